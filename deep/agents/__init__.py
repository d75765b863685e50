"""TD3-family agents on one TD3 core: TD3, DR, M2TD3, RARL and the time-constrained methods.

``METHODS`` (:mod:`tcmdp.deep.methods`) lists the twelve methods with what each means; ``make_agent`` builds
one. The trainer is :mod:`tcmdp.deep.train` (``tcmdp train``).
"""

from __future__ import annotations

import numpy as np
import torch

from tcmdp.deep.agents.base import Agent, EnvInfo
from tcmdp.deep.agents.buffer import Batch, ReplayBuffer
from tcmdp.deep.agents.m2td3 import M2TD3Agent
from tcmdp.deep.agents.rarl import RARLAgent
from tcmdp.deep.agents.tc_m2td3 import TCM2TD3Agent
from tcmdp.deep.agents.td3 import TD3Config, TD3Core
from tcmdp.deep.methods import FAMILIES, METHODS, VARIANTS, Method, resolve_method

AGENT_CLASSES: dict[str, type[Agent]] = {"td3": Agent, "m2td3": M2TD3Agent, "rarl": RARLAgent, "tc-m2td3": TCM2TD3Agent}
assert set(AGENT_CLASSES) == set(FAMILIES)


def make_agent(method: Method, info: EnvInfo, cfg: TD3Config, device: torch.device, rng: np.random.Generator) -> Agent:
    """The agent of ``method`` (its family's class) on an env described by ``info``."""
    return AGENT_CLASSES[method.family](method, info, cfg, device, rng)


__all__ = [
    "AGENT_CLASSES",
    "Agent",
    "Batch",
    "EnvInfo",
    "M2TD3Agent",
    "METHODS",
    "Method",
    "RARLAgent",
    "ReplayBuffer",
    "TCM2TD3Agent",
    "TD3Core",
    "TD3Config",
    "VARIANTS",
    "make_agent",
    "resolve_method",
]


def __getattr__(name: str) -> object:
    # The observation variants had two names, VARIANT_NAMES here and VARIANTS in tcmdp.deep.envs.
    if name == "VARIANT_NAMES":
        import warnings

        warnings.warn("tcmdp.deep.agents.VARIANT_NAMES is VARIANTS now", DeprecationWarning, stacklevel=2)
        return VARIANTS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
