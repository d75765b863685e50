"""Time-constrained worst case: natures played against the frozen agent, the lowest return the worst case.

:func:`evaluate_tc_worst` plays each nature of :data:`NATURES` that the config names, and any natures its caller
builds, on the same evaluation episodes (seeds ``seed + 10_000 + e``, or the static protocol's) in one episode loop
(:func:`tcmdp.deep.evaluation.natures.nature_episodes`); ``tc_worst.json`` records each nature's returns, mean, std
and cost, and the lowest mean as the TC worst case. ``horizon``
(:class:`~tcmdp.deep.evaluation.horizon.HorizonNature`), ``search``
(:class:`~tcmdp.deep.evaluation.search.SearchNature`) and ``planning``
(:class:`~tcmdp.deep.evaluation.planning.PlanningNature`) simulate with the env and need no training; the first
two score whole rests of the episode, which is what finds a slow nature's harm at a small radius
(docs/evaluation.md#the-natures). ``learned`` is the adversary
below, trained first (:class:`LearnedNature` plays its deterministic policy); ``zero`` holds psi at psi_0
(:class:`~tcmdp.deep.evaluation.natures.ZeroNature`), the static value of the same episodes, which a worst case
is never above. Without ``learned`` nothing trains. The episodes' psi_0 is drawn from U(Psi) by their seeds (the
paper's), or with ``start_grid = k`` the episodes are the static protocol's, psi_0 at its k^d grid points and its
seeds: ten uniform draws of psi_0 move the mean by more than nature moves it at a small radius, and on the static
protocol's own episodes the ``zero`` nature's returns are the static protocol's, so the TC worst case is never
above the static value of its episodes.

The adversary is the plain TD3 agent of :mod:`tcmdp.deep.agents` on nature's side of the game (docs/design.md#the-game):
it observes ``z_t = [s_t, a_t, u_t]`` (raw state, the frozen agent's deterministic action, normalised psi),
plays ``x_t in [-1, 1]^d`` mapped to ``b_t`` in ``B(0, radius)`` (0.001 in the paper), and is rewarded
``-r_t``. Its training curve (the agent's episodic return, which should fall) is kept as the paper's
sanity check. ``steps`` is a cap: every ``score_every`` steps the adversary's deterministic policy is scored on
``score_episodes`` held-out episodes (the same seeds each time, apart from the training and evaluation episodes'),
and training stops once that held-out score has stopped falling (:func:`converged`). Then ``eval_episodes``
episodes with the adversary's deterministic policy give its score.
A checkpoint (adversary, buffer, counters, held-out scores, stopping state, RNG states) in
``eval/tc_worst_state.pt`` lets a killed run resume; the episode in flight restarts, so a run resumed from a
checkpoint taken at an episode's end (``checkpoint_every`` a multiple of the episode length) continues exactly.
It is checksummed and read as tensors and plain values only, as the training checkpoints are
(:func:`tcmdp.deep.train.checkpoint.read_sealed`): a damaged one is discarded with a warning (the
adversary trains afresh), and one that holds other objects is refused, never unpickled. The choice of the other
natures is not part of its settings: another choice reuses the trained adversary.

Why a second TD3 loop beside :meth:`tcmdp.deep.train.Trainer.run`: there the learner is the agent and nature
is part of the env; here the learner is nature, the frozen agent acts inside each step (it builds the
adversary's observation), the reward is ``-r``, and the state lives in one file under ``eval/`` rather than a
run directory with metrics and agent files. One loop for both would need a wrapper env around the frozen agent
and would change this protocol's numbers (its RNG draws and update schedule differ from the trainer's).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from tcmdp import Ball
from tcmdp.ball import DEFAULT_RADIUS, DEFAULT_UNITS
from tcmdp.deep.agents import METHODS, Agent, EnvInfo, ReplayBuffer, TD3Config
from tcmdp.deep.envs import make_env
from tcmdp.deep.evaluation.horizon import HorizonConfig, HorizonNature
from tcmdp.deep.evaluation.natures import Nature, ZeroNature, nature_episodes
from tcmdp.deep.evaluation.planning import PlanningConfig, PlanningNature
from tcmdp.deep.evaluation.protocol import Partial, run_protocol
from tcmdp.deep.evaluation.search import SearchConfig, SearchNature
from tcmdp.deep.train.checkpoint import read_sealed
from tcmdp.env_registry import param_space
from tcmdp.io import CorruptFile, atomic_write_sealed
from tcmdp.space import ParamSpace

SCORE_SEED_OFFSET = 20_000  # held-out episodes' seeds: seed + 20_000 + e (evaluation's are seed + 10_000 + e)
PLAYS = "best-held-out"  # the learned adversary plays its actor of the lowest held-out score (TCWorstCase.train)
EVAL_SEED_OFFSET = 10_000  # the evaluation episodes of every nature: seed + 10_000 + e (start_grid 0)
NATURES = ("learned", "planning", "horizon", "search", "zero")  # the natures the protocol can build itself
# The protocol's default: every nature. At a small radius only horizon and search find the harm
# (docs/tc_natures.md); at a large one the planning nature, re-planned each step, is the strongest
# (docs/worst_case_check.md).
DEFAULT_NATURES = ("learned", "planning", "horizon", "search", "zero")
# AdversaryConfig fields that choose the other natures or the evaluation's episodes: they leave the adversary's
# checkpoint valid.
_NOT_TRAINING = ("natures", "planning", "horizon", "search", "eval_episodes", "start_grid")


def nature_names(value: str | Sequence[str], field: str = "natures") -> tuple[str, ...]:
    """The natures ``value`` names (``"learned,planning"`` or a sequence of names), checked against :data:`NATURES`.

    Parameters
    ----------
    value
        Comma-separated names, or a sequence of names.
    field
        What the ``ValueError`` calls the value.

    Returns
    -------
    tuple of str
        The names, in the order given.

    Examples
    --------
    >>> nature_names("planning, learned")
    ('planning', 'learned')
    """
    names = tuple(n.strip() for n in value.split(",")) if isinstance(value, str) else tuple(value)
    if not names or any(n not in NATURES for n in names) or len(set(names)) != len(names):
        raise ValueError(f"{field} must name distinct natures among {list(NATURES)}, got {value!r}")
    return names


def check_start_grid(value: object, field: str) -> None:
    """``ValueError`` naming ``field`` unless ``value`` is 0 (uniform starts) or a grid size k >= 2 (a grid's
    linspace needs both ends of each range)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0 or value == 1:
        raise ValueError(f"{field} must be 0 (psi_0 ~ U(Psi)) or a grid size >= 2, got {value!r}")


def tc_episodes(eval_episodes: int, start_grid: int, d: int) -> int:
    """How many episodes each nature plays: ``eval_episodes`` (uniform starts, ``start_grid = 0``) or
    ``eval_episodes * k^d`` (``eval_episodes`` at each point of the start grid of size ``k`` in ``d`` dimensions)."""
    return eval_episodes * start_grid**d if start_grid else eval_episodes


def tc_starts(cfg: AdversaryConfig, space: ParamSpace) -> tuple[np.ndarray | None, int, int]:
    """The episodes every nature plays: ``(starts, first_seed, n)`` for
    :func:`~tcmdp.deep.evaluation.natures.nature_episodes`.

    With ``cfg.start_grid = 0``, ``eval_episodes`` episodes seeded ``seed + 10_000 + e``, psi_0 drawn by the seed
    (``starts`` is ``None``); with ``start_grid = k``, the static protocol's: episode ``e`` at point ``j`` of the
    k^d grid starts at that point, seeded ``seed + e k^d + j``. ``ValueError`` when those seeds would reach the
    held-out scoring's.
    """
    if not cfg.start_grid:
        return None, cfg.seed + EVAL_SEED_OFFSET, cfg.eval_episodes
    n = tc_episodes(cfg.eval_episodes, cfg.start_grid, space.d)
    if n > SCORE_SEED_OFFSET:
        raise ValueError(
            f"start_grid {cfg.start_grid} with eval_episodes {cfg.eval_episodes} plays {n} episodes, whose "
            f"seeds would reach the held-out scoring's (seed + {SCORE_SEED_OFFSET}): at most {SCORE_SEED_OFFSET}"
        )
    # The row order of np.tile is the static protocol's (tcmdp.deep.envs.vector): episode-major, then point.
    return np.tile(space.grid(cfg.start_grid), (cfg.eval_episodes, 1)), cfg.seed, n


def converged(scores: Sequence[float], window: int, tolerance: float) -> bool:
    """Whether a falling score has stopped falling: the last ``window`` scores beat the best before them by at
    most ``tolerance`` of its size.

    With ``m_old = min(scores[:-window])`` and ``m_new = min(scores[-window:])`` the rule is

        m_old - m_new <= tolerance * max(|m_old|, 1),

    and it needs ``window + 1`` scores. The adversary minimises the agent's return, so lower is better.

    Parameters
    ----------
    scores
        Held-out scores in the order they were taken.
    window
        W, how many of the last scores are compared with the best before them.
    tolerance
        The relative fall below which a window counts as no progress.

    Returns
    -------
    bool
        True when the last ``window`` scores fell by no more than the tolerance.

    Examples
    --------
    >>> converged([-100.0, -200.0, -201.0, -200.5], window=2, tolerance=0.01)
    True
    >>> converged([-100.0, -200.0, -300.0, -400.0], window=2, tolerance=0.01)
    False
    """
    if len(scores) <= window:
        return False
    best_before, best_since = min(scores[:-window]), min(scores[-window:])
    return best_before - best_since <= tolerance * max(abs(best_before), 1.0)


@dataclass
class AdversaryConfig:
    """The evaluation adversary. The paper trains it for 5M steps with L = 0.001 raw (its appendix figure).

    Each field's docstring is also its ``tcmdp evaluate`` option's help where
    :class:`~tcmdp.deep.evaluation.api.ProtocolSettings` names it (``--adversary-steps``, ``--natures``, ...).
    """

    steps: int = 5_000_000
    """The cap on the adversary's training steps (the paper's 5M); it stops earlier once its held-out score has
    stopped falling."""
    radius: float = DEFAULT_RADIUS
    """L of the adversary's ball, in its units (the default of every entry point; the paper's is 0.001 raw)."""
    units: str = DEFAULT_UNITS
    """Units of that L: ``normalized`` or ``raw`` (docs/protocol.md#one-unit-for-l)."""
    eval_episodes: int = 10
    """Evaluation episodes, the same for every nature (with a start grid, episodes per start)."""
    start_grid: int = 0
    """psi_0 of the evaluation's episodes: 0 draws it from U(Psi) with each episode's seed (the paper's); k >= 2
    plays the static protocol's first episodes, as many as the evaluation's, at each point of its k^d grid, psi_0
    the point and the seeds its own, so that the ``zero`` nature's returns are the static protocol's (same seed and
    k)."""
    checkpoint_every: int = 50_000
    """Steps between checkpoints of the adversary's training."""
    score_every: int = 1_000
    """K: steps between held-out scorings of the adversary's deterministic policy (docs/evaluation.md)."""
    score_episodes: int = 5
    """Held-out episodes per scoring, the same seeds every time."""
    patience: int = 10
    """W: training stops when the last W held-out scores fell by no more than the tolerance."""
    tolerance: float = 0.01
    """Fall of the held-out score, relative to the best before the last W, that counts as no progress."""
    seed: int = 0
    """Seed of the adversary, its episodes and the held-out episodes."""
    td3: TD3Config = dataclasses.field(default_factory=TD3Config)
    """The adversary's TD3 hyper-parameters."""
    natures: tuple[str, ...] = DEFAULT_NATURES
    """The natures played on the evaluation episodes: ``learned`` (this adversary, trained first), ``planning``
    (:class:`~tcmdp.deep.evaluation.planning.PlanningNature`, a short lookahead each step), ``horizon``
    (:class:`~tcmdp.deep.evaluation.horizon.HorizonNature`, held moves scored to the episode's end), ``search``
    (:class:`~tcmdp.deep.evaluation.search.SearchNature`, a search over schedules) and ``zero`` (psi held at
    psi_0); the lowest mean is the worst case, so with ``zero`` it is never above the static value of its own
    starts."""
    planning: PlanningConfig = dataclasses.field(default_factory=PlanningConfig)
    """The planning nature's lookahead."""
    horizon: HorizonConfig = dataclasses.field(default_factory=HorizonConfig)
    """The horizon nature's re-planning."""
    search: SearchConfig = dataclasses.field(default_factory=SearchConfig)
    """The search nature's budget."""

    def __post_init__(self) -> None:
        if isinstance(self.td3, dict):
            self.td3 = TD3Config(**self.td3)
        if isinstance(self.planning, dict):
            self.planning = PlanningConfig(**self.planning)
        if isinstance(self.horizon, dict):
            self.horizon = HorizonConfig(**self.horizon)
        if isinstance(self.search, dict):
            self.search = SearchConfig(**self.search)
        self.natures = nature_names(self.natures)
        for name in ("steps", "eval_episodes", "checkpoint_every", "score_every", "score_episodes", "patience"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        check_start_grid(self.start_grid, "start_grid")
        tolerance = self.tolerance
        if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float)) or not 0 <= tolerance < math.inf:
            raise ValueError(f"tolerance must be finite and >= 0, got {tolerance!r}")
        Ball(self.radius, units=self.units)
        if self.td3.batch_size is None:
            self.td3 = dataclasses.replace(self.td3, batch_size=256)
        # A short adversary run still learns: never wait longer than a quarter of it.
        self.td3 = dataclasses.replace(self.td3, learning_starts=min(self.td3.learning_starts, self.steps // 4))


def adversary_observation(obs: np.ndarray, a: np.ndarray, u: np.ndarray, state_dim: int) -> np.ndarray:
    """The adversary's observation ``z_t = [s_t, a_t, u_t]``: the raw state (the first ``state_dim`` entries of the
    agent's observation), the frozen agent's action and the normalised psi, in float32."""
    return np.concatenate([obs[:state_dim], a, u]).astype(np.float32)


class LearnedNature:
    """The trained adversary as a nature: ``x_t = mu(z_t)``, its deterministic policy on ``z_t = [s_t, a_t, u_t]``.

    Parameters
    ----------
    adversary
        The TD3 adversary.
    state_dim
        The raw state's length: the first entries of the agent's observation.
    training_steps
        The steps it trained for, reported by :meth:`cost`.
    """

    name = "learned"

    def __init__(self, adversary: Agent, state_dim: int, training_steps: int) -> None:
        self.adversary, self.sd, self.training_steps = adversary, state_dim, training_steps

    def reset(self, env, seed: int) -> None:
        pass

    def act(self, env, obs: np.ndarray, a: np.ndarray, info: dict) -> np.ndarray:
        return self.adversary.policy(adversary_observation(obs, a, info["u"], self.sd))

    def cost(self) -> dict[str, float]:
        """No simulator steps while it plays; its training steps beside."""
        return {"sim_steps_per_step": 0.0, "training_steps": float(self.training_steps)}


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
        adversary = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in _NOT_TRAINING}
        self.settings = {"env": env_name, "variant": variant, "agent": agent, "plays": PLAYS, **adversary}
        self.ball = Ball(cfg.radius, units=cfg.units)
        self.env = make_env(env_name, nature="tc", variant=variant, psi0="uniform", ball=self.ball)
        # Held-out scoring has its own env: resetting the training env mid-episode would change its episode.
        self.score_env = make_env(env_name, nature="tc", variant=variant, psi0="uniform", ball=self.ball)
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
        self.held_out: list[dict] = []  # {"step", "return"}: the mean held-out return at each scoring
        self.stop: dict | None = None  # {"step", "reason"} once training has stopped
        # The actor at its lowest held-out score so far, and that scoring's step: the one played once training stops.
        self.best_actor: dict[str, torch.Tensor] | None = None
        self.best_step: int | None = None
        if state_path.is_file():
            self._load()  # resume a killed run

    def _z(self, obs: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = self.policy(obs[None])[0]
        return a, adversary_observation(obs, a, u, self.sd)

    def train(self, progress: bool = True) -> list[dict]:
        """Train until :func:`converged` on the held-out scores or until ``steps``; returns the training curve."""
        cfg, buf, adv = self.cfg, self.buffer, self.adversary
        if self.stop is not None:
            return self.curve
        starts, batch = cfg.td3.learning_starts, cfg.td3.batch_size
        episode_over, ep_return = True, 0.0
        zero = np.zeros(self.d, dtype=np.float32)  # the adversary is nature here: no nature of its own
        bar = tqdm(total=cfg.steps, initial=self.step, desc="tc-worst adversary", unit="step", disable=not progress)
        with bar:
            while self.stop is None:
                if episode_over:
                    # Reset at the top of the loop, not where the episode ends: a checkpoint taken at an episode's
                    # end then holds the RNG before the next episode's seed, so a resumed run draws the same one.
                    obs, info = self.env.reset(seed=int(self.rng.integers(2**31)))
                    a, z = self._z(obs, info["u"])
                    episode_over, ep_return = False, 0.0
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
                    episode_over = True
                else:
                    a, z = a_next, z_next
                if self.step % cfg.score_every == 0 and self.step >= starts:
                    self.held_out.append({"step": self.step, "return": float(self.score().mean())})
                    scores = [h["return"] for h in self.held_out]
                    if scores[-1] == min(scores):
                        self.best_actor = {k: v.detach().clone() for k, v in adv.core.actor.state_dict().items()}
                        self.best_step = self.step
                    if converged(scores, cfg.patience, cfg.tolerance):
                        self.stop = {"step": self.step, "reason": "converged"}
                if self.stop is None and self.step == cfg.steps:
                    self.stop = {"step": self.step, "reason": "cap"}
                if self.stop is not None and self.best_actor is not None:
                    # Play the best scored actor, not the last: an adversary whose policy drifts to a worse one
                    # (a saturated corner) after its best scoring would otherwise be evaluated at its worse one.
                    adv.core.actor.load_state_dict(self.best_actor)
                if self.step % cfg.checkpoint_every == 0 or self.stop is not None:
                    self._save()
        return self.curve

    def nature(self) -> LearnedNature:
        """The adversary's deterministic policy as a :class:`~tcmdp.deep.evaluation.natures.Nature`."""
        return LearnedNature(self.adversary, self.sd, self.step)

    def evaluate(self) -> np.ndarray:
        """Returns of the evaluation episodes (:func:`tc_starts`) against the adversary's deterministic policy."""
        starts, first, n = tc_starts(self.cfg, self.env.get_wrapper_attr("param_space"))
        return nature_episodes(self.env, self.policy, self.nature(), first, n, starts)

    def score(self) -> np.ndarray:
        """Returns of the ``score_episodes`` held-out episodes against the adversary's deterministic policy."""
        first = self.cfg.seed + SCORE_SEED_OFFSET
        return nature_episodes(self.score_env, self.policy, self.nature(), first, self.cfg.score_episodes)

    def _save(self) -> None:
        state = {
            "settings": self.settings,
            "adversary": self.adversary.state_dict(),
            "buffer": self.buffer.state_dict(),
            "step": self.step,
            "curve": self.curve,
            "held_out": self.held_out,
            "stop": self.stop,
            "best_actor": self.best_actor,
            "best_step": self.best_step,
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
        self.held_out, self.stop = list(state["held_out"]), state["stop"]
        self.best_actor, self.best_step = state.get("best_actor"), state.get("best_step")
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
    natures: Sequence[Nature] = (),
) -> dict:
    """Run (or resume) the TC worst-case protocol and write ``out``; returns the result.

    Each nature of ``cfg.natures`` (the learned adversary is trained first, or resumed from
    ``eval/tc_worst_state.pt``), then each of ``natures``, plays the same episodes against ``policy``:
    ``eval_episodes`` of them, seeds ``seed + 10_000 + e`` and psi_0 drawn by the seed, or with
    ``cfg.start_grid = k`` the static protocol's first ``eval_episodes`` episodes at each of its k^d grid points
    (psi_0 the point, episode ``e`` at point ``j`` seeded ``seed + e k^d + j``); the TC worst case is the lowest
    mean return among them,

        TC worst = min over natures nu of (1/n) sum_e G_e(pi, nu),

    an upper bound on the TC-RMDP's worst case over all natures of the ball (each one played is feasible).

    Parameters
    ----------
    env_name, variant
        The env and the observation ``policy`` takes.
    policy
        The frozen agent, batched: ``obs (n, obs_dim) -> actions (n, act_dim)``.
    out
        The result file, ``eval/tc_worst.json``.
    cfg
        The adversary, the natures to run and the evaluation episodes.
    device
        Where the adversary trains.
    progress
        A progress bar for the adversary's training.
    agent
        Identifies the evaluated agent: neither results nor an adversary checkpoint of another agent are reused.
    natures
        Natures built by the caller (for example an exact nature of a discretised model), played after those of
        ``cfg.natures``; their names are part of the settings, so a result with other natures is recomputed.

    Returns
    -------
    dict
        ``natures: {name: {returns, mean, std, cost}}``; ``returns``, ``mean``, ``std`` of the lowest-mean nature,
        named by ``worst_nature``; with the learned nature, its ``curve``, ``held_out``, ``stop_step`` and
        ``stop_reason``.
    """
    names = [*cfg.natures, *(n.name for n in natures)]
    if len(set(names)) != len(names):
        raise ValueError(f"natures must have distinct names, got {names}")
    space = param_space(env_name)
    starts, first, n = tc_starts(cfg, space)
    settings = {
        "steps": cfg.steps,
        "radius": cfg.radius,
        "units": cfg.units,
        "eval_episodes": cfg.eval_episodes,
        "start_grid": cfg.start_grid,
        "score_every": cfg.score_every,
        "score_episodes": cfg.score_episodes,
        "patience": cfg.patience,
        "tolerance": cfg.tolerance,
        "seed": cfg.seed,
        "td3": dataclasses.asdict(cfg.td3),  # the adversary's learner: another one is another result
        "agent": agent,
        "natures": names,
        "plays": PLAYS if "learned" in names else None,
        "planning": dataclasses.asdict(cfg.planning) if "planning" in names else None,
        # Absent unless played, so that results computed before these natures existed keep their settings.
        **{k: dataclasses.asdict(getattr(cfg, k)) for k in ("horizon", "search") if k in names},
    }

    def compute(partial: Partial) -> dict:
        # One chunk, the adversary's training, resumes from its own torch checkpoint (networks and replay buffer
        # do not fit a JSON partial file), so ``partial`` stays empty.
        players: list[Nature] = []
        learned: dict = {}
        if "learned" in cfg.natures:
            game = TCWorstCase(env_name, variant, policy, cfg, out.with_name("tc_worst_state.pt"), device, agent)
            curve = game.train(progress)
            players.append(game.nature())
            learned = {
                "curve": curve,
                "held_out": game.held_out,
                "stop_step": game.stop["step"],
                "stop_reason": game.stop["reason"],
                "played_step": game.best_step,
            }
        if "planning" in cfg.natures:
            players.append(PlanningNature(policy, cfg.planning))
        if "horizon" in cfg.natures:
            players.append(HorizonNature(policy, cfg.horizon))
        if "search" in cfg.natures:
            players.append(SearchNature(policy, cfg.search))
        if "zero" in cfg.natures:
            players.append(ZeroNature(space.d))
        players += natures
        env = make_env(env_name, nature="tc", variant=variant, psi0="uniform", ball=Ball(cfg.radius, units=cfg.units))
        per: dict[str, dict] = {}
        for nature in players:
            returns = nature_episodes(env, policy, nature, first, n, starts)
            per[nature.name] = {
                "returns": returns.tolist(),
                "mean": float(returns.mean()),
                "std": float(returns.std()),
                "cost": nature.cost(),
            }
        env.close()
        worst = min(per, key=lambda name: per[name]["mean"])
        fields = {k: per[worst][k] for k in ("returns", "mean", "std")}
        return {**fields, "worst_nature": worst, "natures": per, **learned}

    return run_protocol("tc-worst", out, settings, compute)
