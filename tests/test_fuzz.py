"""A fuzz corpus of broken inputs (hypothesis, seeded, bounded in time).

Every case must end in exit status 1 with one line ``jou: error: <where>: <what>`` naming the
place, or exit 0 with the input's decision reported — never a traceback, a hang, or an output
file left behind by a failed run.
"""

from __future__ import annotations

import io
import os
import shutil
import stat
import string
import tempfile
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from jou_lib.cli import main
from jou_lib.studies.published import PUBLISHED_MODEL, PUBLISHED_STATISTICS

FUZZ = settings(max_examples=60, deadline=5000, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])


def run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = main(argv)  # a traceback here fails the test
    return code, out.getvalue(), err.getvalue()


def assert_clean_failure_or_success(code: int, err: str, out_file: Path) -> None:
    if code == 0:
        assert out_file.exists()
        return
    assert code == 1
    lines = [ln for ln in err.splitlines() if ln.startswith("jou: error: ")]
    assert len(lines) == 1, err
    where_what = lines[0][len("jou: error: "):]
    assert ": " in where_what and where_what.split(": ")[0], lines[0]
    assert "Traceback" not in err
    assert not out_file.exists(), "a failed run left an output file"
    assert not list(out_file.parent.glob(f".{out_file.name}*")), "a temporary file was left behind"


# --- STATS.csv -----------------------------------------------------------------------------

STATS_TEXT = PUBLISHED_STATISTICS.read_text()
JUNK = st.sampled_from(["", "nan", "inf", "-inf", "x", "1e999", "true", "0x10", " ", '"', ",", "\t", "1,2", "None", "-0"])


@seed(1)
@FUZZ
@given(data=st.data())
def test_fit_survives_edited_stats(tmp_path, data):
    lines = STATS_TEXT.splitlines()
    k = data.draw(st.integers(3, len(lines) - 1), label="line")
    fields = lines[k].split(",")
    action = data.draw(st.sampled_from(["replace", "drop", "dup", "truncate", "delete_line", "swap_header"]))
    if action == "replace":
        fields[data.draw(st.integers(0, len(fields) - 1))] = data.draw(JUNK)
        lines[k] = ",".join(fields)
    elif action == "drop":
        del fields[data.draw(st.integers(0, len(fields) - 1))]
        lines[k] = ",".join(fields)
    elif action == "dup":
        lines.insert(k, lines[k])
    elif action == "truncate":
        lines[k] = lines[k][: data.draw(st.integers(0, len(lines[k])))]
    elif action == "delete_line":
        del lines[k]
    else:
        header = lines[3].split(",")
        i, j = data.draw(st.integers(0, len(header) - 1)), data.draw(st.integers(0, len(header) - 1))
        header[i], header[j] = header[j], header[i]
        lines[3] = ",".join(header)
    case = Path(tempfile.mkdtemp(dir=tmp_path))
    stats = case / "STATS.csv"
    stats.write_text("\n".join(lines) + "\n")
    out = case / "MODEL.yaml"
    code, _, err = run(["fit", str(stats), "--out", str(out)])
    assert_clean_failure_or_success(code, err, out)


@seed(2)
@FUZZ
@given(text=st.text(alphabet=string.printable, max_size=400))
def test_fit_survives_arbitrary_text(tmp_path, text):
    stats = tmp_path / "random.csv"
    stats.write_text(text)
    out = tmp_path / "m.yaml"
    if out.exists():
        out.unlink()
    code, _, err = run(["fit", str(stats), "--out", str(out)])
    assert_clean_failure_or_success(code, err, out)


def test_fit_on_binary_and_empty_files(tmp_path):
    for name, data in (("empty.csv", b""), ("binary.csv", bytes(range(256)) * 4), ("header.csv", STATS_TEXT.splitlines()[3].encode())):
        p = tmp_path / name
        p.write_bytes(data)
        out = tmp_path / "m.yaml"
        code, _, err = run(["fit", str(p), "--out", str(out)])
        assert_clean_failure_or_success(code, err, out)
        assert code == 1 and name in err


# --- MODEL.yaml (as a simulation truth) -----------------------------------------------------

MODEL_TEXT = PUBLISHED_MODEL.read_text()


@seed(3)
@settings(max_examples=25, deadline=10000, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_simulate_survives_edited_model_truth(tmp_path, data):
    lines = MODEL_TEXT.splitlines()
    k = data.draw(st.integers(0, len(lines) - 1))
    action = data.draw(st.sampled_from(["delete", "junk", "indent", "truncate"]))
    if action == "delete":
        del lines[k]
    elif action == "junk":
        lines[k] = lines[k].split(":")[0] + ": " + data.draw(st.sampled_from(["[1, 2]", "x", "nan", "{}", "[a, b, c]", "-1", ""]))
    elif action == "indent":
        lines[k] = "   " + lines[k]
    else:
        lines = lines[:k]
    case = Path(tempfile.mkdtemp(dir=tmp_path))
    truth = case / "truth.yaml"
    truth.write_text("\n".join(lines) + "\n")
    out = case / "sim"
    code, _, err = run(["simulate", "uncertainty", "--out", str(out), "--truth", str(truth), "--loops", "1"])
    if code == 0:
        assert (out / "truth.yaml").exists()
        shutil.rmtree(out)
    else:
        assert_clean_failure_or_success(code, err, out)


# --- baglists ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "unc"
    code, _, err = run(["simulate", "uncertainty", "--out", str(out), "--loops", "2", "--seed", "3"])
    assert code == 0, err
    return out


BAGLIST_EDITS = st.sampled_from([
    lambda t: t.replace("LEFT", "LEFFT"), lambda t: t.replace("LEFT", ""), lambda t: t.replace(" 2\n", " two\n"),
    lambda t: t.replace(" 2\n", " 0\n"), lambda t: t.replace(" 2\n", " -3\n"), lambda t: t.replace(" 2\n", " 2 extra\n"),
    lambda t: t.replace(".bag", ".bgg"), lambda t: t.replace('"', ""), lambda t: t.replace('"', "", 1),
    lambda t: "", lambda t: "# only a comment\n", lambda t: t + "\x00\x01\n", lambda t: t.replace("\n", "\r\n"),
    lambda t: t.replace(" 2\n", " 99\n"), lambda t: t + t.splitlines()[-1] + "\n", lambda t: t.replace(" 2\n", "\n"),
])  # fmt: skip


@seed(4)
@settings(max_examples=40, deadline=20000, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(edit=BAGLIST_EDITS, k=st.integers(0, 4))
def test_extract_survives_edited_baglists(sim, tmp_path, edit, k):
    src = sorted(sim.glob("*.baglist"))[k]
    bl = sim / f"fuzz_{k}.baglist"
    bl.write_text(edit(src.read_text()))
    out = tmp_path / "legs.csv"
    if out.exists():
        out.unlink()
    try:
        code, _, err = run(["extract", str(bl), "--out", str(out)])
    finally:
        bl.unlink()
    assert_clean_failure_or_success(code, err, out)
    if code == 1:
        assert bl.name in err


def test_missing_inputs_name_the_file(tmp_path):
    for argv, name in (
        (["fit", "nope.csv"], "nope.csv"),
        (["stats", "nope.csv"], "nope.csv"),
        (["extract", "nope.baglist"], "nope.baglist"),
        (["vive", "nope_dir"], "nope_dir"),
        (["simulate", "uncertainty", "--truth", "nope.yaml"], "nope.yaml"),
    ):
        out = tmp_path / "out.any"
        code, _, err = run([*argv, "--out", str(out)])
        assert code == 1 and name in err and err.startswith("jou: error: ") and err.count("\n") == 1, err
        assert not out.exists()


# --- issue 13: titles and output names as a hostile user writes them -------------------------

TITLE = st.text(alphabet=st.sampled_from(list('#",;\'\n\r\t ab1é\\')) | st.characters(codec="utf-8"), min_size=1, max_size=30)


@seed(5)
@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(title=TITLE)
def test_titles_round_trip_through_legs_and_stats(tmp_path, title):
    """A trajectory title with '#', quotes, commas or newlines survives LEGS.csv and STATS.csv
    (before: a title starting with '#' lost its rows to the comment rule, a newline split a row)."""
    import numpy as np
    import pandas as pd

    from jou_lib.io.formats import LEG_COLUMNS, read_legs, read_stats, write_legs, write_stats
    from jou_lib.core.statistics import GroupStats

    rng = np.random.default_rng(5)
    legs = pd.DataFrame({c: rng.normal(size=4) for c in LEG_COLUMNS})
    legs["trajectory"], legs["side"], legs["baglist"], legs["bag"] = title, "LEFT", "x.baglist", title + ".bag"
    legs["direction"], legs["imu_ok"], legs["d0"] = "forward", True, 3.0
    for c in ("leg", "loop", "t_start_ns", "t_end_ns"):
        legs[c] = np.arange(4)
    write_legs(legs, tmp_path / "LEGS.csv")
    back = read_legs(tmp_path / "LEGS.csv")
    assert back["trajectory"].tolist() == [title] * 4 and back["bag"].tolist() == [title + ".bag"] * 4
    clean = title.strip()  # STATS.csv fields are stripped (hand-written files)
    if clean:
        g = GroupStats(clean, 0.5, 0.0, True, 4, 0, 3.0, 0.01, 0.0, 0.0, 1e-6, 0.0, 0.0, 1e-6, 0.0, 1e-6, source=title.strip())
        write_stats([g], tmp_path / "STATS.csv")
        (back_g,) = read_stats(tmp_path / "STATS.csv")
        assert back_g.trajectory == clean and back_g.source == clean


OUT_NAME = st.one_of(
    st.text(alphabet=st.sampled_from(list("ab./ \n#-é")), min_size=0, max_size=12).filter(lambda n: ".." not in n),
    st.integers(240, 270).map(lambda n: "n" * n),
    st.integers(240, 270).map(lambda n: "é" * (n // 2)),
    st.sampled_from(["", ".", "..", "/", "x/", "x/.", "./x", "STATS.csv", "STATS.csv/x", "fifo", "ABS:/proc/x/y", "ABS:/sys/x"]),
)


@seed(6)
@settings(max_examples=80, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=OUT_NAME)
def test_fit_survives_hostile_output_names(tmp_path, name):
    """Every --out either gets the model at exactly that path or one error line, never a
    traceback, a file elsewhere (``newres/`` as ``newres``) or a temporary file left behind
    (before: tracebacks for a name near 255 bytes, a folder, a path under a file; 'x/' wrote x)."""
    case = Path(tempfile.mkdtemp(dir=tmp_path))
    (case / "STATS.csv").write_bytes(PUBLISHED_STATISTICS.read_bytes())
    os.mkfifo(case / "fifo")  # a special file of its own (never /dev/null: a regressed run would replace it)
    # inside the case folder (a name starting with '/' too), except the two unwritable absolute paths
    target = name[4:] if name.startswith("ABS:") else f"{case}/{name}"
    before = {p: p.stat().st_mode for p in case.rglob("*")}
    code, _, err = run(["fit", str(case / "STATS.csv"), "--out", target])
    assert (case / "STATS.csv").read_bytes() == PUBLISHED_STATISTICS.read_bytes()
    assert not [p for p in case.rglob("*") if p.name.endswith(".tmp")]
    assert stat.S_ISFIFO(os.stat(case / "fifo").st_mode)
    if code == 0:
        assert not target.endswith("/") and Path(target).is_file() and "d0:" in Path(target).read_text()
        assert not Path(target).name in ("", ".", "..")
    else:
        assert code == 1 and "Traceback" not in err
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("jou: error: "), err
        assert {p: p.stat().st_mode for p in case.rglob("*")} == before  # nothing made
