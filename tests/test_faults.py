"""Faults of the operating system, signals, silent wrong results and bounds (issue 13), through
every command: each case ends in a correct result or in exit status 1 with one line
``jou: error: <where>: <what>``, and leaves no partial or temporary file behind; a previous
output stays intact and an input is never overwritten.

Faults are real: a file-size limit (``RLIMIT_FSIZE``), a read-only folder and a full disk (a
tiny tmpfs in a private mount namespace, when ``unshare`` may mount; ``/sys`` refuses writes even
to root), ``/dev/full`` and a closed stdout, signals sent to a running ``python -m jou_lib``.
A signal is sent at a known moment: the child runs jou with one function wrapped to announce
itself (a marker file) and wait, so the signal always lands mid-write.
"""

from __future__ import annotations

import os
import resource
import shutil
import signal
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from _cli import one_error, run, unwritable_folder  # noqa: E402
from jou_lib.io.setup import default_setup
from jou_lib.io.bags import read_topics, write_bag
from jou_lib.cli import main
from jou_lib.io.formats import read_legs, read_stats
from jou_lib.studies.published import PUBLISHED_MODEL, PUBLISHED_STATISTICS

JACKAL = default_setup()  # the thesis's Jackal, data/setups/jackal_thesis.yaml

ROOT = Path(__file__).resolve().parents[1]


# --- helpers ---------------------------------------------------------------------------------


def temporaries(*roots: Path) -> list[Path]:
    """Temporary files and folders of jou (``.<name>.XXXXXXXX.tmp``, ``jou-salvage-*``) under roots."""
    found = []
    for root in roots:
        if root.exists():
            found += [p for p in root.rglob("*") if p.name.endswith(".tmp") or p.name.startswith("jou-salvage-")]
    return found


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


#: A child's memory is bounded, so that a case that would read or compute without bound (the
#: faults of class 4) fails with an error instead of exhausting the machine.
CHILD_MEMORY = 3 << 30


def jou(argv, *, tmpdir: Path | None = None, preexec=None, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    """``python -m jou_lib`` in a child process (memory bounded; its own TMPDIR when given)."""
    env = dict(os.environ)
    if tmpdir is not None:
        tmpdir.mkdir(parents=True, exist_ok=True)
        env["TMPDIR"] = str(tmpdir)
    kw.setdefault("capture_output", True)

    def setup() -> None:
        resource.setrlimit(resource.RLIMIT_DATA, (CHILD_MEMORY, CHILD_MEMORY))
        if preexec is not None:
            preexec()

    return subprocess.run([sys.executable, "-m", "jou_lib", *map(str, argv)], text=True, env=env, preexec_fn=setup,
                          timeout=timeout, **kw)  # fmt: skip


def fsize_limit(nbytes: int):
    """preexec_fn: a file-size limit (``ulimit -f``); jou must get EFBIG, not be killed by SIGXFSZ."""

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, nbytes))

    return limit


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    """A small simulation (5 loops per trajectory and IMU state) and its LEGS.csv, STATS.csv, MODEL.yaml."""
    root = tmp_path_factory.mktemp("faults")
    sim = root / "sim"
    assert main(["simulate", "uncertainty", "--out", str(sim), "--loops", "5", "--seed", "5"]) == 0
    legs, stats, model = root / "LEGS.csv", root / "STATS.csv", root / "MODEL.yaml"
    assert main(["extract", *map(str, sorted(sim.glob("*.baglist"))), "--out", str(legs)]) == 0
    assert main(["stats", str(legs), "--out", str(stats)]) == 0
    assert main(["fit", str(stats), "--out", str(model)]) == 0
    assert main(["simulate", "vive-leica", "--out", str(root / "vl")]) == 0
    return {"vl": root / "vl", "root": root, "sim": sim, "legs": legs, "stats": stats, "model": model,
            "bag": sim / "straight_1.bag", "bag2": sim / "vtheta_+0.2_1.bag", "baglist": sim / "straight.baglist"}  # fmt: skip


def _file_commands(c: dict) -> dict[str, list]:
    """Every command with a file output: its arguments before ``--out``."""
    return {
        "fit": ["fit", c["stats"]],
        "stats": ["stats", c["legs"]],
        "extract": ["extract", c["baglist"]],
        "apply": ["apply", c["model"], c["bag"]],
        "rosparam": ["rosparam", c["model"]],
    }


# --- 1. operating-system errors are user errors ---------------------------------------------------


@pytest.mark.parametrize("command", ["fit", "stats", "extract", "apply", "rosparam"])
@pytest.mark.parametrize("kind", ["folder", "parent_is_file", "empty", "trailing_slash", "device", "too_long"])
def test_bad_file_outputs_are_one_line_errors(chain, tmp_path, capsys, command, kind):
    """Failed before: tracebacks (IsADirectoryError, FileExistsError, 'Device or resource busy',
    name too long), and '--out newres/' wrote a file named newres."""
    case = tmp_path / "case"
    case.mkdir()
    (case / "dir").mkdir()
    (case / "afile").write_text("keep")
    os.mkfifo(case / "fifo")  # not a device node of the system: a regressed run must not replace /dev/null
    out = {
        "folder": case / "dir",
        "parent_is_file": case / "afile" / "x.out",
        "empty": "",
        "trailing_slash": f"{case / 'newres'}/",
        "device": case / "fifo",
        "too_long": case / ("n" * 300 + ".out"),
    }[kind]
    code, _, err = run([*_file_commands(chain)[command], "--out", out], capsys)
    one_error(code, err)
    assert sorted(p.name for p in case.iterdir()) == ["afile", "dir", "fifo"] and (case / "afile").read_text() == "keep"
    assert not any((case / "dir").iterdir()) and not temporaries(case)
    assert stat.S_ISFIFO(os.stat(case / "fifo").st_mode)


@pytest.mark.parametrize("command", ["simulate", "export", "tum", "vive"])
def test_bad_folder_outputs_are_one_line_errors(chain, tmp_path, capsys, command):
    (tmp_path / "afile").write_text("keep")
    head = {"simulate": ["simulate", "vive-leica"], "export": ["export", chain["bag"]], "tum": ["tum", chain["bag"]],
            "vive": ["vive", chain["vl"]]}[command]  # fmt: skip
    for out in (tmp_path / "afile", tmp_path / "afile" / "sub", ""):
        code, _, err = run([*head, "--out", out], capsys)
        one_error(code, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"] and (tmp_path / "afile").read_text() == "keep"


def test_a_name_near_the_limit_is_written(chain, tmp_path, capsys):
    """A 255-byte name is valid: the temporary file's prefix must not push it over (failed before:
    'File name too long' for the temporary name, a traceback)."""
    name = "m" * (255 - len(".yaml")) + ".yaml"
    code, _, err = run(["fit", chain["stats"], "--out", tmp_path / name], capsys)
    assert code == 0, err
    assert (tmp_path / name).read_text() == chain["model"].read_text()
    assert [p.name for p in tmp_path.iterdir()] == [name]
    code, _, err = run(["fit", chain["stats"], "--out", tmp_path / ("m" + name)], capsys)
    one_error(code, err, "longer than the file system allows")


def test_missing_output_folders_are_created_or_reported(chain, tmp_path, capsys):
    out = tmp_path / "a" / "b" / "MODEL.yaml"
    assert run(["fit", chain["stats"], "--out", out], capsys)[0] == 0 and out.read_text() == chain["model"].read_text()
    code, _, err = run(["fit", chain["stats"], "--out", "/proc/jou-no-such-folder/MODEL.yaml"], capsys)
    one_error(code, err, "/proc/jou-no-such-folder")


@pytest.mark.parametrize("command", ["fit", "stats", "apply", "rosparam"])
def test_unwritable_output_folder(chain, capsys, command):
    """Failed before: PermissionError traceback from mkstemp."""
    ro = unwritable_folder()
    code, _, err = run([*_file_commands(chain)[command], "--out", ro / "jou-test.out"], capsys)
    one_error(code, err, str(ro / "jou-test.out"))


def _mount_namespace(tmp_path: Path) -> list[str]:
    """The command prefix of a private mount namespace where tmpfs may be mounted, or skip."""
    if shutil.which("unshare") is None:
        pytest.skip("no unshare")
    probe = tmp_path / "probe"
    probe.mkdir()
    for prefix in (["unshare", "-m", "--propagation", "private"], ["unshare", "-r", "-m", "--propagation", "private"]):
        r = subprocess.run([*prefix, "sh", "-c", f"mount -t tmpfs -o size=64k tmpfs {probe}"], capture_output=True, timeout=60)
        if r.returncode == 0:
            return prefix
    pytest.skip("cannot mount a tmpfs in a private mount namespace here")


def _in_namespace(prefix: list[str], script: str) -> subprocess.CompletedProcess:
    return subprocess.run([*prefix, "sh", "-c", script], capture_output=True, text=True, timeout=600)


def test_read_only_folder_and_full_disk(chain, tmp_path):
    """A read-only file system and a full disk (tiny tmpfs) mid-write: one line, nothing left in the
    folder (failed before: tracebacks; a '.sim.*.tmp' folder of partial bags filled the disk)."""
    prefix = _mount_namespace(tmp_path)
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    py = f"{sys.executable} -m jou_lib"
    r = _in_namespace(prefix, textwrap.dedent(f"""
        mount -t tmpfs -o size=1m tmpfs {mnt} && mkdir {mnt}/ro && echo old > {mnt}/ro/MODEL.yaml && mount -o remount,ro {mnt} || exit 99
        {py} fit {chain['stats']} --out {mnt}/ro/MODEL.yaml; echo "rc=$?"
        cat {mnt}/ro/MODEL.yaml; ls -A {mnt}/ro
    """))
    assert r.returncode != 99, r.stderr
    assert r.stdout.splitlines() == ["rc=1", "old", "MODEL.yaml"], r.stdout
    one_error(1, r.stderr, f"{mnt}/ro/MODEL.yaml", "Read-only file system")
    r = _in_namespace(prefix, textwrap.dedent(f"""
        mount -t tmpfs -o size=200k tmpfs {mnt} || exit 99
        {py} simulate uncertainty --out {mnt}/sim --loops 1; echo "rc=$?"
        {py} export {chain['bag']} --out {mnt}/export; echo "rc=$?"
        ls -A {mnt}
    """))
    assert r.returncode != 99, r.stderr
    assert r.stdout.splitlines() == ["rc=1", "rc=1"], r.stdout  # and the tmpfs is empty
    assert len(r.stderr.splitlines()) == 2 and r.stderr.count("No space left on device") == 2 and "Traceback" not in r.stderr, r.stderr


@pytest.mark.parametrize("command", ["simulate", "export", "fit", "salvage"])
def test_file_size_limit_mid_write(chain, tmp_path, command):
    """``ulimit -f`` mid-write, also in --salvage's temporary bag: one line naming the output, no
    file left (failed before: tracebacks; partial bags, temporary files)."""
    case = tmp_path / "case"
    case.mkdir()
    tmpdir = tmp_path / "TMPDIR"
    if command == "salvage":
        data = chain["bag"].read_bytes()
        (case / "run.bag").write_bytes(data[: int(len(data) * 0.8)])
        (case / "run.baglist").write_text('LEFT "cut"\nrun.bag 2\n')
        argv, limit, out = ["extract", case / "run.baglist", "--salvage", "--out", case / "LEGS.csv"], 200_000, case / "LEGS.csv"
    else:
        argv, limit, out = {
            "simulate": (["simulate", "uncertainty", "--loops", "1", "--out", case / "sim"], 500_000, case / "sim"),
            "export": (["export", chain["bag"], "--out", case / "pq"], 50_000, case / "pq"),
            "fit": (["fit", chain["stats"], "--out", case / "MODEL.yaml"], 1000, case / "MODEL.yaml"),
        }[command]
    r = jou(argv, tmpdir=tmpdir, preexec=fsize_limit(limit))
    line = one_error(r.returncode, r.stderr, "File too large")
    assert ".tmp" not in line, line  # the error names the output (or the bag), never a temporary name
    assert r.stdout == ""
    assert not out.exists()  # not even an empty folder
    assert not temporaries(case) and not any(tmpdir.iterdir())


def test_outputs_get_the_umask(chain, tmp_path):
    """Failed before: 0600 files and 0700 folders (mkstemp, mkdtemp) whatever the umask."""

    def umask027() -> None:
        os.umask(0o027)

    assert jou(["fit", chain["stats"], "--out", tmp_path / "MODEL.yaml"], preexec=umask027).returncode == 0
    assert jou(["simulate", "vive-leica", "--out", tmp_path / "vl"], preexec=umask027).returncode == 0
    assert jou(["export", chain["bag"], "--out", tmp_path / "pq"], preexec=umask027).returncode == 0
    assert jou(["tum", chain["bag"], "--out", tmp_path / "tum"], preexec=umask027).returncode == 0
    assert stat.S_IMODE(os.stat(tmp_path / "MODEL.yaml").st_mode) == 0o640
    assert stat.S_IMODE(os.stat(tmp_path / "vl").st_mode) == 0o750
    files = [p for d in ("vl", "pq", "tum") for p in (tmp_path / d).iterdir()]
    assert len(files) > 8 and {stat.S_IMODE(p.stat().st_mode) for p in files} == {0o640}


def test_stdout_full_closed_or_broken(chain, tmp_path):
    """Failed before: exit 0 with stdout closed; with /dev/full or a broken pipe, Python's
    'Exception ignored … OSError' at exit."""
    with open("/dev/full", "w") as full:
        r = jou(["fit", chain["stats"], "--out", tmp_path / "a.yaml"], stdout=full, stderr=subprocess.PIPE, capture_output=False)
    one_error(r.returncode, r.stderr, "stdout", "No space left on device")
    assert (tmp_path / "a.yaml").read_text() == chain["model"].read_text()  # the work was done, only the summary lost

    r = jou(["fit", chain["stats"], "--out", tmp_path / "b.yaml"], preexec=lambda: os.close(1))
    one_error(r.returncode, r.stderr, "stdout", "closed")
    assert not (tmp_path / "b.yaml").exists()

    rd, wr = os.pipe()
    os.close(rd)
    try:
        r = jou(["fit", chain["stats"], "--out", tmp_path / "c.yaml"], stdout=wr, stderr=subprocess.PIPE, capture_output=False)
    finally:
        os.close(wr)
    one_error(r.returncode, r.stderr, "stdout", "Broken pipe")
    assert not temporaries(tmp_path)


# --- 2. signals -----------------------------------------------------------------------------

_PAUSED = """
import importlib, os, sys, time
module, name = {target!r}.split(":")
m = importlib.import_module(module)
orig, calls = getattr(m, name), [0]
def paused(*a, **k):
    calls[0] += 1
    if calls[0] == {nth}:
        open({marker!r}, "w").close()
        time.sleep(120)
    return orig(*a, **k)
setattr(m, name, paused)
from jou_lib.cli import main
sys.exit(main({argv!r}))
"""


def _signal_mid_write(argv, target: str, nth: int, sig: int, tmp_path: Path, tmpdir: Path) -> subprocess.CompletedProcess:
    """Run jou with ``target`` (``module:function``) pausing at its ``nth`` call; send ``sig`` then."""
    marker = tmp_path / "paused"
    code = _PAUSED.format(target=target, nth=nth, marker=str(marker), argv=[str(a) for a in argv])
    env = dict(os.environ, TMPDIR=str(tmpdir))
    tmpdir.mkdir(exist_ok=True)
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                         preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_DATA, (CHILD_MEMORY, CHILD_MEMORY)))  # fmt: skip
    try:
        for _ in range(3000):
            if marker.exists() or p.poll() is not None:
                break
            time.sleep(0.1)
        assert marker.exists(), p.communicate(timeout=60)
        p.send_signal(sig)
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)


@pytest.mark.parametrize(
    "command, target, nth, sig",
    [
        ("simulate", "jou_lib.io.bags.writer:_write_interleaved", 2, signal.SIGTERM),
        ("simulate", "jou_lib.io.bags.writer:_write_interleaved", 2, signal.SIGINT),
        ("extract", "jou_lib.io.formats.legs:_fmt", 1, signal.SIGHUP),
        ("apply", "os:replace", 1, signal.SIGTERM),
        ("export", "pyarrow.parquet:write_table", 2, signal.SIGTERM),
        ("tum", "jou_lib.pipeline.trajectories:write_tum", 2, signal.SIGHUP),
    ],
)  # fmt: skip
def test_signals_remove_temporaries_and_keep_the_previous_output(chain, tmp_path, command, target, nth, sig):
    """SIGTERM, SIGHUP, SIGINT mid-write: exit 128 + n with one line, every temporary file and
    folder removed, the previous output byte for byte (failed before: killed without cleaning up,
    a '.sim.*.tmp/' of partial bags left; SIGINT a traceback)."""
    other = tmp_path / "other"  # a second bag under the first one's name: the same files, other content
    other.mkdir()
    shutil.copyfile(chain["bag2"], other / chain["bag"].name)
    work = tmp_path / "work"
    first, second = {
        "simulate": (["simulate", "uncertainty", "--loops", "1", "--seed", "1", "--out", work / "sim"],
                     ["simulate", "uncertainty", "--loops", "1", "--seed", "2", "--out", work / "sim"]),
        "extract": (["extract", chain["baglist"], "--out", work / "LEGS.csv"],
                    ["extract", *sorted(chain["sim"].glob("*.baglist")), "--out", work / "LEGS.csv"]),
        "apply": (["apply", chain["model"], chain["bag"], "--out", work / "POSES.csv"],
                  ["apply", chain["model"], chain["bag"], "--scaling", "compounded", "--out", work / "POSES.csv"]),
        "export": (["export", chain["bag"], "--out", work / "pq"], ["export", other / chain["bag"].name, "--out", work / "pq"]),
        "tum": (["tum", chain["bag"], "--out", work / "tum"], ["tum", other / chain["bag"].name, "--out", work / "tum"]),
    }[command]  # fmt: skip
    assert main([str(a) for a in first]) == 0
    before = snapshot(work)
    r = _signal_mid_write(second, target, nth, sig, tmp_path, tmp_path / "TMPDIR")
    assert r.returncode == 128 + sig, r.stderr
    assert r.stderr.splitlines() == [f"jou: error: jou {command}: interrupted by {signal.Signals(sig).name}; no partial or temporary file left"], r.stderr
    assert snapshot(work) == before
    assert not temporaries(work, tmp_path / "TMPDIR")


def test_interrupt_during_the_renames_waits_for_them(tmp_path, monkeypatch):
    """A signal while several files are renamed into place is taken after the last rename: the
    output is wholly the new one; before the renames, wholly the old one."""
    from jou_lib.io.common import Interrupted, atomic_files, interrupt, outputs, reset_interrupts

    (tmp_path / "a").write_text("old a")
    (tmp_path / "b").write_text("old b")
    real_replace = os.replace

    def replace_with_a_signal(src, dst):
        interrupt(signal.SIGTERM)  # delivered during the first rename
        real_replace(src, dst)

    reset_interrupts()
    monkeypatch.setattr(outputs.os, "replace", replace_with_a_signal)
    with pytest.raises(Interrupted) as e:
        with atomic_files(tmp_path, "ab") as tmp:
            (tmp / "a").write_text("new a")
            (tmp / "b").write_text("new b")
    monkeypatch.setattr(outputs.os, "replace", real_replace)
    assert e.value.signum == signal.SIGTERM
    assert (tmp_path / "a").read_text() == "new a" and (tmp_path / "b").read_text() == "new b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b"]
    reset_interrupts()
    with pytest.raises(Interrupted):
        with atomic_files(tmp_path, "ab") as tmp:
            (tmp / "a").write_text("newer a")
            interrupt(signal.SIGTERM)  # before the renames: nothing changes
    assert (tmp_path / "a").read_text() == "new a" and sorted(p.name for p in tmp_path.iterdir()) == ["a", "b"]
    reset_interrupts()


# --- 3. silent wrong results ----------------------------------------------------------------


def test_a_title_starting_with_hash_keeps_its_legs(chain, tmp_path, capsys):
    """Failed before: the CSV comment rule ate every row of a trajectory titled '#1 …' (LEGS.csv
    and STATS.csv), so stats found no legs."""
    text = chain["baglist"].read_text().replace('LEFT "straight"', 'LEFT "#1 straight"')
    assert "#1 straight" in text
    bl = chain["sim"] / "hash.baglist"
    bl.write_text(text)
    try:
        assert run(["extract", bl, "--out", tmp_path / "LEGS.csv"], capsys)[0] == 0
    finally:
        bl.unlink()
    legs = read_legs(tmp_path / "LEGS.csv")
    ref = read_legs(chain["legs"])
    assert len(legs) == (ref.trajectory == "straight").sum() and set(legs.trajectory) == {"#1 straight"}
    code, _, err = run(["stats", tmp_path / "LEGS.csv", "--out", tmp_path / "STATS.csv", "--alpha", "0"], capsys)
    assert code == 0, err
    groups = read_stats(tmp_path / "STATS.csv")
    assert {g.trajectory for g in groups} == {"#1 straight"} and sum(g.n for g in groups) == len(legs)


def test_the_same_bag_is_counted_once(chain, tmp_path, capsys):
    """A baglist given twice, a bag in two baglists, a hard link and a symbolic link: reported and
    counted once (failed before: every leg twice in LEGS.csv)."""
    sim = chain["sim"]
    case = tmp_path / "case"
    case.mkdir()
    bag = chain["bag"]
    os.link(bag, case / "hard.bag")
    os.symlink(bag, case / "soft.bag")
    (case / "copy.baglist").write_text(chain["baglist"].read_text().replace("straight_1.bag", str(bag)).replace("straight_2.bag", str(sim / "straight_2.bag")))
    (case / "links.baglist").write_text('LEFT "straight"\nhard.bag 2\nsoft.bag 2\n')
    ref = read_legs(chain["legs"])
    want = ref[ref.trajectory == "straight"].reset_index(drop=True)
    for lists, note in (
        ([chain["baglist"], chain["baglist"]], "given twice"),
        ([chain["baglist"], case / "copy.baglist"], "same bag as"),
        ([chain["baglist"], case / "links.baglist"], "same bag as"),
    ):
        out = tmp_path / "LEGS.csv"
        code, _, err = run(["extract", *lists, "--out", out], capsys)
        assert code == 0, err
        assert note in err and ("counted once" in err or "read once" in err), err
        got = read_legs(out)
        pd.testing.assert_frame_equal(got[list(want.columns)].drop(columns="baglist"), want.drop(columns="baglist"))


def test_a_legs_file_given_twice_is_counted_once(chain, tmp_path, capsys):
    """Failed before: every group's n doubled and its covariance shrunk."""
    code, _, err = run(["stats", chain["legs"], chain["legs"], "--out", tmp_path / "STATS.csv"], capsys)
    assert code == 0, err
    assert "given twice" in err and "counted once" in err
    twice = read_stats(tmp_path / "STATS.csv")
    once = read_stats(chain["stats"])
    assert [(g.trajectory, g.vx, g.n, g.n_outliers, g.e_y, g.c_yy) for g in twice] == [
        (g.trajectory, g.vx, g.n, g.n_outliers, g.e_y, g.c_yy) for g in once
    ]
    removed = pd.read_csv(tmp_path / "STATS.removed.csv")
    assert (removed.reason == "duplicate leg").sum() == len(read_legs(chain["legs"]))


def test_apply_refuses_a_cmd_vel_without_messages(chain, tmp_path, capsys):
    """Failed before: exit 0, every pose given the forward, straight model."""
    topics = [JACKAL.topics.odom_filtered, JACKAL.topics.odom_raw, JACKAL.topics.cmd_vel]
    tables = read_topics(chain["bag2"], topics)
    tables[JACKAL.topics.cmd_vel] = tables[JACKAL.topics.cmd_vel].iloc[:0]
    bag = tmp_path / "nocmd.bag"
    write_bag(bag, {t: (df.attrs["msgtype"], df) for t, df in tables.items()})
    assert len(read_topics(bag, [JACKAL.topics.cmd_vel])[JACKAL.topics.cmd_vel]) == 0
    code, _, err = run(["apply", chain["model"], bag, "--out", tmp_path / "POSES.csv"], capsys)
    one_error(code, err, "nocmd.bag: /cmd_vel", "no messages")
    assert not (tmp_path / "POSES.csv").exists()


def test_apply_says_when_the_model_is_extrapolated(chain, tmp_path, capsys):
    """A model applied outside the vθ it was fitted on says so on stderr (failed before: silent)."""
    from jou_lib.io.formats import read_model, write_model
    from jou_lib.models.quadratic import QuadraticModel, SideFit

    m = read_model(chain["model"])
    narrow = QuadraticModel(d0=m.d0, forward=SideFit(m.forward.coefficients, m.forward.residuals, (-0.1, 0.0, 0.1)),
                            backward=SideFit(m.backward.coefficients, m.backward.residuals, ()))  # fmt: skip
    write_model(narrow, tmp_path / "narrow.yaml")
    code, _, err = run(["apply", tmp_path / "narrow.yaml", chain["bag2"], "--out", tmp_path / "P.csv"], capsys)
    assert code == 0, err
    notes = [ln for ln in err.splitlines() if ln.startswith("jou apply: note: ")]
    assert any("forward poses are commanded at vtheta 0.2" in n and "outside the fitted range [-0.1, 0.1]" in n for n in notes), err
    assert any("backward side records no fitted vtheta" in n for n in notes), err
    code, _, err = run(["apply", chain["model"], chain["bag2"], "--out", tmp_path / "Q.csv"], capsys)
    assert code == 0 and "note" not in err, err  # inside the fitted range: no note


def _edit(src: Path, dst: Path, old: str, new: str, count: int = 1) -> Path:
    text = src.read_text()
    assert old in text, old
    dst.write_text(text.replace(old, new, count))
    return dst


def _stats_row_edit(stats: Path, dst: Path, column: str, value: str) -> Path:
    lines = stats.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if not ln.startswith("#"))
    header = lines[k].split(",")
    row = lines[k + 1].split(",")
    row[header.index(column)] = value
    lines[k + 1] = ",".join(row)
    dst.write_text("\n".join(lines) + "\n")
    return dst


def test_absurd_values_are_refused(chain, tmp_path, capsys):
    """Failed before: inf/nan in STATS.csv and MODEL.yaml, nan d0, any alpha, nan update distance."""
    legs = read_legs(chain["legs"])
    legs.loc[0, "e_x"] = 1e308
    from jou_lib.io.formats import write_legs

    write_legs(legs, tmp_path / "big_legs.csv")
    big_stats = _stats_row_edit(chain["stats"], tmp_path / "big_stats.csv", "e_x", "1e308")
    cases = [
        (["stats", tmp_path / "big_legs.csv", "--out", tmp_path / "o.csv"], "not finite"),
        (["fit", big_stats, "--out", tmp_path / "o.yaml"], "not finite"),
        (["stats", chain["legs"], "--d0", "nan", "--out", tmp_path / "o.csv"], "--d0"),
        (["stats", chain["legs"], "--d0", "inf", "--out", tmp_path / "o.csv"], "--d0"),
        (["stats", chain["legs"], "--d0", "-3", "--out", tmp_path / "o.csv"], "--d0"),
        (["stats", chain["legs"], "--alpha", "1", "--out", tmp_path / "o.csv"], "--alpha"),
        (["stats", chain["legs"], "--alpha", "-0.1", "--out", tmp_path / "o.csv"], "--alpha"),
        (["stats", chain["legs"], "--alpha", "nan", "--out", tmp_path / "o.csv"], "--alpha"),
        (["rosparam", chain["model"], "--update-distance", "nan", "--out", tmp_path / "o.yaml"], "update distance"),
        (["rosparam", chain["model"], "--update-distance", "-5", "--out", tmp_path / "o.yaml"], "update distance"),
        (["apply", chain["model"], chain["bag"], "--update-distance", "inf", "--out", tmp_path / "o.csv"], "update distance"),
    ]
    for argv, expect in cases:
        code, _, err = run(argv, capsys)
        one_error(code, err, expect)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big_legs.csv", "big_stats.csv"]


def test_malformed_tables_and_yaml_are_refused(chain, tmp_path, capsys):
    """A column given twice, '1_0' read as 10, YAML 'true' as a number, a key given twice, a misspelt
    key (failed before: the last column, 10, 1.0, the last key, the default)."""
    from jou_lib.io.formats import write_physical_model
    from jou_lib.models.physical import PhysicsParams

    physical = tmp_path / "physical.yaml"
    write_physical_model(PhysicsParams(), physical)
    stats_text = chain["stats"].read_text()
    header = stats_text.splitlines()[0]
    (tmp_path / "dupcol.csv").write_text(stats_text.replace(header, header.replace("e_y", "e_x"), 1))
    legs_text = chain["legs"].read_text()
    lheader = legs_text.splitlines()[0]
    (tmp_path / "duplegs.csv").write_text(legs_text.replace(lheader, lheader.replace("raw_e_x", "e_x"), 1))
    cases = [
        (["fit", tmp_path / "dupcol.csv"], "column(s) given twice: e_x"),
        (["stats", tmp_path / "duplegs.csv"], "column(s) given twice: e_x"),
        (["fit", _stats_row_edit(chain["stats"], tmp_path / "us.csv", "n", "1_0")], "'1_0'"),
        (["fit", _stats_row_edit(chain["stats"], tmp_path / "uf.csv", "e_x", "0.0_1")], "'0.0_1'"),
        (["rosparam", _edit(chain["model"], tmp_path / "d0u.yaml", "d0: 3.0", "d0: 3_0")], "d0"),
        (["rosparam", _edit(chain["model"], tmp_path / "d0t.yaml", "d0: 3.0", "d0: true")], "d0: expected a number, got True"),
        (["rosparam", _edit(chain["model"], tmp_path / "d0s.yaml", "d0: 3.0", "d0: '3.0'")], "d0: expected a number"),
        (["rosparam", _edit(chain["model"], tmp_path / "dup.yaml", "d0: 3.0", "d0: 3.0\nd0: 6.0")], "key 'd0' given twice"),
        (["rosparam", _edit(chain["model"], tmp_path / "res.yaml", "residuals:", "residual:")], "residual: unknown key"),
        (["rosparam", _edit(PUBLISHED_MODEL, tmp_path / "comp.yaml", "    c_yy:", "    c_yyy:")], "c_yyy: unknown component"),
        (["rosparam", _edit(physical, tmp_path / "p1.yaml", "scale:", "scael:")], "scael: unknown key; did you mean 'scale'?"),
        (["rosparam", _edit(physical, tmp_path / "p2.yaml", "scale: 0.015", "scale: true")], "scale: expected a number, got True"),
        (["rosparam", _edit(physical, tmp_path / "p3.yaml", "kind: physical", "kind: physical\nkind: physical")], "given twice"),
    ]
    for argv, expect in cases:
        code, _, err = run([*argv, "--out", tmp_path / "out.any"], capsys)
        one_error(code, err, expect)
        assert not (tmp_path / "out.any").exists()
    # the YAML numbers of 1.2: '1e-3' is a number, '010' ten, not eight
    code, _, err = run(["rosparam", _edit(chain["model"], tmp_path / "e.yaml", "d0: 3.0", "d0: 3e0"), "--out", tmp_path / "e_out.yaml"], capsys)
    assert code == 0, err


def test_simulate_refuses_a_truth_that_is_not_a_covariance(chain, tmp_path, capsys):
    """Failed before: a negative variance or a non-PSD covariance silently clipped to PSD."""
    neg = _stats_row_edit(chain["stats"], tmp_path / "neg.csv", "c_xx", "-1e-6")
    rows = read_stats(chain["stats"])
    g = rows[0]
    c = np.sqrt(g.c_xx * g.c_yy) * 1.5  # |correlation| 1.5: positive variances, not PSD
    nonpsd = _stats_row_edit(chain["stats"], tmp_path / "nonpsd.csv", "c_xy", repr(float(c)))
    for truth, expect in ((neg, "negative variance c_xx"), (nonpsd, "not positive semi-definite"),
                          (PUBLISHED_MODEL, "vtheta 0.2): a negative variance c_thetatheta")):  # fmt: skip
        code, _, err = run(["simulate", "uncertainty", "--truth", truth, "--loops", "1", "--out", tmp_path / "sim"], capsys)
        one_error(code, err, str(truth), expect)
        assert not (tmp_path / "sim").exists()


def test_tum_of_a_ros2_bag_folder_given_as_dot(chain, tmp_path, capsys, monkeypatch):
    """Failed before: 'jou tum .' wrote '_reference.tum', '_filtered.tum', '_raw.tum'."""
    from rosbags.convert.converter import convert

    ros2 = tmp_path / "run42"
    convert([chain["bag"]], ros2, "sqlite3", 9, None, "", None, None, [], [], [], [])
    monkeypatch.chdir(ros2)
    code, _, err = run(["tum", ".", "--out", tmp_path / "tum"], capsys)
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "tum").iterdir()) == ["run42_filtered.tum", "run42_raw.tum", "run42_reference.tum"]
    code, _, err = run(["tum", chain["bag"], "--out", tmp_path / "tum1"], capsys)
    for kind in ("filtered", "raw", "reference"):
        a = (tmp_path / "tum" / f"run42_{kind}.tum").read_text().splitlines()[1:]
        b = (tmp_path / "tum1" / f"straight_1_{kind}.tum").read_text().splitlines()[1:]
        assert a == b  # the same trajectories as from the ROS1 bag


# --- 4. bounds ------------------------------------------------------------------------------


def test_absurd_work_is_refused_naming_the_limit(chain, tmp_path):
    """Failed before: ran without bound (a TiB of bags for vx = 1e-9, 10⁹ loops)."""
    slow = _stats_row_edit(chain["stats"], tmp_path / "slow.csv", "vx", "1e-9")
    slowish = _stats_row_edit(chain["stats"], tmp_path / "slowish.csv", "vx", "1e-4")  # 8.3 h per leg, 33 h in all
    many = _stats_row_edit(chain["stats"], tmp_path / "many.csv", "n", "1000000000")
    for argv, expect in (
        (["--loops", "1000000000"], "at most 1000 loops"),
        (["--truth", slow], "the limit is 100 h (MAX_RECORDING_H)"),
        (["--truth", slowish], "the limit is 1 h per leg (MAX_LEG_S)"),
        (["--truth", many], "at most 1000 (MAX_LOOPS)"),
    ):
        r = jou(["simulate", "uncertainty", *argv, "--out", tmp_path / "sim"], timeout=120)
        one_error(r.returncode, r.stderr, expect)
    assert not (tmp_path / "sim").exists() and not temporaries(tmp_path)


@pytest.mark.parametrize("device", ["/dev/zero", "/dev/urandom", "fifo"])
def test_a_device_is_refused_not_read_forever(chain, tmp_path, device):
    """Failed before: /dev/zero as a CSV or a bag (named *.bag) was read until memory ran out; a
    FIFO blocked forever."""
    if device == "fifo":
        src = tmp_path / "pipe"
        os.mkfifo(src)
    else:
        src = Path(device)
    (tmp_path / "dev.bag").symlink_to(src)
    (tmp_path / "dev.csv").symlink_to(src)
    (tmp_path / "dev.baglist").write_text('LEFT "dev"\ndev.bag 1\n')
    for argv in (["fit", tmp_path / "dev.csv", "--out", tmp_path / "m.yaml"],
                 ["stats", tmp_path / "dev.csv", "--out", tmp_path / "s.csv"],
                 ["tum", tmp_path / "dev.bag", "--out", tmp_path / "tum"],
                 ["extract", tmp_path / "dev.baglist", "--salvage", "--out", tmp_path / "l.csv"]):  # fmt: skip
        r = jou(argv, timeout=120)
        one_error(r.returncode, r.stderr, "not a regular file")
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "pipe") == ["dev.bag", "dev.baglist", "dev.csv"]


# --- 5. an input is never overwritten -------------------------------------------------------


def test_an_output_that_is_an_input_is_refused(chain, tmp_path, capsys):
    """Failed before: 'jou fit S --out S', 'jou stats L --out L', 'jou apply M B --out B' … replaced
    their input."""
    case = tmp_path / "case"
    shutil.copytree(chain["root"], case, ignore=shutil.ignore_patterns("sim"))
    shutil.copytree(chain["sim"], case / "sim", ignore=shutil.ignore_patterns("vtheta*"))
    os.link(case / "STATS.csv", case / "hard.csv")
    (case / "soft.csv").symlink_to(case / "STATS.csv")
    (case / "x.removed.csv").write_bytes((case / "LEGS.csv").read_bytes())
    bag = case / "sim" / "straight_1.bag"
    before = snapshot(case)
    for argv in (
        ["fit", case / "STATS.csv", "--out", case / "STATS.csv"],
        ["fit", case / "STATS.csv", "--out", case / "hard.csv"],
        ["fit", case / "soft.csv", "--out", case / "STATS.csv"],
        ["stats", case / "LEGS.csv", "--out", case / "LEGS.csv"],
        ["stats", case / "x.removed.csv", "--out", case / "x.csv"],
        ["apply", case / "MODEL.yaml", bag, "--out", bag],
        ["apply", case / "MODEL.yaml", bag, "--out", case / "MODEL.yaml"],
        ["extract", case / "sim" / "straight.baglist", "--out", bag],
        ["extract", case / "sim" / "straight.baglist", "--out", case / "sim" / "straight.baglist"],
        ["rosparam", case / "MODEL.yaml", "--out", case / "MODEL.yaml"],
        ["simulate", "uncertainty", "--truth", case / "sim" / "truth.csv", "--loops", "1", "--out", case / "sim"],
    ):
        code, _, err = run(argv, capsys)
        one_error(code, err, "is also an input")
    assert snapshot(case) == before


# --- 6. byte-order marks, newlines in paths ---------------------------------------------------


def test_a_byte_order_mark_is_accepted(chain, tmp_path, capsys):
    """Failed before: the baglist's first line '\\ufeffLEFT' was not LEFT; a STATS.csv header
    column '\\ufefftrajectory' was missing."""
    bom = b"\xef\xbb\xbf"
    bl = chain["sim"] / "bom.baglist"
    bl.write_bytes(bom + chain["baglist"].read_bytes())
    try:
        assert run(["extract", bl, "--out", tmp_path / "LEGS.csv"], capsys)[0] == 0
    finally:
        bl.unlink()
    assert run(["extract", chain["baglist"], "--out", tmp_path / "LEGS0.csv"], capsys)[0] == 0
    a, b = read_legs(tmp_path / "LEGS.csv"), read_legs(tmp_path / "LEGS0.csv")
    pd.testing.assert_frame_equal(a.drop(columns="baglist"), b.drop(columns="baglist"))
    (tmp_path / "S.csv").write_bytes(bom + chain["stats"].read_bytes())
    (tmp_path / "L.csv").write_bytes(bom + chain["legs"].read_bytes())
    assert run(["fit", tmp_path / "S.csv", "--out", tmp_path / "M.yaml"], capsys)[0] == 0
    assert run(["stats", tmp_path / "L.csv", "--out", tmp_path / "S2.csv"], capsys)[0] == 0
    assert (tmp_path / "M.yaml").read_text().split("\n", 1)[1] == chain["model"].read_text().split("\n", 1)[1]
    assert [g.e_y for g in read_stats(tmp_path / "S2.csv")] == [g.e_y for g in read_stats(chain["stats"])]


def test_a_path_with_a_newline_gives_one_error_line(tmp_path, capsys):
    odd = tmp_path / "two\nlines"
    odd.mkdir()
    (odd / "afile").write_text("")
    for argv in (["fit", odd / "nope.csv", "--out", tmp_path / "m.yaml"],
                 ["fit", PUBLISHED_STATISTICS, "--out", odd / "afile" / "x\ry"],
                 ["extract", odd / "a\u2028b.baglist", "--out", tmp_path / "l.csv"]):  # fmt: skip
        code, _, err = run(argv, capsys)
        line = one_error(code, err)
        assert "two\\nlines" in line
    code, _, err = run(["fit", PUBLISHED_STATISTICS, "--out", odd / "x\ny.yaml"], capsys)
    assert code == 0 and (odd / "x\ny.yaml").exists(), err  # a valid name is written
