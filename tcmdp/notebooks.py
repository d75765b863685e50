"""What the notebooks share: their size switch, their output folder, their tables, key numbers and figures.

Each notebook runs at ``full`` size by default or at ``small`` (``TCMDP_NOTEBOOK_SIZE=small``: seconds, what the
test suite runs); its figures (PNG + PDF), tables (CSV + Markdown) and ``results.json`` of key numbers go to
``$TCMDP_NOTEBOOK_OUT/<notebook>`` (by default the folder the notebook names).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from tcmdp.io import atomic_write_json
from tcmdp.plotting import save_figure

SIZES = ("small", "full")


def notebook_settings(name: str, default_out: Path) -> tuple[bool, Path]:
    """A notebook's size and output folder, from the environment.

    Parameters
    ----------
    name : str
        The notebook's name (its output subfolder).
    default_out : Path
        Where outputs go when ``TCMDP_NOTEBOOK_OUT`` is unset (the repository's notebooks name
        ``paper_figures/notebooks``).

    Returns
    -------
    tuple
        ``(FULL, out)``: ``FULL`` unless ``TCMDP_NOTEBOOK_SIZE=small``; ``out`` is
        ``$TCMDP_NOTEBOOK_OUT/name`` (or ``default_out/name``), created.
    """
    size = os.environ.get("TCMDP_NOTEBOOK_SIZE", "full")
    if size not in SIZES:
        raise ValueError(f"TCMDP_NOTEBOOK_SIZE must be one of {list(SIZES)}, got {size!r}")
    out = Path(os.environ.get("TCMDP_NOTEBOOK_OUT") or default_out) / name
    out.mkdir(parents=True, exist_ok=True)
    return size == "full", out


def sweep_dir(default: Path) -> Path:
    """The sweep a notebook reads its trained agents from: ``$TCMDP_PENDULUM_SWEEP``, else ``default`` (the
    repository's notebook 04 names the committed Pendulum-v1 answer's archive, whose ``runs/`` holds the study's
    agents cut to their actors)."""
    return Path(os.environ.get("TCMDP_PENDULUM_SWEEP") or default)


def sweep_runs(sweep: Path, methods: list[str], seed: int = 0, env: str = "Pendulum-v1") -> dict[str, Path]:
    """The finished run directory of each method's ``seed`` in a sweep's first grid, or a ``FileNotFoundError``
    that says which is missing and how to make it."""
    runs = {m: Path(sweep) / "runs" / env / m / f"seed-{seed}" for m in methods}
    missing = [m for m, run in runs.items() if not (run / "done.json").is_file()]
    if missing:
        raise FileNotFoundError(
            f"no finished {env} run of {missing} (seed {seed}) under {sweep}: run 'tcmdp sweep pendulum --out "
            f"{sweep} --seeds {seed}' (docs/sweep.md gives its cost), or point TCMDP_PENDULUM_SWEEP at such a sweep"
        )
    return runs


def write_results(out: Path, results: dict[str, Any]) -> None:
    """The notebook's key numbers as ``results.json`` (what the test suite checks)."""
    atomic_write_json(out / "results.json", results)


def show_figure(fig: Any, stem: Path) -> None:
    """Save ``fig`` as ``stem.png`` / ``stem.pdf`` (``tcmdp.plotting.save_figure``) and display the PNG inline, so the
    executed notebook carries the figure in its outputs."""
    from IPython.display import Image, display

    display(Image(filename=str(save_figure(fig, stem)[0])))
