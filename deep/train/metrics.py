"""A run's metrics: the statistics of one logging window, the ``metrics.csv`` / ``metrics.jsonl`` file (append a
row, drop the rows after a checkpoint on resume) and :func:`read_metrics`, the one reader of that file."""

from __future__ import annotations

import csv
import io
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from tcmdp.io import atomic_write_text

METRIC_FORMATS = ("csv", "jsonl")


def metrics_path(run_dir: str | os.PathLike, fmt: str) -> Path:
    """The metrics file of ``run_dir`` in format ``fmt`` (``"csv"`` or ``"jsonl"``)."""
    if fmt not in METRIC_FORMATS:
        raise ValueError(f"metrics must be one of {list(METRIC_FORMATS)}, got {fmt!r}")
    return Path(run_dir) / f"metrics.{fmt}"


def append_row(path: Path, row: dict[str, Any]) -> None:
    """Append one row to the metrics file ``path`` (a CSV header first when the file is new or empty).

    Parameters
    ----------
    path
        ``metrics.csv`` or ``metrics.jsonl``; the suffix decides the format. A symbolic link there is refused
        (``OSError``): the run writes its own file only.
    row
        Column name to value (``None`` is an empty CSV cell, JSON ``null``).
    """
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)
    with open(fd, "a", newline="") as f:
        if path.suffix == ".jsonl":
            f.write(json.dumps(row) + "\n")
        else:
            writer = csv.DictWriter(f, fieldnames=list(row))
            if os.fstat(fd).st_size == 0:
                writer.writeheader()
            writer.writerow(row)


class DamagedMetrics(ValueError):
    """A metrics file with a line that is neither a row nor the half-written last line of a killed run."""


def _parse(path: Path) -> tuple[str, list[tuple[int, str, dict[str, Any]]]]:
    """The header line (CSV; ``""`` for JSONL or a file without one) and the rows ``(step, line, row)`` of ``path``.

    A last line without its newline is what a killed run leaves mid-write: it is left out (as a header cut before
    its newline is, with no row after it). Any other line that is not a row raises :class:`DamagedMetrics` naming
    the file and the line: a row there would be lost, or read under the wrong columns.
    """
    text = path.read_text(encoding="utf-8", errors="replace")
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines.pop()  # the half-written last line

    def damaged(number: int, what: str) -> DamagedMetrics:
        return DamagedMetrics(
            f"{path}: line {number} {what}, so the file cannot be continued without losing or mislabelling rows;"
            " repair that line or move the file aside (the checkpoint is not affected)"
        )

    rows: list[tuple[int, str, dict[str, Any]]] = []
    header: list[str] | None = None
    header_line = ""
    for number, line in enumerate(lines, 1):
        if path.suffix == ".jsonl":
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                row = None
            if not isinstance(row, dict) or not _is_step(row.get("step")):
                raise damaged(number, "is not a JSON metrics row with an integer step")
            rows.append((row["step"], line, row))
            continue
        fields = next(csv.reader(io.StringIO(line)), [])
        if header is None:
            if not fields or fields[0] != "step" or len(set(fields)) != len(fields):
                raise damaged(number, "is not the metrics header (step, ...)")
            header, header_line = fields, line
        elif len(fields) != len(header) or not fields[0].isdigit():
            raise damaged(number, f"is not a row of the header's {len(header)} columns")
        else:
            rows.append((int(fields[0]), line, {k: _cell(v) for k, v in zip(header, fields)}))
    return header_line, rows


def _is_step(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def truncate_rows(path: Path, step: int) -> int:
    """Drop the rows of ``path`` logged after ``step`` (and a half-written last line), atomically; returns the
    step of the last row kept (0 when none is).

    Parameters
    ----------
    path
        ``metrics.csv`` or ``metrics.jsonl``; nothing happens when it does not exist.
    step
        The step of the checkpoint a run resumes from.

    Returns
    -------
    int
        The step of the last row at or before ``step``.

    Raises
    ------
    DamagedMetrics
        When a line other than the last one is not a row (an edited or damaged file): nothing is rewritten.
    """
    if not path.exists():
        return 0
    header, rows = _parse(path)
    kept = [(at, line) for at, line, _ in rows if at <= step]
    atomic_write_text(path, header + "".join(line for _, line in kept))
    return max((at for at, _ in kept), default=0)


def _cell(text: str) -> int | float | str | None:
    if text == "":
        return None
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def read_metrics(run_dir: str | os.PathLike) -> list[dict[str, Any]]:
    """The metric rows of a run, from its ``metrics.csv`` or ``metrics.jsonl``.

    Parameters
    ----------
    run_dir
        A run directory written by ``tcmdp train``.

    Returns
    -------
    list of dict
        One dict per row, in file order: column name to ``int``, ``float``, ``str`` (a non-numeric cell) or
        ``None`` (no value, e.g. ``return_mean`` before the first episode ends). Empty without a metrics file. A
        last line still being written is left out.

    Raises
    ------
    DamagedMetrics
        Naming the file and the line that is not a row.
    """
    for fmt in METRIC_FORMATS:
        path = metrics_path(run_dir, fmt)
        if path.is_file():
            return [row for _, _, row in _parse(path)[1]]
    return []


def training_curve(run_dir: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """The learning curve of a run: the mean episodic return of each logging window.

    Parameters
    ----------
    run_dir
        A run directory written by ``tcmdp train``.

    Returns
    -------
    steps : numpy.ndarray
        The ``step`` of each metrics row that has a ``return_mean`` (int).
    returns : numpy.ndarray
        Its ``return_mean``. Both are empty for a run without metrics or finished episodes.
    """
    rows = [r for r in read_metrics(run_dir) if r.get("return_mean") is not None]
    return np.array([int(r["step"]) for r in rows], dtype=int), np.array([float(r["return_mean"]) for r in rows])


def training_seconds(run_dir: str | os.PathLike) -> float:
    """A run's training wall time from its metrics: ``sum_k (step_k - step_{k-1}) / sps_k`` over its rows.

    Parameters
    ----------
    run_dir
        A run directory written by ``tcmdp train``.

    Returns
    -------
    float
        Seconds over every row logged, across every resumption (each row's ``sps`` is its own window's rate);
        0 without metrics.
    """
    seconds = 0.0
    for start, end, sps in training_windows(run_dir):
        seconds += (end - start) / sps
    return seconds


def training_windows(run_dir: str | os.PathLike) -> list[tuple[int, int, float]]:
    """A run's logged windows ``(step_{k-1}, step_k, sps_k)``, from step 0: each row's steps and their rate.

    Parameters
    ----------
    run_dir
        A run directory written by ``tcmdp train``.

    Returns
    -------
    list of (int, int, float)
        The start and end step of each window and its env steps per second; empty without metrics.
    """
    windows, last = [], 0
    for row in read_metrics(run_dir):
        windows.append((last, row["step"], row["sps"]))
        last = row["step"]
    return windows


class MetricsWindow:
    """Running statistics between two metric rows: episodes, loss sums, psi (as ``u``) and nature's action.

    Parameters
    ----------
    d
        The dimension of psi.
    step
        The step the window starts at (for the SPS column).
    """

    def __init__(self, d: int, step: int) -> None:
        self.t0, self.step0 = time.perf_counter(), step
        self.returns: list[float] = []
        self.lengths: list[int] = []
        self.loss_sum: dict[str, Any] = {}  # device tensors: averaged with one host sync per row
        self.loss_n: dict[str, int] = {}
        self.u_sum, self.u_sq, self.du_max = np.zeros(d), np.zeros(d), 0.0
        self.x_abs, self.n = 0.0, 0

    def state_dict(self) -> dict[str, Any]:
        """The window's statistics so far, for a checkpoint taken inside it (torch-loadable with
        ``weights_only=True``: numbers, lists and tensors)."""
        return {
            "elapsed": time.perf_counter() - self.t0,
            "step0": self.step0,
            "returns": [float(r) for r in self.returns],  # an env's reward may be a numpy scalar
            "lengths": [int(n) for n in self.lengths],
            "loss_sum": dict(self.loss_sum),
            "loss_n": dict(self.loss_n),
            "u_sum": self.u_sum.tolist(),
            "u_sq": self.u_sq.tolist(),
            "du_max": float(self.du_max),
            "x_abs": float(self.x_abs),
            "n": int(self.n),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue the window of :meth:`state_dict` (its SPS counts the time before the checkpoint too)."""
        self.t0, self.step0 = time.perf_counter() - state["elapsed"], state["step0"]
        self.returns, self.lengths = list(state["returns"]), list(state["lengths"])
        self.loss_sum, self.loss_n = dict(state["loss_sum"]), dict(state["loss_n"])
        self.u_sum, self.u_sq = np.array(state["u_sum"]), np.array(state["u_sq"])
        self.du_max, self.x_abs, self.n = state["du_max"], state["x_abs"], state["n"]

    def add_losses(self, losses: dict[str, Any]) -> None:
        """Add one gradient step's losses."""
        for name, value in losses.items():
            self.loss_sum[name] = self.loss_sum.get(name, 0.0) + value
            self.loss_n[name] = self.loss_n.get(name, 0) + 1

    def observe(self, u: np.ndarray, u_next: np.ndarray, x: np.ndarray | None) -> None:
        """Add one env step: normalised psi before and after it, and nature's action (``None`` if nature is fixed)."""
        self.u_sum += u_next
        self.u_sq += u_next * u_next
        self.du_max = max(self.du_max, float(np.abs(u_next - u).max()))
        if x is not None:
            self.x_abs += float(np.abs(x).mean())
        self.n += 1

    def episode(self, ep_return: float, ep_length: int) -> None:
        """Add one finished episode."""
        self.returns.append(ep_return)
        self.lengths.append(ep_length)

    def losses(self) -> dict[str, float]:
        """The window means of the losses (one host sync)."""
        return {name: float(self.loss_sum[name]) / self.loss_n[name] for name in self.loss_sum}

    def row(self, step: int, episodes: int, losses: dict[str, float | None], adversarial: bool) -> dict[str, Any]:
        """The metric row closing the window at ``step``.

        Parameters
        ----------
        step, episodes
            The run's counters.
        losses
            The loss columns (window means, ``None`` before learning starts).
        adversarial
            Whether nature acts (the ``nature_x_abs`` column is ``None`` otherwise).

        Returns
        -------
        dict
            ``step, episodes, sps, return_mean, return_last, length_mean``, the losses, ``u{k}_mean``, ``u{k}_std``,
            ``du_max`` and ``nature_x_abs``; the caller appends the agent's statistics.
        """
        n, d = max(1, self.n), self.u_sum.size
        elapsed = time.perf_counter() - self.t0
        mean = self.u_sum / n
        std = np.sqrt(np.maximum(self.u_sq / n - mean**2, 0.0))
        return {
            "step": step,
            "episodes": episodes,
            "sps": (step - self.step0) / max(elapsed, 1e-9),
            "return_mean": float(np.mean(self.returns)) if self.returns else None,
            "return_last": self.returns[-1] if self.returns else None,
            "length_mean": float(np.mean(self.lengths)) if self.lengths else None,
            **losses,
            **{f"u{k}_mean": float(mean[k]) for k in range(d)},
            **{f"u{k}_std": float(std[k]) for k in range(d)},
            "du_max": self.du_max,
            "nature_x_abs": self.x_abs / n if adversarial else None,
        }
