"""A fuzz corpus of broken inputs (hypothesis, seeded, bounded in time).

Every case must end in exit status 1 with one line ``jou: error: <where>: <what>`` naming the
place, or exit 0 with the input's decision reported — never a traceback, a hang, or an output
file left behind by a failed run.
"""

from __future__ import annotations

import io
import shutil
import string
import tempfile
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from jou_lib.cli import main
from jou_lib.published import PUBLISHED_MODEL, PUBLISHED_STATISTICS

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
