"""The exact TC nature: the optimal time-constrained adversary of the discretised pendulum, played in Pendulum-v1.

``ExactNature`` is a nature policy (:class:`tcmdp.deep.evaluation.natures.Nature`, name ``"exact"``) for an env
built with ``make_env("Pendulum-v1", nature="tc", ball=ball)``. It first solves, on the discretised pendulum of
``tcmdp.theory.make_pendulum``, nature's problem against the agent's tabular policy ``pi`` (its actor on the grid,
:func:`tcmdp.bridge.policy.agent_tabular_policy`) at the radius of ``ball``: a finite-horizon backward induction
over the episode's ``T`` steps (default), the exact minimiser of the episode return the protocol measures, or the
discounted fixed point of ``T^pi_B`` (``horizon=None``, :func:`tcmdp.theory.worst_case_oracle`, the value the bridge
reports). Then, at each step, it plays the move of that solution from the env's own continuous state.

Timing. The theory's value ``v[g, s]`` is indexed by the *previous* psi ``g``: at ``(g, s_t)`` the agent plays
``a_t``, nature (seeing ``a_t``: the ``"sa"`` timing) picks ``g' in N(g)``, and ``s_{t+1} ~ P_{g'}(. | s_t, a_t)``.
The env's TC nature moves ``psi_{t+1} = proj(psi_t + b_t)`` *before* the physics steps with ``a_t``, so
``s_{t+1} ~ p_{psi_{t+1}}(. | s_t, a_t)``: the theory's ``g`` is the env's current ``psi_t`` (``info["psi"]``,
under which ``s_t`` was generated), its ``g'`` the env's ``psi_{t+1}``, and ``psi_0`` is the env's (nature does
not pick it). The two conventions agree with no shift.

The move. At step ``t``, from the env's state ``(th, thdot)`` (``env.unwrapped.state``, the same whatever the
agent observes), its psi and the agent's torque ``a_t`` (as given to the env), every grid point ``g'`` that the
ball reaches from psi is scored by the model's own one-step rule: the successor ``(th', thdot')`` of Pendulum-v1's
dynamics under ``psi_g'`` spread bilinearly onto the 4 surrounding grid states
(:meth:`tcmdp.theory.models.pendulum.PendulumGrid.spread`), valued by ``V_{t+1}[g']``. Nature moves to the
lowest (the reward does not depend on psi), ``x = (psi_g' - psi) / (L * ball.scale)``, which the env's ball maps
back to ``b = psi_g' - psi``: never beyond L. At a grid state with a grid torque this score is the model's
``W[g', s, a] - r[s, a]``, so on the discretised model itself the nature plays the exact minimiser (the tests
evaluate the joint chain). A psi_0 off the grid (the env draws psi_0 ~ U(Psi)) is scored against the grid points
within L of it: the first move lands on the grid, and psi stays on it from then on.

Resolution. The grid must resolve L: an L-inf ball whose reach is a whole number of grid steps in every dimension
(or all of it), so that the grid points within L of a grid point are exactly the ball's; any other radius is
refused with a ``ValueError`` that names it and a grid that would resolve it (:func:`check_resolved`). The
default 11 points per dimension resolve the default L = 0.1 normalised (one grid step).

Cost: one tabular solve per agent and radius (``T`` backups of the ``(G, S, A)`` model, or the discounted solve),
recorded as ``solve_seconds``; then, per env step, one evaluation of the model's one-step rule per grid point within
the ball (``moves_scored_per_step``), no simulator step.

:func:`evaluate_runs` (the script ``python -m paper_figures.exact_nature RUN_DIR... --radius L --out DIR``) plays
each trained agent's protocol evaluation episodes (seeds ``seed + 10000 + e``) against the exact nature and
against nature's ``x = 0`` and writes one JSON per run under ``DIR/agents/`` (skipped when already there with
the same settings, run name and agent).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from tcmdp import Ball
from tcmdp.bridge.policy import agent_tabular_policy, to_gym_return
from tcmdp.bridge.tables import latest_agent_id, read_kept, run_about, run_cache_path
from tcmdp.deep.envs import make_env
from tcmdp.deep.evaluation.natures import ZeroNature, nature_episodes
from tcmdp.deep.evaluation.tc_worst import EVAL_SEED_OFFSET
from tcmdp.deep.report.stats import mean_ci
from tcmdp.io import atomic_write_json, portable_path
from tcmdp.theory import PsiNeighbourhood, start_value, worst_case_oracle
from tcmdp.theory.mdp import ParametricMDP
from tcmdp.theory.models.pendulum import pendulum_step
from tcmdp.theory.operators import as_policy

HORIZON = 200  # Pendulum-v1's episode length
INTERVAL = "95% Student t interval of the mean over episodes"
_TOL = 1e-9  # the relative slack of tcmdp.neighbours: grid points exactly L apart are neighbours


def check_resolved(mdp: ParametricMDP, ball: Ball) -> None:
    """Refuse a ball the psi grid cannot resolve, with a ``ValueError`` naming the radius.

    The grid resolves an L-inf ball of radius L > 0 when in every dimension ``k`` the reach ``r_k`` of one step (the
    fraction of the range it crosses, ``ball.reach(space, 1)``) is a whole number of grid steps, ``r_k (n_k - 1)``
    an integer, or the whole range (``r_k = 1``).
    """
    if mdp.grid_shape is None or mdp.info.get("model") != "pendulum":
        raise ValueError("the exact nature needs the discretised pendulum of tcmdp.theory.make_pendulum")
    if ball.norm != "inf":
        raise ValueError(f"the exact nature needs an L-inf ball (a box of grid steps), got norm {ball.norm!r}")
    if ball.radius <= 0:
        raise ValueError(f"radius must be > 0 for the exact nature (at 0 nature cannot move), got {ball.radius!r}")
    r = ball.reach(mdp.space, 1)
    for k, n in enumerate(mdp.grid_shape):
        steps = r[k] * (n - 1)
        if r[k] < 1 - _TOL and abs(steps - round(steps)) > 1e-6:
            # The fewest points whose spacing divides the reach: j steps of 1 / (m - 1) for the smallest such j.
            good = [m for j in range(1, 101) if abs(r[k] * ((m := round(j / r[k]) + 1) - 1) - j) <= 1e-6]
            hint = f"; {good[0]} points per dimension would resolve it" if good else ""
            raise ValueError(
                f"radius {ball.radius} {ball.units} is {steps:.4g} steps of the {n}-point psi grid in dimension {k} "
                f"({mdp.space.names[k]}), not a whole number: the grid cannot resolve it{hint}"
            )


def exact_values(
    mdp: ParametricMDP, ball: Ball, policy: np.ndarray, horizon: int | None = HORIZON, tol: float = 1e-6
) -> np.ndarray:
    """Nature's exact value against ``policy`` on the discretised pendulum, as a table over time.

    With a ``horizon`` T, the undiscounted T-step worst case by backward induction from ``V_T = 0``:

        V_t[g, s] = sum_a pi(a | g, s) min_{g' in N(g)} ( r[s, a] + sum_s' P_g'(s' | s, a) V_{t+1}[g', s'] ),

    ``g`` the psi under which ``s`` was reached (the ``"sa"`` timing of ``tcmdp.theory.worst_case_oracle``). With
    ``horizon=None``, the discounted fixed point ``v`` of ``T^pi_B`` from ``worst_case_oracle`` (to ``tol``).

    Parameters
    ----------
    mdp : ParametricMDP
        The discretised pendulum.
    ball : Ball
        Nature's one-step reach.
    policy : ndarray
        The agent's tabular policy (``(S,)``, ``(G, S)``, ``(S, A)`` or ``(G, S, A)``).
    horizon : int or None
        T, or None for the discounted value.
    tol : float
        The discounted solve's sup-norm error (unused with a horizon: the induction is exact).

    Returns
    -------
    ndarray
        ``V[t, g, s]``: shape ``(T + 1, G, S)``, or ``(1, G, S)`` for the discounted value.
    """
    if horizon is None:
        return worst_case_oracle(mdp, ball, policy, tol=tol).v[None]
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
        raise ValueError(f"horizon must be a positive integer or None, got {horizon!r}")
    pi = as_policy(policy, mdp.G, mdp.S, mdp.A)
    nbhd = PsiNeighbourhood(mdp, ball)
    values = np.zeros((horizon + 1, mdp.G, mdp.S))
    for t in range(horizon - 1, -1, -1):
        w = mdp.reward + mdp.expected_next(values[t + 1])
        values[t] = np.einsum("gsa,gsa->gs", pi, nbhd.erode(w))
    return values


class ExactNature:
    """The exact TC nature of the discretised pendulum, as a nature policy of the Pendulum-v1 env (module docstring).

    Parameters
    ----------
    mdp : ParametricMDP
        The discretised pendulum (:func:`tcmdp.theory.make_pendulum`); its psi grid must resolve ``ball``.
    ball : Ball
        The env's ball (the nature checks at each reset that the env has this one).
    policy : ndarray
        The agent's tabular policy on ``mdp``.
    horizon : int or None
        The episode length T (the finite-horizon solution), or None for the discounted one.
    tol : float
        The discounted solve's tolerance.
    """

    name = "exact"

    def __init__(
        self, mdp: ParametricMDP, ball: Ball, policy: np.ndarray, horizon: int | None = HORIZON, tol: float = 1e-6
    ) -> None:
        check_resolved(mdp, ball)
        self.mdp, self.ball, self.horizon = mdp, ball, horizon
        self.grid = mdp.info["grid"]
        start = time.perf_counter()
        self.values = exact_values(mdp, ball, policy, horizon, tol)
        self.solve_seconds = time.perf_counter() - start
        self._u = mdp.space.normalize(mdp.points)
        self._limit = ball.reach(mdp.space, 1) * (1 + _TOL) + _TOL
        self._t, self._steps, self._scored = 0, 0, 0

    @classmethod
    def from_run(cls, run_dir: Path, mdp: ParametricMDP, ball: Ball, **kwargs: Any) -> ExactNature:
        """The exact nature against the trained agent of a ``tcmdp train`` run (its deterministic actor on the grid);
        ``kwargs`` go to the constructor."""
        from tcmdp.deep.train import load_agent

        agent, _ = load_agent(run_dir)
        return cls(mdp, ball, agent_tabular_policy(agent, mdp, str(run_dir)), **kwargs)

    def start_value(self, start_psi: str = "mean") -> float:
        """The exact value at the model's start states: ``V_0`` (or the discounted ``v``) at psi_0 uniform on the
        grid (``"mean"``, the env's psi_0 rule up to the grid) or picked by nature (``"worst"``)."""
        return start_value(self.mdp, self.values[0], start_psi)

    def targets(self, t: int, th: np.ndarray, thdot: np.ndarray, torque: np.ndarray, psi: np.ndarray) -> np.ndarray:
        """Nature's grid point ``g'`` at step ``t`` from each continuous ``(th, thdot, psi)`` and torque.

        Parameters
        ----------
        t : int
            Steps already taken in the episode.
        th, thdot, torque : ndarray, shape ``(N,)``
            The states and the agent's torques (clipped to [-2, 2], as the env does).
        psi : ndarray, shape ``(N, d)``
            The psi now in the env (physical units).

        Returns
        -------
        ndarray of int, shape ``(N,)``
            For each, the grid point within the ball of psi that minimises ``V_{t+1}`` after one model step.
        """
        nxt = self.values[min(t + 1, len(self.values) - 1)]
        u = self.mdp.space.normalize(np.asarray(psi, dtype=float).reshape(-1, self.mdp.space.d), clip=True)
        reached = np.all(np.abs(self._u[None, :, :] - u[:, None, :]) <= self._limit, axis=-1)
        points = self.mdp.points
        new_th, new_w = pendulum_step(
            np.asarray(th, dtype=float)[:, None],
            np.asarray(thdot, dtype=float)[:, None],
            np.clip(np.asarray(torque, dtype=float), -2.0, 2.0)[:, None],
            points[None, :, 0],
            points[None, :, 1],
        )
        states, weights = self.grid.spread(new_th, new_w)
        score = (nxt[np.arange(self.mdp.G)[None, :, None], states] * weights).sum(axis=-1)
        self._scored += int(reached.sum())
        return np.where(reached, score, np.inf).argmin(axis=1)

    def move(self, psi: np.ndarray, g: int) -> np.ndarray:
        """The env action ``x in [-1, 1]^d`` whose ball step takes ``psi`` to grid point ``g`` (within the ball).

        In float64: a float32 ``x`` would leave psi up to ``1e-8`` of the range off the grid point, more than the
        slack of the ball's reach (``1e-9``), so that a neighbour exactly L away could drop out of the next reach.
        """
        step = self.ball.radius * self.ball.scale(self.mdp.space)
        return np.clip((self.mdp.points[g] - np.asarray(psi, dtype=float)) / step, -1.0, 1.0)

    def reset(self, env: gym.Env, seed: int) -> None:
        ball = env.get_wrapper_attr("ball")
        if ball != self.ball:
            raise ValueError(f"the env's ball {ball!r} is not the exact nature's {self.ball!r}")
        steps = env.spec.max_episode_steps if env.spec is not None else None
        if self.horizon is not None and steps != self.horizon:
            raise ValueError(f"the env's episodes last {steps} steps, the exact nature was solved for {self.horizon}")
        self._t = 0

    def act(self, env: gym.Env, obs: np.ndarray, a: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        th, thdot = env.unwrapped.state
        psi = np.asarray(info["psi"], dtype=float)
        g = int(self.targets(self._t, np.array([th]), np.array([thdot]), np.asarray(a).reshape(1), psi[None])[0])
        self._t += 1
        self._steps += 1
        return self.move(psi, g)

    def cost(self) -> dict[str, float]:
        return {
            "sim_steps_per_step": 0.0,
            "moves_scored_per_step": self._scored / max(self._steps, 1),
            "solve_seconds": self.solve_seconds,
        }


def exact_episodes(
    policy: Callable[[np.ndarray], np.ndarray],
    variant: str,
    nature: ExactNature,
    episodes: int,
    seed: int = 0,
) -> dict[str, Any]:
    """A frozen agent's returns against the exact nature and against ``x = 0`` on the protocol's episodes.

    Both play the TC worst-case protocol's evaluation episodes, seeds ``seed + 10000 + e`` (psi_0 ~ U(Psi)), in
    ``make_env("Pendulum-v1", nature="tc", variant=variant, ball=nature.ball)``.

    Parameters
    ----------
    policy : callable
        The frozen agent, ``obs (n, obs_dim) -> actions (n, 1)``.
    variant : str
        Its observation variant.
    nature : ExactNature
        The exact nature against the agent's tabular policy.
    episodes : int
        Episodes per nature.
    seed : int
        The protocol's seed.

    Returns
    -------
    dict
        Per nature (``exact``, ``zero``): returns, mean and its interval; the model's exact value in gym units
        (psi_0 uniform on the grid, and picked by nature) for the nature's ``objective``, and the nature's cost.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    env = make_env("Pendulum-v1", nature="tc", variant=variant, psi0="uniform", ball=nature.ball)
    out: dict[str, Any] = {"interval": INTERVAL}
    try:
        for who in (nature, ZeroNature(nature.mdp.space.d)):
            returns = nature_episodes(env, policy, who, seed + EVAL_SEED_OFFSET, episodes)
            mean, low, high = mean_ci(returns)
            out[who.name] = {"returns": returns.tolist(), "mean": mean, "ci95": [low, high]}
    finally:
        env.close()
    horizon = nature.horizon
    out["objective"] = f"undiscounted {horizon}-step return" if horizon else f"discounted, gamma {nature.mdp.gamma}"
    out["exact_value_gym"] = to_gym_return(nature.mdp, nature.start_value("mean"), nature.horizon)
    out["exact_value_gym_worst_psi0"] = to_gym_return(nature.mdp, nature.start_value("worst"), nature.horizon)
    out["cost"] = nature.cost()
    return out


def exact_rollouts(
    nature: ExactNature,
    policy: Callable[[np.ndarray], np.ndarray],
    variant: str,
    episodes: int,
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """A frozen agent's Pendulum-v1 returns against the exact nature and with psi held still, from grid psi_0.

    As :func:`exact_episodes`, but each episode's psi_0 is a point of the model's psi grid drawn uniformly (seeded
    by ``seed``), the model's own start rule, and the reset seeds are ``seed + e``: what compares an agent's
    returns in the gym env with its exact values on the model.

    Parameters
    ----------
    nature : ExactNature
        The exact nature against the agent's tabular policy.
    policy : callable
        The frozen agent, ``obs (n, obs_dim) -> actions (n, 1)``.
    variant : str
        Its observation variant.
    episodes : int
        Episodes per nature.
    seed : int
        Seeds the psi_0 draws and the episodes.

    Returns
    -------
    dict
        ``{"exact": returns, "zero": returns}``, each of shape ``(episodes,)``, the same episodes for both.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    starts = nature.mdp.points[np.random.default_rng(seed).integers(nature.mdp.G, size=episodes)]
    env = make_env("Pendulum-v1", nature="tc", variant=variant, ball=nature.ball)
    try:
        return {
            who.name: nature_episodes(env, policy, who, seed, episodes, starts)
            for who in (nature, ZeroNature(nature.mdp.space.d))
        }
    finally:
        env.close()


def run_result(
    run_dir: Path, mdp: ParametricMDP, ball: Ball, episodes: int, seed: int, horizon: int | None, tol: float
) -> dict[str, Any]:
    """:func:`exact_episodes` of a run's latest agent (read once: ``agent`` is the id ``FILE:SHA256[:16]`` of the
    bytes its weights came from, as ``tcmdp evaluate`` records it)."""
    from tcmdp.deep.evaluation.policy import rowwise_policy
    from tcmdp.deep.train.checkpoint import load_run_agent

    agent, loaded = load_run_agent(run_dir)
    nature = ExactNature(mdp, ball, agent_tabular_policy(agent, mdp, str(run_dir)), horizon, tol)
    played = exact_episodes(rowwise_policy(agent.core.actor), agent.method.variant, nature, episodes, seed)
    return {"agent": loaded, **played}


def evaluate_runs(
    run_dirs: Sequence[Path],
    mdp: ParametricMDP,
    ball: Ball,
    episodes: int,
    out: Path,
    settings: dict[str, Any],
    seed: int = 0,
    horizon: int | None = HORIZON,
    tol: float = 1e-6,
) -> list[dict[str, Any]]:
    """:func:`run_result` for each run directory, one JSON per run in ``out/agents/`` written atomically as soon as
    it is done; a run whose JSON is there with the same ``settings``, name and agent
    (:func:`~tcmdp.bridge.tables.latest_agent_id`) is read, not redone."""
    check_resolved(mdp, ball)
    abouts = [run_about(Path(run), mdp) for run in run_dirs]  # refuse bad input before any solve
    results = []
    for run, about in zip(run_dirs, abouts):
        name, agent = portable_path(run, Path.cwd()), latest_agent_id(Path(run))
        kept = read_kept(out, name, agent, settings)
        if kept is not None:
            results.append(kept)
            continue
        result = {"settings": settings, "run": name, **about}
        result |= run_result(Path(run), mdp, ball, episodes, seed, horizon, tol)
        atomic_write_json(run_cache_path(out, name, agent), result)
        results.append(result)
    return results
