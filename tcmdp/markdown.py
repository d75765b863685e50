"""Markdown tables: the one writer of the ``| a | b |`` layout every table of the project uses."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tcmdp.io import atomic_write_csv, atomic_write_text


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    """A GitHub-flavoured Markdown table of already formatted cells.

    Parameters
    ----------
    header
        The column names.
    rows
        One sequence of cell texts per row, as many as ``header``.

    Returns
    -------
    str
        The header line, the ``|---|`` rule and one line per row, each ending in a newline.
    """
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        if len(row) != len(header):
            raise ValueError(f"row must have {len(header)} cells like the header {list(header)}, got {list(row)}")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def write_table(out: Path, stem: str, rows: list[dict[str, Any]], fields: list[str], digits: int = 3) -> str:
    """Write rows of values as ``stem.csv`` (full precision) and ``stem.md`` (floats to ``digits`` places).

    Parameters
    ----------
    out : Path
        The folder.
    stem : str
        The files' name without its suffix.
    rows : list of dict
        One mapping per row; a field a row lacks is an empty cell.
    fields : list of str
        The columns, in order.
    digits : int
        Decimal places of the Markdown's floats.

    Returns
    -------
    str
        The Markdown table (for display in a notebook).
    """
    atomic_write_csv(out / f"{stem}.csv", rows, fields)

    def cell(x: Any) -> str:
        return f"{x:.{digits}f}" if isinstance(x, float | np.floating) else str(x)

    md = markdown_table(fields, [[cell(r.get(f, "")) for f in fields] for r in rows])
    atomic_write_text(out / f"{stem}.md", md)
    return md
