"""Names a package hands on without importing them until first use (PEP 562).

``import esdrl`` and ``esdrl --help`` should not pay for MuJoCo, torch or matplotlib, yet
``from esdrl.rl import train`` should keep working. A package face lists which submodule
holds each name; :func:`attributes` returns the module's ``__getattr__`` and ``__dir__``::

    __getattr__, __dir__ = attributes(__name__, {"train": "esdrl.rl.train"})

For type checkers the face imports the same names under ``if TYPE_CHECKING:``
(``tests/test_lazy.py`` checks the two lists agree and every name resolves).
"""

from __future__ import annotations

import importlib
import sys
import types
from collections.abc import Callable, Mapping

__all__ = ["attributes"]

#: package -> the names it hands on that are also the names of the submodules defining
#: them (``esdrl.rl.train`` defines ``train``).
_SHADOWED: dict[str, frozenset[str]] = {}


class _Face(types.ModuleType):
    """A package face whose handed-on names stay what they are when the submodule of the
    same name is imported (the import system sets ``package.train`` to the submodule; an
    eager ``from esdrl.rl.train import train`` in ``__init__`` would have replaced it)."""

    def __setattr__(self, name: str, value: object) -> None:
        if (isinstance(value, types.ModuleType) and name in _SHADOWED.get(self.__name__, ())
                and value.__name__ == f"{self.__name__}.{name}"):
            value = getattr(value, name)
        super().__setattr__(name, value)


def attributes(
    package: str, names: Mapping[str, str]
) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package``: ``names`` maps an attribute to the module
    that defines it; a submodule of ``package`` is importable as an attribute too."""

    def getattr_(name: str) -> object:
        if name in names:
            value = getattr(importlib.import_module(names[name]), name)
            setattr(sys.modules[package], name, value)  # next time: a plain attribute
            return value
        try:
            return importlib.import_module(f"{package}.{name}")
        except ModuleNotFoundError as err:
            if err.name != f"{package}.{name}":
                raise
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    _SHADOWED[package] = frozenset(n for n, m in names.items() if m == f"{package}.{n}")
    if _SHADOWED[package]:
        sys.modules[package].__class__ = _Face

    def dir_() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(names))

    return getattr_, dir_
