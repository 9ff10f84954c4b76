"""Lazy package namespaces: a package's ``__init__`` names what its modules export without importing
them; a name is imported from its module when first used (PEP 562 module ``__getattr__``).

Start-up is a feature: ``jou`` is started many times (one bag at a time, in scripts, in ``--jobs``
workers), and importing every module of a package to reach one of them pulled scipy and pandas
into ``import jou_lib.io.bags`` and ``jou --help``. ``from jou_lib.io.formats import read_stats``
works as before and imports :mod:`jou_lib.io.formats.stats` alone.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from importlib import import_module
from typing import Any

__all__ = ["lazy_namespace"]


def lazy_namespace(package: str, exports: Mapping[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for ``package``: ``exports`` maps each exported name to the
    module (relative to the package, e.g. ``'.reader'``) that defines it; a name that is a
    submodule maps to itself (``'.reader'`` for ``reader``)."""

    def __getattr__(name: str) -> Any:
        try:
            where = exports[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        module = import_module(where, package)
        value = module if where.lstrip(".") == name else getattr(module, name)
        import sys

        setattr(sys.modules[package], name, value)  # the next use is a plain attribute lookup
        return value

    def __dir__() -> list[str]:
        return sorted(exports)

    return __getattr__, __dir__
