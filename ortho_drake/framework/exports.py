"""A package's public names, imported from their modules on first use.

``from ortho_drake.config import load_scenario`` works, and ``import ortho_drake.config``
imports none of the package's modules (pydrake, scikit-learn and trimesh load only where
needed: a worker, ``--help``). Each package's ``__init__`` lists its names by module and ends
with ``__getattr__, __dir__ = lazy_exports(__name__, EXPORTS)`` (PEP 562).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable


def lazy_exports(package: str, exports: dict[str, tuple[str, ...]]
                 ) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """The package's ``__getattr__`` and ``__dir__`` for ``exports`` (module name -> the
    public names it holds). A name given by two modules is an error here, not a silent
    choice."""
    where: dict[str, str] = {}
    for module, names in exports.items():
        for name in names:
            if name in where:
                raise ValueError(f"{package}: {name!r} is exported by both {where[name]} and "
                                 f"{module}")
            where[name] = module

    def __getattr__(name: str) -> object:
        module = where.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(f"{package}.{module}"), name)

    def __dir__() -> list[str]:
        return sorted(where)

    return __getattr__, __dir__
