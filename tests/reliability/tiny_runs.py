"""The smallest real training runs, for the reliability tests: Pendulum-v1, a 16-unit network, a few hundred steps."""

from __future__ import annotations

from pathlib import Path

from tcmdp.deep.agents import TD3Config
from tcmdp.deep.train import TrainConfig, Trainer, prepare_run_dir


def tiny_config(steps: int = 300, checkpoint_every: int = 150) -> TrainConfig:
    """A TD3 run of ``steps`` steps that learns from step 100, logging every 100 steps."""
    td3 = TD3Config(learning_starts=100, batch_size=8, hidden=16)
    return TrainConfig(env="Pendulum-v1", steps=steps, checkpoint_every=checkpoint_every, log_every=100, td3=td3)


def trained(out: Path, cfg: TrainConfig, until: int | None = None) -> Trainer:
    """``cfg`` trained in the fresh directory ``out`` to its end (or paused at ``until``, its writer closed)."""
    trainer = Trainer(cfg, prepare_run_dir(out, cfg), progress=False)
    assert trainer.run(until=until) == ("done" if until is None else "paused")
    if until is not None:
        trainer.writer.close()
    return trainer
