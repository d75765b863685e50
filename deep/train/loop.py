"""The training loop: :class:`Trainer` plays the game between the agent, nature and the env for one run.

A run directory holds (docs/design.md#runs):

- ``config.json``: the :class:`~tcmdp.deep.train.TrainConfig` and the run's ``run_id``, written first by
  :func:`~tcmdp.deep.train.prepare_run_dir`;
- ``metrics.csv`` or ``metrics.jsonl``: one row every ``log_every`` steps (episodic return, losses, SPS,
  psi and adversary statistics, method statistics), and ``tb/`` with the same scalars for TensorBoard;
- ``checkpoint.pt``: everything needed to continue (agent, optimisers, replay buffer, RNG states, counters),
  rewritten atomically every ``checkpoint_every`` steps, at the end, and on SIGINT/SIGTERM;
  ``agents/agent-STEP.pt``: the agent alone at each checkpoint (for learning curves and evaluation).

``Trainer(cfg, out, resume=True)`` continues from ``checkpoint.pt``: the counters, buffer, networks, RNGs and the
metrics window in progress are restored, metric rows written after the checkpoint are dropped, and the episode in
flight is replayed: the checkpoint holds its reset seed, its psi_0 and every action sent to the env, and the env,
reset alike and stepped with them, is back in the state it had (the agent neither acts nor learns during the
replay). So on the CPU of the same machine, with the config unchanged, a run resumed from any checkpoint, periodic
or written on SIGTERM mid-episode, is the uninterrupted run, every ``sps`` aside. A replay that ends in another
observation (another CPU's float path) warns and goes on from where it ended; one whose episode ends before its
recorded actions do warns and starts a new episode. (A run resumed with more ``steps`` is the shorter run trained
on, which is the longer run only for methods without a schedule over the run's steps, docs/sweep.md.) A NaN or
infinite loss or action stops the run with an error before the next checkpoint is written, so the checkpoint it
names is the last good one (its checksum verified). The checkpoint records the run's config and its ``run_id``
(from ``config.json``): a resume whose config disagrees with it (a hand-edited ``config.json``) is refused,
``steps`` aside (it may extend the run), and a checkpoint of another run is never resumed.
The same seed gives the same run on the CPU (torch, numpy and env seeds all derive from ``seed``).
"""

from __future__ import annotations

import math
import os
import signal
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from tcmdp.deep.agents import Agent, EnvInfo, ReplayBuffer, make_agent
from tcmdp.deep.train.checkpoint import (
    IDENTITY,
    agent_identity,
    last_good_checkpoint,
    read_checkpoint,
    write_checkpoint,
)
from tcmdp.deep.train.config import TrainConfig
from tcmdp.deep.train.metrics import MetricsWindow, append_row, metrics_path, truncate_rows
from tcmdp.deep.train.rundir import check_fresh, run_id, write_config


class NonFiniteLoss(RuntimeError):
    """A loss or an action became NaN or infinite; the run stopped without overwriting its last good checkpoint."""


class Trainer:
    """Trains one :class:`~tcmdp.deep.train.TrainConfig` in the run directory ``out``: the game of
    docs/design.md#the-game.

    Constructing a trainer reads files (a resumed run's checkpoint) but never writes or deletes any: a fresh run
    needs a directory prepared by :func:`~tcmdp.deep.train.prepare_run_dir`, and :meth:`run` is what writes.

    Parameters
    ----------
    cfg
        The run's config (for a resumed run, the saved one, ``steps`` possibly extended).
    out
        The run directory.
    resume
        Continue the run in ``out`` from its ``checkpoint.pt``. Otherwise ``out`` must be freshly prepared for
        ``cfg`` (``ValueError`` if it is not, or if it already holds a run).
    progress
        Show a tqdm bar with the rate and ETA.
    """

    def __init__(self, cfg: TrainConfig, out: str | os.PathLike, resume: bool = False, progress: bool = True) -> None:
        self.cfg, self.out, self.progress, self.resumed = cfg, Path(out), progress, resume
        if not resume:
            check_fresh(self.out, cfg)
        self.run_id = run_id(self.out)
        spec = cfg.spec
        torch.manual_seed(cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)
        self.device = torch.device(cfg.device)
        self.env = cfg.make_env()
        self.info = EnvInfo.from_env(self.env, cfg.ball())
        self.agent: Agent = make_agent(spec, self.info, cfg.td3, self.device, self.rng)
        self.buffer = ReplayBuffer(
            min(cfg.td3.buffer_size, cfg.steps), self.info.obs_dim, self.info.act_dim, self.info.space, self.device
        )
        self.step = self.updates = self.episodes = 0
        self._stop: int | None = None
        self._rollout: tuple | None = None  # (obs, info, return, length) of the episode in flight
        self._episode: dict[str, Any] | None = None  # how to replay it: reset seed, psi_0, actions, last obs
        self.writer: Any = None
        self.loss_names = ["critic_loss", "actor_loss"] + (
            ["adv_critic_loss", "adv_actor_loss"] if spec.family == "rarl" else []
        )
        self.metrics_path = metrics_path(self.out, cfg.metrics)
        self._latest_good = True  # whether checkpoint.pt verified: only a good one may become checkpoint.prev.pt
        self.window = MetricsWindow(self.info.space.d, self.step)
        if resume:
            self._load_checkpoint()

    # --- the loop -----------------------------------------------------------------------------------------
    def run(self, callback: Callable[[Trainer, dict[str, Any]], None] | None = None, until: int | None = None) -> str:
        """Train until ``cfg.steps``; returns "done" or "interrupted" (SIGINT/SIGTERM). ``callback(trainer,
        row)`` runs after each metrics row (tests use it to stop early or inject faults). With ``until``, return
        "paused" at that step instead; a later ``run`` continues the same episode."""
        from tqdm import tqdm

        cfg, env, agent, buffer = self.cfg, self.env, self.agent, self.buffer
        if self.step == 0:
            cfg.check_learns()
        batch_size, learning_starts = cfg.td3.batch_size, cfg.td3.learning_starts
        end = cfg.steps if until is None else min(until, cfg.steps)
        no_x = np.zeros(self.info.space.d, dtype=np.float32)
        if self.writer is None:
            self._open()
        bar = tqdm(total=cfg.steps, initial=self.step, unit="step", disable=not self.progress, mininterval=1.0)
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            obs, info, ep_return, ep_length = self._rollout or (None, None, 0.0, 0)
            while self.step < end and self._stop is None:
                if obs is None:
                    # Seeded from the run's RNG and only when the next episode begins, so a resumed run draws the
                    # seeds the uninterrupted run draws.
                    seed = cfg.seed if self.step == 0 else int(self.rng.integers(2**31))
                    obs, info = self._begin_episode(seed, agent.episode_psi(self.step, cfg.steps))
                    ep_return, ep_length = 0.0, 0
                u = info["u"]
                if self.step < learning_starts:
                    a, x = agent.random_action()
                else:
                    a, x = agent.act(obs, u)
                    if not (np.isfinite(a).all() and (x is None or np.isfinite(x).all())):
                        self._stop_non_finite(f"non-finite action at step {self.step}: the networks hold NaN/inf")
                next_obs, reward, terminated, truncated, info = env.step((a, x) if agent.adversarial else a)
                self._record(a, x, next_obs)
                x = no_x if x is None else x
                buffer.add(obs, a, x, reward, terminated, info["psi_prev"], info["psi"], next_obs)
                self.window.observe(u, info["u"], x if agent.adversarial else None)
                ep_return += reward
                ep_length += 1
                self.step += 1
                if self.step > learning_starts:
                    self.window.add_losses(agent.update(buffer.sample(batch_size), self.updates))
                    self.updates += 1
                if terminated or truncated:
                    self._episode_end(ep_return, ep_length)
                    agent.end_episode(ep_length)
                    obs, self._episode = None, None
                else:
                    obs = next_obs
                if self.step % 100 == 0:
                    bar.update(self.step - bar.n)
                if self.step % cfg.log_every == 0:
                    row = self._log()
                    bar.set_postfix(sps=f"{row['sps']:.0f}", ret=row["return_mean"])
                    if callback is not None:
                        callback(self, row)
                if self.step % cfg.checkpoint_every == 0 or self.step == cfg.steps:
                    self.save_checkpoint()
            self._rollout = (obs, info, ep_return, ep_length)
            if self._stop is not None:
                self.save_checkpoint()
        except BaseException:
            self.writer.close()
            raise
        finally:
            for s, handler in old.items():
                signal.signal(s, handler)
            bar.close()
        if self.step < cfg.steps and self._stop is None:
            return "paused"
        self.writer.close()
        return "done" if self._stop is None else "interrupted"

    def stop(self, signum: int = signal.SIGINT) -> None:
        """Ask the loop to stop after the current step (what SIGINT/SIGTERM do)."""
        self._stop = signum

    @property
    def stop_signal(self) -> int | None:
        """The signal that stopped (or is stopping) the loop; ``None`` when none did."""
        return self._stop

    def _on_signal(self, signum: int, frame: Any) -> None:
        self.stop(signum)

    def _begin_episode(self, seed: int | None, psi: np.ndarray | None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the env with ``seed`` and psi_0 and start the record of the episode in flight; the loop and the
        replay of a checkpoint both begin an episode here, so the record they keep is one."""
        self._episode = {"seed": seed, "psi": psi, "a": [], "x": [], "obs": None}
        return self.env.reset(seed=seed, options=None if psi is None else {"psi": psi})

    def _record(self, a: np.ndarray, x: np.ndarray | None, obs: np.ndarray) -> None:
        """Append one step to the record of the episode in flight (the actions a resume replays)."""
        self._episode["a"].append(a)
        if self.agent.adversarial:
            self._episode["x"].append(x)
        self._episode["obs"] = obs

    def _episode_state(self) -> dict[str, Any] | None:
        """The episode in flight as the checkpoint keeps it (tensors, loadable with ``weights_only=True``)."""
        ep = self._episode
        if ep is None or not ep["a"]:
            return None
        return {
            "seed": ep["seed"],
            "psi": None if ep["psi"] is None else torch.from_numpy(np.array(ep["psi"])),
            "a": torch.from_numpy(np.stack(ep["a"])),
            "x": torch.from_numpy(np.stack(ep["x"])) if ep["x"] else None,
            "obs": torch.from_numpy(np.array(ep["obs"])),
        }

    def _replay(self, ep: dict[str, Any]) -> tuple:
        """Bring the env back into the episode in flight of a checkpoint: reset it with the episode's seed and
        psi_0, step it with the recorded actions; returns the loop's ``(obs, info, return, length)``."""
        psi = None if ep["psi"] is None else ep["psi"].numpy()
        obs, info = self._begin_episode(ep["seed"], psi)
        ep_return, length = 0.0, 0
        actions = ep["a"].numpy()
        for i, a in enumerate(actions):
            x = None if ep["x"] is None else ep["x"][i].numpy()
            obs, reward, terminated, truncated, info = self.env.step((a, x) if self.agent.adversarial else a)
            self._record(a, x, obs)
            ep_return += reward
            length += 1
            if (terminated or truncated) and i + 1 < len(actions):
                self._episode = None
                self._warn_replay(f"ended after {length} of its {len(actions)} steps; a new episode starts")
                return None, None, 0.0, 0
        if not np.array_equal(obs, ep["obs"].numpy()):
            self._warn_replay("replayed to another observation than the checkpoint's; the run goes on from it")
        return obs, info, ep_return, length

    def _warn_replay(self, what: str) -> None:
        warnings.warn(
            f"{self.out}: the episode in flight at step {self.step} {what} (another CPU's float path?)",
            RuntimeWarning,
            stacklevel=4,
        )

    def _open(self) -> None:
        """The first writes of this trainer: a resumed run's config (``steps`` may have been extended) and its
        metrics cut back to the checkpoint, then the TensorBoard writer."""
        from torch.utils.tensorboard import SummaryWriter

        if self.resumed:
            write_config(self.out, self.cfg, self.run_id)
            last = truncate_rows(self.metrics_path, self.step)
            logged = self.step // self.cfg.log_every * self.cfg.log_every  # the last row the checkpoint saw
            if last < logged:
                warnings.warn(
                    f"{self.metrics_path}: its last row is at step {last}, the checkpoint at {self.step}: the rows "
                    f"of steps {last + self.cfg.log_every}-{logged} are missing (the file was cut or restored from "
                    "an older copy) and cannot be logged again; training resumes with that gap",
                    RuntimeWarning,
                    stacklevel=3,
                )
        # Events after the checkpoint are dropped; those of its own step (its metrics row, an episode ending there)
        # were written before it and stay.
        self.writer = SummaryWriter(str(self.out / "tb"), purge_step=self.step + 1 if self.step else None)

    # --- metrics ------------------------------------------------------------------------------------------
    def _episode_end(self, ep_return: float, ep_length: int) -> None:
        self.episodes += 1
        self.window.episode(ep_return, ep_length)
        self.writer.add_scalar("charts/episodic_return", ep_return, self.step)
        self.writer.add_scalar("charts/episodic_length", ep_length, self.step)

    def _losses(self) -> dict[str, float]:
        """Window means of the losses (one host sync); raises :class:`NonFiniteLoss` on NaN/inf."""
        losses = self.window.losses()
        bad = {k: v for k, v in losses.items() if not math.isfinite(v)}
        if bad:
            self._stop_non_finite(f"non-finite loss at step {self.step}: {bad}")
        return losses

    def _stop_non_finite(self, what: str) -> None:
        """Raise :class:`NonFiniteLoss` naming the newest checkpoint whose checksum verifies."""
        good = last_good_checkpoint(self.out)
        last = f"the last good checkpoint is {good}" if good is not None else "no good checkpoint was written yet"
        raise NonFiniteLoss(f"{what}; stopped, {last}")

    def _log(self) -> dict[str, Any]:
        losses = self._losses()
        row = self.window.row(
            self.step, self.episodes, {name: losses.get(name) for name in self.loss_names}, self.agent.adversarial
        )
        row.update(self.agent.stats())
        for key, value in row.items():
            if key != "step" and value is not None:
                self.writer.add_scalar(f"train/{key}", value, self.step)
        append_row(self.metrics_path, row)
        self.window = MetricsWindow(self.info.space.d, self.step)
        return row

    # --- checkpoints --------------------------------------------------------------------------------------
    def save_checkpoint(self) -> Path:
        """Write ``checkpoint.pt`` (and ``agents/agent-STEP.pt``) atomically, after checking the losses.

        Returns
        -------
        Path
            The checkpoint's path.
        """
        self._losses()
        state = {
            "config": self.cfg.to_json(),
            "run_id": self.run_id,
            "step": self.step,
            "updates": self.updates,
            "episodes": self.episodes,
            # The agent file is this entry alone: it says what it is an agent of, so a config edited later is caught.
            "agent": {**self.agent.state_dict(), IDENTITY: agent_identity(self.cfg)},
            "buffer": self.buffer.state_dict(),
            "numpy_rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "cuda_rng": torch.cuda.get_rng_state_all() if self.device.type == "cuda" else None,
            "window": self.window.state_dict(),
            "episode": self._episode_state(),
        }
        path = write_checkpoint(self.out, state, keep_previous=self._latest_good)
        self._latest_good = True
        return path

    def _load_checkpoint(self) -> None:
        state, self._latest_good = read_checkpoint(self.out, self.device, self.run_id)
        check_same_config(self.cfg, state.get("config"), self.out)
        self.step, self.updates, self.episodes = state["step"], state["updates"], state["episodes"]
        self.agent.load_state_dict(state["agent"])
        self.buffer.load_state_dict(state["buffer"])
        self.rng.bit_generator.state = state["numpy_rng"]
        torch.set_rng_state(state["torch_rng"])
        if state["cuda_rng"] is not None:
            torch.cuda.set_rng_state_all(state["cuda_rng"])
        # Checkpoints written before these were kept start a new window and a new episode.
        self.window = MetricsWindow(self.info.space.d, self.step)
        if state.get("window") is not None:
            self.window.load_state_dict(state["window"])
        if state.get("episode") is not None:
            self._rollout = self._replay(state["episode"])


def check_same_config(cfg: TrainConfig, saved: dict[str, Any] | None, out: Path) -> None:
    """``ValueError`` naming every field where ``cfg`` (read from ``config.json``) differs from the config the
    checkpoint was trained with, ``steps`` aside (a resume may extend the run). A checkpoint without a config
    (written before checkpoints recorded one) is not checked."""
    if saved is None:
        return
    given = _flat(cfg.to_json())
    had = _flat(saved)
    diffs = [
        f"{k}={given.get(k)!r} (checkpoint: {had.get(k)!r})"
        for k in sorted(given | had)
        if k != "steps" and given.get(k) != had.get(k)
    ]
    if diffs:
        raise ValueError(
            f"{out / 'config.json'} disagrees with the config its checkpoint was trained with: {', '.join(diffs)};"
            " restore it, or start a new run"
        )


def _flat(obj: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in obj.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out
