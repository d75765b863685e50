"""Figures: matplotlib on its file-only backend, and figures saved atomically as PNG and PDF.

matplotlib is imported inside these functions, never when ``tcmdp`` is imported.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from tcmdp.io import atomic_write


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend (files only, no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def atomic_savefig(fig: Any, path: str | os.PathLike, **kwargs: Any) -> Path:
    """``fig.savefig`` to ``path`` atomically (format from the suffix), without a creation date in a PDF, so
    that the same figure gives the same PNG and PDF bytes (a rebuilt result is byte for byte the committed one).

    Parameters
    ----------
    fig
        A matplotlib figure.
    path
        The file to write.
    **kwargs
        Passed to ``fig.savefig`` (e.g. ``dpi``).

    Returns
    -------
    Path
        ``path``.
    """
    fmt = Path(path).suffix.lstrip(".") or "png"
    if fmt == "pdf":
        kwargs.setdefault("metadata", {"CreationDate": None})
    return atomic_write(path, lambda f: fig.savefig(f, format=fmt, **kwargs))


def save_figure(
    fig: Any, stem: str | os.PathLike, formats: tuple[str, ...] = ("png", "pdf"), dpi: int = 120
) -> list[Path]:
    """Write ``fig`` as ``stem.png`` and ``stem.pdf`` (atomically), then close it.

    Parameters
    ----------
    fig
        A matplotlib figure made through pyplot.
    stem
        The path without suffix.
    formats
        The suffixes to write.
    dpi
        The raster resolution.

    Returns
    -------
    list of Path
        The files written, in the order of ``formats``.
    """
    paths = [atomic_savefig(fig, Path(f"{stem}.{fmt}"), dpi=dpi) for fmt in formats]
    pyplot().close(fig)
    return paths
