"""jou import motive / vicon: motion-capture exports -> geometry_msgs/PoseStamped in jou's Z-up frame.

Oracles: a known trajectory written by the test in each export's conventions with scipy's
Rotation — Y up (the heading of the body's x axis on the X–Z floor, measured from X towards −Z,
is the yaw; x = X, y = −Z), helical angles (rotation vectors), Euler XYZ in degrees — and read
back from the bag; occluded and absent frames counted as written; malformed exports are one-line
errors naming the file and the line.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from _import_files import known_trajectory, write_motive, write_vicon, y_up
from scipy.spatial.transform import Rotation

from jou_lib.cli import main
from jou_lib.core.geometry import wrap_angle
from jou_lib.errors import JouError
from jou_lib.importers.motive import read_motive_csv
from jou_lib.importers.reference import ReferenceSource, import_mocap, read_reference
from jou_lib.importers.vicon import read_vicon_track, vicon_helical
from jou_lib.io.bags import read_topics


def _msg_rotation(df) -> Rotation:
    return Rotation.from_quat(df[["qx", "qy", "qz", "qw"]].to_numpy(copy=True))


def _yaw_of_x_axis(rot: Rotation) -> np.ndarray:
    """The heading of a body's x axis on a Z-up floor."""
    d = rot.apply([1.0, 0.0, 0.0])
    return np.arctan2(d[:, 1], d[:, 0])


@pytest.mark.parametrize("tilt_deg", [0.0, 3.0])
def test_motive_y_up_quaternions_give_the_yaw_about_the_up_axis(tmp_path, tilt_deg):
    t, pos, rot, yaw = known_trajectory(tilt_deg=tilt_deg)
    P, Ry = y_up(pos, rot)  # what Motive writes (Y up), here in mm
    f = write_motive(tmp_path / "take.csv", t, {"robot": (Ry.as_quat(), P * 1000.0)}, length_units="Millimeters")
    res = import_mocap("motive", f, tmp_path / "m.bag")
    ref = read_topics(res.bag, ["/reference/pose"])["/reference/pose"]
    # the oracle, in the export's own terms: the body's x axis on the X–Z floor, y = −Z
    d = Ry.apply([1.0, 0.0, 0.0])
    expect_yaw = np.arctan2(-d[:, 2], d[:, 0])
    np.testing.assert_allclose(wrap_angle(_yaw_of_x_axis(_msg_rotation(ref)) - expect_yaw), 0.0, atol=1e-9)
    np.testing.assert_allclose(wrap_angle(expect_yaw - yaw), 0.0, atol=1e-9 if tilt_deg == 0 else 2e-3)
    np.testing.assert_allclose(ref[["x", "y", "z"]].to_numpy(), np.c_[P[:, 0], -P[:, 2], P[:, 1]], atol=1e-12)
    np.testing.assert_allclose(ref[["x", "y"]].to_numpy(), pos[:, :2], atol=1e-12)
    # the body's up axis (Y in the export) is the message's z axis: level bodies have pure-yaw quaternions
    up = _msg_rotation(ref).apply([0.0, 0.0, 1.0])
    np.testing.assert_allclose(up, Ry.apply([0.0, 1.0, 0.0])[:, [0, 2, 1]] * [1, -1, 1], atol=1e-9)
    if tilt_deg == 0:
        np.testing.assert_allclose(ref[["qx", "qy"]].to_numpy(), 0.0, atol=1e-12)
    np.testing.assert_array_equal(ref["stamp_ns"].to_numpy(), np.rint(t * 1e6).astype(np.int64) * 1000)
    assert ref.attrs["frame_id"] == "reference"


@pytest.mark.parametrize("order", ["XYZ", "ZYX", "YXZ"])
@pytest.mark.parametrize("euler", ["intrinsic", "extrinsic"])
def test_motive_euler_rotation_types(tmp_path, order, euler):
    t, pos, rot, yaw = known_trajectory(n=50, tilt_deg=2.0)
    P, Ry = y_up(pos, rot)
    seq = order if euler == "intrinsic" else order.lower()
    ang = Ry.as_euler(seq, degrees=True)  # in the order's sequence
    cols = np.zeros_like(ang)  # Motive's columns are the angles about X, Y, Z
    for k, c in enumerate(order):
        cols[:, "XYZ".index(c)] = ang[:, k]
    f = write_motive(tmp_path / "e.csv", t, {"robot": (cols, P)}, rotation_type=order)
    tr = read_motive_csv(f, euler=euler)
    assert np.max((tr.rotation.inv() * Ry).magnitude()) < 1e-9
    # a level body (only the angle about the up axis Y): the same yaw whichever reading of the order
    lev = np.zeros((len(t), 3))
    lev[:, 1] = np.degrees(yaw)
    f2 = write_motive(tmp_path / "l.csv", t, {"robot": (lev, P)}, rotation_type=order)
    tr2 = read_reference(ReferenceSource("motive", str(f2), euler=euler))
    np.testing.assert_allclose(wrap_angle(_yaw_of_x_axis(tr2.rotation) - yaw), 0.0, atol=1e-9)


def test_motive_missing_frames_are_skipped_and_counted_and_other_bodies_ignored(tmp_path):
    t, pos, rot, _ = known_trajectory(n=40)
    P, Ry = y_up(pos, rot)
    q = Ry.as_quat()
    q[[3, 4, 10]] = np.nan  # the robot untracked in three frames (empty cells)
    frames = list(range(40))
    frames = frames[:20] + [f + 2 for f in frames[20:]]  # two frame numbers absent
    other = (Rotation.identity(40).as_quat(), np.ones((40, 3)))
    f = write_motive(tmp_path / "m.csv", t, {"robot": (q, P), "cart": other}, frames=frames, label_column=0)
    with pytest.raises(JouError, match=r"2 rigid bodies in the export \(cart, robot\): give --object NAME"):
        read_motive_csv(f)
    tr = read_motive_csv(f, "robot")
    assert len(tr.t_ns) == 37 and tr.missing == 5
    assert "37 frames, 5 without it skipped (3 with empty cells, 2 frame numbers absent)" in tr.notes[0]
    keep = np.delete(np.arange(40), [3, 4, 10])
    np.testing.assert_allclose(tr.position_m, P[keep], atol=1e-12)


def _motive_lines(tmp_path):
    t, pos, rot, _ = known_trajectory(n=5)
    P, Ry = y_up(pos, rot)
    f = write_motive(tmp_path / "m.csv", t, {"robot": (Ry.as_quat(), P)})
    return f, f.read_text().splitlines()


def test_malformed_motive_exports_name_the_file_and_line(tmp_path):
    f, lines = _motive_lines(tmp_path)

    def err(new_lines, **kw) -> JouError:
        f.write_text("\n".join(new_lines) + "\n")
        with pytest.raises(JouError) as ei:
            read_motive_csv(f, **kw)
        return ei.value

    e = err(["Frame,Time"] + lines[1:])
    assert e.where == f"{f}:1" and "not an OptiTrack Motive CSV export" in e.what
    bad = list(lines)
    cells = bad[8].split(",")
    cells[3] = "0.1x"
    bad[8] = ",".join(cells)
    e = err(bad)
    assert e.where == f"{f}:9" and e.what == "rigid body 'robot': Rotation Y is not a number ('0.1x')"
    bad = list(lines)
    bad[9], bad[10] = bad[10], bad[9]
    e = err(bad)
    assert e.where == f"{f}:11" and "Time (Seconds)" in e.what and "is not after" in e.what
    e = err(lines, object_name="cart")
    assert e.where == str(f) and e.what == "rigid body 'cart' not in the export (rigid bodies: robot)"
    bad = list(lines)
    cells = bad[8].split(",")
    cells[2:6] = [repr(2 * float(c)) for c in cells[2:6]]  # a quaternion scaled by 2
    bad[8] = ",".join(cells)
    e = err(bad)
    assert e.where == f"{f}:9" and "has norm 2, not 1" in e.what
    e = err([lines[0].replace("Rotation Type,Quaternion", "Rotation Type,Helical")] + lines[1:])
    assert e.where == f"{f}:1" and "Rotation Type 'Helical'" in e.what
    e = err([lines[0].replace(",Length Units,Meters", "")] + lines[1:])
    assert e.where == f"{f}:1" and "give --length-unit m|mm" in e.what
    tr = read_motive_csv(f, length_unit="mm")  # the option, for an export without Length Units
    np.testing.assert_allclose(tr.position_m, read_motive_csv(f, length_unit="m").position_m * 1e-3)
    e = err([ln for ln in lines if not ln.startswith(",Type")])
    assert "no 'Type' row" in e.what


def test_vicon_helical_objects_export_gives_the_yaw_and_position(tmp_path):
    t, pos, rot, yaw = known_trajectory(n=400, tilt_deg=1.0)
    hel = vicon_helical(rot)
    assert np.max(np.linalg.norm(hel, axis=1)) > math.pi  # Vicon's continuous vectors past π
    f = write_vicon(tmp_path / "v.csv", np.arange(1, 401), hel, pos * 1000.0, occluded={7, 8})
    res = import_mocap("vicon", f, tmp_path / "v.bag")
    ref = read_topics(res.bag, ["/reference/pose"])["/reference/pose"]
    keep = np.delete(np.arange(400), [7, 8])
    assert np.max((_msg_rotation(ref).inv() * rot[keep]).magnitude()) < 1e-9
    np.testing.assert_allclose(wrap_angle(_yaw_of_x_axis(_msg_rotation(ref)) - _yaw_of_x_axis(rot[keep])), 0.0, atol=1e-9)
    np.testing.assert_allclose(ref[["x", "y", "z"]].to_numpy(), pos[keep], atol=1e-12)
    np.testing.assert_array_equal(ref["stamp_ns"].to_numpy(), keep * 10_000_000)  # frame 1 at its own zero
    assert any("2 without it skipped (2 with empty cells, 0 frame numbers absent)" in n for n in res.notes)


def test_vicon_segments_export_in_degrees_with_euler_xyz(tmp_path):
    t, pos, rot, yaw = known_trajectory(n=100, dt=0.05, tilt_deg=2.0)
    frames = np.r_[np.arange(1, 51), np.arange(54, 104)]  # three frame numbers absent
    ang = np.degrees(rot.as_euler("XYZ"))
    f = write_vicon(tmp_path / "s.csv", frames, ang, pos * 1000.0, section="Segments", names=("Robot:Base",),
                    angle_unit="deg", preamble=("Devices", "1000", "", ""))  # fmt: skip
    tr = read_vicon_track(f, angles="euler-xyz")
    assert tr.object == "Robot" and tr.missing == 3
    assert np.max((tr.rotation.inv() * rot).magnitude()) < 1e-9
    np.testing.assert_array_equal(tr.t_ns, (frames - 1) * 10_000_000)
    # the same numbers read as helical angles are another rotation (through the 2° tilt: for a level
    # body (0, 0, θ) is the same rotation in both conventions), so the convention is an option
    assert np.max((read_vicon_track(f).rotation.inv() * rot).magnitude()) > 0.01


def test_vicon_y_up_export(tmp_path):
    t, pos, rot, yaw = known_trajectory(n=60)
    P, Ry = y_up(pos, rot)
    f = write_vicon(tmp_path / "y.csv", np.arange(1, 61), vicon_helical(Ry), P * 1000.0)
    tr = read_reference(ReferenceSource("vicon", str(f), up="y"))
    np.testing.assert_allclose(wrap_angle(_yaw_of_x_axis(tr.rotation) - yaw), 0.0, atol=1e-9)
    np.testing.assert_allclose(tr.position_m, pos, atol=1e-12)


def test_cli_mocap_commands(tmp_path, capsys):
    t, pos, rot, _ = known_trajectory(n=30)
    P, Ry = y_up(pos, rot)
    f = write_motive(tmp_path / "take.csv", t, {"robot": (Ry.as_quat(), P)})
    assert main(["import", "motive", str(f), "--out", str(tmp_path / "m.bag")]) == 0
    out, err = capsys.readouterr()
    assert out.strip() == f"jou import motive: take.csv -> {tmp_path / 'm.bag'}"
    assert "Y up (Motive's default)" in err and "seconds from the take's own zero" in err
    assert main(["import", "motive", str(f), "--out", str(tmp_path / "n.bag"), "--setup-out", str(tmp_path / "s.yaml")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("jou: error: --setup-out: a setup needs the odometry under test in the same bag") and "--reference motive:" in err
    assert not (tmp_path / "n.bag").exists() and not (tmp_path / "s.yaml").exists()
    v = write_vicon(tmp_path / "v.csv", np.arange(1, 31), vicon_helical(rot), pos * 1000.0, names=("a", "b"))
    assert main(["import", "vicon", str(v), "--out", str(tmp_path / "v.bag")]) == 1
    assert capsys.readouterr().err.strip() == f"jou: error: {v}: 2 objects in the export (a, b): give --object NAME"
    assert main(["import", "vicon", str(v), "--object", "b", "--out", str(tmp_path / "v.bag")]) == 0
    capsys.readouterr()
    assert main(["import", "motive", str(f), "--out", str(tmp_path / "m.bag"), "--length-unit", "mm"]) == 1
    assert "contradicts the export's Length Units Meters" in capsys.readouterr().err
