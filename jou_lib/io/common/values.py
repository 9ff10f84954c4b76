"""The numbers and booleans of a table field or a YAML value: digit separators refused, an integer too
large for a double named, a bool never a number.
"""

from __future__ import annotations

import math

from ...errors import JouError

__all__ = ["as_double", "parse_bool", "parse_float", "parse_int", "yaml_number"]


# --- numbers ---------------------------------------------------------------------------------


def parse_float(text: str) -> float:
    """A number of a table field: as :func:`float`, but digit separators (``1_0``) are refused."""
    if "_" in text:
        raise ValueError(f"not a number: {text!r} (no '_' in numbers)")
    return float(text)


def parse_int(text: str) -> int:
    """An integer of a table field: as :func:`int`, but digit separators (``1_0``) are refused."""
    if "_" in text:
        raise ValueError(f"not an integer: {text!r} (no '_' in numbers)")
    return int(text)


def as_double(value: int | float, where: str) -> float:
    """``float(value)``, and an integer beyond the largest double (about 1.8e308: ``10**400``) a
    :class:`JouError` naming ``where`` instead of an OverflowError (a YAML integer has no bound)."""
    try:
        return float(value)
    except OverflowError:
        k = math.floor(math.log10(abs(int(value))))
        raise JouError(where, f"too large for a double: an integer of about {'-' if value < 0 else ''}10^{k} "
                              "(the largest double is about 1.8e308)") from None  # fmt: skip


def yaml_number(value, where: str, finite: bool = True) -> float:
    """A YAML value that must be a number: an int or a float, never a bool (``true`` is not 1)
    or a string (a quoted ``"0.5"``, ``1_0``); non-finite values are refused unless ``finite`` is
    False."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise JouError(where, f"expected a number, got {value!r}")
    x = as_double(value, where)
    if finite and not math.isfinite(x):
        raise JouError(where, f"value is not finite ({value!r})")
    return x


def parse_bool(text: str) -> bool:
    """``true``/``false`` (also 1/0, yes/no, any case) of a table's ``imu_ok`` field."""
    t = text.strip().lower()
    if t in ("true", "1", "yes"):
        return True
    if t in ("false", "0", "no"):
        return False
    raise ValueError(f"imu_ok must be true or false, got {text!r}")
