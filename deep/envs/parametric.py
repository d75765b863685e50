"""``ParametricEnv``: psi as a first-class part of an env (set/get, the psi_0 rule, psi in ``info``).

Every other wrapper of ``tcmdp.deep.envs`` (natures, observation variants) sits on top of this one and reaches it
through ``env.get_wrapper_attr``. Contract (docs/design.md#the-game):

- ``set_psi(psi)`` writes psi (physical units) into the simulator; ``get_psi()`` returns the psi in it.
  psi outside Psi, or of the wrong dimension, raises ``ValueError`` naming the dimension and the bounds.
- ``reset(seed=, options=)``: the option keys are ``"psi"`` and the base env's own (Pendulum's ``x_init``,
  ``y_init``); any other key is a ``ValueError`` (a misspelt ``"psii"`` must not silently fall back to the psi_0
  rule). psi_0 is ``options["psi"]`` when given, else ``fixed_psi`` when set (the
  vectorised evaluator pins one psi per sub-env that way), else the psi_0 rule: ``"uniform"`` draws
  psi_0 ~ U(Psi) (domain randomisation), ``"nominal"`` takes ``space.nominal``. psi_0 is written *before* the
  simulator resets, so s_0 is generated under psi_0. The draw uses this wrapper's own generator, seeded from
  ``seed`` on a stream separate from the simulator's, so the same seed gives the same psi_0 and s_0.
- ``info`` at reset and after every step: ``psi`` (the psi now in the model; after a step, the psi under which
  the new observation was generated), ``u = normalize(psi)``; after a step also ``psi_prev`` (the psi under
  which the previous observation was generated). A nature wrapper that rewrites psi before stepping therefore
  gets ``psi_prev = psi_t`` and ``psi = psi_{t+1}``.
- ``step(action)``: a NaN or infinite agent action is a ``ValueError`` before the simulator sees it (MuJoCo would
  run on with NaN observations).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from tcmdp import PARAM_SPACES
from tcmdp.deep.envs.physics import TARGETS, make_writer
from tcmdp.schedules import Constant, Schedule, Uniform

PSI0_RULES = ("uniform", "nominal")
# reset options the base envs read themselves (gymnasium's Pendulum: the initial state's bounds).
BASE_OPTIONS: dict[str, tuple[str, ...]] = {"Pendulum-v1": ("x_init", "y_init")}


def stream_rng(seed: int, stream: int) -> np.random.Generator:
    """A generator for one consumer (``stream``) of an episode seed, independent of the simulator's own
    ``np_random`` (which gymnasium seeds from ``SeedSequence(seed)`` itself)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(stream,)))


class ParametricEnv(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Adds psi to an env built by ``gym.make(name)``, ``name`` in ``tcmdp.PARAM_SPACES``; see the module
    docstring for the contract."""

    def __init__(self, env: gym.Env, psi0: str = "uniform") -> None:
        if psi0 not in PSI0_RULES:
            raise ValueError(f"psi0 must be one of {list(PSI0_RULES)}, got {psi0!r}")
        name = env.spec.id if env.spec is not None else None
        if name not in PARAM_SPACES or name not in TARGETS:
            raise ValueError(f"env must be built by gym.make with an id in {sorted(TARGETS)}, got {name!r}")
        gym.utils.RecordConstructorArgs.__init__(self, psi0=psi0)
        gym.Wrapper.__init__(self, env)
        space = PARAM_SPACES[name]
        self.param_space = space
        self.agent_action_space = env.action_space
        self.psi0 = psi0
        self._rule: Schedule = Uniform(space) if psi0 == "uniform" else Constant(space)
        self._writer = make_writer(name, env)
        self._rng = np.random.default_rng()
        self._fixed_psi: np.ndarray | None = None
        self._low, self._high = space.low.tolist(), space.high.tolist()
        self._options = ("psi", *BASE_OPTIONS.get(name, ()))
        self.set_psi(space.nominal)
        self._psi_obs = self._psi

    @property
    def fixed_psi(self) -> np.ndarray | None:
        """When set, every later reset without ``options["psi"]`` starts at this psi (None: the psi_0 rule)."""
        return self._fixed_psi

    @fixed_psi.setter
    def fixed_psi(self, psi: object) -> None:
        self._fixed_psi = None if psi is None else self._checked(psi)

    def _checked(self, psi: object) -> np.ndarray:
        space = self.param_space
        try:
            p = np.array(psi, dtype=float)  # a copy: the caller may mutate its array afterwards
        except (TypeError, ValueError) as exc:
            raise ValueError(f"psi must be a numeric vector of length {space.d}, got {psi!r}") from exc
        if p.shape != (space.d,):
            bounds = ", ".join(f"{n} in [{lo}, {hi}]" for n, lo, hi in zip(space.names, space.low, space.high))
            raise ValueError(f"psi must have {space.d} dimensions ({bounds}), got shape {p.shape}: {psi!r}")
        # Plain floats: this runs every step under a nature, and numpy calls on 3 numbers cost more than the
        # comparisons. A NaN fails both comparisons, so non-finite psi is rejected too.
        for k, (value, lo, hi) in enumerate(zip(p.tolist(), self._low, self._high)):
            if not lo <= value <= hi:
                raise ValueError(f"psi[{k}] ({space.names[k]}) = {value} is outside its bounds [{lo}, {hi}]")
        return p

    def set_psi(self, psi: object) -> None:
        """Write psi (physical units) into the simulator; ``ValueError`` if it is not a point of Psi."""
        p = self._checked(psi)
        self._writer.write(p)
        self._psi = p
        # ParamSpace.normalize without its re-validation of a psi just checked: u = (psi - low) / (high - low).
        self._u = ((p - self.param_space.low) / self.param_space.width).astype(np.float32)

    def get_psi(self) -> np.ndarray:
        """The psi in the simulator now (physical units)."""
        return self._psi.copy()

    def _info(self, info: dict[str, Any]) -> dict[str, Any]:
        info["psi"] = self._psi.copy()
        info["u"] = self._u.copy()
        return info

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        if seed is not None:
            self._rng = stream_rng(seed, 0)
        rest = dict(options or {})
        unknown = sorted(str(k) for k in rest if k not in self._options)
        if unknown:
            raise ValueError(f"reset options must be among {list(self._options)}, got unknown {unknown}")
        if "psi" in rest:
            self.set_psi(rest.pop("psi"))
        elif self._fixed_psi is not None:
            self.set_psi(self._fixed_psi)
        else:
            self.set_psi(self._rule.reset(self._rng))
        obs, info = self.env.reset(seed=seed, options=rest or None)
        self._psi_obs = self._psi
        return obs, self._info(info)

    def check_action(self, action: Any) -> None:
        """``ValueError`` unless ``action`` is a finite number array of the agent's action shape; a nature calls it
        before it moves psi, so that a refused step changes nothing."""
        shape = self.agent_action_space.shape
        try:
            arr = np.asarray(action, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"action must be numbers of shape {shape}, got {action!r}") from None
        if arr.shape != shape:
            raise ValueError(f"action must have shape {shape}, got shape {arr.shape}: {arr.tolist()}")
        if not np.isfinite(arr).all():
            raise ValueError(f"action must be finite, got {arr.tolist()} (the policy produced NaN/inf)")

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        self.check_action(action)
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["psi_prev"] = self._psi_obs.copy()
        self._psi_obs = self._psi
        return obs, reward, terminated, truncated, self._info(info)
