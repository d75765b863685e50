"""Every public function, class and method of ``tcmdp.theory`` has a numpydoc docstring.

A summary line, a ``Parameters`` section when it takes arguments, a ``Returns`` (or ``Yields``) section when it
returns something, and for a class with constructor arguments or fields a ``Parameters`` or ``Attributes``
section (or, for a dataclass, an attribute docstring under every field, as :mod:`tcmdp.options` reads them).
Properties are documented like attributes (a summary), and a method that overrides a documented base method
inherits the base's docstring, so neither needs sections of its own.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import pkgutil

import tcmdp.theory
from tcmdp.options import field_docs


def public_modules() -> list[str]:
    names = [m.name for m in pkgutil.walk_packages(tcmdp.theory.__path__, "tcmdp.theory.")]
    return sorted(["tcmdp.theory", *names])


def section(doc: str, *titles: str) -> bool:
    lines = [line.strip() for line in doc.splitlines()]
    return any(a in titles and b and set(b) == {"-"} for a, b in zip(lines, lines[1:], strict=False))


def problems_of_function(name: str, fn, doc: str | None) -> list[str]:
    if not doc or not doc.strip():
        return [f"{name}: no docstring"]
    out = []
    if "Args:" in doc:
        out.append(f"{name}: Google-style 'Args:' section")
    params = [p for p in inspect.signature(fn).parameters if p not in ("self", "cls")]
    if params and not section(doc, "Parameters"):
        out.append(f"{name}: no Parameters section")
    returns = inspect.signature(fn).return_annotation
    if returns not in (None, "None", inspect.Signature.empty) and not section(doc, "Returns", "Yields"):
        out.append(f"{name}: no Returns section")
    return out


def every_field_documented(cls: type) -> bool:
    return dataclasses.is_dataclass(cls) and set(field_docs(cls)) >= {f.name for f in dataclasses.fields(cls)}


def overrides(cls: type, attr: str) -> bool:
    return any(attr in vars(base) for base in cls.__mro__[1:] if base is not object)


def problems() -> list[str]:
    out = []
    for module_name in public_modules():
        module = importlib.import_module(module_name)
        for name, obj in vars(module).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != module_name:
                continue
            where = f"{module_name}.{name}"
            if inspect.isfunction(obj):
                out += problems_of_function(where, obj, obj.__doc__)
            elif inspect.isclass(obj):
                doc = obj.__doc__ or ""
                fields = dataclasses.is_dataclass(obj) and dataclasses.fields(obj)
                init = vars(obj).get("__init__")
                takes = fields or (inspect.isfunction(init) and len(inspect.signature(init).parameters) > 1)
                if not doc.strip():
                    out.append(f"{where}: no docstring")
                elif takes and not section(doc, "Parameters", "Attributes") and not every_field_documented(obj):
                    out.append(f"{where}: no Parameters or Attributes section")
                for attr, member in vars(obj).items():
                    if attr.startswith("_") or overrides(obj, attr):
                        continue
                    if isinstance(member, property):
                        if not (member.__doc__ or "").strip():
                            out.append(f"{where}.{attr}: property without a docstring")
                    elif inspect.isfunction(member) or isinstance(member, (classmethod, staticmethod)):
                        fn = member.__func__ if isinstance(member, (classmethod, staticmethod)) else member
                        out += problems_of_function(f"{where}.{attr}", fn, fn.__doc__)
    return out


def test_public_theory_api_has_numpydoc_docstrings():
    found = problems()
    assert not found, "docstrings to complete:\n" + "\n".join(found)


def test_the_checker_sees_a_missing_section():
    def undocumented(x: int) -> int:
        """Twice ``x``."""
        return 2 * x

    assert problems_of_function("f", undocumented, undocumented.__doc__) == [
        "f: no Parameters section",
        "f: no Returns section",
    ]
