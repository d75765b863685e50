"""Writing psi into the simulator, by body and geom *name* (DESIGN section 5, "Environments").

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
  each contact with the floor has sliding friction exactly psi (``tests/deep_envs`` reads it back from
  ``data.contact``). In these models the floor and the bodies share solref/solimp/margin, and the floor's
  condim (3) is already the larger one, so the priority changes nothing but the friction rule. Consequence:
  the nominal world friction (e.g. Hopper's 1.0) is the contact friction, whereas the stock Hopper's foot
  contacts use max(1.0, 2.0) = 2.0.
- **Masses**: ``body_mass`` of the named body; the body's inertia tensor is *not* scaled (the released
  code of M2TD3 and of the paper only sets ``body_mass``). After a mass write we call ``mj_setConst`` on a
  scratch ``MjData`` so the derived constants (subtree masses, hence ``subtree_com`` and the com-frame
  observations of Ant/HumanoidStandup; the inverse weights that scale soft contacts) are exactly those a
  model compiled with these masses would have. It runs on a scratch ``MjData`` because it overwrites
  ``qpos``; it costs a few microseconds (Hopper) to ~30 (HumanoidStandup) and only runs when a mass changed.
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
        self._scratch = mujoco.MjData(self.model)
        self._friction_dims = [k for k, t in enumerate(targets) if t.kind == "friction"]
        self._mass_dims = [k for k, t in enumerate(targets) if t.kind == "mass"]
        self._geom_ids = [self._id(mujoco.mjtObj.mjOBJ_GEOM, targets[k].name) for k in self._friction_dims]
        self._body_ids = [self._id(mujoco.mjtObj.mjOBJ_BODY, targets[k].name) for k in self._mass_dims]
        if self._geom_ids:
            # The floor outranks every other geom, so its friction is the contact's friction.
            self.model.geom_priority[self._geom_ids] = int(self.model.geom_priority.max()) + 1

    def _id(self, kind: mujoco.mjtObj, name: str) -> int:
        idx = mujoco.mj_name2id(self.model, kind, name)
        if idx < 0:
            raise ValueError(f"the MuJoCo model has no {kind.name[6:].lower()} named {name!r}")
        return idx

    def read(self) -> np.ndarray:
        """psi as it is in the model now."""
        psi = np.empty(len(self._friction_dims) + len(self._mass_dims))
        psi[self._friction_dims] = self.model.geom_friction[self._geom_ids, 0]
        psi[self._mass_dims] = self.model.body_mass[self._body_ids]
        return psi

    def write(self, psi: np.ndarray) -> None:
        """Write a validated psi: sliding friction of the floor geom, masses of the bodies."""
        if self._geom_ids:
            self.model.geom_friction[self._geom_ids, 0] = psi[self._friction_dims]
        masses = psi[self._mass_dims]
        if np.any(self.model.body_mass[self._body_ids] != masses):
            self.model.body_mass[self._body_ids] = masses
            mujoco.mj_setConst(self.model, self._scratch)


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
