"""A nature that searches over schedules: :class:`SearchNature`, cross-entropy search over piecewise-constant moves.

A held direction is one kind of slow nature; the worst one may turn. At the first step of each episode this nature
searches the schedules of ``K`` segments (``segments``), move ``x_j in [-1, 1]^d`` held over episode steps
``[j S, (j + 1) S)`` with ``S = ceil(T / K)``, for the one whose whole episode returns least, each schedule scored
by simulating the episode from a copy of the env's state (:class:`~tcmdp.deep.evaluation.lookahead.Rollouts`,
a population in lockstep). Then it plays the best schedule found.

The search is the cross-entropy method on the ``K d`` numbers of a schedule:

1. the first population holds the constant schedules of zero, the ``2^d`` corners and ``2 d`` face centres (so
   the search starts from what committing to one held move at ``t = 0`` achieves), filled up with draws of
   ``N(0, I)`` clipped to the cube;
2. the ``elite`` schedules of lowest return among the population give the mean and standard deviation of the
   next population, ``x ~ N(mu, sigma^2)`` clipped to ``[-1, 1]`` (sigma floored at 0.05, so the search never
   freezes);
3. repeated while the budget lasts: ``rollouts`` simulated episodes per evaluation episode, that is at most
   ``rollouts T`` simulator steps, ``rollouts // population`` generations.

Since the best schedule is kept over all generations and the constant ones are in the first, the nature is never
less harmful than the best held move committed to at ``t = 0``, when the futures are the real episode (an env
deterministic after reset and a policy whose rows do not depend on the batch, :mod:`~tcmdp.deep.evaluation.lookahead`):
the schedule it plays then returns exactly its score.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from tcmdp.deep.envs import TCNature
from tcmdp.deep.evaluation.horizon import MAX_FUTURES, check_integer, dims_mask
from tcmdp.deep.evaluation.lookahead import Rollouts, fixed_candidates, layer, per_step_cost, piecewise, steps_left

MIN_STD = 0.05  # the floor of the search distribution's standard deviation


@dataclass(frozen=True)
class SearchConfig:
    """The search nature's budget (``tcmdp evaluate --search-segments --search-rollouts``; its seed is the
    protocols' ``--seed``)."""

    segments: int = 4
    """K: segments of a schedule, each a move held over a K-th of the episode."""
    rollouts: int = 64
    """The budget: simulated episodes per evaluation episode (at most rollouts x T simulator steps)."""
    population: int = 16
    """Schedules per generation of the cross-entropy search (at least the 1 + 2^d + 2d constant ones in the first)."""
    elite: int = 4
    """The lowest-return schedules of a generation that shape the next."""
    seed: int = 0
    """Seed of the search (each episode's own stream of it)."""

    def __post_init__(self) -> None:
        check_integer(self, ("segments", "elite"), 1)
        check_integer(self, ("population",), 1, MAX_FUTURES)
        check_integer(self, ("rollouts",), 1, 1000 * MAX_FUTURES)
        check_integer(self, ("seed",), 0)
        if self.elite > self.population:
            raise ValueError(f"elite must be at most population ({self.population}), got {self.elite}")
        if self.rollouts < self.population:
            raise ValueError(f"rollouts must be at least population ({self.population}), got {self.rollouts}")


class SearchNature:
    """Cross-entropy search over piecewise-constant schedules at each episode's start, then the best one played.

    Parameters
    ----------
    policy
        The frozen agent, batched: ``obs (n, obs_dim) -> actions (n, act_dim)``.
    cfg
        Segments, budget and seed (default :class:`SearchConfig`).
    dims
        The psi dimensions the nature moves (default all; :class:`~tcmdp.deep.evaluation.horizon.HorizonNature`).

    Notes
    -----
    :attr:`found` holds, per episode, the best schedule's score at each generation (it never rises).
    """

    name = "search"

    def __init__(
        self,
        policy: Callable[[np.ndarray], np.ndarray],
        cfg: SearchConfig | None = None,
        dims: tuple[int, ...] | None = None,
    ) -> None:
        self.cfg = SearchConfig() if cfg is None else cfg
        self.dims = dims
        self.rollouts = Rollouts(policy)
        self._steps = 0
        self.found: list[list[float]] = []

    def reset(self, env: gym.Env, seed: int) -> None:
        """Seed the episode's search from the nature's seed and the episode's ``seed``."""
        nature = layer(env, TCNature)
        if nature is None:
            raise ValueError(f"the search nature plays in an env built with nature='tc', got {env}")
        self.space = nature.param_space
        self._mask = dims_mask(self.space.d, self.dims)
        self._rng = np.random.default_rng([self.cfg.seed, seed])
        self._length = steps_left(env)
        self._segment = -(-self._length // self.cfg.segments)
        self._t, self._best = 0, None

    def _first_population(self) -> np.ndarray:
        cfg, d = self.cfg, self.space.d
        constant = np.repeat(fixed_candidates(d)[:, None, :], cfg.segments, axis=1)
        fill = max(cfg.population - len(constant), 0)
        drawn = np.clip(self._rng.standard_normal((fill, cfg.segments, d)), -1.0, 1.0)
        # float32, as the env receives the move played: a future then moves psi exactly as the real env will.
        return np.concatenate([constant, drawn]).astype(np.float32) * self._mask

    def search(self, env: gym.Env, a: np.ndarray) -> np.ndarray:
        """The schedule ``(K, d)`` of lowest simulated return found within the budget, from ``env``'s state."""
        cfg = self.cfg
        population, spent = self._first_population(), 0
        best, best_score, found = None, np.inf, []
        while True:
            scores = self.rollouts.simulate(env, a, piecewise(population, 0, self._segment), len(population))[0]
            spent += len(population)
            order = np.argsort(scores, kind="stable")
            if scores[order[0]] < best_score:
                best, best_score = population[order[0]].copy(), float(scores[order[0]])
            found.append(best_score)
            if spent + cfg.population > cfg.rollouts:
                break
            elite = population[order[: cfg.elite]]
            mu, sigma = elite.mean(axis=0), np.maximum(elite.std(axis=0), MIN_STD)
            draws = self._rng.standard_normal((cfg.population, *mu.shape))
            population = np.clip(mu + sigma * draws, -1.0, 1.0).astype(np.float32) * self._mask
        self.found.append(found)
        return best

    def act(self, env: gym.Env, obs: np.ndarray, a: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """Search at the episode's first step; then the best schedule's move of the step."""
        if self._best is None:
            self._best = self.search(env, a)
        x = self._best[min(self._t // self._segment, self.cfg.segments - 1)]
        self._t += 1
        self._steps += 1
        return x

    def cost(self) -> dict[str, float]:
        """Per episode step played: simulator steps, batched policy calls and the rows they evaluated."""
        return per_step_cost(self.rollouts, self._steps)
