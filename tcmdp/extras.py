"""The optional extras of the distribution and the one-line error for a part used without its extra.

``pip install tcmdp`` is the exact theory (``tcmdp``, ``tcmdp.theory``). The deep half and the sweeps need more,
and a part used without what it needs stops at once with :class:`MissingExtraError`, whose message names the
extra to install, rather than with a ``ModuleNotFoundError`` from somewhere inside.
"""

from __future__ import annotations

import importlib.util

# extra -> the modules it installs that tcmdp imports (the import names, not the distributions').
EXTRAS: dict[str, tuple[str, ...]] = {
    "deep": ("torch", "gymnasium", "mujoco", "tensorboard"),
    "sweep": ("ray",),
    "sb3": ("stable_baselines3",),
    "jax": ("jax",),
}


class MissingExtraError(ImportError):
    """A part of tcmdp was imported without the optional extra that installs its dependencies."""


def require_extra(extra: str, part: str) -> None:
    """Raise :class:`MissingExtraError` unless every module of ``extra`` can be imported.

    Parameters
    ----------
    extra
        A key of :data:`EXTRAS`.
    part
        What needs it, as the user knows it (``"tcmdp.deep"``, ``"tcmdp sweep"``): the message starts with it.

    Raises
    ------
    MissingExtraError
        One line: the part, the extra, the missing modules and the command that installs them.
    """
    if extra not in EXTRAS:
        raise ValueError(f"extra must be one of {list(EXTRAS)}, got {extra!r}")
    missing = [name for name in EXTRAS[extra] if importlib.util.find_spec(name) is None]
    if missing:
        raise MissingExtraError(
            f"{part} needs the '{extra}' extra (missing: {', '.join(missing)}); install it with "
            f"pip install 'tcmdp[{extra}]'"
        )
