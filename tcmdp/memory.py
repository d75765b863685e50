"""Memory a new allocation may take, and the check every large allocation passes before it is made."""

from __future__ import annotations

import os
import resource


def available_memory() -> int | None:
    """Bytes a new allocation may take: the system's available memory (Linux ``MemAvailable``) or, where the
    process has an address-space limit (``RLIMIT_AS``, ``ulimit -v``), the room left under it, whichever is less.

    Returns
    -------
    int or None
        Bytes, or None where neither is known.
    """
    known = [b for b in (_system_available(), _address_space_left()) if b is not None]
    return min(known) if known else None


def require_memory(nbytes: float, what: str, advice: str = "use a coarser grid") -> None:
    """Raise ``ValueError`` before building ``what`` when its estimated ``nbytes`` exceed
    :func:`available_memory`.

    Parameters
    ----------
    nbytes
        Estimated peak bytes.
    what
        What would be built, for the message.
    advice
        What to change, for the message.

    Raises
    ------
    ValueError
        Naming ``what``, its size and the limit.
    """
    free = available_memory()
    if free is not None and nbytes > free:
        raise ValueError(
            f"{what} needs about {_gib(nbytes)} GiB (estimate), but only {_gib(free)} GiB of memory is available "
            f"to this process: {advice}"
        )


def _gib(nbytes: float) -> str:
    gib = nbytes / 2**30
    return f"{gib:.2f}" if gib < 1e6 else f"{gib:.2e}"


def _system_available() -> int | None:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _address_space_left() -> int | None:
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY:
        return None
    try:
        with open("/proc/self/status") as fh:
            used = next(int(line.split()[1]) * 1024 for line in fh if line.startswith("VmSize:"))
    except (OSError, StopIteration):
        return soft
    return max(0, soft - used)
