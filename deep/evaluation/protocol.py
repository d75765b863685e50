"""The skeleton every evaluation protocol runs: settings -> finished? -> partial -> compute -> write.

A protocol's result file ``eval/<name>.json`` records the ``settings`` it was computed under. A result already
there with the same settings is returned as it is (never recomputed); otherwise the protocol computes its
chunks (grid blocks, schedules), each saved to ``eval/<name>.partial.json`` as soon as it is done, so a killed
evaluation resumes where it stopped; the result is written atomically and the partial file removed. A result or
partial file that is not valid JSON (damaged after it was written) is named in a warning and computed again.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tcmdp.io import atomic_write_json, read_json

PROTOCOLS = ("static", "fixed", "tc-worst")


class Partial:
    """Results of one protocol kept in ``eval/<name>.partial.json`` while it runs.

    ``settings`` identify the computation; a partial file written under other settings is discarded (the
    settings changed, so its numbers do not belong to this run). ``done`` maps a chunk key to its result.

    Parameters
    ----------
    path
        The partial file, ``eval/<name>.partial.json``.
    settings
        What identifies the computation.
    """

    def __init__(self, path: Path, settings: dict[str, Any]) -> None:
        self.path, self.settings = path, settings
        self.done: dict[str, Any] = {}
        saved = _readable(path, "its chunks are computed again")
        if saved.get("settings") == settings and isinstance(saved.get("done"), dict):
            self.done = saved["done"]

    def save(self, key: str, value: Any) -> None:
        """Record chunk ``key``'s result ``value`` (JSON) and rewrite the partial file atomically."""
        self.done[key] = value
        atomic_write_json(self.path, {"settings": self.settings, "done": self.done})

    def finish(self) -> None:
        """Remove the partial file (the result is written)."""
        self.path.unlink(missing_ok=True)


def finished(path: Path, settings: dict[str, Any]) -> dict | None:
    """The final result at ``path`` if it exists and was computed with ``settings``.

    Parameters
    ----------
    path
        A protocol's result file.
    settings
        What identifies the computation (counts, seeds, the evaluated agent's hash).

    Returns
    -------
    dict or None
        The saved result, or ``None`` when there is none or it was computed under other settings.
    """
    result = _readable(path, "the protocol runs again")
    return result if result.get("settings") == settings else None


def _readable(path: Path, then: str) -> dict[str, Any]:
    """The JSON object at ``path``; ``{}`` when there is none, or (after a warning naming it) a damaged one."""
    if not path.is_file():
        return {}
    try:
        saved = read_json(path, then)
    except ValueError as exc:
        print(f"warning: {exc}", file=sys.stderr)
        return {}
    if not isinstance(saved, dict):
        print(f"warning: {path}: not a JSON object; {then}", file=sys.stderr)
        return {}
    return saved


def run_protocol(
    protocol: str,
    out: Path,
    settings: dict[str, Any],
    compute: Callable[[Partial], dict[str, Any]],
    partial_settings: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Return the finished result at ``out`` for ``settings``, or compute, write and return it.

    Parameters
    ----------
    protocol
        The protocol's name, recorded in the result (``"static"``, ``"fixed"``, ``"tc-worst"``).
    out
        The result file; the partial results go to ``out`` with the suffix ``.partial.json``.
    settings
        What identifies the result (a result under other settings is recomputed).
    compute
        ``compute(partial) -> fields`` runs the protocol, skipping the chunks in ``partial.done`` and saving each
        new one with ``partial.save``; ``fields`` are the result's entries after ``protocol`` and ``settings``.
    partial_settings
        What identifies the partial results, when it is more than ``settings`` (e.g. the chunking); default
        ``settings``.

    Returns
    -------
    dict
        ``{"protocol": protocol, "settings": settings, **fields}``, as written to ``out``.
    """
    done = finished(out, settings)
    if done is not None:
        return done
    partial = Partial(out.with_suffix(".partial.json"), settings if partial_settings is None else partial_settings)
    result = {"protocol": protocol, "settings": settings, **compute(partial)}
    atomic_write_json(out, result)
    partial.finish()
    return result


def positive(**values: Any) -> None:
    """Raise ``ValueError`` naming the first value that is not a positive integer."""
    for name, value in values.items():
        if isinstance(value, bool) or int(value) != value or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
