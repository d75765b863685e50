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

A field holding another settings dataclass stands for that dataclass's fields when it carries a :class:`Nest`
(:func:`nest`): each of them is an option under a *flat name*, ``prefix + field`` or one given, so that a
command's options and a spec's keys stay one flat list while the settings nest; :func:`unflatten` and
:func:`flatten` map the flat names to the nested settings and back.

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


@dataclasses.dataclass(frozen=True)
class Nest:
    """How the fields of a nested settings dataclass stand among its parent's options, under *flat names*.

    Put on the parent's field as its metadata, ``field(default_factory=AdversaryConfig, metadata=nest(Nest(...)))``:
    :func:`add_options` then adds an option per flat name (``--adversary-steps`` for ``adversary.steps``), its help
    the nested field's docstring and its default the nested default's value, and :func:`unflatten` and
    :func:`flatten` map flat names to the nested settings and back (a sweep spec's keys, say).

    Parameters
    ----------
    prefix
        A field's flat name is ``prefix + field``.
    only
        Just these fields have flat names (default: every field).
    exclude
        Fields without a flat name (the parent sets them another way).
    names
        ``{field: flat name}`` where it is not ``prefix + field``.
    nests
        ``{field: Nest}`` of fields that hold a dataclass in turn; each names its fields with its own prefix, not
        added to this one.
    joined
        Fields of ``tuple[str, ...]`` whose flat form is one comma-separated text (an option of one value); the
        dataclass reads the text itself.
    """

    prefix: str = ""
    only: tuple[str, ...] | None = None
    exclude: tuple[str, ...] = ()
    names: Mapping[str, str] = dataclasses.field(default_factory=dict)
    nests: Mapping[str, Nest] = dataclasses.field(default_factory=dict)
    joined: tuple[str, ...] = ()

    def flat_name(self, name: str) -> str:
        """The flat name of field ``name``."""
        return self.names.get(name, self.prefix + name)


_NEST = "tcmdp.options.nest"


def nest(rule: Nest) -> dict[str, Nest]:
    """Field metadata that nests a settings dataclass under the flat names of ``rule``."""
    return {_NEST: rule}


@dataclasses.dataclass(frozen=True)
class Flat:
    """One setting of a dataclass under its flat name: where it is, its type and default in their flat form.

    Parameters
    ----------
    name
        The flat name (the option is ``--`` + it, underscores as dashes).
    path
        Field names from the outer dataclass down to the setting (``("adversary", "steps")``).
    owner
        The dataclass that has the field.
    hint
        Its annotation; ``str`` for a joined tuple.
    default
        Its default (the nested default's value for a nested field); ``dataclasses.MISSING`` where there is none.
    doc
        Its attribute docstring.
    joined
        Whether its flat form is one comma-separated text.
    """

    name: str
    path: tuple[str, ...]
    owner: type
    hint: Any
    default: Any
    doc: str
    joined: bool = False


def flat_fields(cls: type) -> dict[str, Flat]:
    """Every setting of the dataclass ``cls`` under its flat name, in the class's order.

    A field is its own flat name; a field holding a dataclass stands for that dataclass's fields when its metadata
    carries a :class:`Nest` (:func:`nest`), and is left out otherwise.

    Parameters
    ----------
    cls
        The settings dataclass.

    Returns
    -------
    dict
        ``{flat name: Flat}``.
    """
    out: dict[str, Flat] = {}
    _collect(cls, (), None, None, out)
    return out


def _collect(cls: type, path: tuple[str, ...], rule: Nest | None, defaults: Any, out: dict[str, Flat]) -> None:
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints, docs = typing.get_type_hints(cls), field_docs(cls)
    for name in fields if rule is None or rule.only is None else rule.only:
        f = fields[name]
        if rule is not None and name in rule.exclude:
            continue
        inner = f.metadata.get(_NEST) if rule is None else rule.nests.get(name)
        if inner is not None:
            value = f.default_factory() if defaults is None else getattr(defaults, name)
            _collect(hints[name], (*path, name), inner, value, out)
            continue
        if dataclasses.is_dataclass(hints[name]):
            continue
        flat = name if rule is None else rule.flat_name(name)
        default = f.default if defaults is None else getattr(defaults, name)
        joined = rule is not None and name in rule.joined
        hint = str if joined else hints[name]
        default = ",".join(default) if joined else default
        out[flat] = Flat(flat, (*path, name), cls, hint, default, docs.get(name, ""), joined)


def unflatten(cls: type, values: Mapping[str, Any]) -> dict[str, Any]:
    """The keyword arguments of ``cls`` that flat ``values`` give, each nested dataclass built from its own.

    A nested dataclass appears only where a value of it is given (the others keep their default). An error
    raised while one is built, and that starts with a field's name, names its flat name instead.

    Parameters
    ----------
    cls
        The settings dataclass.
    values
        ``{flat name: value}``.

    Returns
    -------
    dict
        ``{field: value}``, ready for ``cls(**kwargs)``.

    Raises
    ------
    ValueError
        For a name that is no flat name of ``cls``, or a value its nested dataclass refuses.
    """
    flats = flat_fields(cls)
    unknown = [n for n in values if n not in flats]
    if unknown:
        raise ValueError(f"{cls.__name__} has no settings {unknown}; its settings: {list(flats)}")
    tree: dict[str, Any] = {}
    for name, value in values.items():
        node = tree
        for part in flats[name].path[:-1]:
            node = node.setdefault(part, {})
        node[flats[name].path[-1]] = value
    return _built(cls, tree, None)


def _built(cls: type, tree: dict[str, Any], rule: Nest | None) -> dict[str, Any]:
    hints, kwargs = typing.get_type_hints(cls), {}
    for f in dataclasses.fields(cls):
        if f.name not in tree:
            continue
        inner = f.metadata.get(_NEST) if rule is None else rule.nests.get(f.name)
        if inner is None:
            kwargs[f.name] = tree[f.name]
            continue
        try:
            kwargs[f.name] = hints[f.name](**_built(hints[f.name], tree[f.name], inner))
        except ValueError as exc:
            word = re.match(r"\w+", str(exc))
            named = inner.only or {n.name for n in dataclasses.fields(hints[f.name])}
            named = set(named) - set(inner.exclude) - set(inner.nests)
            if word is None or word.group() not in named:
                raise
            raise ValueError(inner.flat_name(word.group()) + str(exc)[word.end() :]) from exc
    return kwargs


def flatten(settings: Any) -> dict[str, Any]:
    """The flat form of a settings dataclass: ``{flat name: value}``, the inverse of :func:`unflatten`.

    Parameters
    ----------
    settings
        An instance of a settings dataclass.

    Returns
    -------
    dict
        Each setting of :func:`flat_fields` by its flat name, a joined tuple as its comma-separated text.
    """
    out = {}
    for name, flat in flat_fields(type(settings)).items():
        value = settings
        for part in flat.path:
            value = getattr(value, part)
        out[name] = ",".join(value) if flat.joined else value
    return out


def path_arg(text: str) -> Path:
    """The ``type`` of every path option: ``Path(text)``, but an empty text is refused, where ``Path("")`` would be
    the working directory (``--out ''`` wrote there).

    Parameters
    ----------
    text
        The option's value.

    Returns
    -------
    Path
    """
    if not text:
        raise argparse.ArgumentTypeError("an empty path names no file or directory")
    return Path(text)


def add_options(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    cls: type,
    *,
    only: Iterable[str] | None = None,
    exclude: Iterable[str] = (),
    extra: Mapping[str, Mapping[str, Any]] | None = None,
) -> list[str]:
    """Add one option per setting of the dataclass ``cls`` (:func:`flat_fields`) to ``parser`` (a parser or an
    argument group).

    Fields holding a dataclass (a nested config) are skipped unless they carry a :class:`Nest`: add them with
    their own call.

    Parameters
    ----------
    parser
        Where the options go.
    cls
        The settings dataclass.
    only
        Add just these settings, by flat name, in this order (default: every one, in the class's order).
    exclude
        Settings to leave out (the command sets them another way).
    extra
        ``{setting: argparse keyword arguments}`` merged into a setting's ``add_argument`` call, for what the
        dataclass cannot say: ``choices`` drawn from a registry, a ``type`` that normalises (``str.lower``) or that
        picks the one form a command takes of a field annotated with several (``int`` of ``int | tuple[int,
        int]``), a ``help`` that lists the registry. The help still ends with the field's default.

    Returns
    -------
    list of str
        The flat names of the settings added.
    """
    flats = flat_fields(cls)
    names = list(flats) if only is None else list(only)
    unknown = [n for n in [*names, *exclude, *(extra or {})] if n not in flats]
    if unknown:
        raise ValueError(f"{cls.__name__} has no fields {unknown}; its fields: {list(flats)}")
    added = []
    for name in names:
        f = flats[name]
        if name in exclude:
            continue
        given = dict((extra or {}).get(name, {}))
        many = None if "type" in given else many_type(f.hint)
        kind = given.get("type") or many or scalar_type(f.hint, f"{f.owner.__name__}.{f.path[-1]}")
        kwargs: dict[str, Any] = {"dest": name, "help": plain(f.doc)}
        if kind is bool:  # a switch: --name turns a False default on; a True one gets --name/--no-name
            action = argparse.BooleanOptionalAction if f.default else "store_true"
            kwargs |= {"action": action, "default": f.default is True}
        else:
            kwargs |= {"type": path_arg if kind is Path else kind, "default": None} | ({"nargs": "+"} if many else {})
        kwargs |= given
        kwargs["help"] = _shown(kwargs["help"])
        if f.default is not dataclasses.MISSING and f.default is not None and f.default is not False:
            kwargs["help"] += f" (default: {_shown(f.default)})"
        parser.add_argument(option_name(name), **kwargs)
        added.append(name)
    return added


def given_options(cls: type, args: argparse.Namespace, exclude: Iterable[str] = ()) -> dict[str, Any]:
    """The settings of ``cls`` that the parsed ``args`` set (an option left unset is ``None`` and not included).

    Parameters
    ----------
    cls
        The dataclass whose options :func:`add_options` added.
    args
        The parsed command line.
    exclude
        Settings to leave out, by flat name.

    Returns
    -------
    dict
        ``{field: value}``, ready for ``cls(**given)``: every field left out keeps the dataclass's default, the
        values of a ``tuple[X, ...]`` field come as a tuple, as the field holds them, and a nested dataclass of
        which an option was given is built from its options (:func:`unflatten`).
    """
    names = (n for n in flat_fields(cls) if n not in exclude)
    given = {n: getattr(args, n) for n in names if getattr(args, n, None) is not None}
    return unflatten(cls, {n: tuple(v) if isinstance(v, list) else v for n, v in given.items()})
