"""Atomic file writes and run-directory locks: a result file is either absent or complete, never half-written,
and a run directory has one writer at a time.

Every writer goes to a temporary file in the target's directory, then ``os.replace`` renames
it over the target, which POSIX makes atomic. The new file gets the mode an ``open`` would give it
(``0o666`` less the umask), so collaborators read results as they read any other file. A failure
(full disk, read-only directory, a path through a file) raises ``OSError`` naming the target, not the
temporary file.

:func:`atomic_write_sealed` also stores a zip archive's SHA-256 in its comment; :func:`verify_sealed` checks it.
:func:`file_sha256` is the one hash of a file's contents (agent files, saved policies).

:class:`RunLock` is an OS file lock (``flock``) on ``DIR/.lock``: the kernel drops it when its process
exits or is killed, so a lock is never stale; a second writer gets :class:`RunLocked` naming the holder's PID.
The lock file is opened without following links and must be a regular file of one link, so a planted link never
makes the lock truncate another file. Whoever takes the lock also removes the temporary files a killed writer
left in the directory (:func:`remove_stale_temporaries`).

:func:`read_json` is the one reader of the JSON files tcmdp writes: a truncated or edited file is a ``ValueError``
naming the file and what to do, not a bare parser error.
"""

from __future__ import annotations

import csv
import errno
import fcntl
import fnmatch
import hashlib
import io
import json
import os
import re
import stat
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import IO, Any


def current_umask() -> int:
    """The process umask, read without changing it (``os.umask`` sets it, which races with other threads)."""
    try:
        match = re.search(r"^Umask:\s*([0-7]+)", Path("/proc/self/status").read_text(), re.MULTILINE)
    except OSError:
        match = None
    if match is not None:
        return int(match.group(1), 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def make_dir(path: str | os.PathLike) -> Path:
    """``mkdir -p path``, with an ``OSError`` that says what is wrong: a file in the way (named), or a place
    where no directory can be made (``/proc``, a read-only file system)."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError) as exc:
        # A link that resolves to nothing (dangling, or a loop) does not "exist" but still blocks the directory.
        blocker = next((p for p in (path, *path.parents) if p.is_symlink() or (p.exists() and not p.is_dir())), path)
        if blocker.is_symlink() and not blocker.exists():
            try:
                blocker.resolve(strict=True)
                reason = "is a symbolic link to nothing"
            except RuntimeError:
                reason = "is a symbolic link in a loop"
            except OSError as err:
                reason = "is a symbolic link in a loop" if err.errno == errno.ELOOP else "is a symbolic link to nothing"
            raise NotADirectoryError(errno.ENOTDIR, f"{reason}, not a directory", str(blocker)) from exc
        raise NotADirectoryError(errno.ENOTDIR, "is a file, not a directory", str(blocker)) from exc
    except FileNotFoundError as exc:  # a parent that cannot hold new directories, e.g. under /proc
        raise FileNotFoundError(exc.errno, f"cannot create a directory here ({exc.strerror})", str(path)) from exc
    return path


# mkstemp's names, ``.{target}.{8 random characters}.tmp``: only these are removed as stale temporaries.
_TEMPORARY = re.compile(r"\.(.+)\.[a-z0-9_]{8}\.tmp")


def is_temporary(name: str) -> bool:
    """Whether the file name ``name`` is one of :func:`atomic_write`'s temporaries (``.TARGET.XXXXXXXX.tmp``)."""
    return _TEMPORARY.fullmatch(name) is not None


def remove_stale_temporaries(
    folder: str | os.PathLike, spare: tuple[str, ...] = (), only: tuple[str, ...] | None = None
) -> list[Path]:
    """Remove the temporary files that :func:`atomic_write` left in ``folder`` when its process was killed between
    writing and renaming. Call it only while holding the folder's :class:`RunLock`: a live writer's temporary file
    looks the same.

    Parameters
    ----------
    folder
        A directory written by :func:`atomic_write` (nothing happens when it does not exist).
    spare
        Glob patterns of file names whose temporaries are left alone: files that writers without the lock write
        into ``folder`` (a static shard's), whose temporary may belong to a live writer.
    only
        Glob patterns of file names: when given, only their temporaries are removed (those of static shards once
        their results are merged).

    Returns
    -------
    list of Path
        The files removed.
    """
    removed = []
    try:
        entries = list(os.scandir(folder))
    except (FileNotFoundError, NotADirectoryError):
        return removed
    for entry in entries:
        match = _TEMPORARY.fullmatch(entry.name)
        if match is None or any(fnmatch.fnmatchcase(match.group(1), p) for p in spare):
            continue
        if only is not None and not any(fnmatch.fnmatchcase(match.group(1), p) for p in only):
            continue
        if entry.is_file(follow_symlinks=False):
            Path(entry.path).unlink(missing_ok=True)
            removed.append(Path(entry.path))
    return removed


def portable_path(path: str | os.PathLike, root: str | os.PathLike, keep: int = 4) -> str:
    """``path`` as a file meant to be committed or shared may name it: no machine's absolute paths.

    Relative to ``root`` when it lies under it; otherwise ``.../`` and its last ``keep`` parts (a run directory
    ``.../runs/Pendulum-v1/TD3/seed-0`` stays recognisable without the home directory it sat in).

    Parameters
    ----------
    path
        Any path, absolute or relative to the current directory.
    root
        The directory the result is relative to (a checkout, a sweep folder).
    keep
        How many trailing parts name a path outside ``root``.

    Returns
    -------
    str
        The portable name.

    Examples
    --------
    >>> portable_path("/repo/runs/demo/seed-0", "/repo")
    'runs/demo/seed-0'
    >>> portable_path("/home/me/sweeps/pendulum/runs/Pendulum-v1/TD3/seed-0", "/repo")
    '.../runs/Pendulum-v1/TD3/seed-0'
    >>> portable_path("/scratch/study", "/repo")
    '.../scratch/study'
    """
    full, base = Path(os.path.abspath(path)), Path(os.path.abspath(root))
    if full == base or base in full.parents:
        return full.relative_to(base).as_posix() or "."
    parts = full.parts[1:] if full.anchor else full.parts  # the anchor ('/') is never a part to keep
    return "/".join(("...", *parts[-keep:]))


def read_json(path: str | os.PathLike, remedy: str = "restore it or remove it") -> Any:
    """The JSON value of the file ``path``.

    Parameters
    ----------
    path
        A JSON file.
    remedy
        What the user can do about a damaged file, appended to the error.

    Returns
    -------
    Any
        The parsed value.

    Raises
    ------
    ValueError
        Naming ``path``, where the text stops being JSON (a truncated or hand-edited file) and ``remedy``.
    OSError
        When the file cannot be read (missing, a directory), naming it.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
        return json.loads(text)
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a JSON file (byte {exc.start} is not UTF-8); {remedy}") from None
    except json.JSONDecodeError as exc:
        where = "it is empty" if not text.strip() else f"{exc.msg} at line {exc.lineno} column {exc.colno}"
        raise ValueError(f"{path}: not valid JSON, truncated or edited ({where}); {remedy}") from None


# What a write's errno means when the disk had no room for it (EFBIG is also what a full disk looks like under a
# file-size limit, and what a file at its file system's largest size gets).
NO_ROOM = {
    errno.ENOSPC: "the disk is full",
    errno.EDQUOT: "the disk quota is used up",
    errno.EFBIG: "the disk is full or the file reached the largest size allowed",
}


def no_room(exc: OSError) -> str | None:
    """What ``exc``, an error of a write, says when the disk had no room left for it, with what to do; ``None``
    for any other error.

    Parameters
    ----------
    exc
        The write's error.

    Returns
    -------
    str or None
        E.g. ``"the disk is full (No space left on device); free space there, then run the same command again"``.
    """
    meaning = NO_ROOM.get(exc.errno)
    if meaning is None:
        return None
    return f"{meaning} ({exc.strerror or exc}); free space there, then run the same command again"


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], None]) -> Path:
    """Call ``write(f)`` on a temporary binary file, then rename it onto ``path``.

    The file gets mode ``0o666 & ~umask``. An ``OSError`` on the way (the write, ``fsync``, the rename; a full
    disk or a read-only directory) is raised again with ``filename`` set to ``path``, and the temporary file is
    removed, so the previous ``path`` (if any) is untouched.
    """
    target = Path(path)
    make_dir(target.parent)
    tmp: str | None = None
    try:
        # mkstemp creates exclusively (O_EXCL), so a link planted under the temporary name is never followed.
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), 0o666 & ~current_umask())
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except OSError as exc:
        _discard(tmp)
        raise type(exc)(exc.errno, exc.strerror or str(exc), str(target)) from exc
    except BaseException:
        _discard(tmp)
        raise
    return target


def _discard(tmp: str | None) -> None:
    if tmp is not None:
        try:
            Path(tmp).unlink(missing_ok=True)
        except OSError:
            pass  # the directory went away or became read-only: nothing left to clean


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write(path, lambda f: f.write(text.encode("utf-8")))


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False, default=_jsonable) + "\n")


def atomic_write_csv(path: str | os.PathLike, rows: Iterable[Mapping[str, Any]], fieldnames: list[str]) -> Path:
    """Write dict rows as CSV with a header to ``path`` atomically."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fieldnames)
    writer.writeheader()
    writer.writerows(rows)
    return atomic_write_text(path, buf.getvalue())


def _jsonable(obj: Any) -> Any:
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} as JSON: {obj!r}")


class RunLocked(OSError):
    """Another live process holds the lock on a run directory (``filename``: the directory)."""


class RunLock:
    """An exclusive OS lock (``flock``) on the run directory ``path``, held from ``acquire`` to ``release``.

    The lock lives in ``path/.lock``, which records the holder's PID and what it does; the kernel releases
    it when the holding process exits, however it dies, so a killed run never leaves a stale lock. A ``.lock``
    that is a symbolic link, not a regular file, or a file with other hard links is refused (``OSError`` naming
    it): the lock writes its file, and must never write another one. Taking the lock removes the stale temporary
    files of ``path`` and of its ``scratch`` subfolders (:func:`remove_stale_temporaries`), but for the files
    named by ``spare``.
    ``acquire`` never waits: a second writer gets :class:`RunLocked`, one line naming the holder's PID.
    The lock belongs to one open file, so two ``RunLock`` of the same directory exclude each other even
    within one process. Use as a context manager::

        with RunLock(run_dir, "tcmdp train"):
            ...

    Parameters
    ----------
    path
        The run directory (created if missing).
    what
        What the holder does, recorded beside its PID for the error a second writer gets.
    scratch
        Subfolders of ``path`` this holder writes as well (``agents`` of a run directory), cleaned with it.
    spare
        Glob patterns of files that others write into ``path`` without the lock (static shards beside an
        evaluation): their temporaries are not removed.
    """

    FILE = ".lock"

    def __init__(
        self, path: str | os.PathLike, what: str = "tcmdp", scratch: tuple[str, ...] = (), spare: tuple[str, ...] = ()
    ) -> None:
        self.path, self.what, self.scratch, self.spare = Path(path), what, scratch, spare
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        """Whether this object holds the lock now."""
        return self._fd is not None

    def acquire(self) -> RunLock:
        """Take the lock, or raise :class:`RunLocked` at once if another holder has it."""
        if self._fd is not None:
            return self
        fd = _open_lock_file(make_dir(self.path) / self.FILE)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid, _, what = os.pread(fd, 200, 0).decode("utf-8", "replace").strip().partition(" ")
            os.close(fd)
            holder = f"PID {pid} ({what})" if pid else "a process that has not recorded its PID yet"
            raise RunLocked(
                errno.EWOULDBLOCK, f"locked by {holder}; wait for it to finish or stop it", str(self.path)
            ) from None
        except BaseException:
            os.close(fd)
            raise
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()} {self.what}\n".encode(), 0)
        except OSError as exc:  # a full disk: name the lock file, as every other failed write names its file
            os.close(fd)
            raise type(exc)(exc.errno, exc.strerror or str(exc), str(self.path / self.FILE)) from None
        self._fd = fd
        for folder in (self.path, *(self.path / name for name in self.scratch)):
            remove_stale_temporaries(folder, self.spare)
        return self

    def release(self) -> None:
        """Drop the lock (``.lock`` stays: removing it would let two writers lock two different files)."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            os.ftruncate(fd, 0)
        finally:
            os.close(fd)  # closing the open file's last descriptor releases the flock

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def when_unlocked(fn: Callable[[], Any], wait: float) -> Any:
    """``fn()``, called again each second while it raises :class:`RunLocked`, for at most ``wait`` seconds.

    Parameters
    ----------
    fn : callable
        What takes a lock (``RunLock(...).acquire`` or a function that does).
    wait : float
        Seconds to keep trying (a retried task whose killed predecessor the kernel has not released yet).

    Returns
    -------
    object
        What ``fn`` returns; after ``wait`` seconds, the last :class:`RunLocked` is raised.
    """
    deadline = time.monotonic() + wait
    while True:
        try:
            return fn()
        except RunLocked:
            if time.monotonic() >= deadline:
                raise
            time.sleep(1.0)


def _open_lock_file(path: Path) -> int:
    """``open(path, O_RDWR | O_CREAT)`` that follows no link and returns only a regular file of one link."""
    remedy = "it is not a lock tcmdp made; remove it"
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW | os.O_NONBLOCK, 0o666)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise OSError(errno.ELOOP, f"is a symbolic link; {remedy}", str(path)) from None
        if exc.errno == errno.EISDIR:
            raise OSError(errno.EISDIR, f"is a directory; {remedy}", str(path)) from None
        raise
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode) or info.st_nlink != 1:
        os.close(fd)
        what = "not a regular file" if not stat.S_ISREG(info.st_mode) else f"a file with {info.st_nlink} hard links"
        raise OSError(errno.EPERM, f"is {what}; {remedy}", str(path))
    return fd


# --- checksummed archives ----------------------------------------------------------------------------------
# A zip archive (what torch.save writes) carries its SHA-256 in the archive comment, which zip readers skip: the
# file stays loadable by any reader, and one rename publishes the data and its checksum together.
_EOCD = b"PK\x05\x06"  # end-of-central-directory record: the last 22 bytes of a zip without a comment
_SEAL = b"tcmdp-sha256:"
_SEAL_LEN = len(_SEAL) + 64


class CorruptFile(ValueError):
    """A checksummed file is truncated, altered or not a checksummed archive at all."""


class _Hashing:
    """A write-only file that hashes what goes through it and keeps the last 22 bytes (the zip end record)."""

    def __init__(self, f: IO[bytes]) -> None:
        self.f, self.digest, self.tail = f, hashlib.sha256(), b""
        self.error: OSError | None = None  # torch turns a failed write into "unexpected pos"; this keeps the cause

    def write(self, data: bytes) -> int:
        data = bytes(data)
        self.digest.update(data)
        self.tail = (self.tail + data)[-22:]
        try:
            return self.f.write(data)
        except OSError as exc:
            self.error = exc
            raise

    def flush(self) -> None:
        self.f.flush()


def atomic_write_sealed(path: str | os.PathLike, write: Callable[[IO[bytes]], None]) -> str:
    """Like :func:`atomic_write` for a zip archive (``write`` is e.g. ``lambda f: torch.save(obj, f)``), with the
    SHA-256 of the archive stored in its comment. The temporary file is read back and verified before it replaces
    ``path``, so a write that went wrong never replaces a good file. Returns the hex digest.
    """
    digest = ""

    def sealed(f: IO[bytes]) -> None:
        nonlocal digest
        hashing = _Hashing(f)
        try:
            write(hashing)
        except Exception:
            if hashing.error is not None:
                raise hashing.error from None
            raise
        if len(hashing.tail) < 22 or hashing.tail[:4] != _EOCD or hashing.tail[-2:] != b"\x00\x00":
            raise ValueError(f"{path}: the writer did not produce a zip archive without a comment")
        digest = hashing.digest.hexdigest()
        f.seek(-2, os.SEEK_END)
        f.write(_SEAL_LEN.to_bytes(2, "little") + _SEAL + digest.encode())
        f.flush()
        os.fsync(f.fileno())
        reread = hashlib.sha256()
        with open(f.fileno(), "rb", closefd=False) as again:
            again.seek(0)
            _hash_unsealed(again, reread, os.fstat(f.fileno()).st_size)
        if reread.hexdigest() != digest:
            raise OSError(errno.EIO, "read back differently from what was written (failing disk?)", str(path))
        f.seek(0, os.SEEK_END)

    atomic_write(path, sealed)
    return digest


def _hash_into(digest: Any, f: IO[bytes], size: int | None = None) -> None:
    """Feed the next ``size`` bytes of ``f`` (``None``: up to its end) to ``digest``, a block at a time."""
    left = size
    while left is None or left > 0:
        block = f.read(1 << 22 if left is None else min(left, 1 << 22))
        if not block:
            break
        digest.update(block)
        if left is not None:
            left -= len(block)


def _hash_unsealed(f: IO[bytes], digest: Any, size: int) -> None:
    """Hash a sealed archive of ``size`` bytes as it was before sealing (comment length 0, no comment)."""
    _hash_into(digest, f, size - _SEAL_LEN - 2)
    digest.update(b"\x00\x00")


def file_sha256(source: str | os.PathLike | bytes) -> str:
    """The SHA-256 hex digest of a file, read a block at a time, or of its bytes already read.

    Parameters
    ----------
    source
        The file's path, or its contents.

    Returns
    -------
    str
        64 hexadecimal digits.
    """
    if isinstance(source, bytes):
        return hashlib.sha256(source).hexdigest()
    digest = hashlib.sha256()
    with open(source, "rb") as f:
        _hash_into(digest, f)
    return digest.hexdigest()


def verify_sealed(source: str | os.PathLike | bytes, name: str | os.PathLike | None = None) -> str:
    """Check the checksum of a file written by :func:`atomic_write_sealed` (a path, or its bytes).

    Parameters
    ----------
    source
        The file, or its bytes as read.
    name
        What errors call it (default: the path, or "data").

    Returns
    -------
    str
        The hex digest.

    Raises
    ------
    CorruptFile
        Naming the file and what is wrong: too short, no checksum, or a checksum that does not match.
    """
    name = str(name if name is not None else "data" if isinstance(source, bytes) else source)
    f: IO[bytes] = io.BytesIO(source) if isinstance(source, bytes) else open(source, "rb")
    with f:
        size = f.seek(0, os.SEEK_END)
        if size < 22 + _SEAL_LEN:
            raise CorruptFile(f"{name}: truncated ({size} bytes), not a complete checksummed file")
        f.seek(size - _SEAL_LEN - 22)
        end = f.read(22 + _SEAL_LEN)
        seal = end[22:]
        if end[:4] != _EOCD or end[20:22] != _SEAL_LEN.to_bytes(2, "little") or not seal.startswith(_SEAL):
            raise CorruptFile(f"{name}: no checksum at its end (truncated, or written without one)")
        stored = seal[len(_SEAL) :].decode("ascii", "replace")
        digest = hashlib.sha256()
        f.seek(0)
        _hash_unsealed(f, digest, size)
    if digest.hexdigest() != stored:
        raise CorruptFile(f"{name}: checksum mismatch (the file changed after it was written)")
    return stored


def git_commit(repo: str | os.PathLike) -> dict[str, object]:
    """The commit checked out at ``repo`` and whether tracked files differ from it, for provenance records.

    Parameters
    ----------
    repo : path
        Any folder inside a git checkout.

    Returns
    -------
    dict
        ``{"commit": sha, "dirty": bool}``, or ``{"commit": "unknown", "dirty": None}`` outside a checkout or
        without git.
    """
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True, check=True)
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=repo, capture_output=True, text=True
        )
    except (OSError, subprocess.CalledProcessError):
        return {"commit": "unknown", "dirty": None}
    return {"commit": head.stdout.strip(), "dirty": bool(status.stdout.strip())}
