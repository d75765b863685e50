import json

import numpy as np
import pytest

from tcmdp import Ball, make_schedule, param_space
from tcmdp.deep.envs import make_env
from tcmdp.deep.envs.parametric import stream_rng
from tcmdp.deep.evaluation.api import Evaluation, ProtocolSettings, evaluate_run
from tcmdp.deep.evaluation.fixed import evaluate_fixed, run_schedule
from tcmdp.deep.evaluation.protocol import Partial
from tcmdp.deep.evaluation.static import evaluate_static
from tcmdp.deep.evaluation.tc_worst import AdversaryConfig, TCWorstCase, evaluate_tc_worst
from tcmdp.deep.train import TrainConfig, Trainer, prepare_run_dir
from tcmdp.schedules import FIXED_ADVERSARIES


def pd_policy(obs: np.ndarray) -> np.ndarray:
    """A scripted Pendulum controller: torque against the angle and the angular velocity."""
    cos, sin, thdot = obs[:, 0], obs[:, 1], obs[:, 2]
    return np.clip(-2.0 * np.arctan2(sin, cos) - 0.5 * thdot, -2.0, 2.0)[:, None].astype(np.float32)


def one_episode(psi, seed, steps):
    env = make_env("Pendulum-v1", max_episode_steps=steps)
    obs, _ = env.reset(seed=seed, options={"psi": psi})
    total, done = 0.0, False
    while not done:
        obs, r, terminated, truncated, _ = env.step(pd_policy(obs[None])[0])
        total += r
        done = terminated or truncated
    return total


def test_static_worst_case_is_the_min_of_per_point_means(tmp_path):
    result = evaluate_static(
        "Pendulum-v1",
        "vanilla",
        pd_policy,
        tmp_path / "static.json",
        grid_size=2,
        episodes=2,
        n_envs=3,
        seed=5,
        max_episode_steps=40,
        progress=False,
    )
    grid = param_space("Pendulum-v1").grid(2)
    assert np.allclose(result["psi"], grid)
    brute = np.array([[one_episode(psi, 5 + e * len(grid) + j, 40) for e in range(2)] for j, psi in enumerate(grid)])
    np.testing.assert_allclose(result["returns"], brute, rtol=1e-6)
    means = brute.mean(axis=1)
    assert result["worst"] == pytest.approx(means.min())
    assert result["average"] == pytest.approx(means.mean())
    assert result["worst_psi"] == grid[np.argmin(means)].tolist()
    assert not (tmp_path / "static.partial.json").exists()


def test_static_resumes_from_partial_results(tmp_path):
    out = tmp_path / "static.json"
    settings = {"grid_size": 2, "episodes": 1, "seed": 0, "max_episode_steps": 10, "agent": "", "n_envs": 2}
    Partial(out.with_suffix(".partial.json"), settings).save("0", [[-1.0], [-2.0]])  # first chunk "done"
    result = evaluate_static(
        "Pendulum-v1",
        "vanilla",
        pd_policy,
        out,
        grid_size=2,
        episodes=1,
        n_envs=2,
        seed=0,
        max_episode_steps=10,
        progress=False,
    )
    assert result["returns"][:2] == [[-1.0], [-2.0]]
    assert result["returns"][2][0] == pytest.approx(one_episode(param_space("Pendulum-v1").grid(2)[2], 2, 10))


def test_static_discards_partial_results_of_another_chunking(tmp_path):
    out = tmp_path / "static.json"
    settings = {"grid_size": 2, "episodes": 1, "seed": 0, "max_episode_steps": 10, "agent": "", "n_envs": 1}
    Partial(out.with_suffix(".partial.json"), settings).save("0", [[-1.0]])
    result = evaluate_static(
        "Pendulum-v1",
        "vanilla",
        pd_policy,
        out,
        grid_size=2,
        episodes=1,
        n_envs=2,
        seed=0,
        max_episode_steps=10,
        progress=False,
    )
    grid = param_space("Pendulum-v1").grid(2)
    np.testing.assert_allclose(result["returns"], [[one_episode(psi, j, 10)] for j, psi in enumerate(grid)])


def test_fixed_resumes_from_partial_results_schedule_by_schedule(tmp_path):
    out = tmp_path / "fixed.json"
    kw = {"schedules": ["cosine", "linear"], "radius": 0.1, "horizon": 15, "episodes": 2, "seed": 4}
    whole = evaluate_fixed("Pendulum-v1", "vanilla", pd_policy, tmp_path / "whole.json", progress=False, **kw)
    settings = {**kw, "units": "normalized", "agent": ""}
    # "cosine" is done in the partial file (with numbers no rollout gives): it is taken as is, not redone.
    marker = {"returns": [1.0, 2.0], "mean": 1.5, "std": 0.5, "psi_path_episode0": [[1.0, 1.0]]}
    Partial(out.with_suffix(".partial.json"), settings).save("cosine", marker)
    calls = []

    def counting(obs):
        calls.append(len(obs))
        return pd_policy(obs)

    result = evaluate_fixed("Pendulum-v1", "vanilla", counting, out, progress=False, **kw)
    assert result["schedules"]["cosine"] == marker
    assert result["schedules"]["linear"] == whole["schedules"]["linear"]
    assert len(calls) == 15  # one batched call per step of the one schedule left
    assert not out.with_suffix(".partial.json").exists()
    assert json.loads(out.read_text()) == result
    # Finished: a third call neither steps the policy nor rewrites the file.
    before = out.stat().st_mtime_ns
    assert evaluate_fixed("Pendulum-v1", "vanilla", counting, out, progress=False, **kw) == result
    assert len(calls) == 15 and out.stat().st_mtime_ns == before
    # A partial file of other settings (another seed) is not reused.
    again = tmp_path / "again.json"
    Partial(again.with_suffix(".partial.json"), {**settings, "seed": 5}).save("cosine", marker)
    fresh = evaluate_fixed("Pendulum-v1", "vanilla", pd_policy, again, progress=False, **kw)
    assert fresh["schedules"] == whole["schedules"]


@pytest.mark.parametrize("name", FIXED_ADVERSARIES)
def test_fixed_adversaries_follow_tcmdp_schedules(name):
    space = param_space("Pendulum-v1")
    _, paths = run_schedule("Pendulum-v1", "vanilla", pd_policy, name, 0.1, 30, episodes=2, seed=3)
    for e in range(2):
        schedule = make_schedule(name, space, ball=Ball(0.1), horizon=30)
        schedule.reset(stream_rng(3 + e, 1))
        np.testing.assert_allclose(paths[e], schedule.trajectory(31))


def test_tc_worst_adversary_trains_keeps_its_curve_and_resumes(tmp_path):
    cfg = AdversaryConfig(steps=420, radius=0.01, eval_episodes=2, checkpoint_every=100, seed=1, natures=("learned",))
    cfg.td3.batch_size = 32
    result = evaluate_tc_worst("Pendulum-v1", "vanilla", pd_policy, tmp_path / "tc_worst.json", cfg, progress=False)
    # Pendulum episodes last 200 steps: two finished during training, each with the agent's return.
    assert [c["step"] for c in result["curve"]] == [200, 400]
    assert len(result["returns"]) == 2 and result["mean"] == pytest.approx(np.mean(result["returns"]))
    again = TCWorstCase("Pendulum-v1", "vanilla", pd_policy, cfg, tmp_path / "tc_worst_state.pt")
    assert again.step == 420  # restored from the checkpoint, nothing left to train
    # Nature's reward is minus the agent's: the first episode's rewards sum to minus its return.
    rewards = again.buffer.storage[:200, again.buffer.slices["rew"]]
    assert -float(rewards.sum()) == pytest.approx(result["curve"][0]["return"], rel=1e-5)
    assert again.train(progress=False) == result["curve"]


def tiny_run(path, method="TD3"):
    cfg = TrainConfig(env="Pendulum-v1", method=method, steps=60, checkpoint_every=30, log_every=30, seed=0)
    cfg.td3.learning_starts = 30
    cfg.td3.batch_size = 16
    Trainer(cfg, prepare_run_dir(path, cfg), progress=False).run()
    return path


def eval_args(run_dir, protocol="all", step=None, **sizes):
    """The evaluation of ``run_dir`` with tiny protocols (``sizes`` override them)."""
    tiny = dict(
        grid_size=2,
        episodes=1,
        n_envs=4,
        horizon=20,
        fixed_episodes=2,
        adversary_steps=40,
        adversary_episodes=1,
        planning_horizon=1,
        planning_samples=0,
    )
    return Evaluation(run_dir=run_dir, protocol=protocol, step=step), ProtocolSettings.from_flat(tiny | sizes)


def test_an_evaluation_beside_a_static_shard_leaves_the_shards_temporary_file(tmp_path):
    # A sweep runs static shards (no lock) beside the run's locked protocol: taking the lock must not remove the
    # temporary file a live shard is about to rename (it did, and the shard failed with FileNotFoundError).
    run = tiny_run(tmp_path / "run")
    (run / "eval").mkdir(exist_ok=True)
    shard = run / "eval" / ".static.chunk-2.json.abcd1234.tmp"
    shard.write_text("a shard being written")
    stale = run / "eval" / ".fixed.json.abcd1234.tmp"
    stale.write_text("left by a killed write")
    evaluate_run(*eval_args(run, protocol="fixed"), progress=False)
    assert shard.exists() and not stale.exists() and (run / "eval" / "fixed.json").is_file()
    # Once the static protocol has merged its shards, no shard is live: their temporaries go, the others stay.
    other = run / "eval" / ".tc_worst.json.abcd1234.tmp"
    other.write_text("a live write beside the merge")
    evaluate_static("Pendulum-v1", "vanilla", pd_policy, run / "eval" / "static.json", 2, 1, 2, progress=False)
    assert not shard.exists() and other.exists() and (run / "eval" / "static.json").is_file()


def test_evaluate_cli_writes_every_protocol_and_skips_finished_ones(tmp_path, capsys):
    run = tiny_run(tmp_path / "run")
    results = evaluate_run(*eval_args(run), progress=False)
    assert set(results) == {"static", "fixed", "tc-worst"}
    for name in ("static", "fixed", "tc_worst"):
        assert json.loads((run / "eval" / f"{name}.json").read_text())["protocol"] in ("static", "fixed", "tc-worst")
    before = (run / "eval" / "static.json").stat().st_mtime_ns
    evaluate_run(*eval_args(run, "static"), progress=False)
    assert (run / "eval" / "static.json").stat().st_mtime_ns == before  # finished: not redone
    # Another agent (an earlier snapshot) is evaluated afresh, not served the final agent's results.
    evaluate_run(*eval_args(run, "static", step=30), progress=False)
    saved = json.loads((run / "eval" / "static.json").read_text())
    assert saved["settings"]["agent"].startswith("agent-000000030.pt:")


def test_evaluate_bad_input(tmp_path):
    with pytest.raises(ValueError, match="has no config.json"):
        evaluate_run(*eval_args(tmp_path))
    (tmp_path / "config.json").write_text(json.dumps({"env": "Pendulum-v1", "method": "TD3", "steps": 300, "seed": 0}))
    with pytest.raises(ValueError, match=r"has no agent file in agents/ \(no checkpoint was written yet\)"):
        evaluate_run(*eval_args(tmp_path))
    with pytest.raises(ValueError, match="protocol must be one of .*got 'worst'"):
        evaluate_run(*eval_args(tmp_path, "worst"))
    run = tiny_run(tmp_path / "run")
    with pytest.raises(ValueError, match="fixed_episodes must be a positive integer, got 0"):
        evaluate_run(*eval_args(run, fixed_episodes=0))


def test_evaluate_cli_without_progress_bars_prints_only_its_news(tmp_path, capsys):
    from tcmdp.cli import main as cli_main

    run = tiny_run(tmp_path / "run")
    argv = ["evaluate", str(run), "--protocol", "fixed", "--horizon", "20", "--fixed-episodes", "1", "--no-progress"]
    assert cli_main(argv) == 0
    out, err = capsys.readouterr()
    assert "fixed adversaries:" in out and "results in" in out
    assert "it/s" not in err and "%|" not in err  # no tqdm bar


def test_the_adversarys_learning_starts_is_checked_recorded_and_not_served_stale(tmp_path):
    for bad, message in (
        (-1, "must be >= 0, got -1"),
        (1.5, "must be an integer, got 1.5"),
        (True, "must be an integer, got True"),
    ):
        with pytest.raises(ValueError, match=f"adversary_learning_starts {message}"):
            ProtocolSettings.from_flat({"adversary_learning_starts": bad})
    run = tiny_run(tmp_path / "run")
    evaluate_run(*eval_args(run, "tc-worst", adversary_learning_starts=5), progress=False)
    first = json.loads((run / "eval" / "tc_worst.json").read_text())
    assert first["settings"]["td3"]["learning_starts"] == 5
    # Another learning_starts is another adversary: its result is computed, not the first one's served.
    evaluate_run(*eval_args(run, "tc-worst", adversary_learning_starts=10), progress=False)
    again = json.loads((run / "eval" / "tc_worst.json").read_text())
    assert again["settings"]["td3"]["learning_starts"] == 10  # at most a quarter of the 40-step cap
