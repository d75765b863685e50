"""Any policy under the paper's three protocols: :func:`evaluate_policy`.

A policy is a callable from a batch of observations ``(n, obs_dim)`` (float32, the observation ``variant`` of
:func:`tcmdp.deep.envs.make_env`) to a batch of actions ``(n, act_dim)`` in the env's action box; it should be
deterministic, as the protocols evaluate the agent's greedy policy::

    from tcmdp.deep.evaluation import ProtocolSizes, evaluate_policy
    results = evaluate_policy(policy, "Hopper-v5", "runs/mine/eval", variant="vanilla")
    results["static"]["worst"], results["fixed"]["schedules"]["cosine"]["mean"], results["tc-worst"]["mean"]

``tcmdp evaluate RUN_DIR`` (a trained agent) and ``tcmdp evaluate --policy sb3:PATH.zip`` (a Stable-Baselines3
model, :mod:`tcmdp.deep.evaluation.sb3`) both run through this function, so the API and the command line give
the same numbers for the same policy and sizes. Results are files ``static.json``, ``fixed.json`` and
``tc_worst.json`` in ``out``, each resumable and not recomputed under the same settings (``agent`` names the
policy in those settings: give each policy its own ``agent`` string or its own ``out``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
from tcmdp.deep.envs import ENV_NAMES, VARIANTS, make_env
from tcmdp.deep.evaluation.protocol import PROTOCOLS, positive

from tcmdp import Ball

Policy = Callable[[np.ndarray], np.ndarray]


@dataclasses.dataclass(frozen=True)
class ProtocolSizes:
    """How large each protocol is; the defaults are the paper's.

    Parameters
    ----------
    grid_size, episodes, n_envs
        Static protocol: points per psi dimension, episodes per point, sub-envs stepped together.
    fixed_radius, horizon, fixed_episodes
        Fixed adversaries: the schedules' L, the episode length, episodes per schedule.
    adversary_steps, adversary_radius, adversary_units, adversary_episodes
        TC worst case: the adversary's training steps (paper: 5M), its ball's L and the units of L (``"raw"``, as
        the TC methods train by default, docs/protocol.md), evaluation episodes.
    seed
        Seed of every protocol.
    """

    grid_size: int = 10
    episodes: int = 5
    n_envs: int = 50
    fixed_radius: float = 0.1
    horizon: int = 1000
    fixed_episodes: int = 10
    adversary_steps: int = 5_000_000
    adversary_radius: float = 0.001
    adversary_units: str = "raw"
    adversary_episodes: int = 10
    seed: int = 0

    def __post_init__(self) -> None:
        positive(
            grid_size=self.grid_size,
            episodes=self.episodes,
            n_envs=self.n_envs,
            horizon=self.horizon,
            fixed_episodes=self.fixed_episodes,
            adversary_steps=self.adversary_steps,
            adversary_episodes=self.adversary_episodes,
        )
        if isinstance(self.seed, bool) or int(self.seed) != self.seed or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        if self.horizon < 2:
            raise ValueError(f"horizon must be >= 2 (a schedule needs two steps), got {self.horizon}")
        for name in ("fixed_radius", "adversary_radius"):
            try:
                Ball(getattr(self, name), units=self.adversary_units if name == "adversary_radius" else "normalized")
            except ValueError as exc:
                raise ValueError(f"{name}: {exc}") from exc


def protocols_of(name: str | tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """``"all"``, one protocol name or a sequence of them, as a tuple of protocol names."""
    names = PROTOCOLS if name == "all" else (name,) if isinstance(name, str) else tuple(name)
    for n in names:
        if n not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {[*PROTOCOLS, 'all']}, got {n!r}")
    return names


def check_policy(policy: Policy, env_name: str, variant: str) -> None:
    """Call ``policy`` on two observations of ``make_env(env_name, variant=variant)``; ``ValueError`` unless it
    returns finite actions of shape ``(2, act_dim)``."""
    env = make_env(env_name, variant=variant)
    obs = np.stack([env.reset(seed=s)[0] for s in (0, 1)])
    want = (2, *env.action_space.shape)
    env.close()
    try:
        actions = np.asarray(policy(obs), dtype=float)
    except Exception as exc:
        raise ValueError(
            f"policy failed on a batch of observations of shape {obs.shape} ({env_name}, variant {variant!r}): {exc}"
        ) from exc
    if actions.shape != want or not np.isfinite(actions).all():
        raise ValueError(
            f"policy must map observations {obs.shape} to finite actions {want} ({env_name}, variant {variant!r}), "
            f"got shape {actions.shape}"
        )


def evaluate_policy(
    policy: Policy,
    env_name: str,
    out: Path | str,
    variant: str = "vanilla",
    protocols: str | tuple[str, ...] = "all",
    sizes: ProtocolSizes | None = None,
    device: str = "cpu",
    progress: bool = True,
    agent: str = "",
) -> dict[str, dict]:
    """Run the paper's evaluation protocols on ``policy``.

    Parameters
    ----------
    policy
        Batch of observations ``(n, obs_dim)`` -> batch of actions ``(n, act_dim)``, deterministic.
    env_name
        An env of ``ENV_NAMES`` (``"Hopper-v5"``, ...).
    out
        Folder of the result files ``static.json``, ``fixed.json``, ``tc_worst.json`` (and their partial files).
    variant
        The observation the policy takes: ``"vanilla"`` ``s_t``, ``"stacked"``, ``"oracle"``.
    protocols
        ``"all"``, one of ``"static"``, ``"fixed"``, ``"tc-worst"``, or a tuple of them.
    sizes
        The protocols' sizes (default: the paper's, :class:`ProtocolSizes`).
    device
        Where the TC worst-case adversary trains.
    progress
        Progress bars.
    agent
        Identifies the policy in the results' settings (results of another ``agent`` are never reused).

    Returns
    -------
    dict
        ``{protocol: result}``: ``static`` has ``worst``, ``worst_psi``, ``average`` and the grid's means;
        ``fixed`` has ``schedules[name]["mean"]``; ``tc-worst`` has ``mean``, ``std`` and the adversary's curve.
    """
    from tcmdp.deep.evaluation.fixed import evaluate_fixed
    from tcmdp.deep.evaluation.static import evaluate_static
    from tcmdp.deep.evaluation.tc_worst import AdversaryConfig, evaluate_tc_worst

    if env_name not in ENV_NAMES:
        raise ValueError(f"env must be one of {list(ENV_NAMES)}, got {env_name!r}")
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {list(VARIANTS)}, got {variant!r}")
    names = protocols_of(protocols)
    sizes = ProtocolSizes() if sizes is None else sizes
    check_policy(policy, env_name, variant)
    out = Path(out)
    results: dict[str, dict] = {}
    for protocol in names:
        if protocol == "static":
            results[protocol] = evaluate_static(
                env_name,
                variant,
                policy,
                out / "static.json",
                sizes.grid_size,
                sizes.episodes,
                sizes.n_envs,
                sizes.seed,
                progress=progress,
                agent=agent,
            )
        elif protocol == "fixed":
            results[protocol] = evaluate_fixed(
                env_name,
                variant,
                policy,
                out / "fixed.json",
                radius=sizes.fixed_radius,
                horizon=sizes.horizon,
                episodes=sizes.fixed_episodes,
                seed=sizes.seed,
                progress=progress,
                agent=agent,
            )
        else:
            adversary = AdversaryConfig(
                steps=sizes.adversary_steps,
                radius=sizes.adversary_radius,
                units=sizes.adversary_units,
                eval_episodes=sizes.adversary_episodes,
                seed=sizes.seed,
            )
            results[protocol] = evaluate_tc_worst(
                env_name, variant, policy, out / "tc_worst.json", adversary, device, progress, agent
            )
    return results
