"""Training and the TC worst case on the device of ``--device`` (``cpu`` by default; ``benchmarks/device_check.sh``
runs these on ``cuda``): the networks live there, a resumed run is the whole run, and the agent file a GPU run
writes loads and acts alike on the CPU."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from tcmdp.deep.agents import TD3Config
from tcmdp.deep.evaluation.api import ProtocolSettings, evaluate_policy
from tcmdp.deep.evaluation.policy import rowwise_policy
from tcmdp.deep.train import TrainConfig, Trainer, prepare_run_dir
from tcmdp.deep.train.checkpoint import load_run_agent


def _config(method: str, device: str) -> TrainConfig:
    td3 = TD3Config(learning_starts=100, batch_size=32, hidden=32)
    return TrainConfig(
        env="Pendulum-v1",
        method=method,
        device=device,
        steps=300,
        td3=td3,
        log_every=100,
        checkpoint_every=150,
        metrics="jsonl",
    )


def _rows(path) -> list[dict]:
    # Wall-clock fields differ between any two runs; the rest is the run's arithmetic.
    return [{k: v for k, v in json.loads(line).items() if k not in ("sps", "time")} for line in open(path)]


def _same(a, b, device: str) -> None:
    if device == "cpu":
        assert a == b
    else:  # cuBLAS may pick other kernels between processes: equal to float32 rounding, not bit for bit
        np.testing.assert_allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("method", ["TD3", "TC-M2TD3"])
def test_a_run_on_the_device_trains_there_and_resumes_as_the_whole_run(tmp_path, device, method):
    torch.set_num_threads(1)
    cfg = _config(method, device)
    whole = Trainer(cfg, prepare_run_dir(tmp_path / "whole", cfg), progress=False)
    assert {p.device.type for p in whole.agent.core.actor.parameters()} == {torch.device(device).type}
    assert whole.run() == "done"
    cut = Trainer(cfg, prepare_run_dir(tmp_path / "cut", cfg), progress=False)
    cut.run(until=150)
    on = Trainer(cfg, tmp_path / "cut", resume=True, progress=False)
    assert on.step == 150 and on.run() == "done"
    a, b = _rows(tmp_path / "whole" / "metrics.jsonl"), _rows(tmp_path / "cut" / "metrics.jsonl")
    assert [r["step"] for r in a] == [r["step"] for r in b] == [100, 200, 300]
    for x, y in zip(a, b, strict=True):
        keys = sorted(k for k in x if isinstance(x[k], float | int) and x[k] is not None)
        _same([x[k] for k in keys], [y[k] for k in keys], device)


def test_an_agent_trained_on_the_device_acts_alike_on_the_cpu(tmp_path, device):
    torch.set_num_threads(1)
    cfg = _config("TC-M2TD3", device)
    trainer = Trainer(cfg, prepare_run_dir(tmp_path / "run", cfg), progress=False)
    assert trainer.run() == "done"
    on_cpu, _ = load_run_agent(tmp_path / "run", device="cpu")
    assert {p.device.type for p in on_cpu.core.actor.parameters()} == {"cpu"}
    obs = np.random.default_rng(0).normal(size=(16, on_cpu.core.actor.l1.in_features)).astype(np.float32)
    here = rowwise_policy(trainer.agent.core.actor, device)(obs)
    there = rowwise_policy(on_cpu.core.actor, "cpu")(obs)
    np.testing.assert_allclose(here, there, rtol=0, atol=1e-5 if device != "cpu" else 0)


def test_the_tc_worst_case_adversary_trains_on_the_device(tmp_path, device):
    torch.set_num_threads(1)
    sizes = ProtocolSettings.from_flat(
        dict(horizon=20, adversary_steps=60, adversary_learning_starts=20, adversary_episodes=2, planning_samples=0)
    )

    def policy(obs):
        return np.clip(-obs[:, :1], -2.0, 2.0)

    runs = {
        d: evaluate_policy(policy, "Pendulum-v1", tmp_path / d, protocols="tc-worst", sizes=sizes, device=d)["tc-worst"]
        for d in dict.fromkeys(["cpu", device])
    }
    here = runs[device]
    assert here["natures"]["learned"]["cost"]["training_steps"] == 60
    # The worst case is the least mean return of the natures, the zero nature among them.
    assert here["mean"] == min(n["mean"] for n in here["natures"].values()) <= here["natures"]["zero"]["mean"]
    # Only the learned adversary runs on the device: every other nature plays the same episodes on any.
    for name in ("planning", "horizon", "search", "zero"):
        assert here["natures"][name]["returns"] == runs["cpu"]["natures"][name]["returns"]
