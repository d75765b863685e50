"""``tcmdp report RUN_DIRS... --out DIR``: the paper's tables and figures from evaluated run directories.

What it writes, and which results it uses: :func:`tcmdp.deep.report.api.build_report`, the Python API.
"""

from __future__ import annotations

import argparse
import sys

from tcmdp.deep.report.api import ReportOptions, build_report
from tcmdp.options import add_options, given_options, path_arg


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``tcmdp report`` options: the run directories and ``--out``, then one per field of
    :class:`~tcmdp.deep.report.api.ReportOptions` (:mod:`tcmdp.options`)."""
    parser.add_argument("runs", nargs="+", type=path_arg, help="run directories (each with config.json and eval/)")
    parser.add_argument("--out", type=path_arg, required=True, help="output directory")
    add_options(parser, ReportOptions)


def main(args: argparse.Namespace) -> int:
    summary = build_report(args.runs, args.out, ReportOptions(**given_options(ReportOptions, args)))
    for warning in summary["warnings"]:
        print(f"warning: {warning}", file=sys.stderr)
    print(f"report: {args.out / 'tables.md'}, {args.out / 'tables.tex'}, {args.out / 'summary.json'}")
    print(f"figures ({len(summary['figures'])} files) in {args.out / 'figures'}")
    return 0
