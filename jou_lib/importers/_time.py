"""Time columns of other people's logs: what their numbers mean, decided once and said out loud.

A log's time column is a clock in some unit (s, ms, µs, ns; Unix time or from its own zero) or a
counter of cycles (frames, control ticks) whose period is a *nominal* number: a control loop that
really runs 2.4 % slower stretches every interval by 2.4 %. So a column is read as seconds only
when the user says so (``--time-unit``, ``--period`` / ``--rate``) or when its numbers leave no
other reading (a Unix time in exactly one unit; fractions with a step too short for milliseconds),
and every importer reports on stderr which reading it took and why.

Values are parsed as :class:`decimal.Decimal` and converted to integer nanoseconds exactly
(``1521299413.993`` s is 1521299413993000000 ns, not the nearest float; exponents such as
``1.5e9`` are numbers like any other), so no stamp is rounded twice.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from decimal import ROUND_HALF_EVEN, Decimal, InvalidOperation

import numpy as np
from numpy.typing import NDArray

from ..errors import JouError

__all__ = ["UNIT_NS", "TimeBasis", "parse_decimal", "decimal_ns", "column_stamps"]

#: Nanoseconds per unit of a time column.
UNIT_NS = {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "ns": 1}

#: Unix time of 2001-09-09 and 2100-01-01 (s): a column whose values lie in this range in exactly
#: one unit is a Unix time in that unit.
_UNIX_RANGE_S = (1.0e9, 4.102e9)

#: The sampling periods (s) taken as plausible for a robot's log: 10 kHz to 1 Hz.
_PLAUSIBLE_PERIOD_S = (1e-4, 1.0)

#: The ROS1 time range (s): a stamp must lie in [0, 2**32) s.
_ROS1_MAX_S = 2**32


@dataclass(frozen=True)
class TimeBasis:
    """What a time column means, as the user stated it (all None: to be inferred, or refused).

    Attributes
    ----------
    unit : {'s', 'ms', 'us', 'ns'} or None
        The column is a clock in this unit.
    period_s : float or None
        The column counts cycles of this period (``--period``; ``--rate HZ`` is ``1 / HZ``).
    option : str
        How the user said it, for messages (``'--time-unit ms'``, ``'--rate 50'``).
    """

    unit: str | None = None
    period_s: float | None = None
    option: str = ""

    def __post_init__(self) -> None:
        if self.unit is not None and self.period_s is not None:
            raise JouError("--time-unit/--period/--rate", "give one of them: a clock's unit or a counter's period")
        if self.unit is not None and self.unit not in UNIT_NS:
            raise JouError("--time-unit", f"expected one of {', '.join(UNIT_NS)}, got {self.unit!r}")
        if self.period_s is not None and not (math.isfinite(self.period_s) and self.period_s > 0):
            raise JouError(self.option or "--period", f"must be a finite number > 0, got {self.period_s!r}")

    @classmethod
    def from_options(cls, time_unit: str | None = None, period: float | None = None, rate: float | None = None) -> TimeBasis:
        """The basis of the command-line options (at most one of them given)."""
        given = [n for n, v in (("--time-unit", time_unit), ("--period", period), ("--rate", rate)) if v is not None]
        if len(given) > 1:
            raise JouError("/".join(given), "give one of them: a clock's unit (--time-unit) or a counter's period (--period or --rate)")
        if rate is not None:
            if not (math.isfinite(rate) and rate > 0):
                raise JouError("--rate", f"must be a finite number > 0 (Hz), got {rate!r}")
            return cls(period_s=1.0 / rate, option=f"--rate {rate:g}")
        if period is not None:
            return cls(period_s=period, option=f"--period {period:g}")
        if time_unit is not None:
            return cls(unit=time_unit, option=f"--time-unit {time_unit}")
        return cls()


def parse_decimal(text: str) -> Decimal:
    """A finite decimal number (``'1.5'``, ``'-3'``, ``'1.5e9'``); ValueError otherwise.

    Digit separators (``1_0``, which :class:`~decimal.Decimal` would accept) are refused, as
    everywhere in jou.
    """
    t = text.strip()
    if not t or "_" in t:
        raise ValueError(text)
    try:
        d = Decimal(t)
    except InvalidOperation:
        raise ValueError(text) from None
    if not d.is_finite():
        raise ValueError(text)
    return d


def decimal_ns(value: Decimal, ns_per_unit: Decimal | int) -> int:
    """``value × ns_per_unit`` rounded to the nearest integer (half to even)."""
    return int((value * Decimal(ns_per_unit)).to_integral_value(rounding=ROUND_HALF_EVEN))


def _unix_units(first: Decimal, last: Decimal) -> list[str]:
    lo, hi = _UNIX_RANGE_S
    return [u for u, ns in UNIT_NS.items() if all(lo <= float(v) * ns * 1e-9 <= hi for v in (first, last))]


def column_stamps(
    values: Sequence[Decimal], where_row: Sequence[str], column: str, where: str, basis: TimeBasis
) -> tuple[NDArray[np.int64], str]:
    """Integer-ns stamps of a time column, and the sentence saying how it was read.

    Parameters
    ----------
    values : Decimals, one per row
    where_row : ``FILE:LINE`` of each row (for errors)
    column : the column's name (for messages)
    where : the file (for messages about the column as a whole)
    basis : what the user said the column means

    Returns
    -------
    stamps : int64 array (ns), strictly increasing
    note : str

    Raises
    ------
    JouError
        ``FILE``: a column whose unit cannot be told (naming the options to give);
        ``FILE:LINE``: a time that is not after the previous row's, a stamp outside the ROS1 range.
    """
    if len(values) < 2:
        raise JouError(where, f"{column}: fewer than 2 rows")
    for i in range(1, len(values)):
        if values[i] <= values[i - 1]:
            raise JouError(
                where_row[i],
                f"{column} {values[i]} is not after the previous row's {values[i - 1]}: the time must increase "
                "(a counter that wrapped or restarted, or rows out of order?)",
            )
    steps = np.diff(np.asarray([float(v) for v in values]))
    med = float(np.median(steps))
    first, last = values[0], values[-1]
    integral = all(v == v.to_integral_value() for v in values)
    options = "give --time-unit s|ms|us|ns if it is a clock, or --period S / --rate HZ if it counts cycles"
    if basis.period_s is not None:
        period = Decimal(repr(basis.period_s))
        stamps = [decimal_ns(v, period * 1_000_000_000) for v in values]
        note = (
            f"{column} counts cycles of {basis.period_s:g} s ({basis.option}): a nominal period; if the cycles "
            "really last longer or shorter, every interval is off by the same factor"
        )
    else:
        unit = basis.unit
        if unit is not None:
            why = f"({basis.option})"
        else:
            unix = _unix_units(first, last)
            lo, hi = _PLAUSIBLE_PERIOD_S
            if len(unix) == 1:
                unit = unix[0]
                why = f"(the values read as Unix time in {unit} only; give --time-unit if not)"
            elif not integral and lo <= med < 0.1:
                unit = "s"
                why = (
                    f"(values with fractions, median step {med:g}: as ms it would be faster than 10 kHz; "
                    "give --time-unit if not)"
                )
            else:
                kind = "integers" if integral else "numbers"
                raise JouError(
                    where,
                    f"the unit of {column} cannot be told ({kind} from {first} to {last}, median step {med:g}): {options}",
                )
        ns = UNIT_NS[unit]
        stamps = [decimal_ns(v, ns) for v in values]
        period_s = med * ns * 1e-9
        note = f"{column} read as a clock in {unit} {why}: median period {period_s * 1e3:.4g} ms"
        if not _PLAUSIBLE_PERIOD_S[0] <= period_s <= 10.0:
            raise JouError(
                where,
                f"{column} as {unit} gives a median period of {period_s:g} s, not a robot's log (1e-4 … 10 s): {options}",
            )
    a = np.asarray(stamps, dtype=object)
    bad = [i for i, s in enumerate(stamps) if not 0 <= s < _ROS1_MAX_S * 1_000_000_000]
    if bad:
        raise JouError(where_row[bad[0]], f"{column} {values[bad[0]]} is {Decimal(stamps[bad[0]]).scaleb(-9):.6g} s, outside the ROS1 time range [0, 2**32 s)")
    return np.asarray(a.astype(np.int64), dtype=np.int64), note
