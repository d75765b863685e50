"""``tcmdp evaluate``: the paper's evaluation protocols on a trained run or on any saved policy.

- ``tcmdp evaluate RUN_DIR``: a ``tcmdp train`` run; results in ``RUN_DIR/eval/``.
- ``tcmdp evaluate --policy sb3:PATH.zip --env Hopper-v5 [--variant V] [--out DIR]``: a Stable-Baselines3 model;
  results in ``DIR`` (default ``PATH-eval/`` beside the file).

Results go to ``{static,fixed,tc_worst}.json`` (with the settings they were computed under); each protocol
resumes from its partial results, and a protocol already finished with the same settings is not redone. Both
forms run :func:`tcmdp.deep.evaluation.api.evaluate_policy`, the Python API.
"""

from __future__ import annotations

import argparse
import contextlib
import json
from pathlib import Path

from tcmdp.deep.evaluation.protocol import PROTOCOLS

from tcmdp.ball import UNITS
from tcmdp.io import RunLock, atomic_write_json, file_sha256

POLICY_KINDS = ("sb3",)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", type=Path, nargs="?", help="a 'tcmdp train' run directory (or give --policy)")
    parser.add_argument("--policy", help="KIND:PATH of a saved policy instead of a run directory: sb3:PATH.zip")
    parser.add_argument("--env", help="the env of --policy (e.g. Hopper-v5)")
    parser.add_argument("--variant", default=None, help="the observation --policy takes (default vanilla)")
    parser.add_argument("--out", type=Path, help="results folder of --policy (default PATH-eval beside the file)")
    parser.add_argument("--protocol", default="all", help=f"one of {', '.join(PROTOCOLS)}, all (default all)")
    parser.add_argument("--step", type=int, default=None, help="evaluate agents/agent-STEP.pt (default: the latest)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--seed", type=int, default=0)
    g = parser.add_argument_group("static")
    g.add_argument("--grid-size", type=int, default=10, help="points per psi dimension (default 10)")
    g.add_argument("--episodes", type=int, default=5, help="episodes per grid point (default 5)")
    g.add_argument("--n-envs", type=int, default=50, help="sub-envs stepped together (default 50)")
    g.add_argument(
        "--static-chunk",
        type=int,
        metavar="START",
        help="only the N_ENVS grid points from index START, kept for a later full run to merge (a shard)",
    )
    g = parser.add_argument_group("fixed adversaries")
    g.add_argument("--fixed-radius", type=float, default=0.1, help="L of the schedules (default 0.1)")
    g.add_argument("--horizon", type=int, default=1000, help="episode length (default 1000)")
    g.add_argument("--fixed-episodes", type=int, default=10, help="episodes per schedule (default 10)")
    g = parser.add_argument_group("tc worst case")
    g.add_argument("--adversary-steps", type=int, default=5_000_000, help="adversary training steps (paper: 5M)")
    g.add_argument("--adversary-radius", type=float, default=0.001, help="L of the adversary's ball (default 0.001)")
    g.add_argument("--adversary-units", choices=UNITS, default="raw", help="units of that L (default raw)")
    g.add_argument("--adversary-episodes", type=int, default=10, help="evaluation episodes (default 10)")


def sizes_from_args(args: argparse.Namespace):
    """The protocol sizes of the command line (its options carry the field names of ``ProtocolSizes``), every one
    checked whichever protocols run, so a bad one is an error before any work starts."""
    import dataclasses

    from tcmdp.deep.evaluation.api import ProtocolSizes

    return ProtocolSizes(**{f.name: getattr(args, f.name) for f in dataclasses.fields(ProtocolSizes)})


def _saved_policy(args: argparse.Namespace):
    """(policy, env name, variant, results folder, agent id) of ``--policy KIND:PATH``."""
    from tcmdp.deep.envs import ENV_NAMES

    kind, sep, path = args.policy.partition(":")
    if not sep or kind not in POLICY_KINDS or not path:
        raise ValueError(f"--policy must be KIND:PATH with KIND in {list(POLICY_KINDS)}, got {args.policy!r}")
    if args.run_dir is not None:
        raise ValueError(f"give a run directory or --policy, not both (got {str(args.run_dir)!r} and --policy)")
    if args.env not in ENV_NAMES:
        raise ValueError(f"--policy needs --env, one of {list(ENV_NAMES)}, got {args.env!r}")
    if args.step is not None:
        raise ValueError("--step selects a checkpoint of a run directory; --policy names one file")
    from tcmdp.deep.evaluation.sb3 import load_sb3_policy

    file = Path(path)
    policy, _ = load_sb3_policy(file, args.device)
    out = args.out if args.out is not None else file.with_name(file.stem + "-eval")
    return policy, args.env, args.variant or "vanilla", out, f"{kind}:{file.name}:{file_sha256(file)[:16]}"


def _run_policy(args: argparse.Namespace):
    """(policy, env name, variant, results folder, agent id) of the run directory ``args.run_dir``."""
    from tcmdp.deep.evaluation.policy import rowwise_policy
    from tcmdp.deep.train.checkpoint import agent_file as find_agent_file
    from tcmdp.deep.train.checkpoint import load_agent_file

    run_dir: Path | None = args.run_dir
    if run_dir is None:
        raise ValueError("give a 'tcmdp train' run directory, or --policy sb3:PATH.zip --env ENV")
    for option in ("env", "variant", "out"):
        if getattr(args, option) is not None:
            raise ValueError(f"--{option} goes with --policy; a run directory has its own")
    if not (run_dir / "config.json").is_file():
        raise ValueError(f"run_dir {str(run_dir)!r} has no config.json (is it a 'tcmdp train' output?)")
    agent_file = find_agent_file(run_dir, args.step)
    # The agent file is read once: its hash and the weights come from the same bytes, even while the run trains on
    # and writes newer agent files. Results are stored with that hash: evaluating another checkpoint (or a run
    # trained further) never reuses them.
    agent, env, sha256 = load_agent_file(run_dir, agent_file, args.device)
    env.close()
    agent_id = f"{agent_file.name}:{sha256[:16]}"
    print(f"evaluating {agent_file} (training step {_agent_step(agent_id)}, sha256 {sha256[:16]})")
    env_name = json.loads((run_dir / "config.json").read_text())["env"]
    # Rows equal one-observation forwards bit for bit, so results do not depend on the batching.
    policy = rowwise_policy(agent.core.actor, args.device)
    return policy, env_name, agent.method.variant, run_dir / "eval", agent_id


def evaluate_run(args: argparse.Namespace, progress: bool = True) -> dict[str, dict]:
    """Run the requested protocols on ``args.run_dir`` or ``args.policy``; returns ``{protocol: result}``."""
    from tcmdp.deep.evaluation.api import evaluate_policy, protocols_of

    protocols = protocols_of(args.protocol)
    # A Namespace built by hand (tcmdp sweep, tests) may leave the --policy options out.
    for option in ("policy", "env", "variant", "out", "static_chunk"):
        if not hasattr(args, option):
            setattr(args, option, None)
    sizes = sizes_from_args(args)
    policy, env_name, variant, out, agent_id = _saved_policy(args) if args.policy else _run_policy(args)
    results: dict[str, dict] = {}
    # One evaluator per results folder at a time (training may go on beside it: it never writes eval/). A static
    # chunk writes its own file: chunks of one run run side by side, each task locked by whoever schedules it.
    with contextlib.nullcontext() if args.static_chunk is not None else RunLock(out, "tcmdp evaluate"):
        if "static" in protocols and args.static_chunk is not None:
            # One shard of the static grid (tcmdp sweep spreads them over workers); the full run merges them.
            from tcmdp.deep.evaluation.static import evaluate_static_chunk

            path = evaluate_static_chunk(
                env_name,
                variant,
                policy,
                out / "static.json",
                args.static_chunk,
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
                policy, env_name, out, variant, protocols, sizes, args.device, progress, agent_id
            )
    step = _agent_step(agent_id)
    for protocol, r in results.items():
        if step is not None and "chunk" not in r:
            record_step(out / f"{protocol.replace('-', '_')}.json", r, step)
        if "chunk" in r:
            print(f"static: shard from grid point {args.static_chunk} in {r['chunk']}")
        elif protocol == "static":
            print(f"static: worst {r['worst']:.1f} at psi={r['worst_psi']}, average {r['average']:.1f}")
        elif protocol == "fixed":
            print(f"fixed adversaries: { {k: round(v['mean'], 1) for k, v in r['schedules'].items()} }")
        else:
            print(f"tc worst case: {r['mean']:.1f} ± {r['std']:.1f} after {sizes.adversary_steps} adversary steps")
    print(f"results in {out}")
    return results


def _agent_step(agent_id: str) -> int | None:
    """The training step of an agent id ``agent-STEP.pt:HASH`` (None for a saved policy)."""
    name = agent_id.partition(":")[0]
    return int(name[len("agent-") : -len(".pt")]) if name.startswith("agent-") and name.endswith(".pt") else None


def record_step(path: Path, result: dict, step: int) -> dict:
    """Record in the result file which training step's agent it evaluated (``agent_step``)."""
    if result.get("agent_step") != step:
        result["agent_step"] = step
        atomic_write_json(path, result)
    return result


def main(args: argparse.Namespace) -> int:
    evaluate_run(args)
    return 0
