"""``reference: kind: position`` — a GNSS antenna (NavSatFix, NMEA GGA) or a prism (PointStamped) that
gives positions only, on synthetic robots whose truth is known (tests/synth_robot.py): the antenna
0.3 m ahead of the axle, RTK noise of 1.5 cm at 10 Hz, fixes dropped mid-run, a 70 ms read latency
(both streams stamped by the robot's clock). The legs against the truth, the heading reported only
where observed, the point and the clock recovered, stats/fit/calibrate on e_x, e_y where θ is
empty, and the one-line errors."""

from __future__ import annotations

import math
import numpy as np
import pandas as pd
import pytest

import synth_robot as sr
from _cli import one_error, run
from jou_lib.core.geodesy import Origin
from jou_lib.errors import JouError
from jou_lib.io.bags import write_bag
from jou_lib.io.formats.legs import read_legs
from jou_lib.io.setup import PositionReference, setup_from_dict
from jou_lib.pipeline.legs import E_THETA_MAX_SD_RAD, extract_bag_legs

ORIGIN = Origin(47.3, 8.5, 400.0)
LATENCY_NS = 70_000_000  # the fix is stamped when read: 70 ms after it was taken
POINT = (0.3, 0.0)  # the antenna in base_link (m)


def _drive(seed: int) -> sr.Drive:
    """Speeds and turns both ways that change every few seconds (the speed profile the clock aligns on)."""
    rng = np.random.default_rng(seed)
    segs = [(0.0, 0.0, 3.0)]
    for _ in range(24):
        segs.append((float(rng.choice([0.2, 0.35, 0.5])), float(rng.choice([0.0, 0.0, 0.3, -0.3, 0.15, -0.15])),
                     float(rng.uniform(3, 8))))  # fmt: skip
    return sr.Drive(tuple(segs + [(0.0, 0.0, 3.0)]), ramp_s=1.0)


def _recording(seed: int = 1, noise_m: float = 0.015, scale: float = 0.01, gain: float = 0.02) -> sr.Recording:
    return sr.record(_drive(seed), scale=scale, gain=gain, mocap_hz=10, jitter_m=noise_m, body=(*POINT, 0.0),
                     ref_epoch_ns=sr.T0 + LATENCY_NS, seed=seed)  # fmt: skip


def _navsat(rec: sr.Recording, drop: slice = slice(50, 60), sigma_m: float = 0.015) -> pd.DataFrame:
    """The reference's antenna positions as NavSatFix (through latitude and longitude), ``drop`` without a fix."""
    return sr.navsat_table(rec, tuple(ORIGIN), drop, sigma_m)


def _nmea(rec: sr.Recording, float_from: int | None = None) -> pd.DataFrame:
    return sr.nmea_table(rec, tuple(ORIGIN), latency_ns=LATENCY_NS, float_from=float_from)


def _setup(**reference) -> dict:
    doc = sr.pose_setup(kind="position", topic="/fix", clock_rate=1.0)
    doc["reference"].pop("body_in_base")
    doc["reference"]["point_in_base"] = "auto"
    doc["reference"].update(reference)
    doc["legs"]["length"] = 4.0
    return doc


def _write(tmp_path, rec: sr.Recording, name: str = "gnss.bag", fix=None, msgtype="sensor_msgs/msg/NavSatFix"):
    path = tmp_path / name
    write_bag(path, {sr.ODOM_TOPIC: ("nav_msgs/msg/Odometry", rec.odom), "/fix": (msgtype, _navsat(rec) if fix is None else fix)})
    return path


def _code_err(result: tuple[int, str, str]) -> tuple[int, str]:
    return result[0], result[2]


def _against_truth(rec: sr.Recording, legs: list[dict]) -> np.ndarray:
    """Per leg: measured − true (e_x, e_y, e_θ) and the stated 1σ of e_θ."""
    out = []
    for leg in legs:
        e = rec.leg_truth(leg["t_start_ns"], leg["t_end_ns"])["e"]
        out.append([leg["e_x"] - e[0], leg["e_y"] - e[1], leg["e_theta"] - e[2], leg["heading_sd"]])
    return np.array(out)


@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    """One noisy GNSS bag (1.5 cm RTK noise, fixes dropped, 70 ms latency) and its legs."""
    tmp = tmp_path_factory.mktemp("gnss")
    rec = _recording()
    path = _write(tmp, rec)
    setup = setup_from_dict(_setup(), "gnss.yaml")
    legs, skipped = extract_bag_legs(path, setup=setup)
    return rec, path, setup, legs, skipped


def test_setup_reads_the_position_kind() -> None:
    s = setup_from_dict(_setup(fix="float", max_sigma=0.05, origin=[47.3, 8.5, 400.0], heading_window=1.5), "g.yaml")
    ref = s.reference
    assert isinstance(ref, PositionReference) and ref.kind == "position"
    assert (ref.point_in_base, ref.fix, ref.max_sigma, ref.origin, ref.heading_window) == (None, "float", 0.05, (47.3, 8.5, 400.0), 1.5)
    assert setup_from_dict(_setup(point_in_base=[0.3, -0.1]), "g.yaml").reference.point_in_base == (0.3, -0.1)
    for key, value, says in (("fix", "dgps", "g.yaml: reference.fix"), ("origin", [95.0, 8.5, 0.0], "g.yaml: reference.origin"),
                             ("point_in_base", "front", "g.yaml: reference.point_in_base"),
                             ("body_in_base", [0, 0, 0], "g.yaml: reference.body_in_base")):  # fmt: skip
        with pytest.raises(JouError) as err:
            setup_from_dict(_setup(**{key: value}), "g.yaml")
        assert str(err.value).startswith(says), str(err.value)


def test_reintegrate_takes_out_a_known_shape_error() -> None:
    """The synthetic odometry (distance ×1.01, turning ×1.02 + 3 mrad/m) re-integrated with that error
    out has the true track's shape: its steps equal the truth's to the integration's accuracy."""
    from jou_lib.core.heading import reintegrate
    from jou_lib.core.geometry import se2, se2_inv

    rec = sr.record(_drive(4), scale=0.01, gain=0.02, drift=0.003)
    k = slice(None, None, 20)  # 50 Hz
    back = reintegrate(rec.odo[k], 0.01, 0.02, 0.003)
    truth = rec.base[k]
    assert np.allclose(reintegrate(rec.odo[k]), rec.odo[k])
    rel = lambda P: se2_inv(se2(*P[0])) @ se2(P[:, 0], P[:, 1], P[:, 2])  # noqa: E731  each pose in the first's frame
    err = rel(back)[:, :2, 2] - rel(truth)[:, :2, 2]
    raw = rel(rec.odo[k])[:, :2, 2] - rel(truth)[:, :2, 2]
    assert np.max(np.abs(err)) < 0.01 * np.max(np.abs(raw)) and np.max(np.abs(err)) < 5e-3


def test_exact_data_give_the_true_legs(tmp_path) -> None:
    """A consistency check of the geometry (no noise, an exact odometry): point, clock, legs and
    headings as the truth to a fraction of a millimetre."""
    rec = _recording(noise_m=0.0, scale=0.0, gain=0.0)
    path = _write(tmp_path, rec, fix=_navsat(rec, sigma_m=0.001))
    legs, _ = extract_bag_legs(path, setup=setup_from_dict(_setup(), "gnss.yaml"))
    d = _against_truth(rec, legs)
    assert len(legs) >= 8
    assert np.max(np.abs(d[:, :2])) < 5e-4 and np.max(np.abs(d[:, 2])) < 5e-4


def test_noisy_legs_match_the_truth_within_the_noise(noisy) -> None:
    """RTK noise σ = 1.5 cm at each end of a leg: e_x, e_y differ from the truth by about √2 σ per leg,
    with no bias beyond the standard error of the mean; e_θ, where reported, within a few of its stated 1σ."""
    rec, _, _, legs, skipped = noisy
    d = _against_truth(rec, legs)
    n = len(d)
    assert n >= 8
    sd_expected = math.sqrt(2) * 0.015
    for k in (0, 1):
        assert np.std(d[:, k]) < 2.0 * sd_expected
        assert abs(np.mean(d[:, k])) < 4.0 * sd_expected / math.sqrt(n) + 0.005  # + the point's and clock's share
    seen = np.isfinite(d[:, 2])
    assert seen.any()
    assert np.all(d[seen, 3] <= E_THETA_MAX_SD_RAD)
    assert np.all(np.isnan(d[~seen, 2]) & (d[~seen, 3] > E_THETA_MAX_SD_RAD))
    z = d[seen, 2] / d[seen, 3]
    assert np.sqrt(np.mean(z**2)) < 3.0  # the odometry's own shape error within the windows adds to the noise


def test_the_point_and_the_latency_are_recovered(noisy) -> None:
    rec, path, setup, _, _ = noisy
    from jou_lib.pipeline.alignment import align
    from jou_lib.pipeline.recording import read_recording

    al = align(read_recording(path, setup).streams, setup)
    fit, clock = al.body_fit, al.clocks[0]
    # the odometry counts 1 % too far and turns 2 % too much: fitted with the point, not taken for a lever
    # (one draw, loose bounds: whether the stated 1σ hold is tests/test_position_coverage.py's)
    assert abs(fit.x - POINT[0]) < 4 * fit.sd_x and abs(fit.y - POINT[1]) < 4 * fit.sd_y
    scale, gain, _ = fit.shape
    assert abs(scale - 0.01) < 6 * fit.shape_sd[0] and abs(gain - 0.02) < 6 * fit.shape_sd[1]
    assert abs(clock.offset_ns - rec.offset_at_anchor_ns) < 4 * clock.offset_precision_s * 1e9 + 5e6
    notes = " ".join(al.notes)
    assert "point_in_base auto" in notes


def test_nmea_gives_the_legs_of_navsatfix(tmp_path) -> None:
    """The same fixes as NMEA GGA sentences (their own format, 9 decimals of minutes) give the same legs."""
    rec = _recording(seed=2)
    a = _write(tmp_path, rec, "fix.bag", fix=_navsat(rec, drop=slice(0, 0)))
    b = _write(tmp_path, rec, "nmea.bag", fix=_nmea(rec), msgtype="nmea_msgs/msg/Sentence")
    setup = setup_from_dict(_setup(), "gnss.yaml")
    la, _ = extract_bag_legs(a, setup=setup)
    lb, _ = extract_bag_legs(b, setup=setup)
    assert len(la) == len(lb) >= 8
    np.testing.assert_allclose([x["e_x"] for x in la], [x["e_x"] for x in lb], atol=2e-4)
    np.testing.assert_allclose([x["e_y"] for x in la], [x["e_y"] for x in lb], atol=2e-4)


def test_prism_point_stamped(tmp_path) -> None:
    """A prism followed by a total station: PointStamped in the station's frame, 2 mm noise at 20 Hz."""
    rec = sr.record(_drive(3), mocap_hz=20, jitter_m=0.002, body=(0.1, 0.05, 0.0), seed=3)
    pts = rec.mocap[["stamp_ns", "time_ns", "x", "y", "z"]].copy()
    path = _write(tmp_path, rec, "prism.bag", fix=pts, msgtype="geometry_msgs/msg/PointStamped")
    legs, _ = extract_bag_legs(path, setup=setup_from_dict(_setup(), "prism.yaml"))
    d = _against_truth(rec, legs)
    assert len(legs) >= 8 and np.all(np.isfinite(d[:, 2]))  # mm noise: the heading observed on every leg
    assert np.sqrt(np.mean(d[:, :2] ** 2)) < 0.01 and np.sqrt(np.mean(d[:, 2] ** 2)) < 0.01


def test_extract_stats_fit_calibrate_from_a_dozen_lines(tmp_path) -> None:
    """The command line on three GNSS bags: a dozen lines of setup, no converter."""
    bags = [str(_write(tmp_path, _recording(seed=s), f"run{s}.bag")) for s in (4, 5, 6)]
    setup = tmp_path / "gnss.yaml"
    setup.write_text("name: rtk robot\ntopics: {odom_filtered: /odom}\n"
                     "reference: {kind: position, topic: /fix, point_in_base: auto, clock_offset: auto}\n"
                     "legs: {split: distance, length: 4.0}\n"
                     "groups: {by: measured, vx_edges: [0.05, 0.3, 0.6], vtheta_edges: [-0.5, -0.05, 0.05, 0.5]}\n")  # fmt: skip
    legs_csv = tmp_path / "LEGS.csv"
    code, _, err = run(["extract", *bags, "--setup", setup, "--out", legs_csv, "--jobs", "1"])
    assert code == 0, err
    assert "point_in_base auto" in err and "heading reconstructed" in err
    legs = read_legs(legs_csv)
    assert len(legs) >= 24 and np.isfinite(legs["e_x"]).all()
    code, _, err = run(["stats", legs_csv, "--out", tmp_path / "STATS.csv"])
    assert code == 0, err
    code, _, err = run(["fit", tmp_path / "STATS.csv", "--variable", "curvature", "--out", tmp_path / "MODEL.yaml"])
    assert code == 0, err
    code, _, err = run(["calibrate", setup, *bags, "--out", tmp_path / "cal", "--jobs", "1"])
    assert code == 0, err
    cal = (tmp_path / "cal" / "calibration.yaml").read_text()
    assert "point is estimated from every bag" in " ".join(cal.split())  # the held-out body: said, not hidden


@pytest.mark.parametrize("case", ["no fix", "all float", "origin far", "wrong type", "another run"])
def test_one_line_errors(tmp_path, case) -> None:
    rec = _recording(seed=7)
    if case == "no fix":
        path, extra = _write(tmp_path, rec, fix=_navsat(rec, drop=slice(0, None))), {}
        says = "no usable fix"
    elif case == "all float":
        path, extra = _write(tmp_path, rec, fix=_nmea(rec, float_from=0), msgtype="nmea_msgs/msg/Sentence"), {}
        says = "fix: float accepts RTK float"
    elif case == "origin far":
        path, extra = _write(tmp_path, rec), {"origin": [48.3, 8.5, 400.0]}
        says = "km from the origin"
    elif case == "wrong type":
        path, extra = _write(tmp_path, rec, fix=rec.mocap, msgtype="geometry_msgs/msg/PoseStamped"), {}
        says = "kind: position reads"
    else:  # the fixes of another run, an hour later: no motion in common
        other = _navsat(_recording(seed=8))
        other[["stamp_ns", "time_ns"]] += 3600 * 10**9
        path, extra = _write(tmp_path, rec, fix=other), {}
        says = "does not agree with the odometry's"
    setup = tmp_path / "s.yaml"
    import yaml

    setup.write_text(yaml.safe_dump(_setup(**extra)))
    line = one_error(*_code_err(run(["extract", path, "--setup", setup, "--out", tmp_path / "L.csv"])), "gnss.bag: /fix", says)
    assert line
    assert not (tmp_path / "L.csv").exists()


def test_mower_rtk_round_trip_through_latitude_longitude(tmp_path) -> None:
    """The real mower's RTK positions (data/imported/plaza_mower) written back as NavSatFix and read as a
    position reference: the positions come back to 1 mm through latitude and longitude, and every leg's
    reference displacement is the ground truth's between the same two fixes (a consistency check of the
    geodesy and of the legs). Their errors differ from the pose reference's, whose heading disagrees
    with its own track's direction by tens of mrad (slip, or the heading's own error): a position
    reference sees only the track."""
    import yaml

    from jou_lib.core.geodesy import enu_to_geodetic
    from jou_lib.io.bags import read_topics
    from jou_lib.pipeline.recording import read_recording

    root = sr.Path(__file__).resolve().parents[1]
    src = root / "data" / "imported" / "plaza_mower" / "Plaza1.bag"
    t = read_topics(src, ["/odometry/filtered", "/rtk/pose"])
    m = t["/rtk/pose"]
    lat, lon, h = enu_to_geodetic(m["x"], m["y"], np.zeros(len(m)), ORIGIN)
    n = len(m)
    fix = pd.DataFrame({"stamp_ns": m["stamp_ns"], "time_ns": m["time_ns"], "latitude": lat, "longitude": lon, "altitude": h,
                        "status": np.full(n, 2, np.int8), "service": np.ones(n, np.uint16),
                        "covariance_type": np.zeros(n, np.uint8), **{f"cov_{a}{b}": 0.0 for a in "enu" for b in "enu"}})  # fmt: skip
    out = tmp_path / "Plaza1.bag"
    write_bag(out, {"/odometry/filtered": ("nav_msgs/msg/Odometry", t["/odometry/filtered"]), "/rtk/fix": ("sensor_msgs/msg/NavSatFix", fix)})
    doc = yaml.safe_load((root / "data" / "setups" / "plaza_mower.yaml").read_text())
    doc["reference"] = {"kind": "position", "topic": "/rtk/fix", "point_in_base": [0.0, 0.0], "clock_offset": 0.0}
    setup = setup_from_dict(doc, "plaza_position.yaml")
    (ts, pos), = read_recording(out, setup).streams.parts
    gt = {int(k): (x, y) for k, x, y in zip(m["stamp_ns"], m["x"], m["y"])}
    xy = np.array([gt[int(k)] for k in ts])
    np.testing.assert_allclose(pos[:, :2] - pos[0, :2], xy - xy[0], rtol=0, atol=1e-3)  # the plane's origin: the first fix
    legs, _ = extract_bag_legs(out, setup=setup)
    assert len(legs) >= 150
    for leg in legs:
        d = np.subtract(gt[leg["t_end_ns"]], gt[leg["t_start_ns"]])
        assert abs(math.hypot(leg["ref_x"], leg["ref_y"]) - math.hypot(*d)) < 1e-3


def test_a_session_shares_its_point_and_names_a_bag_whose_antenna_moved(tmp_path) -> None:
    """Four bags of one session: one point in base_link from all their tracks together, within its
    precision of the truth and more precise than a bag's own; a fifth bag whose antenna sits 15 cm
    further forward is named with the size of the disagreement."""
    from jou_lib.pipeline.alignment import align, align_session
    from jou_lib.pipeline.recording import read_recording

    # the clock given (its estimate is tested above and in tests/test_position_coverage.py)
    setup = setup_from_dict(_setup(clock_offset=-LATENCY_NS * 1e-9), "gnss.yaml")
    streams = {}
    for s in (11, 12, 13, 14):
        streams[f"run{s}.bag"] = read_recording(_write(tmp_path, _recording(seed=s), f"run{s}.bag"), setup).streams
    moved = sr.record(_drive(15), scale=0.01, gain=0.02, mocap_hz=10, jitter_m=0.015, body=(0.45, 0.0, 0.0),
                      ref_epoch_ns=sr.T0 + LATENCY_NS, seed=15)  # fmt: skip
    found, notes = align_session(dict(streams), setup, "field")
    fit = found["run11.bag"].body_fit
    own = align(streams["run11.bag"], setup).body_fit
    assert abs(fit.x - POINT[0]) < 6 * fit.sd_x and fit.sd_x < own.sd_x
    assert all(a.body_in_base == found["run11.bag"].body_in_base for a in found.values())
    assert not any("differs from the other bags'" in n for n in notes), notes
    streams["moved.bag"] = read_recording(_write(tmp_path, moved, "moved.bag"), setup).streams
    _, notes = align_session(streams, setup, "field")
    named = [n for n in notes if "differs from the other bags'" in n]
    assert len(named) == 1 and "moved.bag: its own point x differs" in named[0], notes


def test_inspect_drafts_a_position_setup_that_extracts(tmp_path) -> None:
    """A folder of GNSS bags: jou inspect --write-setup drafts kind: position (point and clock auto, legs
    of metres) and checks it on the first bag; jou extract then runs with it unchanged."""
    import yaml

    (tmp_path / "runs").mkdir()
    for s in (21, 22):
        _write(tmp_path / "runs", _recording(seed=s), f"run{s}.bag")
    draft = tmp_path / "draft.yaml"
    code, out, err = run(["inspect", tmp_path / "runs", "--write-setup", draft])
    assert code == 0, err
    doc = yaml.safe_load(draft.read_text())
    assert doc["reference"]["kind"] == "position" and doc["reference"]["point_in_base"] == "auto"
    assert doc["legs"]["length"] >= 4.0
    assert "no reference" not in out + err
    code, _, err = run(["extract", tmp_path / "runs", "--setup", draft, "--out", tmp_path / "LEGS.csv", "--jobs", "1"])
    assert code == 0, err
    legs = read_legs(tmp_path / "LEGS.csv")
    assert len(legs) >= 16 and (legs["session"] == "runs").all()  # a folder is a session, named in LEGS.csv


def test_multipath_jump_and_float_mid_run_are_dropped_and_counted(tmp_path) -> None:
    """NMEA with a 50 m multipath jump at one fix and RTK float then no fix for a stretch mid-run: the
    jump and the fixes not RTK fixed are dropped and counted in the notes, no leg crosses the stretch,
    and the legs elsewhere match the clean run's."""

    rec = _recording(seed=9)
    clean = _nmea(rec)
    bad = clean.copy()
    text = list(bad["sentence"])
    fix = _navsat(rec, drop=slice(0, 0))
    k = 300
    lat = fix["latitude"].to_numpy().copy()
    lat[k] += 50.0 / 111_000.0  # 50 m north, one fix
    text[k] = sr._gga((int(fix["stamp_ns"].iloc[k]) - LATENCY_NS) * 1e-9, lat[k], fix["longitude"].iloc[k], fix["altitude"].iloc[k], 4)
    for i in range(600, 640):  # RTK float, then no fix
        q = 5 if i < 620 else 0
        text[i] = sr._gga((int(fix["stamp_ns"].iloc[i]) - LATENCY_NS) * 1e-9, fix["latitude"].iloc[i], fix["longitude"].iloc[i],
                          fix["altitude"].iloc[i], q)  # fmt: skip
    bad["sentence"] = text
    setup = setup_from_dict(_setup(), "gnss.yaml")
    a, _ = extract_bag_legs(_write(tmp_path, rec, "clean.bag", fix=clean, msgtype="nmea_msgs/msg/Sentence"), setup=setup)
    from jou_lib.pipeline.recording import read_recording

    path = _write(tmp_path, rec, "bad.bag", fix=bad, msgtype="nmea_msgs/msg/Sentence")
    notes = " ".join(read_recording(path, setup).streams.notes)
    assert "20 quality 5 (RTK float)" in notes and "20 quality 0 (no fix)" in notes and "1 flagged as jumps" in notes, notes
    b, skipped = extract_bag_legs(path, setup=setup)
    t_gap = (int(fix["stamp_ns"].iloc[600]) - LATENCY_NS, int(fix["stamp_ns"].iloc[639]) - LATENCY_NS)
    assert not [leg for leg in b if leg["t_start_ns"] < t_gap[1] and leg["t_end_ns"] > t_gap[0]]
    assert any("gap" in s["reason"] for s in skipped)
    assert len(b) >= len(a) - 3


def test_one_clock_pools_the_receivers_latency_over_the_session(tmp_path) -> None:
    """session.one_clock with GNSS read by the robot's computer (one clock, a 70 ms read latency): one
    latency for the session from every bag's own, within its (Birge-scaled) precision of the truth and
    used by every bag."""
    from jou_lib.pipeline.alignment import align_session
    from jou_lib.pipeline.recording import read_recording

    doc = _setup()
    doc["session"] = {"one_clock": True}
    setup = setup_from_dict(doc, "gnss.yaml")
    recs = {f"run{s}.bag": _recording(seed=s) for s in (7, 8, 9, 10)}
    streams = {n: read_recording(_write(tmp_path, r, n), setup).streams for n, r in recs.items()}
    found, notes = align_session(streams, setup, "field")
    truth = recs["run7.bag"].offset_at_anchor_ns  # the same latency for every bag
    offsets = {n: a.clocks[0].offset_ns for n, a in found.items()}
    assert len(set(offsets.values())) == 1 and len(found) == 4
    m = found["run7.bag"].clocks[0]
    assert abs(m.offset_ns - truth) < 3 * m.offset_precision_s * 1e9 and m.offset_precision_s < 0.01
    assert any("one clock (session.one_clock): latency" in n for n in notes)


def test_no_bias_of_the_legs_over_seeds(tmp_path) -> None:
    """Over 8 seeds (about 80 legs): the legs' e_x and e_y minus the truth average to 0 within 3 standard
    errors — the legs are cut on the odometry's path, not on the noisy positions', which would end each
    leg at a sample whose noise carries it forward (−6 mm along the track before, 2.9 standard errors)."""
    d = []
    setup = setup_from_dict(_setup(), "gnss.yaml")
    for s in range(60, 68):
        rec = _recording(seed=s)
        legs, _ = extract_bag_legs(_write(tmp_path, rec, f"s{s}.bag"), setup=setup)
        d.append(_against_truth(rec, legs)[:, :2])
    d = np.concatenate(d)
    se = d.std(axis=0, ddof=1) / math.sqrt(len(d))
    assert len(d) >= 60 and np.all(np.abs(d.mean(axis=0)) < 3 * se), (d.mean(axis=0), se)


def test_a_session_shares_its_clock_rate_and_a_weak_bag_borrows_it(tmp_path) -> None:
    """clock_rate auto with a reference whose clock runs 500 ppm fast: one rate for the session from every
    bag's own, within its precision of the truth; a bag whose own clock does not fit alone (a run of about a
    minute: its motion pins the clock only to ±54 ms with the rate free) is aligned at the session's rate
    instead of refused, and said (one draw of 4 bags: a check of the mechanism; the coverage of the stated
    precisions over many draws is tests/test_position_coverage.py's)."""
    from jou_lib.pipeline.alignment import align, align_session
    from jou_lib.pipeline.recording import read_recording

    setup = setup_from_dict(_setup(clock_rate="auto"), "gnss.yaml")

    def rec(s: int, segments: int | None = None) -> sr.Recording:
        drive = _drive(s) if segments is None else sr.Drive(_drive(s).segments[:segments] + ((0.0, 0.0, 3.0),), ramp_s=1.0)
        return sr.record(drive, scale=0.01, gain=0.02, mocap_hz=10, jitter_m=0.015, body=(*POINT, 0.0), rate=1.0005,
                         ref_epoch_ns=sr.T0 + 2_000_000_000 + (s % 3) * 500_000_000, seed=s)  # fmt: skip

    recs = {"rr1.bag": rec(1), "rr3.bag": rec(3), "rr4.bag": rec(4), "weak2.bag": rec(2, segments=14)}
    streams = {n: read_recording(_write(tmp_path, r, n), setup).streams for n, r in recs.items()}
    with pytest.raises(JouError, match="pins the clock only to"):
        align(streams["weak2.bag"], setup)
    found, notes = align_session(streams, setup, "field")
    assert set(found) == set(recs)
    m = found["weak2.bag"].clocks[0]
    assert m.rate_from == "the session's" and abs(m.ppm - 500.0) < 3 * m.rate_precision * 1e6
    for n, a in found.items():  # one draw: within 4σ (the offsets share the session's rate error)
        c = a.clocks[0]
        assert abs(c.offset_ns - recs[n].offset_at_anchor_ns) < 4 * c.offset_precision_s * 1e9, n
    assert any("weak2.bag: its own clock does not fit alone" in n for n in notes), notes
