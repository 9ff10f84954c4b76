"""Findings: the headline results of the report, printed by the notebooks and collected into the README.

A *finding* is one line of a notebook's checked summary cell (its last code cell, marked
``# NBVAL_CHECK_OUTPUT``), printed by :func:`finding`::

    finding 02.vive_trend: Vive centroid error grows 21.6 mm/m (95 % CI 19.9–23.3) [simulated, seed 3]

* ``key`` — stable and unique over the report: lower-case letters, digits, ``_``, ``.``, ``-``,
  by convention the notebook's number and a name (``02.vive_trend``);
* ``text`` — the finding in words, every number formatted by the cell from what it computed (no
  number typed by hand);
* ``source`` — the data it comes from (``thesis tables``, ``simulated, seed 3``, a bag's name),
  in square brackets at the end of the line, itself without brackets.

Because the line is part of the checked summary, ``make test`` (nbval) compares it like the rest of
that cell. ``tools/report.py`` (run by ``make report``) collects the findings of every notebook's
committed outputs with :func:`notebook_findings`, in notebook order, renders them with
:func:`findings_table` and rewrites the README between :data:`START` and :data:`END`
(:func:`replace_section`); ``tests/test_findings.py`` renders the same table from the committed
notebooks and fails when the README's differs (stale). Pure text processing: no numpy, no I/O
except :func:`notebook_findings` reading a notebook.
"""

from __future__ import annotations

import json
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "Finding",
    "finding",
    "format_finding",
    "parse_findings",
    "notebook_findings",
    "collect_findings",
    "findings_table",
    "replace_section",
    "signed",
    "roundoff",
    "START",
    "END",
]

#: The README markers between which the findings table is generated.
START = "<!-- findings:start -->"
END = "<!-- findings:end -->"

_PREFIX = "finding "
_KEY = r"[a-z0-9][a-z0-9_.-]*"
_LINE = re.compile(rf"^finding (?P<key>{_KEY}): (?P<text>.+) \[(?P<source>[^\[\]]+)\]$")


@dataclass(frozen=True)
class Finding:
    """One finding: its key, its text, the data it comes from, and the notebook that printed it."""

    key: str
    text: str
    source: str
    notebook: str = ""  # "04": set by notebook_findings from the file name


def format_finding(key: str, text: str, source: str) -> str:
    """The line :func:`finding` prints (without the newline); ``ValueError`` for an invalid field."""
    if not re.fullmatch(_KEY, key):
        raise ValueError(f"finding key {key!r}: lower-case letters, digits, '_', '.', '-', starting with a letter or digit")
    for name, value in (("text", text), ("source", source)):
        if not isinstance(value, str) or not value.strip() or value != value.strip():
            raise ValueError(f"finding {key}: {name} must be a non-empty string without leading or trailing space")
        if "\n" in value or "\r" in value:
            raise ValueError(f"finding {key}: {name} must be one line")
    if "[" in source or "]" in source:
        raise ValueError(f"finding {key}: the source must not contain square brackets, got {source!r}")
    return f"{_PREFIX}{key}: {text} [{source}]"


def finding(key: str, text: str, source: str) -> None:
    """Print a finding as one recognisable line (see the module docstring); returns None.

    Call it in a notebook's checked summary cell, with the numbers formatted from the cell's
    variables, e.g. ``finding("02.vive_trend", f"... grows {slope * 1e3:.1f} mm/m ...", f"simulated, seed {seed}")``.
    """
    print(format_finding(key, text, source), flush=True)


def parse_findings(text: str, notebook: str = "") -> list[Finding]:
    """The findings in a text (a cell's stdout), in order.

    Every line starting with ``finding `` must be a well-formed finding: a malformed one raises
    ``ValueError`` rather than silently dropping out of the README.
    """
    out = []
    for line in text.splitlines():
        if not line.startswith(_PREFIX):
            continue
        m = _LINE.match(line)
        if m is None:
            raise ValueError(f"malformed finding line{f' in notebook {notebook}' if notebook else ''}: {line!r}")
        out.append(Finding(m["key"], m["text"], m["source"], notebook))
    return out


def _stdout(cell: dict) -> str:
    return "".join(
        "".join(o["text"]) if isinstance(o.get("text"), list) else o.get("text", "")
        for o in cell.get("outputs", [])
        if o.get("output_type") == "stream" and o.get("name") == "stdout"
    )


def notebook_findings(path: str | os.PathLike) -> list[Finding]:
    """The findings a notebook's checked summary cell (its last code cell) printed, as committed.

    ``notebook`` is the file name's first two characters (``04_quadratic_fit.ipynb`` → ``04``).
    Read as plain JSON (nbformat 4), so this needs nothing but the standard library.
    """
    path = Path(path)
    nb = json.loads(path.read_text(encoding="utf-8"))
    code = [c for c in nb.get("cells", []) if c.get("cell_type") == "code"]
    if not code:
        return []
    return parse_findings(_stdout(code[-1]), path.name[:2])


def collect_findings(paths) -> list[Finding]:
    """The findings of several notebooks, in the order given; ``ValueError`` when a key repeats."""
    out: list[Finding] = []
    seen: dict[str, str] = {}
    for path in paths:
        for f in notebook_findings(path):
            if f.key in seen:
                raise ValueError(f"finding key {f.key!r} printed by notebook {seen[f.key]} and notebook {f.notebook}")
            seen[f.key] = f.notebook
            out.append(f)
    return out


def _cell(text: str) -> str:
    return text.replace("\\", "\\\\").replace("|", "\\|")


def findings_table(findings: list[Finding]) -> str:
    """The README's "Results at a glance" table (Markdown), one row per finding, in order."""
    rows = ["| finding | source |", "|---|---|"]
    rows += [f"| {_cell(f.text)} | {_cell(f'notebook {f.notebook}, {f.source}' if f.notebook else f.source)} |" for f in findings]
    return "\n".join(rows) + "\n"


def replace_section(document: str, body: str, start: str = START, end: str = END) -> str:
    """``document`` with everything between the ``start`` and ``end`` marker lines replaced by ``body``.

    ``ValueError`` unless each marker occurs exactly once, on a line of its own, start before end.
    """
    lines = document.splitlines(keepends=True)
    where = {m: [i for i, line in enumerate(lines) if line.strip() == m] for m in (start, end)}
    for m, idx in where.items():
        if len(idx) != 1:
            raise ValueError(f"the marker {m!r} must occur once on a line of its own, found {len(idx)}")
    i, j = where[start][0], where[end][0]
    if i > j:
        raise ValueError(f"the marker {start!r} must come before {end!r}")
    body = body if body.endswith("\n") or not body else body + "\n"
    return "".join(lines[: i + 1]) + body + "".join(lines[j:])


def signed(value: float, spec: str = "+.1f") -> str:
    """A number formatted with ``spec``, a leading minus sign the typographic one (−) of the prose."""
    s = format(value, spec)
    return "\u2212" + s[1:] if s.startswith("-") else s


if __name__ == "__main__":  # pragma: no cover - python -m jou_lib.report NOTEBOOK...: print the table
    print(findings_table(collect_findings(sys.argv[1:])), end="")


def roundoff(value: float, floor: float = 1e-12, unit: str = "", spec: str = ".1e") -> str:
    """A difference that should be floating-point round-off, at the precision it carries.

    ``below 1e-12 m`` when ``|value| < floor`` (its digits would be round-off, which another machine's
    floating-point paths change: 8.9e-16 on one, 8.3e-16 on the next), otherwise the value with
    ``spec`` and the unit. Choose ``floor`` far above round-off and far below a real discrepancy.
    """
    unit = f" {unit}" if unit else ""
    if abs(value) < floor:
        return f"below {floor:g}{unit}"
    return f"{format(value, spec)}{unit}"
