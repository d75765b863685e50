"""Where the exact theory meets the deep agents: the one part of the library that imports both halves.

A trained agent of :mod:`tcmdp.deep` on Pendulum-v1 is, read on the grid of the discretised pendulum
(:func:`tcmdp.theory.make_pendulum`: the same dynamics, the same Psi), a tabular policy the exact solvers of
:mod:`tcmdp.theory` evaluate. This subpackage holds that reading and what is built on it:

- :mod:`~tcmdp.bridge.policy`: an agent's tabular policy, its exact values, model values as gym returns;
- :mod:`~tcmdp.bridge.tables`: the bridge tables, every agent's exact TC worst case at every radius the psi grid
  resolves beside the exact TC and psi-rectangular optima;
- :mod:`~tcmdp.bridge.exact_nature`: :class:`ExactNature`, the exact TC adversary played in Pendulum-v1;
- :mod:`~tcmdp.bridge.restricted`: :class:`RestrictedExactNature`, an exact TC nature restricted to one psi
  dimension, which resolves the small radii the 2-D grid cannot.

It needs the ``deep`` extra (``pip install tcmdp[deep]``).
"""

from tcmdp.bridge.exact_nature import ExactNature
from tcmdp.bridge.policy import agent_tabular_policy, deep_tabular_policy, to_gym_return
from tcmdp.bridge.restricted import RestrictedExactNature
from tcmdp.bridge.tables import bridge_rows, run_bridge

__all__ = [
    "ExactNature",
    "RestrictedExactNature",
    "agent_tabular_policy",
    "bridge_rows",
    "deep_tabular_policy",
    "run_bridge",
    "to_gym_return",
]
