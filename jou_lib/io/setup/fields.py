"""The values of a setup file read one by one, each error naming the file and the key: unknown keys
(with the nearest known one), mappings, strings, numbers, lists of numbers, bin edges, ``auto``.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from typing import Any

from ...errors import JouError


def _check_keys(doc: Mapping, known: tuple[str, ...], where: str) -> None:
    for key in doc:
        if key not in known:
            near = difflib.get_close_matches(str(key), known, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else f" (known: {', '.join(known)})"
            raise JouError(f"{where}{key}", f"unknown key{hint}")


def _mapping(doc: Any, where: str, key: str) -> Mapping:
    if not isinstance(doc, Mapping):
        raise JouError(f"{where}{key}", f"expected a mapping, got {type(doc).__name__}")
    return doc


def _string(value: Any, where: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise JouError(where, f"expected a non-empty string, got {value!r}")
    return value.strip()


def _number(value: Any, where: str, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise JouError(where, f"expected a number, got {value!r}")
    from ..common import as_double  # here, as read_yaml in .reader

    x = as_double(value, where)  # 10**400 is a YAML integer: refused, not an OverflowError
    if not math.isfinite(x):
        raise JouError(where, f"expected a finite number, got {value!r}")
    if positive and not x > 0:
        raise JouError(where, f"must be > 0, got {value!r}")
    if nonneg and x < 0:
        raise JouError(where, f"must be >= 0, got {value!r}")
    return x


def _numbers(value: Any, n: int | None, where: str) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or (n is not None and len(value) != n):
        want = f"a list of {n} numbers" if n is not None else "a list of numbers"
        raise JouError(where, f"expected {want}, got {value!r}")
    return tuple(_number(v, f"{where}[{i}]") for i, v in enumerate(value))


def _edges(value: Any, where: str) -> tuple[float, ...]:
    e = _numbers(value, None, where)
    if len(e) < 2:
        raise JouError(where, "bin edges need at least two values")
    if any(b <= a for a, b in zip(e, e[1:])):
        raise JouError(where, f"bin edges must increase strictly, got {list(e)}")
    return e


def _auto(value: Any) -> bool:
    return isinstance(value, str) and value.strip().lower() == "auto"
