"""Findings (jou_lib.report): the line format, its parser, the README table, and that the README's
"Results at a glance" is the table of the committed notebooks' findings (not stale)."""

from __future__ import annotations

import json
from pathlib import Path

import nbformat
import pytest

from jou_lib.report import (
    END,
    MAX_TEXT_CHARS,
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
    source_problems,
    typed_numbers_in_sources,
    verdict_problems,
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


@pytest.mark.parametrize("text, ok", [
    ("physical compounded 5.81 over 46 legs of 5 trials: not rejected", True),
    ("the quadratic is consistent on its own truth (100 held-out legs of one draw)", True),
    ("inside at 3 of 3 checkpoints over 10 legs", False),  # legs of a trial are not independent units
    ("ℓ = 0 rejected over the 8 published groups", True),
    ("over 10 seeds the verdicts agree in 20 of 20 runs", True),  # no verdict word; a count anyway
    ("the mean correction helps laterally", False),
    ("a consistency check over 6 trials", True),  # 'consistency' is not the verdict 'consistent'
    ("consistent in 10 of 10 draws", True),
    ("BETTER than the other", False),
    ("leave one trial out: physical compounded inside its bounds", False),  # a procedure, not a count
])  # fmt: skip
def test_the_verdict_convention(text, ok):
    assert (verdict_problems(text) == []) is ok


@pytest.mark.parametrize("source, ok", [
    ("simulated, seed 3", True), ("simulated, seeds 1 and 3 (100 draws each)", True), ("thesis tables", True),
    ("real PHIL TurtleBot 2 + Vicon, 6 trials", True), ("notebook 01, `husky_test1.bag`", True),
    ("simulated physics mode", False), ("the robot", False), ("", False),
])  # fmt: skip
def test_the_source_convention(source, ok):
    assert (source_problems(source) == []) is ok


def test_typed_numbers_in_a_source_are_found_in_the_cells_code():
    cell = (
        "src = f'simulated, seed {SEED}'\n"
        "bad = 'simulated, seeds 1 and 2'\n"
        "finding('k.a', f'text {x}', src)\n"
        "finding('k.b', f'text {x}', f'{bad} and more')\n"
        "finding('k.c', 'text', 'real CMU Plaza1, Plaza2')\n"  # digits glued to a name are a name
        "finding('k.d', 'text 2', source=f'simulated, {n} draws of seed 2')\n"
        "finding('k.e', 'text', 'real ' + ', '.join(names))\n"
    )
    assert typed_numbers_in_sources(cell) == {"k.b": ["simulated, seeds 1 and 2"], "k.d": [" draws of seed 2"]}


def test_every_readme_finding_names_its_data_and_counts_its_units():
    """The README's findings (those of the committed notebooks): the source names the data (with its
    seeds when simulated), and a verdict says on how many independent units it rests."""
    problems = [f"{f.notebook} {f.key}: {p}" for f in collect_findings(NOTEBOOKS)
                for p in source_problems(f.source) + verdict_problems(f.text)]  # fmt: skip
    assert not problems, "\n".join(problems)


def test_every_readme_finding_is_read_at_a_glance():
    """The README shows each finding's text alone: a short sentence; the caveats and second-order
    numbers are the ``detail`` printed beneath it in the notebook."""
    long = [f"{f.notebook} {f.key}: {len(f.text)} characters" for f in collect_findings(NOTEBOOKS) if len(f.text) > MAX_TEXT_CHARS]
    assert not long, "\n".join(long)


def test_a_finding_too_long_for_the_readme_is_refused_and_its_detail_printed_beneath(capsys):
    with pytest.raises(ValueError, match="detail="):
        finding("00.x", "y" * (MAX_TEXT_CHARS + 1), "thesis tables")
    finding("00.x", "headline", "thesis tables", detail="a caveat")
    out = capsys.readouterr().out
    assert parse_findings(out) == [Finding("00.x", "headline", "thesis tables")] and "a caveat" in out.splitlines()[1]


def test_every_finding_source_is_formatted_from_the_cells_variables():
    """No seed, count or name with a number is typed into a finding's source in a notebook's summary cell."""
    for path in NOTEBOOKS:
        nb = json.loads(path.read_text(encoding="utf-8"))
        cell = [c for c in nb["cells"] if c["cell_type"] == "code"][-1]
        typed = typed_numbers_in_sources("".join(cell["source"]))
        assert not typed, f"{path.name}: numbers typed into a finding's source: {typed}"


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
