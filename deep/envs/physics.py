"""Writing psi into the simulator, by body and geom *name* (docs/design.md#uncertainty-sets).

Each env's psi dimensions map to simulator quantities:

| env | psi[0] | psi[1] | psi[2] |
|---|---|---|---|
| Ant-v5 | mass of body ``torso`` | mass of body ``front_left_leg`` | mass of body ``front_right_leg`` |
| HalfCheetah-v5 | friction of geom ``floor`` | mass of body ``torso`` | mass of body ``bthigh`` |
| Hopper-v5 | friction of geom ``floor`` | mass of body ``torso`` | mass of body ``thigh`` |
| HumanoidStandup-v5 | mass of body ``torso`` | mass of body ``right_foot`` | mass of body ``left_thigh`` |
| Walker2d-v5 | friction of geom ``floor`` | mass of body ``torso`` | mass of body ``thigh`` |
| Pendulum-v1 | ``PendulumEnv.m`` | ``PendulumEnv.l`` | |

Choices, and why:

- **Walker2d's "thigh"** is the body named ``thigh``, the *right* thigh only (``thigh_left`` keeps its mass),
  as in the paper authors' released code (RRLS ``RobustWalker2d``: ``body_mass[2]``, with a separate
  ``leftthighmass``).
- **World friction governs every floor contact.** MuJoCo combines two geoms' friction by taking the larger
  one unless their ``geom_priority`` differs, in which case the higher-priority geom's friction (and condim)
  is used. We give the floor a priority above every other geom and write psi into its sliding friction, so
  each contact with the floor has sliding friction exactly psi (``tests/deep/envs`` reads it back from
  ``data.contact``). In these models the floor and the bodies share solref/solimp/margin, and the floor's
  condim (3) is already the larger one, so the priority changes nothing but the friction rule. Consequence:
  the nominal world friction (e.g. Hopper's 1.0) is the contact friction, whereas the stock Hopper's foot
  contacts use max(1.0, 2.0) = 2.0.
- **Masses**: ``body_mass`` of the named body; the body's inertia tensor is *not* scaled (the released
  code of M2TD3 and of the paper only sets ``body_mass``). No ``mj_setConst`` is needed for the dynamics:
  ``mj_step`` rebuilds the mass matrix from ``body_mass`` every step. We do keep ``body_subtreemass``
  consistent (one small matrix product), because ``subtree_com`` divides by it and MuJoCo expresses the
  com-frame quantities in Ant's and HumanoidStandup's observations (``cinert``, ``cvel``, ``cfrc_ext``)
  relative to it; with a stale value those observations would describe the wrong centre of mass. The other
  derived constants (``body_invweight0``, ``dof_invweight0``: heuristic scales of the soft constraints,
  computed once at ``qpos0``) stay at their compiled values, as in the released code, so psi changes the
  masses and nothing about the contact model. ``mj_setConst`` would change them too, at several times the
  cost of a write (``benchmarks/bench_envs.py`` times the writes), and only on a scratch ``MjData``, as it
  overwrites ``qpos``.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import mujoco
import numpy as np


@dataclass(frozen=True)
class Target:
    """One psi dimension: ``kind`` in {"friction", "mass", "attribute"} and the geom, body or attribute name."""

    kind: str
    name: str


TARGETS: dict[str, tuple[Target, ...]] = {
    "Ant-v5": (Target("mass", "torso"), Target("mass", "front_left_leg"), Target("mass", "front_right_leg")),
    "HalfCheetah-v5": (Target("friction", "floor"), Target("mass", "torso"), Target("mass", "bthigh")),
    "Hopper-v5": (Target("friction", "floor"), Target("mass", "torso"), Target("mass", "thigh")),
    "HumanoidStandup-v5": (Target("mass", "torso"), Target("mass", "right_foot"), Target("mass", "left_thigh")),
    "Walker2d-v5": (Target("friction", "floor"), Target("mass", "torso"), Target("mass", "thigh")),
    "Pendulum-v1": (Target("attribute", "m"), Target("attribute", "l")),
}


class MujocoWriter:
    """Reads and writes psi in a MuJoCo env's ``model`` through ids looked up by name once."""

    def __init__(self, env: gym.Env, targets: tuple[Target, ...]) -> None:
        self.model = env.unwrapped.model
        # Views into the model's own memory, kept so that a write does not rebuild them every step.
        self._geom_friction = self.model.geom_friction
        self._body_mass = self.model.body_mass
        self._body_subtreemass = self.model.body_subtreemass
        # subtree[i, j] = 1 when body j is body i or one of its descendants: subtreemass = subtree @ mass.
        self._subtree = np.zeros((self.model.nbody, self.model.nbody))
        for j in range(self.model.nbody):
            i = j
            while True:
                self._subtree[i, j] = 1.0
                if i == 0:
                    break
                i = int(self.model.body_parentid[i])
        self._frictions = [
            (k, self._id(mujoco.mjtObj.mjOBJ_GEOM, t.name)) for k, t in enumerate(targets) if t.kind == "friction"
        ]
        self._masses = [
            (k, self._id(mujoco.mjtObj.mjOBJ_BODY, t.name)) for k, t in enumerate(targets) if t.kind == "mass"
        ]
        if len(self._frictions) + len(self._masses) != len(targets):
            raise ValueError(f"MuJoCo psi targets must be 'friction' or 'mass', got {targets}")
        top = int(self.model.geom_priority.max()) + 1
        for _, geom in self._frictions:
            # The floor outranks every other geom, so its friction is the contact's friction.
            self.model.geom_priority[geom] = top

    def _id(self, kind: mujoco.mjtObj, name: str) -> int:
        idx = mujoco.mj_name2id(self.model, kind, name)
        if idx < 0:
            raise ValueError(f"the MuJoCo model has no {kind.name[6:].lower()} named {name!r}")
        return idx

    def read(self) -> np.ndarray:
        """psi as it is in the model now (the simulator's truth, for tests and checks)."""
        psi = np.empty(len(self._frictions) + len(self._masses))
        for k, geom in self._frictions:
            psi[k] = self._geom_friction[geom, 0]
        for k, body in self._masses:
            psi[k] = self._body_mass[body]
        return psi

    def write(self, psi: np.ndarray) -> None:
        """Write a validated psi: sliding friction of the floor geom, masses of the bodies and the subtree
        masses that depend on them."""
        values = psi.tolist()
        for k, geom in self._frictions:
            self._geom_friction[geom, 0] = values[k]
        if self._masses:
            for k, body in self._masses:
                self._body_mass[body] = values[k]
            np.dot(self._subtree, self._body_mass, out=self._body_subtreemass)


class AttributeWriter:
    """Reads and writes psi as attributes of the unwrapped env (the pendulum's ``m`` and ``l``)."""

    def __init__(self, env: gym.Env, targets: tuple[Target, ...]) -> None:
        self.env = env.unwrapped
        self.names = [t.name for t in targets]
        for name in self.names:
            if not hasattr(self.env, name):
                raise ValueError(f"{type(self.env).__name__} has no attribute {name!r}")

    def read(self) -> np.ndarray:
        return np.array([float(getattr(self.env, name)) for name in self.names])

    def write(self, psi: np.ndarray) -> None:
        for name, value in zip(self.names, psi):
            setattr(self.env, name, float(value))


def make_writer(name: str, env: gym.Env) -> MujocoWriter | AttributeWriter:
    """The psi writer of env id ``name`` for an env built by ``gym.make(name)``."""
    targets = TARGETS[name]
    if all(t.kind == "attribute" for t in targets):
        return AttributeWriter(env, targets)
    return MujocoWriter(env, targets)
