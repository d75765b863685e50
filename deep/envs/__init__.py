"""Parametric MuJoCo -v5 environments and Pendulum-v1, and the time-constrained game (docs/design.md).

The contract with the agents and the trainer::

    from tcmdp.deep.envs import ENV_NAMES, make_env
    env = make_env("Hopper-v5", nature="tc", variant="oracle", psi0="uniform", ball=Ball(0.1))
    env.get_wrapper_attr("param_space")     # tcmdp.PARAM_SPACES["Hopper-v5"]
    env.get_wrapper_attr("set_psi")(psi)    # physical units; get_psi() reads it back
    env.get_wrapper_attr("state_dim")       # the first state_dim entries of any observation are s_t
    obs, info = env.reset(seed=0, options={"psi": psi0})   # options optional
    obs, r, terminated, truncated, info = env.step((a_t, x_t))   # nature "tc"/"rarl"; plain a_t otherwise
    info["psi_prev"], info["psi"], info["u"]   # psi_t, psi_{t+1} (under which obs was generated), normalize(psi)

Layers, innermost first: ``gym.make(name)`` -> :class:`ParametricEnv` (psi, psi_0 rule, info) -> a nature
(:class:`ScheduleNature`, :class:`TCNature`, :class:`RARLNature`; none for nature "none") -> an observation
variant (:class:`VanillaObs`, :class:`StackedObs`, :class:`OracleObs`). How psi maps to bodies and geoms,
and how world friction is made to govern the contacts: :mod:`tcmdp.deep.envs.physics`. Batched evaluation over
many psi (gymnasium vector envs, one pinned psi per sub-env): :mod:`tcmdp.deep.envs.vector`. Importing this
package registers the gymnasium ids ``tcmdp/<name>`` (``gymnasium.make("tcmdp/Hopper-v5", nature="tc")``):
:mod:`tcmdp.deep.envs.registration`.
"""

from tcmdp.deep.envs.factory import ENV_NAMES, NATURE_KINDS, make_env
from tcmdp.deep.envs.nature_wrappers import RARLNature, ScheduleNature, TCNature
from tcmdp.deep.envs.observations import OracleObs, StackedObs, VanillaObs
from tcmdp.deep.envs.parametric import PSI0_RULES, ParametricEnv
from tcmdp.deep.envs.registration import ENV_IDS, make_registered, register_envs
from tcmdp.deep.envs.vector import evaluate_psis, make_vector_env, pin_psis
from tcmdp.deep.methods import VARIANTS

register_envs()


def __getattr__(name: str) -> object:
    # The env's nature kinds were named NATURES, the name the TC protocol's nature policies also had.
    if name == "NATURES":
        import warnings

        warnings.warn("tcmdp.deep.envs.NATURES is NATURE_KINDS now", DeprecationWarning, stacklevel=2)
        return NATURE_KINDS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "ENV_IDS",
    "ENV_NAMES",
    "NATURE_KINDS",
    "PSI0_RULES",
    "VARIANTS",
    "OracleObs",
    "ParametricEnv",
    "RARLNature",
    "ScheduleNature",
    "StackedObs",
    "TCNature",
    "VanillaObs",
    "evaluate_psis",
    "make_env",
    "make_registered",
    "make_vector_env",
    "pin_psis",
    "register_envs",
]
