"""tcmdp.deep.report.answer: the runs above their static average and each method's harm, on small scores."""

from __future__ import annotations

import numpy as np
import pytest

from tcmdp.deep.report import answer


def test_runs_whose_tc_worst_case_beats_their_static_average_are_counted():
    scores = {"tc_worst": {"A": [-1.0, -5.0], "B": [-2.0]}, "static_average": {"A": [-3.0, -4.0], "B": [-2.0]}}
    assert answer.above_static_average(scores) == {"runs": 3, "above": 1, "per_method": {"A": 1, "B": 0}}


def test_the_harm_is_the_zero_natures_mean_minus_the_tc_worst_case_per_run():
    scores = {
        "tc_worst": {"A": [-10.0, -20.0, -30.0], "B": [-5.0], "C": [-1.0, -2.0]},
        answer.ZERO: {"A": [-10.0, -15.0, -24.0], "B": [-5.0], "C": [-1.0]},  # C's seeds do not pair
    }
    harm = answer.nature_harm(scores)
    a = harm["methods"]["A"]  # harms 0, 5, 6: mean 11/3, s = sqrt(31/3), t_{0.975, 2} = 4.303
    half = 4.302653 * np.sqrt(31 / 3) / np.sqrt(3)
    assert a["harm"] == pytest.approx(11 / 3) and (a["low"], a["high"]) == pytest.approx((11 / 3 - half, 11 / 3 + half))
    assert (a["n"], a["zero"], a["worst"], a["unharmed"]) == (3, pytest.approx(-49 / 3), -20.0, 1)
    assert harm["methods"]["B"]["unharmed"] == 1 and np.isnan(harm["methods"]["B"]["low"])
    assert harm["left_out"] == ["C"] and (harm["runs"], harm["unharmed"]) == (4, 2)
    md = answer.harm_markdown(harm)
    assert "(2 of 4 runs)" in md and "| A | 3 | -16.3 | -20.0 | 3.7 |" in md
    assert "Left out, some runs without the zero nature: C." in md
