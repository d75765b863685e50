"""Checkpoints and agent files of a run directory, and :func:`load_agent`.

``checkpoint.pt`` holds everything a run needs to continue (agent, optimisers, replay buffer, RNG states,
counters, and the run's config); ``agents/agent-STEP.pt`` holds the agent alone, written at each checkpoint just
before ``checkpoint.pt``. Evaluation and learning curves read the small agent files only: the checkpoint's replay
buffer can weigh gigabytes (5.5 GB for HumanoidStandup).

Every one of these files carries its SHA-256 (:func:`tcmdp.io.atomic_write_sealed`), checked on every load: a
truncated, emptied or overwritten file is refused naming the file, never loaded as NaN weights. Writing a
checkpoint first keeps the one it replaces as ``checkpoint.prev.pt`` (a hard link, no copy), so when
``checkpoint.pt`` turns out corrupt a resume falls back to the previous one with a warning.

A results archive keeps an actor file in place of an agent file (:func:`write_actor_file`): the same name and
the actor's weights alone, a fraction of the size, with the SHA-256 of the agent file it was cut from, which
loading it reports as the file's, so results that name the agent (``agent-STEP.pt:HASH``) still name it.

Loading never runs code from a file: every file is read with ``torch.load(weights_only=True)``, which unpickles
tensors and plain values (dicts, lists, numbers, strings) only. What tcmdp writes is made of nothing else (RNG
states as tensors and plain ints); a file that needs more is refused (:class:`UnsafeFile`), whatever its checksum,
which proves the file whole, not who wrote it. Each checkpoint also records its run's ``run_id``: a checkpoint
of another run (a leftover in a reused directory) is never resumed.

Each agent file (and the actor file cut from it) records what it is an agent of, its ``identity``: the method,
its family and the env (:func:`agent_identity`). Loading it for a run whose ``config.json`` says otherwise (a
config edited by hand) is refused naming the key and both values: results would be filed under a method the
weights were never trained as. An agent file written before files carried it is trusted to be what the config
says, without a warning: the archived runs' files are such files, and their results name them by checksum.
"""

from __future__ import annotations

import io
import os
import pickle
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from tcmdp.deep.agents import Agent, EnvInfo, make_agent
from tcmdp.deep.train.config import TrainConfig
from tcmdp.io import CorruptFile, atomic_write_sealed, file_sha256, verify_sealed

CHECKPOINT = "checkpoint.pt"
PREVIOUS = "checkpoint.prev.pt"
AGENTS = "agents"
_AGENT_FILE = re.compile(r"agent-(\d{9})\.pt")
ACTOR_ONLY = "tcmdp actor-only agent file"
IDENTITY = "identity"
IDENTITY_KEYS = ("method", "family", "env")


class UnsafeFile(ValueError):
    """A file holds objects beyond tensors and plain values: loading it could run code, so it is not loaded."""


def agent_path(run_dir: str | os.PathLike, step: int) -> Path:
    """``run_dir/agents/agent-STEP.pt`` (the path, whether or not it exists)."""
    return Path(run_dir) / AGENTS / f"agent-{step:09d}.pt"


def agent_steps(run_dir: str | os.PathLike) -> list[int]:
    """The training steps of a run's agent files (``agents/agent-STEP.pt``), in increasing order."""
    folder = Path(run_dir) / AGENTS
    return sorted(int(m[1]) for p in folder.glob("agent-*.pt") if (m := _AGENT_FILE.fullmatch(p.name)))


def agent_file(run_dir: str | os.PathLike, step: int | None = None) -> Path:
    """The agent file of a run at ``step``, or its latest one.

    Parameters
    ----------
    run_dir
        A run directory written by ``tcmdp train``.
    step
        The checkpoint step; ``None``: the latest agent file.

    Returns
    -------
    Path
        An existing ``agents/agent-STEP.pt``; ``ValueError`` naming the run directory when there is none.
    """
    if step is not None:
        if isinstance(step, bool) or not isinstance(step, int) or step < 0:
            raise ValueError(f"step must be a training step (an integer >= 0), got {step!r}")
        path = agent_path(run_dir, step)
        if not path.is_file():
            raise ValueError(f"run_dir {str(run_dir)!r} has no agent file {path.name!r} (step={step})")
        return path
    steps = agent_steps(run_dir)
    if not steps:
        raise ValueError(f"run_dir {str(run_dir)!r} has no agent file in {AGENTS}/ (no checkpoint was written yet)")
    return agent_path(run_dir, steps[-1])


def write_checkpoint(run_dir: Path, state: dict[str, Any], keep_previous: bool = True) -> Path:
    """Write ``agents/agent-STEP.pt`` (``state["agent"]``), then ``checkpoint.pt`` (``state``), each atomically
    and checksummed.

    Parameters
    ----------
    run_dir
        The run directory.
    state
        The trainer's state; ``state["step"]`` names the agent file.
    keep_previous
        Keep the ``checkpoint.pt`` being replaced as ``checkpoint.prev.pt`` (pass False when that file is known to
        be corrupt: it must not push out a good previous one).

    Returns
    -------
    Path
        The checkpoint's path.
    """
    run_dir = Path(run_dir)
    atomic_write_sealed(agent_path(run_dir, state["step"]), lambda f: torch.save(state["agent"], f))
    latest = run_dir / CHECKPOINT
    if keep_previous and latest.is_file():
        link = run_dir / f".{PREVIOUS}.link"
        link.unlink(missing_ok=True)
        os.link(latest, link)
        os.replace(link, run_dir / PREVIOUS)  # the previous good checkpoint stays until the new one is verified
    atomic_write_sealed(latest, lambda f: torch.save(state, f))
    return latest


def write_actor_file(source: str | os.PathLike, dest: str | os.PathLike) -> str:
    """Write ``dest``: the agent file ``source`` cut to its actor's weights, what a results archive keeps (the
    actor is all that evaluation and the exact bridge read; the critics, the targets, the optimisers' states and
    a learned nature are the rest, most of the file).

    Parameters
    ----------
    source
        An agent file (``agents/agent-STEP.pt``).
    dest
        The actor file to write (atomically, checksummed); keep the name ``agent-STEP.pt`` so that the run's
        results still name it.

    Returns
    -------
    str
        The SHA-256 of ``source``, which :func:`load_agent_file` returns for ``dest``.
    """
    source = Path(source)
    data = source.read_bytes()
    state = read_sealed(source, "cpu", data)
    if state.get("format") == ACTOR_ONLY:
        raise ValueError(f"{source} is an actor file already (cut from {state['source_sha256'][:16]})")
    digest = file_sha256(data)
    actor = {"format": ACTOR_ONLY, "actor": state["core"]["actor"], "source_sha256": digest}
    if IDENTITY in state:
        actor[IDENTITY] = state[IDENTITY]
    atomic_write_sealed(dest, lambda f: torch.save(actor, f))
    return digest


def agent_identity(cfg: TrainConfig) -> dict[str, str]:
    """What an agent file of a run of ``cfg`` records it is an agent of (under the key ``"identity"``).

    Parameters
    ----------
    cfg
        The run's config.

    Returns
    -------
    dict
        ``method`` (``"TD3"``), ``family`` (``"td3"``, the agent's class of networks) and ``env`` (``"Hopper-v5"``).
    """
    return {"method": cfg.method, "family": cfg.spec.family, "env": cfg.env}


def check_identity(saved: object, cfg: TrainConfig, path: Path, config_path: Path) -> None:
    """``ValueError`` naming the file, the key and both values when the ``identity`` an agent file records
    (``saved``, read from ``path``) disagrees with the run's config ``cfg`` (read from ``config_path``).

    Parameters
    ----------
    saved
        The file's ``identity`` entry; ``None`` (a file written before agent files recorded one) passes: the file
        is taken to be what the config says.
    cfg
        The run's config.
    path
        The agent file, for the message.
    config_path
        The config file, for the message.
    """
    if saved is None:
        return
    if not isinstance(saved, dict):
        raise ValueError(f"{path}: its identity is a {type(saved).__name__}, not a table of {list(IDENTITY_KEYS)}")
    for key, want in agent_identity(cfg).items():
        if saved.get(key) != want:
            raise ValueError(
                f"{path}: {key} {saved.get(key)!r} in the agent file, {want!r} in {config_path}: the config"
                f" disagrees with what the agent was trained as; restore {config_path.name}"
            )


def read_identity(path: str | os.PathLike) -> dict[str, Any] | None:
    """The ``identity`` an agent or actor file records (``None`` for a file written before files recorded one).

    Raises
    ------
    CorruptFile, UnsafeFile
        As :func:`read_sealed`.
    """
    state = read_sealed(Path(path), "cpu")
    return state.get(IDENTITY) if isinstance(state, dict) else None


def agent_digest(path: str | os.PathLike) -> str:
    """The SHA-256 the agent file ``path`` stands for in results: its own, or for an actor file
    (:func:`write_actor_file`) that of the agent file it was cut from."""
    path = Path(path)
    data = path.read_bytes()
    state = read_sealed(path, "cpu", data)
    return state["source_sha256"] if state.get("format") == ACTOR_ONLY else file_sha256(data)


def read_sealed(
    path: Path, device: torch.device | str, data: bytes | None = None, remedy: str = "train the run again"
) -> Any:
    """Verify the checksum of ``path`` (or of ``data``, its bytes already read) and load its tensors and plain values.

    Parameters
    ----------
    path
        A file written by :func:`tcmdp.io.atomic_write_sealed` with ``torch.save``.
    device
        Where its tensors go.
    data
        Its bytes, already read (default: read ``path``).
    remedy
        What to do about a file that needs more than tensors and plain values, for the error.

    Raises
    ------
    CorruptFile
        Naming the file, when its checksum or torch's reading fails.
    UnsafeFile
        Naming the file, when it holds other objects (never unpickled: that could run code from the file).
    """
    data = path.read_bytes() if data is None else data
    verify_sealed(data, path)
    try:
        return torch.load(io.BytesIO(data), map_location=device, weights_only=True)
    except pickle.UnpicklingError as exc:  # weights_only refused an object: it would need code to rebuild
        raise UnsafeFile(
            f"{path}: holds objects beyond tensors and plain values, which tcmdp does not load (unpickling them"
            f" could run code from the file); if an older tcmdp wrote it, {remedy} ({exc})"
        ) from None
    except Exception as exc:  # a checksummed file that torch cannot read: written by something else
        raise CorruptFile(f"{path}: checksum matches but torch cannot load it ({exc})") from exc


def read_checkpoint(run_dir: Path, device: torch.device | str, run_id: str | None) -> tuple[dict[str, Any], bool]:
    """The newest verified state :func:`write_checkpoint` wrote for the run ``run_id``, its tensors on ``device``.

    Parameters
    ----------
    run_dir
        The run directory.
    device
        Where the tensors go.
    run_id
        The run's id (``config.json``'s ``run_id``; ``None`` for a run from before runs had one): a checkpoint of
        another run is refused, never resumed.

    Returns
    -------
    state : dict
        The checkpoint's state.
    latest : bool
        Whether it came from ``checkpoint.pt`` (False: that file was corrupt and ``checkpoint.prev.pt`` was used,
        after a warning on stderr).

    Raises
    ------
    ValueError
        When there is no checkpoint, or no file of the two verifies and belongs to the run (each reason named);
        :class:`UnsafeFile` when one holds more than tensors and plain values.
    """
    run_dir = Path(run_dir)
    latest, previous = run_dir / CHECKPOINT, run_dir / PREVIOUS
    if not latest.exists() and not previous.exists():
        raise ValueError(f"resume directory {run_dir} has no {CHECKPOINT}")
    reasons = []
    for path in (latest, previous):
        if not path.exists():
            reasons.append(f"{path}: missing")
            continue
        try:
            state = read_sealed(path, device)
        except CorruptFile as exc:
            reasons.append(str(exc))
            continue
        if state.get("run_id") != run_id:
            reasons.append(f"{path}: a checkpoint of another run (run_id {state.get('run_id')}, this run {run_id})")
            continue
        if path is previous:
            print(f"warning: {reasons[0]}; resuming from {path} (step {state['step']})", file=sys.stderr)
        return state, path is latest
    raise ValueError(f"resume directory {run_dir} has no loadable checkpoint: {'; '.join(reasons)}")


def last_good_checkpoint(run_dir: Path) -> Path | None:
    """``checkpoint.pt`` if it verifies, else ``checkpoint.prev.pt`` if that does, else None."""
    for path in (Path(run_dir) / CHECKPOINT, Path(run_dir) / PREVIOUS):
        try:
            verify_sealed(path)
            return path
        except (CorruptFile, OSError):
            continue
    return None


def load_agent(run_dir: str | os.PathLike, step: int | None = None, device: str = "cpu") -> tuple[Agent, Any]:
    """The trained agent of a run, read from its agent file, and a fresh env to act in.

    Parameters
    ----------
    run_dir
        A run directory written by ``tcmdp train``.
    step
        Load ``agents/agent-STEP.pt``; ``None``: the latest agent file (the agent of the last checkpoint).
    device
        Where the agent's networks go (a GPU run loads on a CPU machine too).

    Returns
    -------
    agent : Agent
        The method's agent with the saved weights.
    env : gymnasium.Env
        The run's env (method's nature and observation variant, gymnasium's time limit).
    """
    agent, env, _ = load_agent_file(run_dir, agent_file(run_dir, step), device)
    return agent, env


def load_run_agent(run_dir: str | os.PathLike, step: int | None = None, device: str = "cpu") -> tuple[Agent, str]:
    """A run's agent at ``step`` (its latest by default), read once, with the id ``FILE:SHA256[:16]`` of the bytes
    its weights came from: the id ``tcmdp evaluate`` records in its results.

    Returns
    -------
    agent : Agent
    agent_id : str
    """
    path = agent_file(run_dir, step)
    agent, env, sha256 = load_agent_file(run_dir, path, device)
    env.close()
    return agent, agent_id(path, sha256)


def agent_id(path: str | os.PathLike, sha256: str | None = None) -> str:
    """The id ``FILE:SHA256[:16]`` that results record for the agent file ``path``.

    Parameters
    ----------
    path
        An agent file (``agents/agent-STEP.pt``) or an actor file cut from one.
    sha256
        The digest of the bytes the weights came from, when they were already read; default
        :func:`agent_digest` of ``path`` (for an actor file, that of the agent file it was cut from).

    Returns
    -------
    str
        The file's name and the first 16 hex digits of its digest.
    """
    return f"{Path(path).name}:{(agent_digest(path) if sha256 is None else sha256)[:16]}"


def load_agent_file(run_dir: str | os.PathLike, path: Path, device: str = "cpu") -> tuple[Agent, Any, str]:
    """Like :func:`load_agent` for the agent file ``path``, which is read once: the returned SHA-256 of the whole
    file is that of the bytes the weights came from (a run still training may write a newer file meanwhile).

    An actor file (:func:`write_actor_file`) gives an agent whose actor has the saved weights and whose other
    networks are freshly initialised: it acts as the trained agent, and is not one to train on.

    A file whose identity (:func:`agent_identity`) disagrees with the run's ``config.json`` is refused
    (:func:`check_identity`) before any network is built.

    Returns
    -------
    agent : Agent
    env : gymnasium.Env
    sha256 : str
        Hex digest of the file's bytes as read; for an actor file, that of the agent file it was cut from.
    """
    run_dir = Path(run_dir)
    if not (run_dir / "config.json").is_file():
        raise ValueError(f"run_dir {str(run_dir)!r} has no config.json (is it a 'tcmdp train' output?)")
    cfg = TrainConfig.from_json(run_dir / "config.json", device=device)
    spec, ball = cfg.spec, cfg.ball()
    data = Path(path).read_bytes()
    state = read_sealed(Path(path), device, data, remedy=f"train {run_dir} again")
    what = f"{path}: not an agent file of this run ({cfg.method} on {cfg.env})"
    if not isinstance(state, dict):
        raise ValueError(f"{what}: it holds a {type(state).__name__}, not an agent's state; train {run_dir} again")
    check_identity(state.get(IDENTITY), cfg, Path(path), run_dir / "config.json")
    env = cfg.make_env(own_time_limit=False)
    agent = make_agent(
        spec, EnvInfo.from_env(env, ball), cfg.td3, torch.device(device), np.random.default_rng(cfg.seed)
    )
    try:
        if state.get("format") == ACTOR_ONLY:
            agent.core.load_state_dict({"actor": state["actor"]})
            return agent, env, str(state["source_sha256"])
        agent.load_state_dict(state)
    except (KeyError, TypeError, ValueError, AttributeError, RuntimeError) as exc:
        # torch's shape mismatch is a RuntimeError of many lines: its second names the first tensor that differs.
        env.close()
        detail = " ".join(line.strip() for line in str(exc).strip().splitlines()[:2])
        raise ValueError(f"{what}: {type(exc).__name__} {detail}; train {run_dir} again") from None
    return agent, env, file_sha256(data)
