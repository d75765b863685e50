"""tcmdp: time-constrained robust MDPs. This package is the shared psi-space core.

It imports only numpy; ``theory`` (exact operators) and ``deep`` (MuJoCo + torch agents)
build on it and never on each other.
"""

from tcmdp.ball import NORMS, UNITS, Ball, neighbours
from tcmdp.env_registry import ENV_NAMES, PARAM_SPACES, param_space
from tcmdp.schedules import FIXED_ADVERSARIES, SCHEDULES, Schedule, make_rng, make_schedule
from tcmdp.space import ParamSpace

__version__ = "0.1.0"

__all__ = [
    "Ball",
    "ENV_NAMES",
    "FIXED_ADVERSARIES",
    "NORMS",
    "PARAM_SPACES",
    "ParamSpace",
    "SCHEDULES",
    "Schedule",
    "UNITS",
    "make_rng",
    "make_schedule",
    "neighbours",
    "param_space",
]
