"""Any policy under the paper's three protocols: :func:`evaluate_policy`.

A policy is a callable from a batch of observations ``(n, obs_dim)`` (float32, the observation ``variant`` of
:func:`tcmdp.deep.envs.make_env`) to a batch of actions ``(n, act_dim)`` in the env's action box; it should be
deterministic, as the protocols evaluate the agent's greedy policy.

``tcmdp evaluate RUN_DIR`` (a trained agent) and ``tcmdp evaluate --policy sb3:PATH.zip`` (a Stable-Baselines3
model, :mod:`tcmdp.deep.evaluation.sb3`) both run through this function, so the API and the command line give
the same numbers for the same policy and sizes. Results are files ``static.json``, ``fixed.json`` and
``tc_worst.json`` in ``out``, each resumable and not recomputed under the same settings (``agent`` names the
policy in those settings: give each policy its own ``agent`` string or its own ``out``).

Examples
--------
A hand-written controller on Pendulum-v1 at small sizes. The default sizes (:class:`ProtocolSettings`) are the
paper's: on a MuJoCo env, thousands of 1000-step episodes and a 5M-step adversary, hours on one core.

>>> import tempfile
>>> import numpy as np
>>> from tcmdp.deep.evaluation.api import ProtocolSettings, evaluate_policy
>>> from tcmdp.deep.evaluation.planning import PlanningConfig
>>> from tcmdp.deep.evaluation.tc_worst import AdversaryConfig
>>> def policy(obs):
...     return np.clip(-2.0 * obs[:, 1:2], -2.0, 2.0)
>>> adversary = AdversaryConfig(steps=40, eval_episodes=1, planning=PlanningConfig(samples=0))
>>> sizes = ProtocolSettings(grid_size=2, episodes=1, n_envs=4, horizon=20, fixed_episodes=1, adversary=adversary)
>>> results = evaluate_policy(policy, "Pendulum-v1", tempfile.mkdtemp(), sizes=sizes, progress=False)
>>> sorted(results)
['fixed', 'static', 'tc-worst']
>>> worst = results["tc-worst"]
>>> worst["mean"] == min(n["mean"] for n in worst["natures"].values()) <= worst["natures"]["zero"]["mean"]
True
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from tcmdp import Ball
from tcmdp.ball import DEFAULT_RADIUS, DEFAULT_UNITS
from tcmdp.deep.envs import ENV_NAMES, VARIANTS, make_env
from tcmdp.deep.evaluation.protocol import PROTOCOLS, positive
from tcmdp.deep.evaluation.tc_worst import AdversaryConfig, evaluate_tc_worst
from tcmdp.env_registry import param_space
from tcmdp.io import RunLock, atomic_write_json, file_sha256
from tcmdp.options import Nest, flatten, nest, unflatten

Policy = Callable[[np.ndarray], np.ndarray]

# The flat names of the adversary's settings (tcmdp evaluate's options, a sweep spec's [eval] keys): its own fields
# after "adversary_", its natures' after their own prefixes; the seeds are the protocols' seed.
ADVERSARY_OPTIONS = Nest(
    "adversary_",
    exclude=("checkpoint_every", "seed"),
    names={"eval_episodes": "adversary_episodes", "natures": "natures"},
    joined=("natures",),
    nests={
        "td3": Nest("adversary_", only=("learning_starts",)),
        "planning": Nest("planning_", exclude=("seed",)),
        "horizon": Nest("horizon_", exclude=("seed",)),
        "search": Nest("search_", only=("segments", "rollouts")),
    },
)


@dataclasses.dataclass(frozen=True)
class ProtocolSettings:
    """Every protocol's settings: its sizes, seed, radii and units, and the TC worst case's adversary and natures.

    The sizes default to the paper's, the radii to the L of every entry point
    (docs/protocol.md#one-unit-for-l; the paper preset evaluates at the paper's 0.001 raw).

    Each field's docstring is also its ``tcmdp evaluate`` option's help (:mod:`tcmdp.options`). The adversary's
    settings are those of its :class:`~tcmdp.deep.evaluation.tc_worst.AdversaryConfig`, which the options and a
    sweep spec's ``[eval]`` table name flat (``adversary_steps``, ``adversary_episodes``, ``natures``,
    ``planning_horizon``, ...: :data:`ADVERSARY_OPTIONS`); :meth:`from_flat` and :meth:`flat` map those names.
    """

    grid_size: int = 10
    """Static protocol: points per psi dimension."""
    episodes: int = 5
    """Static protocol: episodes per grid point."""
    n_envs: int = 50
    """Static protocol: sub-envs stepped together."""
    fixed_radius: float = DEFAULT_RADIUS
    """Fixed adversaries: L of the schedules, in fixed_units."""
    fixed_units: str = DEFAULT_UNITS
    """Fixed adversaries: units of that L; the schedules are defined in normalized units only."""
    horizon: int = 1000
    """Fixed adversaries: episode length."""
    fixed_episodes: int = 10
    """Fixed adversaries: episodes per schedule."""
    adversary: AdversaryConfig = dataclasses.field(default_factory=AdversaryConfig, metadata=nest(ADVERSARY_OPTIONS))
    """TC worst case: the adversary and the natures, their seeds the protocols' seed."""
    seed: int = 0
    """Seed of every protocol."""

    def __post_init__(self) -> None:
        positive(
            grid_size=self.grid_size,
            episodes=self.episodes,
            n_envs=self.n_envs,
            horizon=self.horizon,
            fixed_episodes=self.fixed_episodes,
        )
        if isinstance(self.seed, bool) or int(self.seed) != self.seed or not 0 <= self.seed < 2**63:
            raise ValueError(f"seed must be an integer in [0, 2**63), got {self.seed!r}")
        if self.horizon < 2:
            raise ValueError(f"horizon must be >= 2 (a schedule needs two steps), got {self.horizon}")
        if self.fixed_units != "normalized":
            raise ValueError(f"fixed_units must be 'normalized' (the schedules' units), got {self.fixed_units!r}")
        try:
            Ball(self.fixed_radius, units=self.fixed_units)
        except ValueError as exc:
            raise ValueError(f"fixed_radius: {exc}") from exc
        a = self.adversary
        seeded = {k: dataclasses.replace(getattr(a, k), seed=self.seed) for k in ("planning", "horizon", "search")}
        object.__setattr__(self, "adversary", dataclasses.replace(a, seed=self.seed, **seeded))

    @classmethod
    def from_flat(cls, values: Mapping[str, Any]) -> ProtocolSettings:
        """The sizes of flat ``values``, as a sweep spec's ``[eval]`` table and ``tcmdp evaluate`` name them.

        Parameters
        ----------
        values
            ``{name: value}``: a field of this class, or a flat name of the adversary's settings
            (``adversary_steps``, ``adversary_episodes``, ``natures``, ``planning_horizon``, ...).

        Returns
        -------
        ProtocolSettings
        """
        return cls(**unflatten(cls, values))

    def flat(self) -> dict[str, Any]:
        """These sizes under their flat names, the inverse of :meth:`from_flat`."""
        return flatten(self)


def check_sizes_for(sizes: ProtocolSettings, env_name: str) -> None:
    """``ValueError`` when ``sizes`` do not fit the env ``env_name``: a radius of the adversary or of the fixed
    schedules that crosses the env's Psi in one step voids the time constraint the protocols measure (as
    training's radius does), and a start grid of more points than the memory holds is refused before the
    adversary trains for hours."""
    space, adversary = param_space(env_name), sizes.adversary
    Ball(adversary.radius, units=adversary.units).check_constrains(space, env_name, "adversary_radius")
    Ball(sizes.fixed_radius, units=sizes.fixed_units).check_constrains(space, env_name, "fixed_radius")
    if adversary.start_grid:
        try:
            space.grid(adversary.start_grid)
        except ValueError as exc:
            raise ValueError(f"adversary_start_grid {adversary.start_grid}: {exc}") from None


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
    sizes: ProtocolSettings | None = None,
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
        The protocols' sizes (default: the paper's, :class:`ProtocolSettings`).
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
        ``fixed`` has ``schedules[name]["mean"]``; ``tc-worst`` has ``mean`` and ``std`` of its lowest nature
        (``worst_nature``), each nature's numbers under ``natures``, and the learned adversary's curve.
    """
    from tcmdp.deep.evaluation.fixed import evaluate_fixed
    from tcmdp.deep.evaluation.static import evaluate_static

    if env_name not in ENV_NAMES:
        raise ValueError(f"env must be one of {list(ENV_NAMES)}, got {env_name!r}")
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {list(VARIANTS)}, got {variant!r}")
    names = protocols_of(protocols)
    sizes = ProtocolSettings() if sizes is None else sizes
    check_sizes_for(sizes, env_name)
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
                units=sizes.fixed_units,
                horizon=sizes.horizon,
                episodes=sizes.fixed_episodes,
                seed=sizes.seed,
                progress=progress,
                agent=agent,
            )
        else:
            results[protocol] = evaluate_tc_worst(
                env_name, variant, policy, out / "tc_worst.json", sizes.adversary, device, progress, agent
            )
    return results


POLICY_KINDS = ("sb3",)


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """What :func:`evaluate_run` evaluates: a ``tcmdp train`` run directory, or a saved policy with its env.

    Each field's docstring is also its ``tcmdp evaluate`` option's help (:mod:`tcmdp.options`).
    """

    run_dir: Path | None = None
    """A 'tcmdp train' run directory (or give --policy); results in RUN_DIR/eval."""
    policy: str | None = None
    """KIND:PATH of a saved policy instead of a run directory: sb3:PATH.zip (needs --trust-sb3-pickle)."""
    trust_sb3_pickle: bool = False
    """Load the --policy sb3: file although Stable-Baselines3 reads it with cloudpickle, which runs any code the
    file holds: give it only for a file you made or trust as you would trust a program."""
    env: str | None = None
    """The env of --policy (e.g. Hopper-v5)."""
    variant: str | None = None
    """The observation --policy takes (default vanilla)."""
    out: Path | None = None
    """Results folder of --policy (default PATH-eval beside the file)."""
    protocol: str = "all"
    """One of static, fixed, tc-worst, or all."""
    step: int | None = None
    """Evaluate agents/agent-STEP.pt of the run directory (default: the latest)."""
    device: str = "cpu"
    """Where the TC worst-case adversary trains: cpu or cuda."""
    static_chunk: int | None = None
    """Only the N_ENVS static grid points from this index, kept for a later full run to merge (a shard)."""


def evaluate_run(
    evaluation: Evaluation,
    sizes: ProtocolSettings | None = None,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> dict[str, dict]:
    """Run the requested protocols on a run directory's agent or on a saved policy (``tcmdp evaluate``).

    Every option is checked before any work starts. Results of a run directory go to ``RUN_DIR/eval/``, each
    stored with the hash of the agent file it evaluated, so another checkpoint (or a run trained further) never
    reuses them; one evaluator at a time writes a results folder.

    Parameters
    ----------
    evaluation
        What to evaluate and where the results go.
    sizes
        The protocols' sizes (default: the paper's).
    progress
        Progress bars.
    log
        Called with each line of news (what is evaluated, each protocol's headline numbers); ``None``: silent.

    Returns
    -------
    dict
        ``{protocol: result}`` as :func:`evaluate_policy` returns it; a static shard gives ``{"chunk": path}``.
    """
    from tcmdp.deep.evaluation.static import CHUNK_FILES, evaluate_static_chunk
    from tcmdp.deep.train.config import check_device

    say = log or (lambda line: None)
    check_device(evaluation.device)  # before the run's config is read, which would be blamed for it
    protocols = protocols_of(evaluation.protocol)
    sizes = ProtocolSettings() if sizes is None else sizes
    policy, env_name, variant, out, agent_id = (
        _saved_policy(evaluation) if evaluation.policy else _run_policy(evaluation, say)
    )
    check_sizes_for(sizes, env_name)
    results: dict[str, dict] = {}
    chunk = evaluation.static_chunk
    # One evaluator per results folder at a time (training may go on beside it: it never writes eval/). A static
    # chunk writes its own file: chunks of one run run side by side, each task locked by whoever schedules it, and
    # beside a locked evaluator, whose lock must leave their temporary files alone.
    lock = RunLock(out, "tcmdp evaluate", spare=(CHUNK_FILES,))
    with contextlib.nullcontext() if chunk is not None else lock:
        if "static" in protocols and chunk is not None:
            # One shard of the static grid (tcmdp sweep spreads them over workers); the full run merges them.
            path = evaluate_static_chunk(
                env_name,
                variant,
                policy,
                out / "static.json",
                chunk,
                sizes.grid_size,
                sizes.episodes,
                sizes.n_envs,
                sizes.seed,
                agent=agent_id,
            )
            results["static"] = {"chunk": str(path)}
            protocols = tuple(p for p in protocols if p != "static")
        if protocols:
            results |= evaluate_policy(
                policy, env_name, out, variant, protocols, sizes, evaluation.device, progress, agent_id
            )
    step = agent_step(agent_id)
    for protocol, r in results.items():
        if step is not None and "chunk" not in r:
            record_step(out / f"{protocol.replace('-', '_')}.json", r, step)
        if "chunk" in r:
            say(f"static: shard from grid point {chunk} in {r['chunk']}")
        elif protocol == "static":
            say(f"static: worst {r['worst']:.1f} at psi={r['worst_psi']}, average {r['average']:.1f}")
        elif protocol == "fixed":
            say(f"fixed adversaries: { {k: round(v['mean'], 1) for k, v in r['schedules'].items()} }")
        else:
            say(tc_worst_line(r))
    say(f"results in {out}")
    return results


def tc_worst_line(result: dict) -> str:
    """The news line of a TC worst-case result: the worst case, the nature that made it, and every nature's mean."""
    each = []
    for name, r in result["natures"].items():
        how = f" after {result['stop_step']} adversary steps ({result['stop_reason']})" if name == "learned" else ""
        each.append(f"{name} {r['mean']:.1f}{how}")
    head = f"tc worst case: {result['mean']:.1f} ± {result['std']:.1f} ({result['worst_nature']})"
    return f"{head}; {', '.join(each)}"


def _saved_policy(evaluation: Evaluation) -> tuple[Policy, str, str, Path, str]:
    """(policy, env name, variant, results folder, agent id) of ``evaluation.policy``, ``KIND:PATH``."""
    from tcmdp.deep.evaluation.sb3 import load_sb3_policy

    kind, sep, path = evaluation.policy.partition(":")
    if not sep or kind not in POLICY_KINDS or not path:
        raise ValueError(f"--policy must be KIND:PATH with KIND in {list(POLICY_KINDS)}, got {evaluation.policy!r}")
    if evaluation.run_dir is not None:
        raise ValueError(f"give a run directory or --policy, not both (got {str(evaluation.run_dir)!r} and --policy)")
    if evaluation.env not in ENV_NAMES:
        raise ValueError(f"--policy needs --env, one of {list(ENV_NAMES)}, got {evaluation.env!r}")
    if evaluation.step is not None:
        raise ValueError("--step selects a checkpoint of a run directory; --policy names one file")
    file = Path(path)
    policy, _ = load_sb3_policy(file, evaluation.device, trust_pickle=evaluation.trust_sb3_pickle)
    out = evaluation.out if evaluation.out is not None else file.with_name(file.stem + "-eval")
    agent_id = f"{kind}:{file.name}:{file_sha256(file)[:16]}"
    return policy, evaluation.env, evaluation.variant or "vanilla", out, agent_id


def _run_policy(evaluation: Evaluation, say: Callable[[str], None]) -> tuple[Policy, str, str, Path, str]:
    """(policy, env name, variant, results folder, agent id) of the run directory ``evaluation.run_dir``."""
    from tcmdp.deep.evaluation.policy import rowwise_policy
    from tcmdp.deep.train.checkpoint import agent_file as find_agent_file
    from tcmdp.deep.train.checkpoint import agent_id as file_agent_id
    from tcmdp.deep.train.checkpoint import load_agent_file
    from tcmdp.deep.train.config import TrainConfig

    run_dir = evaluation.run_dir
    if run_dir is None:
        raise ValueError("give a 'tcmdp train' run directory, or --policy sb3:PATH.zip --env ENV")
    run_dir = Path(run_dir)
    for option in ("env", "variant", "out"):
        if getattr(evaluation, option) is not None:
            raise ValueError(f"--{option} goes with --policy; a run directory has its own")
    if evaluation.trust_sb3_pickle:
        raise ValueError("--trust-sb3-pickle goes with --policy sb3:PATH; a run directory's files are never unpickled")
    if not (run_dir / "config.json").is_file():
        raise ValueError(f"run_dir {str(run_dir)!r} has no config.json (is it a 'tcmdp train' output?)")
    env_name = TrainConfig.from_json(run_dir / "config.json", device="cpu").env
    agent_file = find_agent_file(run_dir, evaluation.step)
    # The agent file is read once: its hash and the weights come from the same bytes, even while the run trains on
    # and writes newer agent files.
    agent, env, sha256 = load_agent_file(run_dir, agent_file, evaluation.device)
    env.close()
    agent_id = file_agent_id(agent_file, sha256)
    say(f"evaluating {agent_file} (training step {agent_step(agent_id)}, sha256 {sha256[:16]})")
    # Rows equal one-observation forwards bit for bit, so results do not depend on the batching.
    policy = rowwise_policy(agent.core.actor, evaluation.device)
    return policy, env_name, agent.method.variant, run_dir / "eval", agent_id


def agent_step(agent_id: str) -> int | None:
    """The training step of an agent id ``agent-STEP.pt:HASH`` (None for a saved policy)."""
    name = agent_id.partition(":")[0]
    return int(name[len("agent-") : -len(".pt")]) if name.startswith("agent-") and name.endswith(".pt") else None


def record_step(path: Path, result: dict, step: int) -> dict:
    """Record in the result file which training step's agent it evaluated (``agent_step``)."""
    if result.get("agent_step") != step:
        result["agent_step"] = step
        atomic_write_json(path, result)
    return result


def __getattr__(name: str) -> object:
    # ProtocolSettings was named ProtocolSizes while it held more than sizes (seeds, units, natures).
    if name == "ProtocolSizes":
        import warnings

        warnings.warn("ProtocolSizes is ProtocolSettings now", DeprecationWarning, stacklevel=2)
        return ProtocolSettings
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
