"""Names a package imports on first use (PEP 562), so that importing it, or a light submodule of
it, does not import torch or a module that would close an import cycle."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(
    namespace: dict[str, Any], exports: Mapping[str, str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """A package's ``__getattr__`` and ``__dir__`` for ``exports``, a map name -> defining module.

    Usage, in a package's ``__init__``: ``__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)``.
    A name is imported on its first access and then kept in the package's namespace.

    :param namespace: the package's ``globals()``
    :param exports: public name -> the full name of the module that defines it
    :return: the module-level ``__getattr__`` and ``__dir__``
    """
    package = namespace["__name__"]

    def __getattr__(name: str) -> Any:
        if name not in exports:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(exports[name]), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted([*namespace, *exports])

    return __getattr__, __dir__


__all__ = ["lazy_exports"]
