"""Command-line options generated from dataclass fields, so that every setting has one source.

A settings dataclass documents each field with an *attribute docstring*: the string literal on the line right
under the field, as PEP 257 describes and the API reference (griffe) reads::

    @dataclass
    class TrainConfig:
        steps: int = 1_000_000
        \"\"\"Env steps in total.\"\"\"

:func:`add_options` turns every field into the option ``--steps`` (underscores become dashes). Its type comes
from the annotation: ``int``, ``float``, ``str`` or ``Path``, each optionally ``| None``; a ``tuple[X, ...]`` of
one of them takes one or more values (``--radii 0 0.1``); a ``bool`` is a switch, ``--name`` for a field that
defaults to ``False`` and the pair ``--name/--no-name`` for one that defaults to ``True``. Its help is the first
paragraph of the docstring, ending with the field's default as ``argparse.ArgumentDefaultsHelpFormatter`` would
show it. A field added to the dataclass is an option of the command at once. The options themselves default to
``None`` (switches excepted), so :func:`given_options` tells the options given on the command line from those left
unset, and the dataclass alone holds the defaults.

The docstrings are read with :mod:`ast` from the class source; this module needs only the standard library.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import re
import textwrap
import types
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

_TYPES = (int, float, str, Path)


def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstring of each field of the dataclass ``cls`` (and of its dataclass bases).

    Parameters
    ----------
    cls
        A dataclass whose source is available to :func:`inspect.getsource`.

    Returns
    -------
    dict
        ``{field name: docstring}`` for the fields that have one, the docstring cleaned by :func:`inspect.cleandoc`.
    """
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass) or klass is object:
            continue
        tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        body = next(node for node in tree.body if isinstance(node, ast.ClassDef)).body
        for node, after in zip(body, body[1:]):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)
            ):
                docs[node.target.id] = inspect.cleandoc(after.value.value)
    return docs


def option_name(name: str) -> str:
    """The command-line spelling of field ``name``: ``--learning-starts`` for ``learning_starts``."""
    return "--" + name.replace("_", "-")


def scalar_type(annotation: Any, where: str) -> type:
    """``int``, ``float``, ``str``, ``Path`` or ``bool`` of an annotation, ``X | None`` read as ``X``; ``TypeError``
    (naming ``where``) for any other annotation."""
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        inner = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(inner) == 1:
            annotation = inner[0]
    if annotation is bool or annotation in _TYPES:
        return annotation
    raise TypeError(f"{where}: a command-line option needs int, float, str, Path or bool, got {annotation!r}")


def many_type(annotation: Any) -> type | None:
    """``X`` of a ``tuple[X, ...]`` annotation (a field that takes one or more values), else ``None``."""
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) is tuple and len(args) == 2 and args[1] is Ellipsis and args[0] in _TYPES:
        return args[0]
    return None


def _shown(value: Any) -> str:
    # Several values as one types them after the option; argparse %-formats help strings.
    text = " ".join(map(str, value)) if isinstance(value, tuple) else str(value)
    return text.replace("%", "%%")


def plain(doc: str) -> str:
    """The first paragraph of a docstring on one line, its reST markup (````x````, ``:role:`x```) dropped."""
    text = " ".join(doc.split("\n\n")[0].split())
    return re.sub(r":\w+:`~?([^`]*)`", r"\1", text).replace("``", "")


def add_options(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    cls: type,
    *,
    only: Iterable[str] | None = None,
    exclude: Iterable[str] = (),
    extra: Mapping[str, Mapping[str, Any]] | None = None,
) -> list[str]:
    """Add one option per field of the dataclass ``cls`` to ``parser`` (a parser or an argument group).

    Fields holding a dataclass (a nested config) are skipped: add them with their own call.

    Parameters
    ----------
    parser
        Where the options go.
    cls
        The settings dataclass.
    only
        Add just these fields, in this order (default: every field, in the class's order).
    exclude
        Fields to leave out (the command sets them another way).
    extra
        ``{field: argparse keyword arguments}`` merged into a field's ``add_argument`` call, for what the dataclass
        cannot say: ``choices`` drawn from a registry, a ``type`` that normalises (``str.lower``) or that picks
        the one form a command takes of a field annotated with several (``int`` of ``int | tuple[int, int]``), a
        ``help`` that lists the registry. The help still ends with the field's default.

    Returns
    -------
    list of str
        The names of the fields added.
    """
    fields = {f.name: f for f in dataclasses.fields(cls)}
    names = list(fields) if only is None else list(only)
    unknown = [n for n in [*names, *exclude, *(extra or {})] if n not in fields]
    if unknown:
        raise ValueError(f"{cls.__name__} has no fields {unknown}; its fields: {list(fields)}")
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    added = []
    for name in names:
        f = fields[name]
        if name in exclude or dataclasses.is_dataclass(hints[name]):
            continue
        given = dict((extra or {}).get(name, {}))
        many = many_type(hints[name])
        kind = given.get("type") or many or scalar_type(hints[name], f"{cls.__name__}.{name}")
        kwargs: dict[str, Any] = {"dest": name, "help": plain(docs.get(name, ""))}
        if kind is bool:  # a switch: --name turns a False default on; a True one gets --name/--no-name
            action = argparse.BooleanOptionalAction if f.default else "store_true"
            kwargs |= {"action": action, "default": f.default is True}
        else:
            kwargs |= {"type": kind, "default": None} | ({"nargs": "+"} if many else {})
        kwargs |= given
        kwargs["help"] = _shown(kwargs["help"])
        if f.default is not dataclasses.MISSING and f.default is not None and f.default is not False:
            kwargs["help"] += f" (default: {_shown(f.default)})"
        parser.add_argument(option_name(name), **kwargs)
        added.append(name)
    return added


def given_options(cls: type, args: argparse.Namespace, exclude: Iterable[str] = ()) -> dict[str, Any]:
    """The fields of ``cls`` that the parsed ``args`` set (an option left unset is ``None`` and not included).

    Parameters
    ----------
    cls
        The dataclass whose options :func:`add_options` added.
    args
        The parsed command line.
    exclude
        Fields to leave out.

    Returns
    -------
    dict
        ``{field: value}``, ready for ``cls(**given)``: every field left out keeps the dataclass's default, and the
        values of a ``tuple[X, ...]`` field come as a tuple, as the field holds them.
    """
    names = (f.name for f in dataclasses.fields(cls) if f.name not in exclude)
    given = {n: getattr(args, n) for n in names if getattr(args, n, None) is not None}
    return {n: tuple(v) if isinstance(v, list) else v for n, v in given.items()}
