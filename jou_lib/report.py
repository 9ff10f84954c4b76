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

Two conventions make a finding checkable (``tests/test_findings.py`` applies them to every finding
of the README and to the summary cells that print them):

* **The source names the data, as the cell computed it** (:func:`source_problems`): ``simulated, …``
  with its seed(s), ``thesis tables``, ``real …`` or a file in backticks; and no number is typed
  into the source's literal text — seeds, counts and names come from the cell's variables
  (:func:`typed_numbers_in_sources` reads the cell's code).
* **A verdict carries its count of independent units** (:func:`verdict_problems`): a text with a
  verdict word (:data:`VERDICT_WORDS`: consistent, inside, rejected, better, …) contains a count of
  :data:`UNITS` — ``5 trials``, ``6 bags``, ``10 seeds``, ``100 draws``, ``8 groups`` (the thesis's
  published groups), ``one draw`` — the units whose number the verdict's inference rests on (legs of
  one trial are not independent units, so ``46 legs`` alone does not count; nor does "leave one trial
out", a procedure, not a count).

Because the line is part of the checked summary, ``make test`` (nbval) compares it like the rest of
that cell. ``tools/report.py`` (run by ``make report``) collects the findings of every notebook's
committed outputs with :func:`notebook_findings`, in notebook order, renders them with
:func:`findings_table` and rewrites the README between :data:`START` and :data:`END`
(:func:`replace_section`); ``tests/test_findings.py`` renders the same table from the committed
notebooks and fails when the README's differs (stale). Pure text processing: no numpy, no I/O
except :func:`notebook_findings` reading a notebook.
"""

from __future__ import annotations

import ast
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
    "MAX_TEXT_CHARS",
    "VERDICT_WORDS",
    "UNITS",
    "source_problems",
    "verdict_problems",
    "typed_numbers_in_sources",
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


#: A finding's text is what the README shows: one short sentence, read at a glance. What qualifies
#: it (the caveats, the second-order numbers) goes in ``detail``, printed beneath it in the notebook.
MAX_TEXT_CHARS = 240

_DETAIL = "  · "


def finding(key: str, text: str, source: str, detail: str | None = None) -> None:
    """Print a finding as one recognisable line (see the module docstring); returns None.

    Call it in a notebook's checked summary cell, with the numbers formatted from the cell's
    variables, e.g. ``finding("02.vive_trend", f"... grows {slope * 1e3:.1f} mm/m ...", f"simulated, seed {seed}")``.
    ``text`` is the headline the README shows (at most :data:`MAX_TEXT_CHARS` characters);
    ``detail``, if given, the caveats and further numbers, printed on the next line of the
    notebook's summary (indented, so it is no finding line itself) and left out of the README.
    """
    line = format_finding(key, text, source)
    if len(text) > MAX_TEXT_CHARS:
        raise ValueError(f"finding {key}: the text has {len(text)} characters; the README shows at most {MAX_TEXT_CHARS}: "
                         "put the caveats in detail=")  # fmt: skip
    if detail is not None:
        if not detail.strip() or "\n" in detail:
            raise ValueError(f"finding {key}: detail must be a non-empty line")
        line += "\n" + _DETAIL + detail.strip()
    print(line, flush=True)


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


#: Words that state a verdict (whole words, any case): a finding using one says on how many
#: independent units (:data:`UNITS`) the verdict rests.
VERDICT_WORDS = ("consistent", "inconsistent", "inside", "outside", "rejected", "rejects", "accepted", "better",
                 "worse", "passes", "fails", "helps", "hurts", "confirms", "confirmed")  # fmt: skip
#: Independent units a verdict is counted in (singular or plural).
UNITS = ("trial", "bag", "session", "seed", "draw", "group", "replicate")
_NUMBER = r"(?:\d+|one|two|three|four|five|six|seven|eight|nine|ten|eleven|twelve)"
_COUNT = re.compile(rf"\b{_NUMBER}(?: of (?:the )?\d+)?(?:[ \u00a0][\w-]+){{0,2}}?[ \u00a0](?:{'|'.join(UNITS)})s?\b(?![ -]out\b)", re.I)
_VERDICT = re.compile(rf"\b(?:{'|'.join(VERDICT_WORDS)})\b", re.I)
_DATA = re.compile(r"^(?:simulated\b|thesis tables\b|real\b)|`[^`]+\.[A-Za-z0-9]+`")
_SEED = re.compile(r"\bseeds? \d+")


def verdict_problems(text: str) -> list[str]:
    """Why a finding's text breaks the verdict convention (module docstring); empty when it keeps it.

    >>> verdict_problems("physical compounded 5.8, rejected over 5 held-out trials")
    []
    >>> verdict_problems("on its own truth each is consistent")
    ["states a verdict ('consistent') without a count of independent units (N trials, bags, sessions, seeds, draws, groups, replicates)"]
    """
    words = sorted({m.group(0).lower() for m in _VERDICT.finditer(text)})
    if words and not _COUNT.search(text):
        return [f"states a verdict ({', '.join(repr(w) for w in words)}) without a count of independent units "
                f"(N {', '.join(u + 's' for u in UNITS)})"]
    return []


def source_problems(source: str) -> list[str]:
    """Why a finding's source breaks the source convention (module docstring); empty when it keeps it.

    >>> source_problems("simulated, seed 3"), source_problems("thesis tables"), source_problems("`run.bag`")
    ([], [], [])
    >>> source_problems("simulated physics mode")
    ['simulated data without its seed']
    """
    out = []
    if not _DATA.search(source):
        out.append("does not name the data: simulated (with its seed), thesis tables, real …, or a file in backticks")
    if source.startswith("simulated") and not _SEED.search(source):
        out.append("simulated data without its seed")
    return out


def _strings(node: ast.AST, assigned: dict[str, ast.AST], seen: frozenset = frozenset()) -> list[str]:
    """The literal string parts of an expression, following names to their assignment in the cell."""
    out = []
    for n in ast.walk(node):
        if isinstance(n, ast.Constant) and isinstance(n.value, str):
            out.append(n.value)
        elif isinstance(n, ast.Name) and n.id in assigned and n.id not in seen:
            out += _strings(assigned[n.id], assigned, seen | {n.id})
    return out


def typed_numbers_in_sources(cell_source: str, name: str = "finding") -> dict[str, list[str]]:
    r"""The literal text of each ``finding(key, text, source)`` call's source that contains a typed
    number (a digit not glued to a word, as in ``Plaza1``): key → those literals; empty when every
    number of every source is formatted from the cell's variables.

    The source expression is read from the cell's code (:mod:`ast`), names followed to their last
    assignment at the cell's top level, so ``src = f"simulated, seed {SEED}"`` passes and
    ``"simulated, seeds 1 and 2"`` does not.

    >>> typed_numbers_in_sources('finding("a", t, f"simulated, seed {SEED}")\nfinding("b", t, "simulated, seed 2")')
    {'b': ['simulated, seed 2']}
    """
    tree = ast.parse(cell_source)
    assigned: dict[str, ast.AST] = {}
    for stmt in tree.body:
        if isinstance(stmt, ast.Assign):
            for target in stmt.targets:
                if isinstance(target, ast.Name):
                    assigned[target.id] = stmt.value
    out: dict[str, list[str]] = {}
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == name):
            continue
        args = list(node.args) + [k.value for k in node.keywords if k.arg in ("key", "text", "source")]
        if len(args) < 3:
            continue
        key = args[0].value if isinstance(args[0], ast.Constant) else ast.unparse(args[0])
        typed = [s for s in _strings(args[2], assigned) if re.search(r"(?<![A-Za-z_])\d", s)]
        if typed:
            out[str(key)] = typed
    return out


if __name__ == "__main__":  # pragma: no cover - python -m jou_lib.report NOTEBOOK...: print the table
    print(findings_table(collect_findings(sys.argv[1:])), end="")
