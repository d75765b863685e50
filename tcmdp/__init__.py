"""tcmdp: time-constrained robust MDPs. This package is the shared psi-space core.

It needs only numpy; ``theory`` (exact operators) and ``deep`` (MuJoCo + torch agents) build on it and never on
each other. Its names are imported on first use: ``import tcmdp`` alone imports nothing else, so that the
command line (``tcmdp.cli``) runs from its first milliseconds, where Ctrl-C already ends it with one line, rather
than tenths of a second later, after numpy.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # what static tools and the API reference read; at run time, __getattr__ below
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

# Each name of __all__ and the module that defines it.
_HOME = {
    **dict.fromkeys(("NORMS", "UNITS", "Ball", "neighbours"), "tcmdp.ball"),
    **dict.fromkeys(("ENV_NAMES", "PARAM_SPACES", "param_space"), "tcmdp.env_registry"),
    **dict.fromkeys(("FIXED_ADVERSARIES", "SCHEDULES", "Schedule", "make_rng", "make_schedule"), "tcmdp.schedules"),
    "ParamSpace": "tcmdp.space",
}


def __getattr__(name: str) -> Any:
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module 'tcmdp' has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value  # once: later look-ups find it without this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_HOME})
