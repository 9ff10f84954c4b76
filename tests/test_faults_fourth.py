"""Bad input, fourth wave (issue 32): damaged model files, doubtful statistics, an absurd simulation
truth, a TUM reference out of time order and absurd navX clocks. Each case ends in a correct result
or in exit status 1 with one line ``jou: error: <where>: <what>`` and nothing written.

Oracles: the thesis's published files (data/thesis) edited one value at a time; the recordings of
tests/synth_robot.py, whose legs are known, against the same recording's TUM file sorted; the
synthetic TurtleBot trial of tests/test_importers.py.
"""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).parent))
import synth_robot as S  # noqa: E402
from _cli import one_error, run  # noqa: E402
from jou_lib.errors import JouError  # noqa: E402
from jou_lib.io.formats import read_any_model, read_stats, read_tum, write_physical_model, write_tum  # noqa: E402
from jou_lib.io.setup import setup_from_dict  # noqa: E402
from jou_lib.models.physical import PhysicsParams  # noqa: E402
from jou_lib.pipeline.extract import extract_legs  # noqa: E402
from jou_lib.studies.published import PUBLISHED_MODEL, PUBLISHED_STATISTICS  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
JACKAL = ROOT / "data" / "setups" / "jackal_thesis.yaml"


@pytest.fixture(autouse=True)
def _warnings_are_errors():
    """A raw numpy warning (an overflow, an invalid cast) fails the test."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


def _edit(src: Path, dst: Path, old: str, new: str) -> Path:
    text = Path(src).read_text(encoding="utf-8")
    assert old in text, old
    dst.write_text(text.replace(old, new, 1), encoding="utf-8")
    return dst


# --- 1. a damaged MODEL.yaml or physical model ---------------------------------------------------

_EX = "e_x: [-1.4798, -0.0983, 0.0512]"  # the forward side's first row of coefficients
_HUGE = "1" + "0" * 400  # an integer beyond the largest double (about 1.8e308)


@pytest.mark.parametrize(
    ("old", "new", "expect"),
    [
        ("d0: 3.0", f"d0: {_HUGE}", "d0: too large for a double"),  # failed before: OverflowError, a traceback
        (_EX, f"e_x: [{_HUGE}, -0.0983, 0.0512]", "forward.coefficients.e_x: too large for a double"),
        ("vtheta: [0.0, 0.1, 0.2, -0.2]", f"vtheta: [0.0, 0.1, 0.2, -{_HUGE}]", "forward.vtheta: too large for a double"),
        ("e_x: 24.128e-6", "e_x: -24.128e-6", "forward.residuals.e_x: a sum of squares must be >= 0"),  # failed before: written
        # refused before as well (kept here: the list)
        (_EX, "e_x: [true, -0.0983, 0.0512]", "forward.coefficients.e_x: expected a number, got True"),
        (_EX, "e_x: [.inf, -0.0983, 0.0512]", "forward.coefficients.e_x: value is not finite"),
        (_EX, "e_x: [-1.4798, -0.0983]", "forward.coefficients.e_x: expected a list [a, b, c]"),
        ("d0: 3.0", "d0: 1e400", "d0: value is not finite"),
    ],
)
def test_a_damaged_model_yaml_is_refused_naming_the_key(tmp_path, capsys, old, new, expect):
    model = _edit(PUBLISHED_MODEL, tmp_path / "m.yaml", old, new)
    for argv in (["rosparam", model, "--out", tmp_path / "p.yaml"],
                 ["rosparam", model, "--for", "diff_drive_controller", "--out", tmp_path / "p.yaml"],
                 ["apply", model, tmp_path / "none.bag", "--out", tmp_path / "p.yaml"]):  # fmt: skip
        one_error(*run(argv, capsys)[::2], "m.yaml: ", expect)
        assert not (tmp_path / "p.yaml").exists()


def test_the_published_model_still_reads(tmp_path, capsys):
    """The checks refuse no file of the thesis's kind: the published model and a fitted one."""
    code, _, err = run(["rosparam", PUBLISHED_MODEL, "--out", tmp_path / "p.yaml"], capsys)
    assert code == 0, err
    code, _, err = run(["fit", PUBLISHED_STATISTICS, "--out", tmp_path / "m.yaml"], capsys)
    assert code == 0, err
    assert read_any_model(tmp_path / "m.yaml").forward.residuals.min() >= 0


@pytest.mark.parametrize(
    ("key", "value", "expect"),
    [
        ("scale", _HUGE, "scale: too large for a double"),  # failed before: a traceback
        ("lever_left", f"[-0.1, {_HUGE}]", "lever_left: too large for a double"),
        ("scale", "-1.0", "scale: must be > -1"),  # failed before: a distance scale error of -100 % was written
        ("q_lat", "-1e-6", "q_lat: a variance must be >= 0"),  # refused before as well
    ],
)
def test_a_damaged_physical_model_is_refused_naming_the_key(tmp_path, capsys, key, value, expect):
    write_physical_model(PhysicsParams(), tmp_path / "phys.yaml")
    text = (tmp_path / "phys.yaml").read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith(f"{key}:"))
    bad = _edit(tmp_path / "phys.yaml", tmp_path / "p.yaml", line, f"{key}: {value}")
    one_error(*run(["rosparam", bad, "--out", tmp_path / "o.yaml"], capsys)[::2], "p.yaml: ", expect)
    assert not (tmp_path / "o.yaml").exists()


def test_a_setup_number_beyond_a_double_is_refused_naming_the_key(tmp_path, capsys):
    """The setup's own reader had the same hole (failed before: OverflowError, a traceback)."""
    setup = _edit(JACKAL, tmp_path / "lab.yaml", "length: 3.0", f"length: {_HUGE}")
    one_error(*run(["fit", PUBLISHED_STATISTICS, "--setup", setup, "--out", tmp_path / "m.yaml"], capsys)[::2],
              "lab.yaml: legs.length", "too large for a double")  # fmt: skip
    assert not (tmp_path / "m.yaml").exists()


# --- 2. jou fit on doubtful statistics ----------------------------------------------------------


def _stats_with(tmp_path: Path, name: str, edit) -> Path:
    """The published statistics with ``edit(fields, header)`` applied to every data row."""
    lines = Path(PUBLISHED_STATISTICS).read_text(encoding="utf-8").splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("trajectory,"))
    header = lines[k].split(",")
    out = lines[: k + 1]
    for ln in lines[k + 1 :]:
        f = ln.split(",")
        edit(f, header)
        out.append(",".join(f))
    path = tmp_path / name
    path.write_text("\n".join(out) + "\n", encoding="utf-8")
    return path


def test_fit_refuses_groups_that_do_not_move(tmp_path, capsys):
    """Failed before: with every forward group at vx = 0 (a turn on the spot, or a robot standing)
    the forward side was fitted and written, a model per d0 = 3 m of legs that drive no distance."""

    def standstill(f, h):
        if float(f[h.index("vx")]) > 0:
            f[h.index("vx")] = "0"

    stats = _stats_with(tmp_path, "still.csv", standstill)
    assert sum(g.vx == 0 for g in read_stats(stats)) == 7
    line = one_error(*run(["fit", stats, "--out", tmp_path / "m.yaml"], capsys)[::2],
                     "still.csv: ", "forward (vx >= 0)", "'straight' (vx 0, vtheta 0, imu_ok true)", "vx = 0")  # fmt: skip
    assert "leave" in line
    # the physical model: failed before with a traceback (scipy: residuals not finite) and raw warnings
    one_error(*run(["fit", stats, "--model", "physical", "--out", tmp_path / "m.yaml"], capsys)[::2],
              "still.csv: ", "'straight' (vx 0, vtheta 0, imu_ok true)", "vx = 0")  # fmt: skip
    assert not (tmp_path / "m.yaml").exists()


def test_fit_names_one_group_that_does_not_move_among_others(tmp_path, capsys):
    """One group at vx = 0 among groups at 0.5 m/s: named (before, the refusal spoke of two speeds and
    proposed the curvature model, which refuses vx = 0 in turn)."""

    def one_still(f, h):
        if f[0] == "vtheta_+0.2" and float(f[h.index("vx")]) > 0:
            f[h.index("vx")] = "0"

    stats = _stats_with(tmp_path, "one.csv", one_still)
    for variable in ("vtheta", "curvature"):
        one_error(*run(["fit", stats, "--variable", variable, "--out", tmp_path / "m.yaml"], capsys)[::2],
                  "one.csv: ", "'vtheta_+0.2' (vx 0, vtheta 0.2, imu_ok true)", "vx = 0")  # fmt: skip
    assert not (tmp_path / "m.yaml").exists()


def test_fit_counts_groups_titled_with_a_hash_and_says_what_it_leaves_out(tmp_path, capsys):
    """Rows titled '#…' are groups (comments are only the lines before the header); the groups left
    out (imu_ok = false) are counted in the summary and in the model's comment."""
    stats = _stats_with(tmp_path, "hash.csv", lambda f, h: f.__setitem__(0, "#" + f[0]))
    code, out, err = run(["fit", stats, "--out", tmp_path / "m.yaml"], capsys)
    assert code == 0 and err == "", err
    assert "8 IMU-initialised groups of 14" in out
    assert "8 of 14 groups (those with imu_ok = true)" in (tmp_path / "m.yaml").read_text()


# --- 3. jou simulate with an absurd truth -------------------------------------------------------


@pytest.mark.parametrize(
    ("column", "value", "expect"),
    [
        ("e_x", "1e300", "e_x = 1e+300 m"),  # failed before: the bags were written
        ("e_theta", "7.0", "e_theta = 7 rad"),
        ("c_yy", "1e300", "c_yy = 1e+300"),
    ],
)
def test_simulate_refuses_an_absurd_truth_before_writing(tmp_path, capsys, column, value, expect):
    rows = iter(range(100))

    def first_row(f, h):
        if next(rows) == 0:
            f[h.index(column)] = value

    truth = _stats_with(tmp_path, "truth.csv", first_row)
    line = one_error(*run(["simulate", "uncertainty", "--truth", truth, "--loops", "1", "--out", tmp_path / "sim"], capsys)[::2],
                     "truth.csv: trajectory 'straight' (vx 0.5, vtheta 0, imu_ok true)", expect)  # fmt: skip
    assert "MAX_TRUTH" in line
    assert not (tmp_path / "sim").exists()


def _constant_model(e_x: str) -> str:
    """A MODEL.yaml whose error per 3 m leg does not depend on vθ: mean (e_x, 0, 0), Σ 1e-5·I."""
    rows = {k: "[0.0, 0.0, 0.0]" for k in ("e_y", "e_theta", "c_xy", "c_xtheta", "c_ytheta")}
    rows |= {"e_x": f"[0.0, 0.0, {e_x}]"} | {k: "[0.0, 0.0, 1.0e-5]" for k in ("c_xx", "c_yy", "c_thetatheta")}
    side = "  coefficients:\n" + "".join(f"    {k}: {v}\n" for k, v in rows.items())
    return f"d0: 3.0\nforward:\n{side}backward:\n{side}"


def test_simulate_refuses_an_absurd_model_truth_before_writing(tmp_path, capsys):
    (tmp_path / "ok.yaml").write_text(_constant_model("0.05"))
    code, _, err = run(["simulate", "uncertainty", "--truth", tmp_path / "ok.yaml", "--loops", "1", "--out", tmp_path / "ok"], capsys)
    assert code == 0, err  # the bound refuses no truth of an odometry's size
    truth = tmp_path / "truth.yaml"
    truth.write_text(_constant_model("1e300"))
    one_error(*run(["simulate", "uncertainty", "--truth", truth, "--loops", "1", "--out", tmp_path / "sim"], capsys)[::2],
              "truth.yaml: trajectory 'straight' (vx 0.5, vtheta 0)", "e_x = 1e+300 m")  # fmt: skip
    assert not (tmp_path / "sim").exists()


# --- 4. a TUM reference out of time order --------------------------------------------------------

BODY = (0.05, -0.02, 0.8)


@pytest.fixture(scope="module")
def tum_rec(tmp_path_factory):
    """A synthetic run (tests/synth_robot.py) and its reference as a TUM file in time order."""
    rec = S.record(S.straight_run(0.2, 3.0, still_s=2.0), jitter_m=2e-4, jitter_rad=1e-3, body=BODY, seed=4)
    m = rec.mocap
    root = tmp_path_factory.mktemp("tum")
    write_tum(root / "sorted.tum", m["stamp_ns"], np.column_stack([m["x"], m["y"], 2 * np.arctan2(m["qz"], m["qw"])]))
    return rec, root


def _tum_legs(rec, folder: Path, tum_lines: list[str], clock="auto"):
    folder.mkdir()
    (folder / "f.tum").write_text("\n".join(tum_lines) + "\n")
    setup = setup_from_dict(S.pose_setup(body_in_base=list(BODY), clock_offset=clock, clock_rate=1.0, topic=None,
                                         file="{stem}.tum"), "t.yaml")  # fmt: skip
    return extract_legs(rec.write(folder / "f.bag"), setup=setup)


def _halves_swapped(lines: list[str]) -> list[str]:
    head, body = lines[:1], lines[1:]
    k = len(body) // 2
    return head + body[k:] + body[:k]


@pytest.mark.parametrize("clock", ["auto", 0.0])
def test_the_order_of_a_tum_files_lines_does_not_change_the_legs(tum_rec, tmp_path, clock):
    """Failed before: the second half of the file first read as a clock step; each part was aligned
    on its own and the legs differed by 0.1 mm (clock_offset: auto), or the file was refused (a
    stated offset)."""
    rec, root = tum_rec
    lines = (root / "sorted.tum").read_text().splitlines()
    ref = _tum_legs(rec, tmp_path / "sorted", lines, clock)
    legs = _tum_legs(rec, tmp_path / "swapped", _halves_swapped(lines), clock)
    np.testing.assert_array_equal(legs["t_start_ns"], ref["t_start_ns"])
    np.testing.assert_array_equal(legs[["e_x", "e_y", "e_theta"]].to_numpy(), ref[["e_x", "e_y", "e_theta"]].to_numpy())
    assert not any("step back" in n for n in legs.attrs["notes"])


def test_read_tum_sorts_stably_and_says_so(tum_rec, tmp_path):
    rec, root = tum_rec
    lines = (root / "sorted.tum").read_text().splitlines()
    t0, p0 = read_tum(root / "sorted.tum")
    notes: list[str] = []
    read_tum(root / "sorted.tum", notes=notes)
    assert notes == []  # a file in time order: nothing said
    (tmp_path / "s.tum").write_text("\n".join(_halves_swapped(lines)) + "\n")
    t, pose = read_tum(tmp_path / "s.tum", notes=notes)
    np.testing.assert_array_equal(t, t0)
    np.testing.assert_array_equal(pose, p0)
    n = len(lines) - 1  # poses; the swapped file: the header, poses n//2 + 1 … n, then 1 … n//2
    first_back = 1 + (n - n // 2) + 1  # the file's line of pose 1
    assert len(notes) == 1 and f"s.tum:{first_back}: 1 line(s) stamped before" in notes[0] and "sorted by stamp" in notes[0], notes
    # a repeated stamp: both lines kept, in the file's order (the legs keep the first, and say so)
    dup = lines[:1] + lines[1:] + [lines[5].replace(lines[5].split()[1], "99.0", 1)]
    (tmp_path / "d.tum").write_text("\n".join(dup) + "\n")
    t, pose = read_tum(tmp_path / "d.tum")
    assert t[4] == t[5] and pose[4, 0] == p0[4, 0] and pose[5, 0] == 99.0


def test_a_stamp_repeated_out_of_place_is_counted_once(tum_rec, tmp_path):
    """A line repeated at the end of the file (a log appended twice): the first sample is kept, as for
    a repeat in a bag; the legs are the sorted file's (failed before: read as a clock step)."""
    rec, root = tum_rec
    lines = (root / "sorted.tum").read_text().splitlines()
    ref = _tum_legs(rec, tmp_path / "sorted", lines)
    legs = _tum_legs(rec, tmp_path / "dup", lines + lines[700:702])
    assert "2 repeated reference stamp(s) counted once" in "\n".join(legs.attrs["notes"])
    np.testing.assert_array_equal(legs["t_start_ns"], ref["t_start_ns"])
    np.testing.assert_array_equal(legs[["e_x", "e_y", "e_theta"]].to_numpy(), ref[["e_x", "e_y", "e_theta"]].to_numpy())


def test_the_legs_say_that_the_tum_file_was_sorted(tum_rec, tmp_path):
    rec, root = tum_rec
    lines = (root / "sorted.tum").read_text().splitlines()
    legs = _tum_legs(rec, tmp_path / "swapped", _halves_swapped(lines))
    assert any("sorted by stamp" in n for n in legs.attrs["notes"]), legs.attrs["notes"]


# --- 6. absurd navX and FPGA times in a TurtleBot import -------------------------------------------


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    from test_importers import _write_trial

    d = tmp_path_factory.mktemp("phil") / "trial_0"
    _write_trial(d)
    return d


def _trial_with(trial: Path, tmp_path: Path, column: str, value: str, row: int) -> tuple[Path, Path]:
    c = tmp_path / "trial"
    shutil.copytree(trial, c)
    f = c / "rio-data-263.255.csv"
    lines = f.read_text().splitlines()
    head = lines[0].split(",")
    fields = lines[row].split(",")
    fields[head.index(column)] = value
    lines[row] = ",".join(fields)
    f.write_text("\n".join(lines) + "\n")
    return c, f


@pytest.mark.parametrize(
    ("column", "value", "row", "expect"),
    [
        ("fpga time", "1e300", 500, "fpga time 1e+300 s"),  # failed before: the bag was written
        ("fpga time", "1e300", -1, "fpga time 1e+300 s"),  # the last row: an infinite int64 cast before
        ("fpga time", "-5", 1, "fpga time -5 s"),  # the FPGA clock counts from the RoboRIO's boot
        ("navx time", "1e300", 500, "navx time 1e+300 ms"),
    ],
)
def test_an_absurd_navx_or_fpga_time_is_refused_naming_the_line(trial, tmp_path, capsys, column, value, row, expect):
    c, f = _trial_with(trial, tmp_path, column, value, row)
    line_no = row if row > 0 else len(f.read_text().splitlines())
    line_no = line_no + 1 if row > 0 else line_no
    out = tmp_path / "x.bag"
    one_error(*run(["import", "turtlebot", c, "--out", out, "--setup-out", tmp_path / "x.yaml"], capsys)[::2],
              f"rio-data-263.255.csv:{line_no}: ", expect)  # fmt: skip
    assert not out.exists() and not (tmp_path / "x.yaml").exists()


def test_read_navx_csv_bounds_both_clocks(tmp_path):
    from jou_lib.importers.navx import read_navx_csv

    g = tmp_path / "rio-data-1.csv"
    head = "raw_accel_x,raw_accel_y,raw_accel_z,raw_gyro_x,raw_gyro_y,raw_gyro_z,yaw,fpga time,navx time"
    ok = f"{head}\n0,0,1,0,0,90,10,1.000,10\n0,0,1,0,0,45,20,1.020,30\n"
    g.write_text(ok)
    assert len(read_navx_csv(g)) == 2
    big = 2**32  # the largest FPGA uptime (s) and navX stamp (ms) taken as a clock
    for row, col in (("0,0,1,0,0,45,20,{},30", "fpga time"), ("0,0,1,0,0,45,20,1.020,{}", "navx time")):
        g.write_text(f"{head}\n0,0,1,0,0,90,10,1.000,10\n{row.format(big)}\n")
        with pytest.raises(JouError, match=f"{col} {big} ") as ei:
            read_navx_csv(g)
        assert ei.value.where == f"{g}:3"


# --- 5 and 7 (jou_lib/pipeline/): how to reproduce them -------------------------------------------


def _jou(argv, **kw) -> subprocess.CompletedProcess:
    """``python -m jou_lib ARGV`` in a child process: its stderr as a user sees it (warnings included)."""
    return subprocess.run([sys.executable, "-m", "jou_lib", *map(str, argv)], capture_output=True, text=True, timeout=300, **kw)


def test_a_robot_turning_on_the_spot_gets_no_raw_warning(tmp_path):
    """The clock search on a robot that only turns on the spot (its body at the rotation centre, no
    jitter: the reference's speed is constant): the signal's scale was fitted by np.polyfit, whose
    RankWarning ('Polyfit may be poorly conditioned', two lines with the source line) came before
    the one-line error."""
    rec = S.record(S.Drive(((0.0, 0.0, 2.0), (0.0, 0.6, 20.0), (0.0, -0.6, 20.0), (0.0, 0.0, 2.0))), seed=1)
    bag = rec.write(tmp_path / "spin.bag")
    setup = tmp_path / "s.yaml"
    setup.write_text(yaml.safe_dump(S.pose_setup(body_in_base=[0.0, 0.0, 0.0], clock_offset="auto", clock_rate=1.0)))
    r = _jou(["extract", bag, "--setup", setup, "--out", tmp_path / "L.csv"])
    one_error(r.returncode, r.stderr, "spin.bag")


_PAUSED_SUBMIT = """
import os, sys, time
import concurrent.futures.process as cfp
orig = cfp.ProcessPoolExecutor.submit
def paused(self, *a, **k):
    if not os.path.exists({marker!r}):
        open({marker!r}, "w").write(str(os.getpid()))
        time.sleep(1.0)
    return orig(self, *a, **k)
cfp.ProcessPoolExecutor.submit = paused
from jou_lib.cli import main
sys.exit(main({argv!r}))
"""


def test_a_sigterm_while_the_pool_forks_its_workers_ends_the_command(tmp_path):
    """Issue 32 item 7, the window tests/test_faults_workers.py does not pause in: the parent inside
    ProcessPoolExecutor.submit, where it forks the workers with the signals blocked. Not reproduced
    as lost on this version (exit 143, nothing written): kept so that the window stays covered."""
    drive = S.Drive(((0.0, 0.0, 1.0), (0.2, 0.0, 8.0), (0.0, 0.0, 1.0)))
    rec = S.record(drive, jitter_m=3e-4, seed=2)
    bags = [rec.write(tmp_path / f"run{k}.bag") for k in range(2)]
    setup = tmp_path / "lab.yaml"
    setup.write_text(yaml.safe_dump({"name": "lab", "topics": {"odom_filtered": S.ODOM_TOPIC},
                                     "reference": {"kind": "pose", "topic": S.MOCAP_TOPIC, "body_in_base": [0, 0, 0], "clock_offset": 0},
                                     "legs": {"split": "distance", "length": 0.5},
                                     "groups": {"by": "measured", "vx_edges": [0.1, 0.3], "vtheta_edges": [-1, 1]}}))  # fmt: skip
    out, marker = tmp_path / "out" / "LEGS.csv", tmp_path / "paused"
    argv = ["extract", *map(str, bags), "--setup", str(setup), "--jobs", "2", "--out", str(out)]
    p = subprocess.Popen([sys.executable, "-c", _PAUSED_SUBMIT.format(marker=str(marker), argv=argv)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    for _ in range(3000):
        if marker.exists() or p.poll() is not None:
            break
        time.sleep(0.02)
    assert marker.exists(), p.communicate(timeout=60)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 128 + signal.SIGTERM, err
    assert err.strip().splitlines() == ["jou: error: jou extract: interrupted by SIGTERM; no partial or temporary file left"], err
    assert not out.exists()


_SIGNAL_IN_SUBMIT = """
import os, sys, time, signal
import concurrent.futures.process as cfp
import jou_lib.pipeline.extract as ex
real_task = ex._bag_legs
def slow(*a, **k):  # each bag takes 2 s in its worker: a batch left running outlives the command's end
    time.sleep(2.0)
    return real_task(*a, **k)
ex._bag_legs = slow
orig = cfp.ProcessPoolExecutor.submit
workers = []
def submit(self, *a, **k):
    f = orig(self, *a, **k)
    if not workers:  # the first bag submitted, the workers forked: a SIGTERM now waits (blocked) until
        workers.extend(self._processes)  # the pool is ready, and comes when the runner unblocks it
        os.kill(os.getpid(), signal.SIGTERM)
    return f
cfp.ProcessPoolExecutor.submit = submit
from jou_lib.cli import main
rc = main({argv!r})
alive = [p for p in workers if os.path.exists(f"/proc/{{p}}") and open(f"/proc/{{p}}/stat").read().split()[2] != "Z"]
sys.stderr.write(f"workers alive when the command ended: {{alive}}\\n")
sys.exit(rc)
"""


def test_a_sigterm_that_comes_as_the_pool_is_ready_ends_its_workers(tmp_path):
    """Issue 32 item 7: a SIGTERM held back while the pool forks its workers comes when the runner
    unblocks it, before it enters the block that ends the workers on a signal. The command printed
    its one line and exit 143, but the workers went on reading every bag (here 6 × 2 s) while the
    interpreter waited for them at exit: the command ran on after it said it was interrupted."""
    sim = ROOT / "data" / "sim" / "uncertainty"
    out = tmp_path / "L.csv"
    argv = ["extract", str(sim / "straight.baglist"), str(sim / "vtheta_+0.1.baglist"), "--jobs", "2", "--out", str(out)]
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-c", _SIGNAL_IN_SUBMIT.format(argv=argv)], capture_output=True, text=True, timeout=120)
    took = time.monotonic() - t0
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 128 + signal.SIGTERM, p.stderr
    assert lines == ["jou: error: jou extract: interrupted by SIGTERM; no partial or temporary file left",
                     "workers alive when the command ended: []"], p.stderr  # fmt: skip
    assert not out.exists()
    assert took < 6 * 2.0 / 2, f"the command took {took:.1f} s: its workers read the bags after the signal"
