"""Structure of the committed notebooks: a clean top-to-bottom run, the report's conventions."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import nbformat
import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("[0-9][0-9]_*.ipynb"))
MACHINE_PATH = re.compile(r"(^|[^A-Za-z0-9_.~-])/(work|tmp|root|home|farm|opt|srv|mnt|usr)/[A-Za-z0-9_.]")


def test_there_are_notebooks():
    assert NOTEBOOKS


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_structure(path):
    nb = nbformat.read(path, as_version=4)
    first = nb.cells[0]
    assert first.cell_type == "markdown" and first.source.startswith(f"# {path.name[:2]} · "), "cell 1: '# NN · Title'"
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert "parameters" in code[0].metadata.get("tags", []), "the first code cell is the tagged parameters cell"
    assert sum("parameters" in c.metadata.get("tags", []) for c in code) == 1
    params = _parameters(code[0].source)
    setups = re.findall(r"^SETUP\w* = \"([^\"]+\.yaml)\"", code[0].source, re.M)
    assert setups, "the parameters cell names a setup (SETUP = \"../data/setups/….yaml\")"
    sessions = params.get("SESSIONS")
    setups += [s["setup"] for s in sessions or []]
    for s in setups:
        assert (path.parent / s).resolve().is_file(), f"the setup {s} named in the parameters cell exists"
    counts = [c.execution_count for c in code]
    assert counts == list(range(1, len(code) + 1)), "executed top to bottom in one clean run (counts 1..N)"
    for c in code:
        for o in c.outputs:
            assert o.output_type != "error", f"error output in cell {c.execution_count}"
            assert not (o.output_type == "stream" and o.name == "stderr"), f"stderr in cell {c.execution_count}"
    assert "# NBVAL_CHECK_OUTPUT" in code[-1].source, "the last code cell is the checked summary"
    assert "version" not in nb.metadata.get("language_info", {}), "the kernel's Python version is machine state (report.py strips it)"
    for c in code:  # base64 images may contain anything; check the text only
        for o in c.outputs:
            for mime in [k for k in o.get("data", {}) if k.startswith("image/")]:
                del o["data"][mime]
    text = nbformat.writes(nb)
    m = MACHINE_PATH.search(text)
    assert m is None, f"machine path in the notebook: {text[max(m.start() - 30, 0):m.end() + 30]!r}"


def _parameters(source: str) -> dict:
    """The parameters cell's assignments: each a literal constant (papermill replaces them by name),
    and a ``SESSIONS`` list, when there is one, of ``{"setup": "….yaml", "bags": ["…", …]}`` (optional
    ``"name"``) or None (one session: ``SETUP`` and its bags, jou_lib.pipeline.sessions)."""
    out = {}
    for stmt in ast.parse(source).body:
        assert isinstance(stmt, ast.Assign) and len(stmt.targets) == 1 and isinstance(stmt.targets[0], ast.Name), (
            f"the parameters cell holds assignments of names only: {ast.unparse(stmt)[:60]!r}")
        name = stmt.targets[0].id
        try:
            out[name] = ast.literal_eval(stmt.value)
        except ValueError:
            raise AssertionError(f"parameter {name} is not a literal constant: {ast.unparse(stmt.value)[:60]!r}") from None
    if "SESSIONS" in out:
        sessions = out["SESSIONS"]
        assert sessions is None or (isinstance(sessions, list) and sessions), "SESSIONS: None or a non-empty list"
        for s in sessions or []:
            assert isinstance(s, dict) and {"setup", "bags"} <= set(s) <= {"setup", "bags", "name"}, f"SESSIONS entry {s!r}"
            assert isinstance(s["setup"], str) and s["setup"].endswith(".yaml"), f"SESSIONS setup {s['setup']!r}"
            assert isinstance(s["bags"], list) and s["bags"] and all(isinstance(b, str) for b in s["bags"]), \
                f"SESSIONS bags {s['bags']!r}: a list of paths or globs"
    return out


@pytest.mark.parametrize("source, ok", [
    ('SETUP = "a.yaml"\nN = 3', True),
    ('SETUP = "a.yaml"\nSESSIONS = None', True),
    ('SETUP = "a.yaml"\nSESSIONS = [{"setup": "b.yaml", "bags": ["x/*.bag"], "name": "day-2"}]', True),
    ('SETUP = "a.yaml"\nN = 2 * 3', False),  # not a literal
    ('SETUP = "a.yaml"\nimport os', False),
    ('SESSIONS = [{"setup": "b.yaml", "bags": "x.bag"}]', False),  # bags: a list
    ('SESSIONS = [{"setup": "b.yaml"}]', False),
    ('SESSIONS = []', False),
    ('SESSIONS = [{"setup": "b.yml", "bags": ["x"]}]', False),
])  # fmt: skip
def test_parameter_cell_rules(source, ok):
    if ok:
        _parameters(source)
    else:
        with pytest.raises(AssertionError):
            _parameters(source)
