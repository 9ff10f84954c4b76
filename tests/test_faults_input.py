"""Bad input, third wave (issue 20): unbounded YAML, numbers that do not fit, empty references,
the command line's own checks and a Ctrl-C while ``jou`` starts. Each case ends in a correct
result or in exit status 1 with one line ``jou: error: <where>: <what>`` and nothing written."""

from __future__ import annotations

import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from _cli import one_error, run  # noqa: E402
from jou_lib.cli import main
from jou_lib.errors import MAX_MESSAGE_CHARS, JouError
from jou_lib.io.bags import list_topics, read_topics, write_bag
from jou_lib.io.common import MAX_YAML_BYTES, MAX_YAML_DEPTH, MAX_YAML_VALUES, read_yaml
from jou_lib.io.formats import read_tum
from jou_lib.io.formats.tum import stamp_ns
from jou_lib.studies.published import PUBLISHED_STATISTICS

ROOT = Path(__file__).resolve().parents[1]
JACKAL = ROOT / "data" / "setups" / "jackal_thesis.yaml"


# --- YAML that would never finish ---------------------------------------------------------------


def _laughs(levels: int, width: int = 9) -> str:
    """A "billion laughs" value: each level a list of ``width`` aliases of the level below, so the
    value expands to width**levels strings while the file stays under a kilobyte."""
    parts = ['&l0 ["ha"' + ', "ha"' * (width - 1) + "]"]
    parts += [f"&l{k} [" + ", ".join([f"*l{k - 1}"] * width) + "]" for k in range(1, levels)]
    return "[" + ", ".join(parts) + "]"


def test_an_alias_bomb_is_refused_before_it_expands(tmp_path, capsys):
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text(f"name: {_laughs(9)}\n")  # 9**9 = 387 million values
    assert bomb.stat().st_size < 1024
    t0 = time.process_time()
    line = one_error(*run(["fit", PUBLISHED_STATISTICS, "--setup", bomb, "--out", tmp_path / "m.yaml"], capsys)[::2],
                     "bomb.yaml", "MAX_YAML_VALUES", str(MAX_YAML_VALUES))  # fmt: skip
    assert time.process_time() - t0 < 10 and len(line) < 300  # refused at once, nothing printed of the value
    assert not (tmp_path / "m.yaml").exists()


def test_anchors_within_the_bound_are_read(tmp_path):
    """The bound counts an alias as the value it repeats: ordinary reuse is unaffected."""
    f = tmp_path / "ok.yaml"
    f.write_text("a: &row [1.0, 2.0, 3.0]\nb: [*row, *row]\nc: *row\n")
    assert read_yaml(f) == {"a": [1.0, 2.0, 3.0], "b": [[1.0, 2.0, 3.0]] * 2, "c": [1.0, 2.0, 3.0]}
    small = tmp_path / "small.yaml"
    small.write_text(f"name: {_laughs(4)}\n")  # 9**4 = 6561 values: within the bound
    assert len(read_yaml(small)["name"]) == 4


def test_deep_nesting_and_huge_files_are_refused(tmp_path, capsys):
    deep = tmp_path / "deep.yaml"
    deep.write_text("name: " + "[" * 100_000 + "]" * 100_000 + "\n")
    one_error(*run(["fit", PUBLISHED_STATISTICS, "--setup", deep, "--out", tmp_path / "m.yaml"], capsys)[::2],
              "deep.yaml", "MAX_YAML_DEPTH", str(MAX_YAML_DEPTH))  # fmt: skip
    ok = tmp_path / "ok.yaml"
    ok.write_text("a: " + "[" * MAX_YAML_DEPTH + "]" * MAX_YAML_DEPTH + "\n")  # the bound itself is allowed (with the mapping: +1)
    with pytest.raises(JouError, match="MAX_YAML_DEPTH"):
        read_yaml(ok)
    ok.write_text("a: " + "[" * (MAX_YAML_DEPTH - 1) + "]" * (MAX_YAML_DEPTH - 1) + "\n")
    assert isinstance(read_yaml(ok)["a"], list)
    big = tmp_path / "big.yaml"
    big.write_text("# " + "x" * MAX_YAML_BYTES + "\nname: x\n")
    one_error(*run(["fit", PUBLISHED_STATISTICS, "--setup", big, "--out", tmp_path / "m.yaml"], capsys)[::2],
              "big.yaml", "MAX_YAML_BYTES")  # fmt: skip


def test_an_error_message_is_one_short_line_and_survives_pickling():
    err = JouError("setup.yaml: name", "expected a string, got " + repr(list(range(100_000))))
    assert len(str(err)) < MAX_MESSAGE_CHARS + 100 and "characters in all" in str(err) and "\n" not in str(err)
    again = pickle.loads(pickle.dumps(err))  # a worker's error reaches the parent unchanged
    assert (again.where, again.what, str(again)) == (err.where, err.what, str(err))


# --- numbers that do not fit ------------------------------------------------------------------


@pytest.mark.parametrize(("text", "ns"), [
    ("1700000000.123456789", 1_700_000_000_123_456_789), ("1.7e9", 1_700_000_000_000_000_000),
    ("1.7000000001234E+09", 1_700_000_000_123_400_000), ("-0.5", -500_000_000), ("2.5e-9", 2), ("3.5e-9", 4), ("12", 12_000_000_000),
])  # fmt: skip
def test_tum_stamps_are_read_exactly(text, ns):
    """Decimal arithmetic: the digits as written, halves to even at 1 ns (a float has 16 digits;
    a stamp in ns since 1970 has 19)."""
    assert stamp_ns(text) == ns


def test_tum_files_with_exponent_stamps(tmp_path):
    f = tmp_path / "a.tum"
    f.write_text("# t x y z qx qy qz qw\n1.7e9 1 2 0 0 0 0 1\n1.7000000005e+09 2 3 0 0 0 0.7071067811865476 0.7071067811865476\n")
    t, P = read_tum(f)
    assert t.tolist() == [1_700_000_000_000_000_000, 1_700_000_000_500_000_000]
    assert np.allclose(P, [[1, 2, 0], [2, 3, np.pi / 2]])
    for bad, what in (("nan", "not finite"), ("1e30", "int64"), ("x1", "not a number")):
        f.write_text(f"{bad} 1 2 0 0 0 0 1\n")
        with pytest.raises(JouError, match=what) as e:
            read_tum(f)
        assert e.value.where.endswith("a.tum:1")


def test_stamps_beyond_int64_in_a_legs_file(tmp_path, capsys):
    from jou_lib.io.formats.legs import LEG_COLUMNS

    row = {c: "0" for c in LEG_COLUMNS} | {"trajectory": "t", "side": "", "baglist": "baglist", "bag": "a.bag",
                                           "direction": "forward", "imu_ok": "true", "d0": "1", "distance": "1"}  # fmt: skip
    for value in ("9223372036854775808", "-9223372036854775809"):  # 2**63 and -(2**63) - 1
        f = tmp_path / "LEGS.csv"
        f.write_text(",".join(LEG_COLUMNS) + "\n" + ",".join(row[c] if c != "t_end_ns" else value for c in LEG_COLUMNS) + "\n")
        one_error(*run(["stats", f, "--out", tmp_path / "S.csv"], capsys)[::2], "LEGS.csv: row 1", "t_end_ns", "64-bit")
    assert not (tmp_path / "S.csv").exists()


def test_fit_keeps_statistics_titled_with_a_hash(tmp_path, capsys):
    """A trajectory title may start with '#' (CSV comments are only the lines before the header):
    the fit is the fit of the same statistics titled otherwise, every group counted."""
    text = Path(PUBLISHED_STATISTICS).read_text(encoding="utf-8")
    lines = text.splitlines(keepends=True)
    head = next(i for i, ln in enumerate(lines) if ln.startswith("trajectory,"))
    hashed = "".join(lines[: head + 1] + ["#" + ln for ln in lines[head + 1 :]])
    (tmp_path / "hash.csv").write_text(hashed, encoding="utf-8")
    (tmp_path / "plain.csv").write_text(text, encoding="utf-8")
    for name in ("hash", "plain"):
        code, out, err = run(["fit", tmp_path / f"{name}.csv", "--out", tmp_path / f"{name}.yaml"], capsys)
        assert code == 0 and "8 IMU-initialised groups of 14" in out, err
    a, b = ((tmp_path / f"{n}.yaml").read_text(encoding="utf-8").splitlines()[1:] for n in ("hash", "plain"))
    assert a == b and len(a) > 20  # the same model; only the first line (naming the input file) differs


# --- the command line's own checks -------------------------------------------------------------


def test_a_broken_setup_is_refused_by_every_command(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\ntopics: {odom_filterd: /odom}\nreference: {kind: pose, topic: /ref}\n")
    bag = tmp_path / "a.bag"
    write_bag(bag, {"/odom": ("nav_msgs/msg/Odometry", _odometry(5))})
    for argv in (["stats", tmp_path / "missing.csv", "--out", tmp_path / "S.csv"], ["export", bag, "--out", tmp_path / "ex"],
                 ["fit", PUBLISHED_STATISTICS, "--out", tmp_path / "M.yaml"]):  # fmt: skip
        one_error(*run([*argv, "--setup", bad], capsys)[::2], "bad.yaml", "odom_filterd")
    assert not (tmp_path / "ex").exists() and not (tmp_path / "M.yaml").exists()


def _odometry(n: int):
    import pandas as pd

    t = np.arange(n, dtype=np.int64) * 20_000_000 + 1_000_000_000
    return pd.DataFrame({"stamp_ns": t, "time_ns": t, "x": np.linspace(0, 1, n), "y": 0.0, "z": 0.0,
                         "qx": 0.0, "qy": 0.0, "qz": 0.0, "qw": 1.0, "vx": 0.5, "vy": 0.0, "vz": 0.0, "wx": 0.0, "wy": 0.0, "wz": 0.0})  # fmt: skip


def test_an_empty_topic_name_is_not_the_default(tmp_path, capsys):
    from jou_lib.studies.published import PUBLISHED_MODEL

    one_error(*run(["rosparam", PUBLISHED_MODEL, "--for", "robot_localization", "--topic", " ", "--out", tmp_path / "r.yaml"], capsys)[::2],
              "--topic", "empty")  # fmt: skip
    assert not (tmp_path / "r.yaml").exists()


@pytest.fixture(scope="module")
def vive_setup(tmp_path_factory):
    """Experiment 2 simulated with a setup whose Vive, guidance and Leica topics are not the thesis's."""
    root = tmp_path_factory.mktemp("vive")
    text = JACKAL.read_text(encoding="utf-8").replace("/vive/pose", "/lab/tracker").replace("/leica/reflectors", "/lab/leica")
    setup = root / "lab.yaml"
    setup.write_text(text.replace("/guidance/reflectors", "/lab/guidance"), encoding="utf-8")
    assert main(["simulate", "vive-leica", "--out", str(root / "vl"), "--setup", str(setup)]) == 0
    return root, setup


def test_vive_uses_the_setup_it_is_given(vive_setup, tmp_path, capsys):
    """Failed before: a second call inside the command dropped --setup (the default topics then)."""
    root, setup = vive_setup
    assert "/lab/tracker" in list_topics(root / "vl" / "vive_leica.bag")
    code, out, err = run(["vive", root / "vl", "--out", tmp_path / "v", "--setup", setup], capsys)
    assert code == 0 and "24 stops" in out, err
    one_error(*run(["vive", root / "vl", "--out", tmp_path / "w"], capsys)[::2], "/vive/pose")  # the default's topic is absent


def test_vive_refuses_a_file_or_a_missing_folder(vive_setup, tmp_path, capsys):
    root, setup = vive_setup
    one_error(*run(["vive", root / "vl" / "vive_leica.bag", "--out", tmp_path / "v"], capsys)[::2], "vive_leica.bag", "not a folder")
    one_error(*run(["vive", tmp_path / "nope", "--out", tmp_path / "v"], capsys)[::2], "nope", "no such folder")
    assert not (tmp_path / "v").exists()


def test_tum_of_a_reference_without_messages(vive_setup, tmp_path, capsys):
    """A bag whose reference connection holds no message: one line naming the topic."""
    sim = tmp_path / "sim"
    assert main(["simulate", "uncertainty", "--out", str(sim), "--loops", "1", "--seed", "3"]) == 0
    src = sim / "straight_1.bag"
    tables = read_topics(src, list_topics(src))
    topics = {t: (df.attrs["msgtype"], df if t != "/leica/reflectors" else df.iloc[:0]) for t, df in tables.items()}
    write_bag(tmp_path / "empty.bag", topics)
    one_error(*run(["tum", tmp_path / "empty.bag", "--out", tmp_path / "tum"], capsys)[::2], "/leica/reflectors", "no messages")
    assert not (tmp_path / "tum").exists()


# --- a Ctrl-C while jou starts ------------------------------------------------------------------


@pytest.mark.parametrize("delay_ms", [5, 15, 30, 50, 80])
def test_a_ctrl_c_while_starting_prints_no_traceback(tmp_path, delay_ms):
    """SIGINT at a moment of the start-up (the interpreter, the command line's import, parsing):
    never a traceback from jou's code; exit 130 with one line once jou runs. Before that the
    interpreter is still initialising (its ``site`` import) and reports the signal itself, a
    "Fatal Python error" no program can catch, or runpy is importing the package, whose
    ``__init__`` holds three assignments and no import (a Ctrl-C there is Python's own
    ``KeyboardInterrupt``, as it is while ``__main__`` imports :mod:`jou_lib.entry`, before the handler
    exists). The command writes nothing (``--help``)."""
    proc = subprocess.Popen([sys.executable, "-m", "jou_lib", "extract", "--help"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    time.sleep(delay_ms / 1000)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    if "Fatal Python error" in err:  # the interpreter's own initialisation (site), before any jou code runs
        assert "jou_lib" not in err, err
        return
    if "Traceback" in err:  # only before the start-up handler exists: runpy, importlib, the package's
        # import-free __init__, __main__'s import of jou_lib.entry and that module's own imports (no
        # Python program can catch a signal before its first handler is installed)
        frames = [(ln.split('"')[1], ln) for ln in err.splitlines() if ln.strip().startswith("File ") and '"' in ln]
        jou = [(f, ln) for f, ln in frames if "jou_lib" in f]
        assert all(f.endswith(("jou_lib/__init__.py", "jou_lib/__main__.py", "jou_lib/entry.py")) for f, _ in jou), err
        assert all("in main" not in ln for f, ln in jou if f.endswith("entry.py")), err  # not once main() runs
        return
    assert "KeyboardInterrupt" not in err, err
    assert proc.returncode in (0, 130, -signal.SIGINT), (proc.returncode, err)
    if proc.returncode == 130:
        assert err.count("\n") == 1 and err.startswith("jou: error: jou") and "SIGINT" in err, err
