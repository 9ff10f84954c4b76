"""Findings (jou_lib.report): the line format, its parser, the README table, and that the README's
"Results at a glance" is the table of the committed notebooks' findings (not stale)."""

from __future__ import annotations

import json
from pathlib import Path

import nbformat
import pytest

from jou_lib.report import (
    END,
    START,
    Finding,
    collect_findings,
    finding,
    findings_table,
    format_finding,
    notebook_findings,
    parse_findings,
    replace_section,
    roundoff,
    signed,
)

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))


def test_a_finding_is_one_line_that_parses_back(capsys):
    finding("02.vive", "error grows 21.6 mm/m (95 % CI [19.9, 23.3]) | largest 91 mm", "simulated, seed 3")
    out = capsys.readouterr().out
    assert out == "finding 02.vive: error grows 21.6 mm/m (95 % CI [19.9, 23.3]) | largest 91 mm [simulated, seed 3]\n"
    assert parse_findings("other output\n" + out + "more\n", "02") == [
        Finding("02.vive", "error grows 21.6 mm/m (95 % CI [19.9, 23.3]) | largest 91 mm", "simulated, seed 3", "02")
    ]


@pytest.mark.parametrize(
    "key, text, source",
    [
        ("Upper", "t", "s"),  # keys are lower case
        ("two words", "t", "s"),
        ("", "t", "s"),
        ("k", "", "s"),
        ("k", "t", ""),
        ("k", "two\nlines", "s"),
        ("k", " padded", "s"),
        ("k", "t", "seed [3]"),  # the source closes the line in brackets
    ],
)
def test_invalid_fields_are_refused(key, text, source):
    with pytest.raises(ValueError):
        format_finding(key, text, source)


def test_a_malformed_finding_line_is_an_error_not_dropped():
    with pytest.raises(ValueError, match="malformed finding"):
        parse_findings("finding 01.x: no source here\n")
    assert parse_findings("findings are lines starting with 'finding '\n") == []  # 'findings' is not 'finding '


def test_table_escapes_pipes_and_names_the_notebook():
    table = findings_table([Finding("a", "x | y", "thesis tables", "04"), Finding("b", "z", "`bag.bag`")])
    assert table == "| finding | source |\n|---|---|\n| x \\| y | notebook 04, thesis tables |\n| z | `bag.bag` |\n"


def test_replace_section_keeps_everything_outside_the_markers():
    doc = f"# T\n\nintro\n{START}\nold | table\n{END}\n\nafter\n"
    assert replace_section(doc, "new\n") == f"# T\n\nintro\n{START}\nnew\n{END}\n\nafter\n"
    assert replace_section(replace_section(doc, "new"), "new\n") == replace_section(doc, "new\n")  # idempotent
    for bad in (f"{START}\n", f"{END}\n{START}\n", f"{START}\n{START}\n{END}\n"):
        with pytest.raises(ValueError):
            replace_section(bad, "x\n")


def test_signed_uses_the_typographic_minus():
    assert signed(-0.2, ".1f") == "\u22120.2" and signed(26.27, "+.0f") == "+26" and signed(0.0, ".1f") == "0.0"


def test_roundoff_prints_a_bound_not_the_digits_of_round_off():
    # 8.9e-16 on one machine, 8.3e-16 on another: the same text on both
    assert roundoff(8.9e-16, 1e-12, "m") == roundoff(8.3e-16, 1e-12, "m") == "below 1e-12 m"
    assert roundoff(-8.9e-16) == "below 1e-12"
    assert roundoff(3.2e-5, 1e-12, "m") == "3.2e-05 m" and roundoff(-2e-11, 1e-12) == "-2.0e-11"


def _notebook(tmp_path, name, cells):
    nb = nbformat.v4.new_notebook()
    for source, stdout in cells:
        c = nbformat.v4.new_code_cell(source)
        c.outputs = [nbformat.v4.new_output("stream", name="stdout", text=stdout)] if stdout else []
        nb.cells.append(c)
    path = tmp_path / name
    nbformat.write(nb, path)
    return path


def test_findings_come_from_the_last_code_cell_only(tmp_path):
    path = _notebook(tmp_path, "07_x.ipynb", [
        ("print(...)", "finding 07.early: not in the checked cell [s]\n"),
        ("# NBVAL_CHECK_OUTPUT", "summary 1\nfinding 07.a: one [s]\nsummary 2\nfinding 07.b: two [t]\n"),
    ])  # fmt: skip
    assert notebook_findings(path) == [Finding("07.a", "one", "s", "07"), Finding("07.b", "two", "t", "07")]


def test_a_key_printed_by_two_notebooks_is_an_error(tmp_path):
    a = _notebook(tmp_path, "07_a.ipynb", [("x", "finding k: one [s]\n")])
    b = _notebook(tmp_path, "08_b.ipynb", [("x", "finding k: two [s]\n")])
    with pytest.raises(ValueError, match="notebook 07 and notebook 08"):
        collect_findings([a, b])


def test_every_notebook_states_its_findings_in_its_checked_cell():
    """Each notebook prints at least one finding, and only in its checked summary (so nbval compares it)."""
    for path in NOTEBOOKS:
        nb = json.loads(path.read_text(encoding="utf-8"))
        code = [c for c in nb["cells"] if c["cell_type"] == "code"]
        assert notebook_findings(path), f"{path.name}: no finding in the checked summary cell"
        for c in code[:-1]:
            text = "".join("".join(o.get("text", "")) for o in c.get("outputs", []) if o.get("output_type") == "stream")
            assert not parse_findings(text), f"{path.name}: a finding outside the checked summary cell"


def test_readme_results_at_a_glance_are_the_notebooks_findings():
    """The README's table is generated (make report); this fails when it is stale or edited by hand."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    expected = replace_section(readme, findings_table(collect_findings(NOTEBOOKS)))
    assert readme == expected, (
        "README.md 'Results at a glance' differs from the notebooks' findings: "
        "run `make report` (or `python tools/report.py --no-execute` to regenerate only the table)"
    )


def test_source_fingerprint_follows_the_code_that_writes_data(tmp_path, monkeypatch):
    """The fingerprint changes with a simulator module and not with a plotting one (jou_lib.simulate)."""
    import shutil

    import jou_lib.simulate as S

    pkg = tmp_path / "jou_lib"
    shutil.copytree(S._PACKAGE, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(S._PACKAGE.parent / "data" / "setups", tmp_path / "data" / "setups")
    monkeypatch.setattr(S, "_PACKAGE", pkg)
    base = S.source_fingerprint()
    (pkg / "plotting" / "core.py").write_text((pkg / "plotting" / "core.py").read_text() + "\n# a comment\n")
    assert S.source_fingerprint() == base
    (pkg / "simulate" / "sensors.py").write_text((pkg / "simulate" / "sensors.py").read_text() + "\n# a comment\n")
    assert S.source_fingerprint() != base
