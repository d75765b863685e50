"""The Pendulum-v1 answer: do the TC methods beat M2TD3, RARL, DR and TD3, with intervals, from a finished sweep.

``python -m paper_figures.pendulum SWEEP_DIR --out DIR`` archives the finished runs of ``tcmdp sweep pendulum``
into ``DIR/runs`` (:mod:`tcmdp.deep.sweep.archive`: configs, metrics, results, the evaluated agents cut to their
actors) and builds from that archive alone, under ``DIR``:

- ``answer.md`` / ``answer.json``, ``answer.png`` / ``answer.pdf`` and ``profiles.png`` / ``profiles.pdf``
  (:mod:`tcmdp.deep.report.answer`): per protocol (TC worst case, static worst case, static average: the paper's
  Tables 1-3), each method's mean return over seeds with its interval and IQM, every TC method against each of
  M2TD3, RARL, DR and TD3 (Welch, Holm, probability of improvement), the runs above their own static average and
  each method's harm under the TC worst case;
- ``report/`` (the main runs) and ``report-FIELD-ablation/`` (the runs of a swept field, with the main TD3 and
  M2TD3 runs as references): Markdown and LaTeX tables with the paper's normalised scores and their IQM, figures;
- with ``--bridge SETTINGS``, ``bridge/``: the exact bridge (:mod:`tcmdp.bridge.tables`) of every agent that has
  a tabular policy (all but the stacked ones; the radius ablation's agents in rows of their own) at every radius
  the psi grid resolves, with the psi-rectangular value;
- ``run.json`` (:func:`tcmdp.deep.sweep.archive.archive_sweep`): the sweep's command, commit and wall time (from
  the invocations ``sweep.json`` records, or ``--command``, ``--commit``, ``--wall-seconds``), every invocation,
  its worker-seconds, the study's cost per method, the runs of each report and the bridge's settings.

``python -m paper_figures.pendulum --rebuild DIR --out NEW --check`` rebuilds all of it from ``DIR/runs`` and
``DIR/run.json`` into ``NEW`` (the bridge solved again) and compares every file with ``DIR``'s, byte for byte.
The bridge's rows are kept per agent in ``bridge/agents/`` (named by the run, checked against its agent), so a
study extended by more seeds and archived again with ``--reuse-bridge DIR`` solves only the new agents.
"""

from __future__ import annotations

import argparse
import json
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tcmdp.deep.methods import METHODS
from tcmdp.deep.report.answer import scores_by_method, write_answer
from tcmdp.deep.report.api import build_report
from tcmdp.deep.sweep.archive import archive_sweep
from tcmdp.io import read_json

ENV = "Pendulum-v1"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m paper_figures.pendulum", description=__doc__.splitlines()[0])
    parser.add_argument("sweep", type=Path, nargs="?", help="the directory of 'tcmdp sweep pendulum --out DIR'")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument(
        "--scores",
        type=Path,
        default=None,
        help="rebuild answer.md, answer.json and the figure from the per-seed scores of an earlier answer.json "
        "instead of a sweep (run.json and the reports are left as they are)",
    )
    parser.add_argument(
        "--rebuild",
        type=Path,
        default=None,
        help="rebuild everything but run.json from the archive DIR (its runs/ and run.json) into --out",
    )
    parser.add_argument("--check", action="store_true", help="with --rebuild: compare every file with DIR's, bytes")
    parser.add_argument("--command", default=None, help="the sweep's command line, recorded in run.json")
    parser.add_argument("--commit", default=None, help="the commit the sweep ran on (default: this checkout's)")
    parser.add_argument("--wall-seconds", type=float, default=None, help="the sweep's measured wall time")
    parser.add_argument(
        "--bridge",
        type=json.loads,
        default=None,
        metavar="JSON",
        help="also the exact bridge of every non-stacked agent, with these settings (e.g. '{\"n_psi\": 11}'; "
        "the defaults of python -m paper_figures.bridge otherwise), recorded in run.json",
    )
    parser.add_argument(
        "--reuse-bridge",
        type=Path,
        default=None,
        metavar="ARCHIVE",
        help="with a sweep directory: start from the bridge rows ARCHIVE kept (its bridge/agents/), so that only "
        "the agents it does not hold (by run name, agent and settings) are solved",
    )
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True)
    args = parser.parse_args(argv)
    sources = [x for x in (args.sweep, args.scores, args.rebuild) if x is not None]
    if len(sources) != 1:
        parser.exit(2, "pendulum: error: give one of a sweep directory, --scores ANSWER_JSON or --rebuild DIR\n")
    if args.check and args.rebuild is None:
        parser.exit(2, "pendulum: error: --check goes with --rebuild\n")
    if args.reuse_bridge is not None and (args.sweep is None or args.bridge is None):
        parser.exit(2, "pendulum: error: --reuse-bridge goes with a sweep directory and --bridge\n")
    try:
        if args.scores is not None:
            saved = read_json(args.scores, "give the answer.json of an earlier run")
            return _write_answer(saved["scores"], saved.get("warnings", []), args.out)
        if args.rebuild is not None:
            made = rebuild(args.rebuild, args.out, args.progress)
            return _check(args.rebuild, args.out, made) if args.check else _print(made)
        archive_sweep(args.sweep, args.out, args.command, args.commit, args.wall_seconds, args.bridge)
        if args.reuse_bridge is not None:
            reuse_bridge(args.reuse_bridge, args.out)
        return _print([*rebuild(args.out, args.out, args.progress), args.out / "run.json"])
    except ValueError as exc:
        parser.exit(2, f"pendulum: error: {exc}\n")


def reuse_bridge(archive: Path, out: Path) -> list[Path]:
    """Copy the bridge rows kept in ``archive/bridge/agents/`` into ``out/bridge/agents/``, over any file of the
    same name (the same run name and agent: rows of other settings). The bridge reads a kept file only for the
    same run name, agent and settings (:func:`tcmdp.bridge.tables.runs_rows`), so the rows of agents trained
    since, or of other settings, are solved. Returns the files copied; ``ValueError`` when ``archive`` kept
    none."""
    files = sorted((Path(archive) / "bridge" / "agents").glob("*.json"))
    if not files:
        raise ValueError(f"--reuse-bridge: {str(archive)!r} has no bridge/agents/*.json (archive it with --bridge)")
    dest = Path(out) / "bridge" / "agents"
    dest.mkdir(parents=True, exist_ok=True)
    for path in files:
        shutil.copyfile(path, dest / path.name)
    return [dest / path.name for path in files]


def rebuild(archive: Path, out: Path, progress: bool = True, bridge: bool = True) -> list[Path]:
    """Everything the answer shows, from the archive ``archive`` (its ``runs/`` and ``run.json``) into ``out``:
    ``answer.*`` and ``profiles.*``, each report of ``run.json``'s ``reports`` and, when it records bridge
    settings, ``bridge/``. Into another folder, the archive's ``runs/`` and ``run.json`` are copied there first
    (the reports and the bridge name runs relative to the folder), and the bridge solves every agent again; into
    the archive, the bridge reads the rows it kept; ``bridge=False`` leaves the bridge out. Returns the files
    written."""
    record = read_json(archive / "run.json", "it is written with the archive; archive the sweep again")
    if Path(out).resolve() != Path(archive).resolve():
        shutil.copytree(archive / "runs", out / "runs", dirs_exist_ok=True)
        shutil.copyfile(archive / "run.json", out / "run.json")
    runs = out / "runs"
    scores, warnings = scores_by_method([runs / k for k in record["runs"]])
    made = write_answer(scores, [*record.get("warnings", []), *warnings], out, ENV)
    for name, keys in record["reports"].items():
        summary = build_report([runs / k for k in keys], out / name)
        made += [out / name / f for f in ("tables.md", "tables.tex", "summary.json")]
        made += [out / name / f for f in summary["figures"]]
    if bridge and record.get("bridge") is not None:
        made += _bridge(runs, bridged_runs(record), out / "bridge", record["bridge"], progress)
    return made


def bridged_runs(record: dict[str, Any]) -> list[str]:
    """The archived runs the bridge solves: the main report's of ``record`` (``run.json``), then the radius
    ablation's (the bridge labels an agent by its training radius, so they are rows of their own; an ablation of
    another field would merge into its method's rows), once each, but the stacked ones, whose agents have no
    tabular policy."""
    reports = [record["reports"]["report"], record["reports"].get("report-radius-ablation", [])]
    keys = dict.fromkeys(k for keys in reports for k in keys)
    return [k for k in keys if METHODS[k.split("/")[1]].variant != "stacked"]


def _bridge(runs: Path, keys: Sequence[str], out: Path, options: dict, progress: bool) -> list[Path]:
    """The exact bridge (:func:`tcmdp.bridge.tables.run_bridge`, ``options`` over its defaults) of the archived
    runs ``keys``, named inside the archive."""
    from tcmdp.bridge.tables import run_bridge

    return run_bridge([runs / k for k in keys], out, progress, root=runs.parent, **options)


def _check(archive: Path, out: Path, made: list[Path]) -> int:
    """Compare each rebuilt file with the archive's: 0 when every one is byte for byte the same."""

    def same(path: Path) -> bool:
        kept = archive / path.relative_to(out)
        return kept.is_file() and kept.read_bytes() == path.read_bytes()

    differ = [p for p in made if not same(p)]
    for path in differ:
        print(f"differs: {path.relative_to(out)}")
    print(f"{len(made) - len(differ)} of {len(made)} rebuilt files are byte for byte the archive's")
    return 1 if differ else 0


def _print(paths: list[Path]) -> int:
    for path in paths:
        print(path)
    return 0


def _write_answer(scores: dict[str, dict[str, list[float]]], warnings: list[str], out: Path) -> int:
    return _print(write_answer(scores, warnings, out, ENV))


if __name__ == "__main__":
    raise SystemExit(main())
