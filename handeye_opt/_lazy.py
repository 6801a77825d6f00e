"""Package attributes imported on first use (PEP 562), for packages whose modules load torch or matplotlib.

A package's ``__init__`` that imports its public names eagerly makes every import of any of its modules
pay for all of them: the method registry loads ``comparisons.learned.methods``, and with it torch (~2 s),
to list the methods. With :func:`lazy_exports` the names stay where they were (``from comparisons import
compare``) and their modules load when a name is first read.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(
    namespace: dict[str, Any], exports: Mapping[str, str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of the package whose ``globals()`` are ``namespace``, for
    ``exports``: public name to the module that defines it, relative to the package (``".api"``). A name
    read once is kept in the namespace."""
    package = namespace["__name__"]

    def __getattr__(name: str) -> Any:
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module, package), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(exports))

    return __getattr__, __dir__
