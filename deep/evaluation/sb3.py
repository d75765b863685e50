"""Stable-Baselines3 models as policies of :func:`tcmdp.deep.evaluation.evaluate_policy` (the ``sb3`` extra).

``tcmdp evaluate --policy sb3:PATH.zip --env Hopper-v5 --trust-sb3-pickle`` is ``load_sb3_policy`` then
``evaluate_policy``. Stable-Baselines3 reads a saved model with cloudpickle, which runs whatever code the file
holds, so loading one needs an explicit trust (``trust_pickle=True``, ``--trust-sb3-pickle``): give it only for
files you made or trust as you would trust a program.

Examples
--------
A model in memory (TD3, SAC, PPO, ...), and the same model saved and loaded (its algorithm is read from the file):

>>> import os, tempfile
>>> import gymnasium as gym
>>> import numpy as np
>>> import tcmdp
>>> from stable_baselines3 import TD3
>>> from tcmdp.deep.evaluation.sb3 import load_sb3_policy, sb3_policy
>>> model = TD3("MlpPolicy", gym.make("tcmdp/Pendulum-v1"), policy_kwargs={"net_arch": [8]}, seed=0)
>>> policy = sb3_policy(model)
>>> path = os.path.join(tempfile.mkdtemp(), "model.zip")
>>> model.save(path)
>>> loaded, _ = load_sb3_policy(path, trust_pickle=True)
>>> obs = np.zeros((4, 3), dtype=np.float32)
>>> bool(np.array_equal(loaded(obs), policy(obs))), loaded(obs).shape
(True, (4, 1))
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from tcmdp.deep.evaluation.api import Policy
from tcmdp.extras import require_extra


def sb3_policy(model: Any) -> Policy:
    """``obs (n, obs_dim) -> model.predict(obs, deterministic=True)`` actions ``(n, act_dim)`` (in the env's
    action box: SB3 rescales and clips them)."""

    def policy(obs: np.ndarray) -> np.ndarray:
        actions, _ = model.predict(np.asarray(obs, dtype=np.float32), deterministic=True)
        return np.asarray(actions, dtype=np.float32).reshape(len(obs), -1)

    return policy


def sb3_algorithm(path: Path) -> str:
    """The algorithm class name (``"TD3"``, ``"SAC"``, ...) of a model saved by SB3's ``model.save(path)``, read
    from the module of its policy class (``stable_baselines3.<algo>.policies``) in the file's ``data``."""
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
        module = data["policy_class"]["__module__"]
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{str(path)!r} is not a model saved by Stable-Baselines3 ({exc})") from exc
    parts = module.split(".")
    if len(parts) < 2 or parts[0] != "stable_baselines3":
        raise ValueError(f"{str(path)!r}: policy class from {module!r}, not from stable_baselines3")
    return parts[1].upper()


def load_sb3_policy(path: Path | str, device: str = "cpu", trust_pickle: bool = False) -> tuple[Policy, Any]:
    """The policy of the SB3 model saved at ``path``, and the model.

    Parameters
    ----------
    path
        A ``.zip`` written by ``model.save``.
    device
        Where the model's networks run.
    trust_pickle
        Required: Stable-Baselines3 unpickles parts of the file with cloudpickle, which runs any code they hold.
        Without it a ``ValueError`` says so and nothing is read.

    Returns
    -------
    (policy, model)
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"--policy sb3:{path}: no such file")
    if not trust_pickle:
        raise ValueError(
            f"--policy sb3:{path}: Stable-Baselines3 loads its files with cloudpickle, which runs any code the file"
            " holds; pass --trust-sb3-pickle (trust_pickle=True) if you trust this file as you would a program"
        )
    require_extra("sb3", "--policy sb3:...")
    import stable_baselines3 as sb3

    name = sb3_algorithm(path)
    algorithm = getattr(sb3, name, None)
    if algorithm is None:
        raise ValueError(f"{str(path)!r} holds a {name} model, which stable_baselines3 {sb3.__version__} lacks")
    model = algorithm.load(path, device=device)
    return sb3_policy(model), model
