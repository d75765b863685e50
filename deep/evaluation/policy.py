"""The frozen agent as a batched deterministic policy, and resumable partial results."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from tcmdp.io import atomic_write_json


def batched_policy(actor: torch.nn.Module, device: torch.device | str = "cpu") -> Callable[[np.ndarray], np.ndarray]:
    """``obs (n, obs_dim) -> mu(obs) (n, act_dim)``: one forward pass for a batch, no autograd."""
    device = torch.device(device)

    def policy(obs: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            x = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=device)
            return actor(x).cpu().numpy()

    return policy


class Partial:
    """Results of one protocol kept in ``eval/<name>.partial.json`` while it runs.

    ``settings`` identify the computation; a partial file written under other settings is discarded (the
    settings changed, so its numbers do not belong to this run). ``done`` maps a chunk key to its result.
    """

    def __init__(self, path: Path, settings: dict[str, Any]) -> None:
        self.path, self.settings = path, settings
        self.done: dict[str, Any] = {}
        if path.is_file():
            saved = json.loads(path.read_text())
            if saved.get("settings") == settings:
                self.done = saved["done"]

    def save(self, key: str, value: Any) -> None:
        self.done[key] = value
        atomic_write_json(self.path, {"settings": self.settings, "done": self.done})

    def finish(self) -> None:
        self.path.unlink(missing_ok=True)


def positive(**values: Any) -> None:
    """Raise ``ValueError`` naming the first value that is not a positive integer."""
    for name, value in values.items():
        if isinstance(value, bool) or int(value) != value or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")


def finished(path: Path, settings: dict[str, Any]) -> dict | None:
    """The final result at ``path`` if it exists and was computed with ``settings``."""
    if path.is_file():
        result = json.loads(path.read_text())
        if result.get("settings") == settings:
            return result
    return None
