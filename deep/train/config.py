"""The configuration of one training run, :class:`TrainConfig`, and its validation."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from tcmdp import Ball
from tcmdp.ball import DEFAULT_RADIUS, DEFAULT_UNITS
from tcmdp.deep.agents import METHODS, Method, TD3Config, resolve_method
from tcmdp.deep.envs import ENV_NAMES, make_env
from tcmdp.deep.train.metrics import METRIC_FORMATS
from tcmdp.env_registry import param_space
from tcmdp.io import read_json

# config.json's key beside the config's fields: the id of the run, which every checkpoint of the run records too.
RUN_ID = "run_id"


def check_device(device: object, name: str = "device") -> None:
    """``ValueError`` naming ``name`` unless ``device`` is ``cpu``, or ``cuda[:N]`` with a CUDA device present.

    Parameters
    ----------
    device
        The device asked for.
    name
        The option or field it was given as, for the message.
    """
    try:
        kind = torch.device(device).type
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"{name} must be 'cpu' or 'cuda[:N]', got {device!r}") from exc
    if kind not in ("cpu", "cuda"):
        raise ValueError(f"{name} must be 'cpu' or 'cuda[:N]', got {device!r}")
    if kind == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"{name} {device!r} was asked for, but this torch build sees no CUDA device")


@dataclass
class TrainConfig:
    """One training run; every field is validated on construction (``ValueError`` naming the field and value).

    Each field's docstring is also its ``tcmdp train`` option's help (:mod:`tcmdp.options`).
    """

    env: str = "Hopper-v5"
    """A name of ``tcmdp.deep.envs.ENV_NAMES``."""
    method: str = "TD3"
    """A key of ``tcmdp.deep.agents.METHODS`` (variant already folded in, e.g. ``"Stacked-TC-RARL"``)."""
    steps: int = 1_000_000
    """Env steps in total."""
    seed: int = 0
    """Seeds torch, numpy and the env: the same seed gives the same run on the CPU."""
    device: str = "cpu"
    """``cpu`` or ``cuda[:N]``."""
    radius: float = DEFAULT_RADIUS
    """L of the TC ball (L-inf) of the TC-* methods, in ``radius_units`` (the default of every entry point,
    docs/protocol.md#one-unit-for-l; the paper presets train at 0.001 raw)."""
    radius_units: str = DEFAULT_UNITS
    """Units of ``radius``: ``normalized`` (L is a fraction of each dimension's range) or ``raw`` (physical units
    per dimension, as the paper's released code trains at 0.001).

    A ``config.json`` without ``radius_units`` (written before it existed) reads as normalised, what those runs were
    trained in."""
    max_episode_steps: int | None = None
    """The episode time limit; unset keeps gymnasium's (1000 MuJoCo, 200 Pendulum)."""
    checkpoint_every: int = 50_000
    """Steps between checkpoints."""
    log_every: int = 1_000
    """Steps between metric rows."""
    metrics: str = "csv"
    """The metrics file format, ``csv`` or ``jsonl``."""
    td3: TD3Config = field(default_factory=TD3Config)
    """The TD3 hyper-parameters; ``batch_size=None`` takes the method's default."""

    def __post_init__(self) -> None:
        if isinstance(self.td3, dict):
            self.td3 = TD3Config(**self.td3)
        if self.env not in ENV_NAMES:
            raise ValueError(f"env must be one of {list(ENV_NAMES)}, got {self.env!r}")
        method = resolve_method(self.method)
        self.method = method.name  # the registry's spelling, whatever the case given
        if self.td3.batch_size is None:
            self.td3 = dataclasses.replace(self.td3, batch_size=method.batch_size)
        for name in ("steps", "checkpoint_every", "log_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if self.metrics not in METRIC_FORMATS:
            raise ValueError(f"metrics must be one of {list(METRIC_FORMATS)}, got {self.metrics!r}")
        check_device(self.device)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < MAX_SEED:
            raise ValueError(f"seed must be an integer in [0, 2**63), got {self.seed!r}")
        ball = self.ball()  # validates the radius and its units
        if method.nature == "tc":
            ball.check_constrains(
                param_space(self.env), self.env, remedy=" (or a RARL method for an unconstrained nature)"
            )

    def check_learns(self) -> None:
        """``ValueError`` when ``steps <= td3.learning_starts``: such a run ends before its first update and leaves
        an untrained network (checked when a fresh run starts, not when a saved config is read)."""
        if self.steps <= self.td3.learning_starts:
            raise ValueError(
                f"steps ({self.steps}) must be larger than td3.learning_starts ({self.td3.learning_starts}): the run"
                " would end before its first update and leave an untrained network; raise --steps or lower"
                " --learning-starts"
            )

    @property
    def spec(self) -> Method:
        """The :class:`~tcmdp.deep.agents.Method` named by ``method``."""
        return METHODS[self.method]

    def ball(self) -> Ball:
        """The TC ball ``B(0, radius)`` (L-inf) in ``radius_units``."""
        return Ball(self.radius, units=self.radius_units)

    def make_env(self, own_time_limit: bool = True) -> Any:
        """The env of this run: the method's nature, psi_0 rule and observation variant, with the ball of ``radius``.

        Parameters
        ----------
        own_time_limit
            Apply ``max_episode_steps`` (training); ``False`` keeps gymnasium's time limit.

        Returns
        -------
        gymnasium.Env
        """
        spec = self.spec
        return make_env(
            self.env,
            nature=spec.nature,
            variant=spec.variant,
            psi0=spec.psi0,
            ball=self.ball(),
            max_episode_steps=self.max_episode_steps if own_time_limit else None,
        )

    def to_json(self) -> dict[str, Any]:
        """The config as the JSON object ``config.json`` holds."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_json(cls, path: str | Path, **override: Any) -> TrainConfig:
        """The config saved at ``path``.

        Parameters
        ----------
        path
            A ``config.json`` written by a run (its ``run_id`` is not a field: :func:`~tcmdp.deep.train.rundir.run_id`
            reads it).
        **override
            Fields to replace (e.g. ``device`` to load a GPU run on a CPU machine).

        Returns
        -------
        TrainConfig
        """
        saved = read_json(path, "restore it, or train a new run in another directory")
        if not isinstance(saved, dict):
            raise ValueError(f"{path}: not a run's config (a JSON object), got {type(saved).__name__}")
        saved.pop(RUN_ID, None)
        problems = config_problems(saved)
        if problems:
            raise ValueError(f"{path}: " + "; ".join(problems))
        saved.setdefault("radius_units", "normalized")  # runs from before the field were trained so
        try:
            return cls(**{**saved, **override})
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{path}: {exc}") from None


# torch.manual_seed takes seeds below 2**64 and numpy's generators any size: 2**63 keeps both and a signed int64.
MAX_SEED = 2**63

# The fields a saved config must hold: what the run is. The others take their defaults when missing (a run saved
# before a field existed was trained with its default).
REQUIRED = ("env", "method", "steps", "seed")


def config_problems(saved: dict[str, Any]) -> list[str]:
    """What is wrong with the shape of a saved config: unknown keys (at the top level and in ``td3``), missing
    required ones, a ``td3`` that is not an object. One line each; empty when the shape is right (the values are
    checked by :class:`TrainConfig` itself)."""
    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    problems = []
    unknown = sorted(set(saved) - fields)
    if unknown:
        problems.append(f"unknown key(s) {unknown} (a run's config has {sorted(fields)})")
    missing = [k for k in REQUIRED if k not in saved]
    if missing:
        problems.append(f"missing key(s) {missing}")
    td3 = saved.get("td3", {})
    if not isinstance(td3, dict):
        problems.append(f"td3 must be an object of TD3Config fields, got {type(td3).__name__}")
    else:
        known = {f.name for f in dataclasses.fields(TD3Config)}
        unknown = sorted(set(td3) - known)
        if unknown:
            problems.append(f"unknown key(s) {unknown} in td3 (TD3Config has {sorted(known)})")
    return problems
