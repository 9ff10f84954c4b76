"""One clock for both recordings (``session.one_clock``), and a session that goes on without a bag it
refuses, against synthetic robots with a known latency (tests/synth_robot.py).

Where the reference and the odometry are stamped by one clock the latency between them is one number
for every bag of a session: each bag's offset is estimated alone, pooled (precision-weighted, each
bag tested against the others) and used by every bag; a bag whose motion fixes no offset (a steady
circle, its odometry recorded only once the robot circles) takes the session's. Without the key that
bag cannot be aligned at all: it is refused and left out, named in one line, and the rest of the
session goes on; only when every bag is refused is the batch refused."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

import synth_robot as S
from _cli import one_error, run
from jou_lib.io.setup import setup_from_dict
from jou_lib.pipeline.alignment import align_session
from jou_lib.pipeline.extract import extract_legs
from jou_lib.pipeline.recording import read_recording

BODY = (0.04, -0.01, 0.3)
LATENCY_NS = 70_000_000  # the reference's stamps run 70 ms ahead: the offset that puts them on the odometry's is −0.07 s
STEADY = S.Drive(((0.1, 0.25, 40.0),))  # a circle at one speed; its odometry only from 1 s to 39 s: no start, no stop


def _record(kind: str, seed: int, latency_ns: int = LATENCY_NS):
    drive = S.calibration_run(0.1, 0.4) if kind == "cal" else STEADY
    span = (0.0, drive.duration) if kind == "cal" else (1.0, drive.duration - 1.0)
    return S.record(drive, jitter_m=5e-4, jitter_rad=2e-3, rate=1.0, ref_epoch_ns=S.T0 + latency_ns, body=BODY,
                    mocap_span=(0.0, drive.duration), odom_span=span, seed=seed)  # fmt: skip


def _doc(**session) -> dict:
    doc = S.pose_setup(clock_rate=1.0, clock_search=1.0)
    doc["groups"] = {"by": "measured", "vx_edges": [-0.3, -0.05, 0.05, 0.3], "vtheta_edges": [-1.0, -0.1, 0.1, 1.0]}
    doc["session"] = {"by": "pattern", "pattern": "^(lab)_", **session}
    return doc


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    d = tmp_path_factory.mktemp("oneclock")
    recs = {"lab_cal1.bag": _record("cal", 1), "lab_cal2.bag": _record("cal", 2), "lab_steady.bag": _record("steady", 3),
            "lab_late.bag": _record("cal", 4, latency_ns=LATENCY_NS + 30_000_000), "lab_steady2.bag": _record("steady", 5)}  # fmt: skip
    for name, rec in recs.items():
        rec.write(d / name)
    return d, recs


def _aligned(d, names, doc):
    setup = setup_from_dict(doc, "lab.yaml")
    found, notes = align_session({n: read_recording(d / n, setup).streams for n in names}, setup, "lab")
    return found, "\n".join(notes)


def test_one_clock_one_latency_for_every_bag_and_the_steady_circle_takes_it(lab):
    d, recs = lab
    names = ["lab_cal1.bag", "lab_cal2.bag", "lab_steady.bag"]
    found, notes = _aligned(d, names, _doc(one_clock=True))
    assert "session lab (3 bags): one clock (session.one_clock): latency" in notes
    assert "lab_steady.bag: its own motion does not fix the clock offset" in notes and "it takes the session's" in notes
    assert "differs from the other bags'" not in notes  # one latency: no bag is named
    clocks = [c for n in names for c in found[n].clocks]
    offsets = {c.offset_ns for c in clocks}
    assert len(offsets) == 1 and {c.rate for c in clocks} == {1.0}  # every bag at the pooled offset
    (off,) = offsets
    sd = clocks[0].offset_precision_s
    truth = recs["lab_cal1.bag"].offset_at_anchor_ns  # −70 ms, the same for every bag (rate 1; float ns: ±256 ns)
    assert truth == pytest.approx(-LATENCY_NS, abs=1e3) and abs(off - truth) * 1e-9 < 3 * sd, (off, truth, sd)
    # the pooled precision is the two calibration runs' together: finer than either alone (about 1/√2)
    own = [c.offset_precision_s for n in ("lab_cal1.bag", "lab_cal2.bag") for c in found[n].clocks]
    assert sd < min(own) or np.isclose(sd, min(own)), (sd, own)
    # and the steady circle's legs against its truth, at the session's latency and body
    legs = extract_legs([d / n for n in names], setup=setup_from_dict(_doc(one_clock=True), "lab.yaml"))
    steady = legs[legs.bag == "lab_steady.bag"]
    assert len(steady) >= 5
    rec = recs["lab_steady.bag"]
    dev = np.array([[r.e_x, r.e_y, r.e_theta] - rec.leg_truth(r.t_start_ns, r.t_end_ns)["e"] for r in steady.itertuples()])
    assert np.max(np.abs(dev[:, :2])) < 3e-3 and np.sqrt(np.mean(dev[:, 2] ** 2)) < 4e-3


def test_a_bag_with_another_latency_is_named(lab):
    """lab_late.bag's reference runs 30 ms further ahead: it is named with that size, the most
    disagreeing; with three bags each is tested against the other two, which hold the late one, so the
    two on time are named too (by less). Estimated alone, the others agree and the latency is theirs."""
    import re

    d, recs = lab
    _, notes = _aligned(d, ["lab_cal1.bag", "lab_cal2.bag", "lab_late.bag"], _doc(one_clock=True))
    named = {m[1]: (float(m[2]), float(m[3])) for m in
             re.finditer(r"(lab_\w+\.bag): its own clock offset differs from the other bags' by ([-+\d.]+) ms \(([-+\d.]+) σ", notes)}
    assert "lab_late.bag" in named, notes
    assert named["lab_late.bag"][0] == pytest.approx(-30.0, abs=5.0)  # ms: its offset is 30 ms more negative
    assert max(named, key=lambda b: abs(named[b][1])) == "lab_late.bag"
    found, notes = _aligned(d, ["lab_cal1.bag", "lab_cal2.bag", "lab_late.bag"], _doc(one_clock=True, alone=["lab_late.bag"]))
    assert "differs from the other bags'" not in notes and "lab_late.bag: estimated alone (session.alone)" in notes
    late, cal = found["lab_late.bag"].clocks[0], found["lab_cal1.bag"].clocks[0]
    assert abs(late.offset_ns - recs["lab_late.bag"].offset_at_anchor_ns) * 1e-9 < 3 * late.offset_precision_s
    assert abs(cal.offset_ns - recs["lab_cal1.bag"].offset_at_anchor_ns) * 1e-9 < 3 * cal.offset_precision_s


def test_without_one_clock_a_bag_that_cannot_be_aligned_is_left_out_and_the_session_goes_on(lab, tmp_path, capsys):
    d, recs = lab
    s = tmp_path / "lab.yaml"
    s.write_text(yaml.safe_dump(_doc()))  # the body pooled (auto), each bag its own offset
    code, _, err = run(["extract", d / "lab_cal1.bag", d / "lab_cal2.bag", d / "lab_steady.bag", "--setup", s, "--out",
                        tmp_path / "L.csv"], capsys)  # fmt: skip
    assert code == 0, err
    refused = [ln for ln in err.splitlines() if "lab_steady.bag" in ln]
    assert len(refused) == 1 and "refused, left out" in refused[0] and "no motion to align the clocks on" in refused[0], err
    legs = extract_legs([d / "lab_cal1.bag", d / "lab_cal2.bag", d / "lab_steady.bag"], setup=setup_from_dict(_doc(), "lab.yaml"))
    assert set(legs.bag) == {"lab_cal1.bag", "lab_cal2.bag"}


def test_at_a_session_rate_too(lab):
    """The rate pooled (``clock_rate: auto``): the steady circle refuses the session's rate and cannot be
    aligned alone: left out, the session goes on."""
    d, _ = lab
    doc = _doc()
    doc["reference"]["clock_rate"] = "auto"
    legs = extract_legs([d / "lab_cal1.bag", d / "lab_cal2.bag", d / "lab_steady.bag"], setup=setup_from_dict(doc, "lab.yaml"))
    assert set(legs.bag) == {"lab_cal1.bag", "lab_cal2.bag"}
    assert sum("lab_steady.bag: refused, left out" in n for n in legs.attrs["notes"]) == 1


def test_every_bag_refused_is_one_error(lab, tmp_path, capsys):
    d, _ = lab
    s = tmp_path / "lab.yaml"
    s.write_text(yaml.safe_dump(_doc()))
    code, _, err = run(["extract", d / "lab_steady.bag", d / "lab_steady2.bag", "--setup", s, "--out", tmp_path / "L.csv"], capsys)
    one_error(code, err, "lab_steady.bag", "no motion to align the clocks on")
    assert not (tmp_path / "L.csv").exists()


@pytest.mark.parametrize("change, text", [
    ({"session": {"one_clock": "yes"}}, "expected true or false"),
    ({"reference": {"clock_rate": "auto"}}, "clock_rate 1"),
    ({"reference": {"clock_offset": 0.0}}, "clock_offset: auto"),
])  # fmt: skip
def test_one_clock_with_what_contradicts_it_is_one_line(tmp_path, capsys, change, text):
    doc = _doc(one_clock=True)
    for part, keys in change.items():
        doc[part].update(keys)
    if doc["reference"]["clock_offset"] != "auto":
        del doc["reference"]["clock_search"]
    s = tmp_path / "lab.yaml"
    s.write_text(yaml.safe_dump(doc))
    one_error(*run(["extract", tmp_path, "--setup", s, "--out", tmp_path / "L.csv"], capsys)[::2], "lab.yaml: session.one_clock", text)


def test_each_bag_left_out_in_turn_the_latency_moves_by_what_the_note_says(lab):
    """What a held-out bag puts into its session's one latency: the note names the bag whose leaving out
    moves the pooled latency most, by how much — with lab_late.bag 30 ms off, that bag, by about a third
    of the 30 ms (three bags of about equal precision) — and the function behind it is the closed form
    (the precision-weighted mean of the others' minus the pooled)."""
    import re

    from jou_lib.pipeline.alignment import _left_out_in_turn

    rows = [("a", 1.0, 1.0), ("a", 3.0, 1.0), ("b", 2.0, 0.5), ("c", 10.0, 2.0)]
    w = np.array([1.0, 1.0, 4.0, 0.25])
    v = np.array([1.0, 3.0, 2.0, 10.0])
    pooled = float(w @ v / w.sum())
    want = {b: float(w[m] @ v[m] / w[m].sum()) - pooled for b, m in (("a", [2, 3]), ("b", [0, 1, 3]), ("c", [0, 1, 2]))}
    worst = max(want, key=lambda b: abs(want[b]))
    assert _left_out_in_turn(rows, pooled) == (worst, pytest.approx(want[worst]))
    assert _left_out_in_turn(rows[:2], pooled) is None  # one bag: nothing to leave out
    d, _ = lab
    _, notes = _aligned(d, ["lab_cal1.bag", "lab_cal2.bag", "lab_late.bag"], _doc(one_clock=True))
    m = re.search(r"latency with each bag left out in turn: at most ([-+\d.]+) ms from the pooled value \(without (\S+)\)", notes)
    assert m, notes
    assert m[2] == "lab_late.bag" and 5.0 < float(m[1]) < 20.0, m[0]  # without the late bag the latency rises toward the others'
