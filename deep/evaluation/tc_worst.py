"""Time-constrained worst case: a TD3 adversary trained against the frozen agent, then evaluated.

The adversary is the plain TD3 agent of :mod:`tcmdp.deep.agents` on nature's side of the game (docs/design.md#the-game):
it observes ``z_t = [s_t, a_t, u_t]`` (raw state, the frozen agent's deterministic action, normalised psi),
plays ``x_t in [-1, 1]^d`` mapped to ``b_t`` in ``B(0, radius)`` (0.001 in the paper), and is rewarded
``-r_t``. Its training curve (the agent's episodic return, which should fall) is kept as the paper's
sanity check. Then ``eval_episodes`` episodes with the adversary's deterministic policy give the score.
A checkpoint (adversary, buffer, counters, RNG states) in ``eval/tc_worst_state.pt`` lets a killed run
resume; the episode in flight restarts. It is checksummed and read as tensors and plain values only, as the
training checkpoints are (:func:`tcmdp.deep.train.checkpoint.read_sealed`): a damaged one is discarded with a
warning (the adversary trains afresh), and one that holds other objects is refused, never unpickled.

Why a second TD3 loop beside :meth:`tcmdp.deep.train.Trainer.run`: there the learner is the agent and nature
is part of the env; here the learner is nature, the frozen agent acts inside each step (it builds the
adversary's observation), the reward is ``-r``, and the state lives in one file under ``eval/`` rather than a
run directory with metrics and agent files. One loop for both would need a wrapper env around the frozen agent
and would change this protocol's numbers (its RNG draws and update schedule differ from the trainer's).
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from tcmdp import Ball
from tcmdp.deep.agents import METHODS, Agent, EnvInfo, ReplayBuffer, TD3Config
from tcmdp.deep.envs import make_env
from tcmdp.deep.evaluation.protocol import Partial, run_protocol
from tcmdp.deep.train.checkpoint import read_sealed
from tcmdp.io import CorruptFile, atomic_write_sealed


@dataclass
class AdversaryConfig:
    """The evaluation adversary. The paper trains it for 5M steps with L = 0.001 (its appendix figure)."""

    steps: int = 5_000_000
    radius: float = 0.001
    units: str = "raw"  # of the radius, as the TC methods train by default (docs/protocol.md)
    eval_episodes: int = 10
    checkpoint_every: int = 50_000
    seed: int = 0
    td3: TD3Config = dataclasses.field(default_factory=TD3Config)

    def __post_init__(self) -> None:
        if isinstance(self.td3, dict):
            self.td3 = TD3Config(**self.td3)
        for name in ("steps", "eval_episodes", "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        Ball(self.radius, units=self.units)
        if self.td3.batch_size is None:
            self.td3 = dataclasses.replace(self.td3, batch_size=256)
        # A short adversary run still learns: never wait longer than a quarter of it.
        self.td3 = dataclasses.replace(self.td3, learning_starts=min(self.td3.learning_starts, self.steps // 4))


class TCWorstCase:
    """Trains the adversary of ``cfg`` against ``policy`` on ``env_name`` (agent observation ``variant``)."""

    def __init__(
        self,
        env_name: str,
        variant: str,
        policy: Callable[[np.ndarray], np.ndarray],
        cfg: AdversaryConfig,
        state_path: Path,
        device: str = "cpu",
        agent: str = "",
    ) -> None:
        self.cfg, self.policy, self.state_path = cfg, policy, state_path
        self.settings = {"env": env_name, "variant": variant, "agent": agent, **dataclasses.asdict(cfg)}
        self.ball = Ball(cfg.radius, units=cfg.units)
        self.env = make_env(env_name, nature="tc", variant=variant, psi0="uniform", ball=self.ball)
        space = self.env.get_wrapper_attr("param_space")
        self.sd = int(self.env.get_wrapper_attr("state_dim"))
        act_dim = int(self.env.get_wrapper_attr("agent_action_space").shape[0])
        self.d = space.d
        z_dim = self.sd + act_dim + space.d
        ones = np.ones(space.d, dtype=np.float32)
        info = EnvInfo(z_dim, space.d, z_dim, -ones, ones, space, self.ball)
        torch.manual_seed(cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)
        self.adversary = Agent(METHODS["TD3"], info, cfg.td3, torch.device(device), self.rng)
        self.buffer = ReplayBuffer(min(cfg.td3.buffer_size, cfg.steps), z_dim, space.d, space, torch.device(device))
        self.step, self.curve = 0, []
        if state_path.is_file():
            self._load()  # resume a killed run

    def _z(self, obs: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = self.policy(obs[None])[0]
        return a, np.concatenate([obs[: self.sd], a, u]).astype(np.float32)

    def train(self, progress: bool = True) -> list[dict]:
        cfg, buf, adv = self.cfg, self.buffer, self.adversary
        starts, batch = cfg.td3.learning_starts, cfg.td3.batch_size
        obs, info = self.env.reset(seed=int(self.rng.integers(2**31)))
        a, z = self._z(obs, info["u"])
        ep_return = 0.0
        zero = np.zeros(self.d, dtype=np.float32)  # the adversary is nature here: no nature of its own
        bar = tqdm(total=cfg.steps, initial=self.step, desc="tc-worst adversary", unit="step", disable=not progress)
        with bar:
            while self.step < cfg.steps:
                x = adv.random_action()[0] if self.step < starts else adv.act(z, info["u"])[0]
                next_obs, r, terminated, truncated, info = self.env.step((a, x))
                a_next, z_next = self._z(next_obs, info["u"])
                buf.add(z, x, zero, -float(r), terminated, info["psi_prev"], info["psi"], z_next)
                if self.step >= starts:
                    adv.update(buf.sample(batch), self.step - starts)
                ep_return += float(r)
                self.step += 1
                bar.update(1)
                if terminated or truncated:
                    self.curve.append({"step": self.step, "return": ep_return})
                    bar.set_postfix(agent_return=f"{ep_return:.1f}")
                    obs, info = self.env.reset(seed=int(self.rng.integers(2**31)))
                    a, z = self._z(obs, info["u"])
                    ep_return = 0.0
                else:
                    a, z = a_next, z_next
                if self.step % cfg.checkpoint_every == 0 or self.step == cfg.steps:
                    self._save()
        return self.curve

    def evaluate(self) -> np.ndarray:
        """Returns of ``eval_episodes`` episodes against the adversary's deterministic policy."""
        returns = []
        for e in range(self.cfg.eval_episodes):
            obs, info = self.env.reset(seed=self.cfg.seed + 10_000 + e)
            total, done = 0.0, False
            while not done:
                a, z = self._z(obs, info["u"])
                obs, r, terminated, truncated, info = self.env.step((a, self.adversary.policy(z)))
                total += float(r)
                done = terminated or truncated
            returns.append(total)
        return np.array(returns)

    def _save(self) -> None:
        state = {
            "settings": self.settings,
            "adversary": self.adversary.state_dict(),
            "buffer": self.buffer.state_dict(),
            "step": self.step,
            "curve": self.curve,
            "rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
        }
        atomic_write_sealed(self.state_path, lambda f: torch.save(state, f))

    def _load(self) -> None:
        try:
            state = read_sealed(self.state_path, self.buffer.device, remedy="remove it to train the adversary afresh")
        except CorruptFile as exc:  # truncated, or from a tcmdp that wrote it unsealed: only progress is lost
            print(f"warning: {exc}; the tc-worst adversary trains afresh", file=sys.stderr)
            return
        if state.get("settings") != self.settings:
            return  # a checkpoint of another configuration: start afresh
        self.adversary.load_state_dict(state["adversary"])
        self.buffer.load_state_dict(state["buffer"])
        self.step, self.curve = int(state["step"]), list(state["curve"])
        self.rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])


def evaluate_tc_worst(
    env_name: str,
    variant: str,
    policy: Callable[[np.ndarray], np.ndarray],
    out: Path,
    cfg: AdversaryConfig,
    device: str = "cpu",
    progress: bool = True,
    agent: str = "",
) -> dict:
    """Run (or resume) the TC worst-case protocol and write ``out``; returns the result. ``agent`` identifies
    the evaluated agent: neither results nor an adversary checkpoint of another agent are reused."""
    settings = {
        "steps": cfg.steps,
        "radius": cfg.radius,
        "units": cfg.units,
        "eval_episodes": cfg.eval_episodes,
        "seed": cfg.seed,
        "agent": agent,
    }

    def compute(partial: Partial) -> dict:
        # One chunk, the adversary's training, resumes from its own torch checkpoint (networks and replay buffer
        # do not fit a JSON partial file), so ``partial`` stays empty.
        game = TCWorstCase(env_name, variant, policy, cfg, out.with_name("tc_worst_state.pt"), device, agent)
        curve = game.train(progress)
        returns = game.evaluate()
        return {"returns": returns.tolist(), "mean": float(returns.mean()), "std": float(returns.std()), "curve": curve}

    return run_protocol("tc-worst", out, settings, compute)
