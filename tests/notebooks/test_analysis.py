"""The library helpers the notebooks rely on (tcmdp.notebooks, tcmdp.theory.conservatism, ...), on small inputs."""

from __future__ import annotations

import numpy as np
import pytest

from tcmdp import Ball
from tcmdp.bridge.policy import to_gym_return
from tcmdp.markdown import write_table
from tcmdp.notebooks import notebook_settings
from tcmdp.theory import PendulumConfig, make_pendulum, river_swim, theorem2_check, worst_case_oracle
from tcmdp.theory.conservatism import evaluate_policies, formulation_policies
from tcmdp.theory.lipschitz import extremal_sequence


def test_settings_read_the_size_and_output(tmp_path, monkeypatch):
    monkeypatch.setenv("TCMDP_NOTEBOOK_OUT", str(tmp_path))
    monkeypatch.setenv("TCMDP_NOTEBOOK_SIZE", "small")
    assert notebook_settings("nb", tmp_path / "default") == (False, tmp_path / "nb")
    assert (tmp_path / "nb").is_dir()
    monkeypatch.delenv("TCMDP_NOTEBOOK_SIZE")
    assert notebook_settings("nb", tmp_path / "default")[0] is True
    monkeypatch.setenv("TCMDP_NOTEBOOK_SIZE", "huge")
    with pytest.raises(ValueError, match="TCMDP_NOTEBOOK_SIZE.*'huge'"):
        notebook_settings("nb", tmp_path / "default")


def test_write_table_csv_and_markdown(tmp_path):
    md = write_table(tmp_path, "t", [{"a": 1.23456, "b": "x"}], ["a", "b"], digits=2)
    assert md == "| a | b |\n|---|---|\n| 1.23 | x |\n"
    assert (tmp_path / "t.csv").read_text().splitlines() == ["a,b", "1.23456,x"]
    assert (tmp_path / "t.md").read_text() == md


@pytest.mark.parametrize(("L_P", "L_r"), [(0.0, 0.01), (0.02, 0.0), (0.02, 0.01)])
def test_extremal_sequence_meets_its_constants(L_P, L_r):
    seq = extremal_sequence(0.9, L_P, L_r, 20)
    assert seq.observed_constants() == pytest.approx((L_P, L_r))
    check = theorem2_check(seq, np.zeros(2, dtype=int))
    assert check.holds
    if L_P == 0:  # rewards falling linearly from an absorbing-free start: J falls by exactly L_r / (1 - gamma)
        assert check.tightness == pytest.approx(1.0)


def test_gym_return_is_the_discounted_sum_of_minus_cost():
    mdp = make_pendulum(PendulumConfig(n_theta=5, n_thdot=5, n_torque=3, n_psi=2))
    assert to_gym_return(mdp, 1 / (1 - mdp.gamma)) == pytest.approx(0.0)  # r = 1 always: no cost
    from tcmdp.theory.models.pendulum import MAX_COST

    assert to_gym_return(mdp, 0.0) == pytest.approx(-MAX_COST / (1 - mdp.gamma))  # c = c_max always
    # An undiscounted sum over an episode of T steps: the same two ends.
    assert to_gym_return(mdp, 200.0, horizon=200) == pytest.approx(0.0)
    assert to_gym_return(mdp, 0.0, horizon=200) == pytest.approx(-200 * MAX_COST)


def test_policies_under_the_same_tests_on_river_swim():
    mdp = river_swim(n_states=4, n_psi=3)
    radii = [0.0, 0.5, 1.0]
    policies = formulation_policies(mdp, radii, tol=1e-8)
    rows = {r["policy"]: r for r in evaluate_policies(mdp, policies, radii, tol=1e-8)}
    assert set(rows) == {"sa-rect L1", "psi-rect", "TC L=0.5", "TC L=1", "static", "nominal"}
    for p in policies:  # each TC policy's own value is its worst case at its L (the same number, two ways)
        if p.L:
            assert rows[p.name][f"TC worst L={p.L:g}"] == pytest.approx(p.value, abs=1e-6)
    res = worst_case_oracle(mdp, Ball(0.5), policies[1].actions, tol=1e-8)  # psi-rect policy
    assert rows["psi-rect"]["TC worst L=0.5"] == pytest.approx(float((res.v @ mdp.start).min()), abs=1e-9)
