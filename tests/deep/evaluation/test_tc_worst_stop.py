"""The TC worst-case adversary trains until its held-out score stops falling, or until its step cap."""

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from test_evaluation import pd_policy

from tcmdp.deep.evaluation.tc_worst import AdversaryConfig, TCWorstCase, converged, evaluate_tc_worst


def first_stop(scores, window, tolerance):
    """The number of scores after which the rule first stops, or None."""
    return next((n for n in range(1, len(scores) + 1) if converged(scores[:n], window, tolerance)), None)


def test_stops_once_a_plateau_fills_the_window():
    # Falls by 10 a scoring until -40 (the 5th score), then stays: the window of 3 after it is no progress.
    scores = [0.0, -10.0, -20.0, -30.0, -40.0, -40.0, -40.0, -40.0, -40.0]
    assert first_stop(scores, window=3, tolerance=0.0) == 8
    # A tolerance of a half: after 7 scores the window's best (-40) is 10 below the best before it (-30), within
    # half of 30; after 6 it is 20 below -20, more than half.
    assert first_stop(scores, window=3, tolerance=0.5) == 7


def test_a_fall_within_the_tolerance_is_no_progress():
    assert converged([-100.0, -100.5, -100.9], window=2, tolerance=0.01)
    assert not converged([-100.0, -100.5, -101.1], window=2, tolerance=0.01)
    # Near zero the tolerance is absolute, not relative to a vanishing best.
    assert converged([0.0, -0.005, -0.009], window=2, tolerance=0.01)


@given(
    st.floats(-1e4, 1e4),
    st.lists(st.floats(0.02, 1.0), min_size=1, max_size=30),
    st.integers(1, 6),
)
def test_hits_the_cap_while_the_curve_keeps_falling(start, falls, window):
    # Every score falls below the one before by more than 1% of its size (and at least 0.02): never converged.
    scores = [start]
    for fall in falls:
        scores.append(scores[-1] - max(fall * max(abs(scores[-1]), 1.0), 0.02))
    assert first_stop(scores, window, tolerance=0.01) is None


@given(st.lists(st.floats(-1e4, 1e4), min_size=1, max_size=20), st.integers(1, 6))
def test_a_rising_or_flat_tail_stops_after_the_window(head, window):
    # After the best score, nothing lower: the rule stops at the window's end at the latest.
    scores = [*head, *[max(head)] * window]
    n = first_stop(scores, window, tolerance=0.0)
    assert n is not None and n <= len(head) + window


def test_needs_more_scores_than_the_window():
    assert not converged([1.0, 1.0], window=2, tolerance=1.0)


def tiny(**overrides):
    cfg = AdversaryConfig(
        **{
            "steps": 800,
            "radius": 0.01,
            "eval_episodes": 1,
            "checkpoint_every": 200,
            "score_every": 100,
            "score_episodes": 1,
            "seed": 2,
            "natures": ("learned",),  # the stopping rule is the learned adversary's alone
            **overrides,
        }
    )
    cfg.td3.batch_size = 32
    return cfg


def test_end_to_end_records_the_held_out_curve_and_why_it_stopped(tmp_path):
    # learning_starts is a quarter of the cap (200): scorings at 200, 300, 400, ...; a huge tolerance converges
    # at the (patience + 1)-th of them.
    cfg = tiny(patience=2, tolerance=1e9)
    result = evaluate_tc_worst("Pendulum-v1", "vanilla", pd_policy, tmp_path / "tc_worst.json", cfg, progress=False)
    assert [h["step"] for h in result["held_out"]] == [200, 300, 400]
    assert (result["stop_step"], result["stop_reason"]) == (400, "converged")
    saved = json.loads((tmp_path / "tc_worst.json").read_text())
    assert saved["held_out"] == result["held_out"] and saved["stop_reason"] == "converged"
    assert saved["settings"]["patience"] == 2 and saved["settings"]["score_every"] == 100
    # The held-out episodes have fixed seeds: rescoring the adversary it plays repeats its lowest score.
    game = TCWorstCase("Pendulum-v1", "vanilla", pd_policy, cfg, tmp_path / "tc_worst_state.pt")
    assert game.stop == {"step": 400, "reason": "converged"}
    best = min(result["held_out"], key=lambda h: h["return"])
    assert result["played_step"] == best["step"] == game.best_step
    assert float(game.score().mean()) == pytest.approx(best["return"], rel=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_played_adversary_is_the_best_scored_one_not_the_last(tmp_path, seed):
    cfg = tiny(steps=700, patience=50, seed=seed)
    game = TCWorstCase("Pendulum-v1", "vanilla", pd_policy, cfg, tmp_path / "tc_worst_state.pt")
    game.train(progress=False)
    scores = [h["return"] for h in game.held_out]
    assert game.best_step == game.held_out[int(np.argmin(scores))]["step"]
    # Whichever scoring was lowest, the actor played once training stopped scores exactly that again.
    assert float(game.score().mean()) == pytest.approx(min(scores), rel=1e-6)
    resumed = TCWorstCase("Pendulum-v1", "vanilla", pd_policy, cfg, tmp_path / "tc_worst_state.pt")
    np.testing.assert_array_equal(resumed.evaluate(), game.evaluate())


def test_end_to_end_hits_the_cap(tmp_path):
    cfg = tiny(steps=600, patience=50)
    result = evaluate_tc_worst("Pendulum-v1", "vanilla", pd_policy, tmp_path / "tc_worst.json", cfg, progress=False)
    assert (result["stop_step"], result["stop_reason"]) == (600, "cap")
    assert [h["step"] for h in result["held_out"]] == [200, 300, 400, 500, 600]


def test_a_killed_run_resumes_exactly(tmp_path, monkeypatch):
    cfg = tiny(patience=3, tolerance=0.0)
    whole = TCWorstCase("Pendulum-v1", "vanilla", pd_policy, cfg, tmp_path / "whole.pt")
    whole.train(progress=False)

    save = TCWorstCase._save

    def save_then_die(self):
        save(self)
        if self.step == 400:
            raise KeyboardInterrupt

    monkeypatch.setattr(TCWorstCase, "_save", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        TCWorstCase("Pendulum-v1", "vanilla", pd_policy, cfg, tmp_path / "killed.pt").train(progress=False)
    monkeypatch.setattr(TCWorstCase, "_save", save)
    resumed = TCWorstCase("Pendulum-v1", "vanilla", pd_policy, cfg, tmp_path / "killed.pt")
    assert resumed.step == 400 and len(resumed.held_out) == 3
    resumed.train(progress=False)
    assert resumed.held_out == whole.held_out and resumed.stop == whole.stop and resumed.curve == whole.curve
    np.testing.assert_array_equal(resumed.evaluate(), whole.evaluate())
