"""Tiny training configs for the agent tests: small networks and budgets, the real code paths."""

from __future__ import annotations

from pathlib import Path

import torch

from tcmdp.deep.agents import TD3Config
from tcmdp.deep.train import TrainConfig, Trainer, prepare_run_dir

torch.set_num_threads(1)  # the test machine is shared; one thread avoids oversubscription stalls


def tiny_config(env: str = "Pendulum-v1", method: str = "TD3", steps: int = 300, **kwargs) -> TrainConfig:
    td3 = TD3Config(learning_starts=kwargs.pop("learning_starts", 100), batch_size=32, hidden=32)
    defaults = {"log_every": 100, "checkpoint_every": 150}
    return TrainConfig(env=env, method=method, steps=steps, td3=td3, **{**defaults, **kwargs})


def train(cfg: TrainConfig, out: Path, callback=None) -> Trainer:
    trainer = Trainer(cfg, prepare_run_dir(out, cfg), progress=False)
    trainer.run(callback)
    return trainer


LEARNED = -400  # a mean return of 1000 steps above this: the pendulum is swung up and held in most episodes


def train_until_learned(out, method: str, steps: int, seed: int) -> tuple[Trainer, list[float]]:
    """``method`` on Pendulum-v1 until the mean return of 1000 steps passes ``LEARNED`` (at most ``steps``): the
    trainer and every logged window's mean return (5 episodes each)."""
    # The paper's TD3 except a smaller network and batch (speed) and learning_starts 1000 (Pendulum is short).
    td3 = TD3Config(learning_starts=1000, hidden=64, batch_size=128)
    cfg = TrainConfig(
        env="Pendulum-v1", method=method, steps=steps, log_every=1000, checkpoint_every=steps, td3=td3, seed=seed
    )
    trainer = Trainer(cfg, prepare_run_dir(out, cfg), progress=False)
    means: list[float] = []

    def stop_when_learned(t, row):
        means.append(row["return_mean"])
        if row["return_mean"] > LEARNED:
            t.stop()

    trainer.run(callback=stop_when_learned)
    return trainer, means
