"""Tests of jou_lib.io.setup (SPEC §5): the default setup, every key's errors naming file and key, and
the setups through the commands: the default gives the same bytes with and without ``--setup``; a
bag with other topic names and another reflector layout gives the same legs with a setup naming them."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
import yaml

from jou_lib import cli
from jou_lib.io.bags import list_topics, read_topics, write_bag
from jou_lib.errors import JouError
from jou_lib.io.formats import read_legs
from jou_lib.core.geometry import layout_mismatch
from jou_lib.pipeline.extract import extract_legs
from jou_lib.io.setup import DEFAULT_SETUP, PoseReference, TripletReference, load_setup, setup_from_dict

JACKAL_DOC = yaml.safe_load(DEFAULT_SETUP.read_text())


def _doc(**changes):
    """The default setup's mapping with changes at dotted keys (None deletes)."""
    doc = yaml.safe_load(DEFAULT_SETUP.read_text())
    for key, value in changes.items():
        *path, last = key.split("__")
        d = doc
        for k in path:
            d = d.setdefault(k, {})
        if value is None:
            d.pop(last, None)
        else:
            d[last] = value
    return doc


def test_default_setup_is_the_thesis_jackal():
    s = load_setup()
    assert s.name == "jackal-thesis" and s.d0 == 3.0
    assert s.topics.odom_filtered == "/odometry/filtered" and s.topics.odom_raw == "/jackal_velocity_controller/odom"
    assert isinstance(s.reference, TripletReference) and s.reference.topic == "/leica/reflectors"
    # the heading of (4.49): rear → front along +x in both triplets; the position reflector off the centre
    for side, sign in (("LEFT", 1), ("RIGHT", -1)):
        r = s.reference.triplet(side)
        assert r[0, 1] == r[1, 1] and r[0, 0] > r[1, 0]
        assert s.reference.lever(side) == (-0.10, sign * 0.22)
    assert s.legs.split == "events" and s.groups.by == "command"
    np.testing.assert_array_equal(s.tracker_in_base[:3, 3], [0.0, 0.0, 0.45])


def test_a_mocap_setup_reads():
    doc = {
        "name": "mocap-lab",
        "topics": {"odom_filtered": "/odom"},
        "reference": {"kind": "pose", "topic": "/vicon/robot/pose", "body_in_base": [0.1, -0.02, 0.5], "clock_offset": "auto"},
        "legs": {"split": "distance", "length": 1.0, "min_step": 0.01},
        "groups": {"by": "measured", "vx_edges": [-0.6, -0.1, 0.1, 0.6], "vtheta_edges": [-1, -0.2, 0.2, 1]},
    }
    s = setup_from_dict(doc, "lab.yaml")
    assert isinstance(s.reference, PoseReference) and s.reference.clock_offset is None
    assert s.reference.body_in_base == (0.1, -0.02, 0.5)
    assert s.topics.odom_raw is None and s.d0 == 1.0 and s.legs.min_step == 0.01
    assert s.groups.vx_edges == (-0.6, -0.1, 0.1, 0.6)
    assert (s.reference.clock_search, s.reference.clock_rate) == (5.0, 1.0)  # the defaults
    doc["reference"] = {"kind": "pose", "file": "{stem}.tum", "clock_offset": -0.25}
    s = setup_from_dict(doc, "lab.yaml")
    assert s.reference.clock_offset == -0.25
    # auto everywhere (SPEC §5): None stands for auto
    doc["reference"] = {"kind": "pose", "topic": "/v", "body_in_base": "auto", "clock_offset": "auto", "clock_search": 12,
                        "clock_rate": "auto"}  # fmt: skip
    r = setup_from_dict(doc, "lab.yaml").reference
    assert (r.body_in_base, r.clock_offset, r.clock_search, r.clock_rate) == (None, None, 12.0, None)
    doc["reference"] = {"kind": "pose", "topic": "/v", "clock_offset": 1.5, "clock_rate": 1.024}
    r = setup_from_dict(doc, "lab.yaml").reference
    assert (r.clock_offset, r.clock_rate) == (1.5, 1.024)
    assert s.reference.file_for(Path("/data/run7.bag")) == Path("/data/run7.tum")


@pytest.mark.parametrize(
    "changes, key, what",
    [
        ({"topics__odom_filterd": "/x"}, "topics.odom_filterd", "did you mean 'odom_filtered'"),
        ({"legs__lenght": 3.0}, "legs.lenght", "did you mean 'length'"),
        ({"colour": "red"}, "colour", "unknown key"),
        ({"topics__odom_filtered": None}, "topics.odom_filtered", "missing"),
        ({"topics__imu": 5}, "topics.imu", "non-empty string"),
        ({"topics__cmd_vel": None}, "groups.by", "needs topics.cmd_vel"),
        ({"reference__kind": "lidar"}, "reference.kind", "'triplets', 'pose' or 'position'"),
        ({"reference__reflectors__LEFT": [[0, 0, 0], [1, 0, 0]]}, "reference.reflectors.LEFT", "three reflectors"),
        ({"reference__reflectors__LEFT": [[0, 0, 0], [1, 0, 0], [2, 0, 0]]}, "reference.reflectors.LEFT", "collinear"),
        ({"reference__reflectors__left": [[0.2, 0.2, 0.3], [-0.2, 0.2, 0.3], [0, 0.2, 0.4]]}, "reference.reflectors.left", "unknown side"),
        ({"reference__reflectors__RIGHT": [[0.2, "a", 0.3], [-0.2, 0.2, 0.3], [0, 0.2, 0.4]]}, "reference.reflectors.RIGHT[0][1]", "a number"),
        ({"reference__layout_tolerance": -1}, "reference.layout_tolerance", "> 0"),
        ({"legs__split": "time"}, "legs.split", "'events' or 'distance'"),
        ({"legs__length": 0}, "legs.length", "> 0"),
        ({"legs__length": True}, "legs.length", "a number"),
        ({"legs__length": float("nan")}, "legs.length", "finite"),
        ({"legs__min_step": 5.0}, "legs.min_step", "smaller than legs.length"),
        ({"groups__by": "measured"}, "groups.vx_edges", "missing"),
        ({"groups__vx_edges": [0, 1]}, "groups.vx_edges", "'by: measured' only"),
        ({"vive__tracker_in_base": [0, 0, 0.45]}, "vive.tracker_in_base", "6 numbers"),
    ],
)
def test_setup_errors_name_file_and_key(tmp_path, changes, key, what):
    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump(_doc(**changes)))
    with pytest.raises(JouError) as info:
        load_setup(f)
    assert info.value.where == f"{f}: {key}"
    assert what in info.value.what


@pytest.mark.parametrize(
    "reference, key, what",
    [
        ({"kind": "pose"}, "reference", "either a topic or a file"),
        ({"kind": "pose", "topic": "/a", "file": "b.tum"}, "reference", "not both"),
        ({"kind": "pose", "topic": "/a", "clock_offset": "soon"}, "reference.clock_offset", "'auto'"),
        ({"kind": "pose", "topic": "/a", "body_in_base": [1, 2]}, "reference.body_in_base", "3 numbers"),
        ({"kind": "pose", "topic": "/a", "reflectors": {}}, "reference.reflectors", "unknown key"),
        ({"kind": "triplets", "topic": "/a"}, "reference.reflectors", "missing"),
        ({"kind": "pose", "topic": "/a", "body_in_base": "guess"}, "reference.body_in_base", "[x, y, yaw] (m, m, rad) or 'auto'"),
        ({"kind": "pose", "topic": "/a", "clock_rate": 1.3, "clock_offset": "auto"}, "reference.clock_rate", "within 1 ± 0.2"),
        ({"kind": "pose", "topic": "/a", "clock_rate": 0, "clock_offset": "auto"}, "reference.clock_rate", "> 0"),
        ({"kind": "pose", "topic": "/a", "clock_rate": "fast", "clock_offset": "auto"}, "reference.clock_rate", "or 'auto'"),
        ({"kind": "pose", "topic": "/a", "clock_rate": "auto"}, "reference.clock_rate", "needs clock_offset: auto"),
        ({"kind": "pose", "topic": "/a", "clock_search": 10}, "reference.clock_search", "clock_offset: auto only"),
        ({"kind": "pose", "topic": "/a", "clock_offset": "auto", "clock_search": -1}, "reference.clock_search", "> 0"),
        ({"kind": "pose", "topic": "/a", "clock_offset": "auto", "clock_serch": 9}, "reference.clock_serch", "did you mean 'clock_search'"),
    ],
)
def test_reference_errors(tmp_path, reference, key, what):
    doc = _doc()
    doc["reference"] = reference
    with pytest.raises(JouError) as info:
        setup_from_dict(doc, "s.yaml")
    assert info.value.where == f"s.yaml: {key}"
    assert what in info.value.what


def test_measured_bins_must_increase():
    doc = _doc(groups={"by": "measured", "vx_edges": [0.5, 0.1], "vtheta_edges": [-1, 1]})
    with pytest.raises(JouError, match="increase strictly"):
        setup_from_dict(doc, "s.yaml")


def test_missing_or_broken_setup_file(tmp_path):
    with pytest.raises(JouError, match="no such file"):
        load_setup(tmp_path / "none.yaml")
    f = tmp_path / "list.yaml"
    f.write_text("- a\n- b\n")
    with pytest.raises(JouError, match="expected a mapping"):
        load_setup(f)
    f.write_text("topics: [\n")
    with pytest.raises(JouError, match="cannot read YAML"):
        load_setup(f)


def test_layout_mismatch_is_rigid():
    """Pairwise distances do not change under a rigid motion; they do when a reflector moves."""
    r = load_setup().reference.triplet("LEFT")
    c, s = np.cos(0.7), np.sin(0.7)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    assert layout_mismatch(r @ R.T + [4.0, -2.0, 1.0], r) < 1e-12
    moved = r.copy()
    moved[2, 2] += 0.01
    assert 0.005 < layout_mismatch(moved, r) <= 0.01


# --- through the commands -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_sim(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    assert cli.main(["simulate", "uncertainty", "--loops", "5", "--seed", "3", "--out", str(out / "sim")]) == 0
    return out / "sim"


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_default_setup_gives_the_same_bytes_as_none(small_sim, tmp_path):
    """Every command with --setup data/setups/jackal_thesis.yaml writes what it writes without."""
    bags = sorted(small_sim.glob("*.bag"))
    baglists = [str(p) for p in sorted(small_sim.glob("*.baglist"))]
    outputs = {}
    for tag, extra in (("none", []), ("default", ["--setup", str(DEFAULT_SETUP)])):
        d = tmp_path / tag
        cmds = [
            ["extract", *baglists, "--out", str(d / "LEGS.csv")],
            ["stats", str(d / "LEGS.csv"), "--out", str(d / "STATS.csv")],
            ["fit", str(d / "STATS.csv"), "--out", str(d / "MODEL.yaml")],
            ["apply", str(d / "MODEL.yaml"), str(bags[0]), "--out", str(d / "POSES.csv")],
            ["rosparam", str(d / "MODEL.yaml"), "--out", str(d / "PARAMS.yaml")],
            ["tum", str(bags[0]), "--out", str(d / "tum")],
            ["export", str(bags[0]), "--out", str(d / "export"), "--format", "csv"],
            ["simulate", "vive-leica", "--out", str(d / "vive_data"), "--seed", "1"],
            ["vive", str(d / "vive_data"), "--out", str(d / "vive")],
        ]
        for cmd in cmds:
            assert cli.main(cmd + extra) == 0, cmd
        outputs[tag] = {p.relative_to(d): _sha(p) for p in sorted(d.rglob("*")) if p.is_file()}
    assert len(outputs["none"]) > 15
    assert outputs["none"] == outputs["default"]


OTHER_TOPICS = {
    "/odometry/filtered": "/ekf/odom",
    "/jackal_velocity_controller/odom": "/wheels/odom",
    "/cmd_vel": "/teleop/cmd",
    "/leica/reflectors": "/tracker/triplet",
    "/imu/data": "/imu",
}


def _other_layout(r: np.ndarray) -> np.ndarray:
    """Another triplet with the same frame (4.47)–(4.50): the front and rear reflectors further apart
    and lower, the position reflector higher, all on the line y = const through the old ones."""
    out = r.copy()
    out[0] += [0.15, 0.0, -0.10]
    out[1] += [-0.05, 0.0, -0.05]
    out[2] += [0.0, 0.0, 0.08]
    return out


def test_other_topics_and_reflectors_give_the_same_legs(small_sim, tmp_path):
    """A bag recorded with other topic names and another reflector layout — built from the default
    bags: topics renamed, every measured triplet replaced by the other layout's reflectors at the
    same triplet frame — gives the same legs as the default bag, with a setup naming them; with the
    default setup it is refused."""
    jackal = load_setup()
    other = {s: _other_layout(jackal.reference.triplet(s)) for s in ("LEFT", "RIGHT")}
    out = tmp_path / "other"
    out.mkdir()
    for bl in small_sim.glob("*.baglist"):
        (out / bl.name).write_text(bl.read_text())
    for bag in sorted(small_sim.glob("*.bag")):
        present = list_topics(bag)
        tables = read_topics(bag, [t for t in present if t in OTHER_TOPICS])
        side = "LEFT" if "vtheta_-" not in bag.name else "RIGHT"
        leica = tables["/leica/reflectors"].copy()
        meas = np.stack([leica[[f"x{i}", f"y{i}", f"z{i}"]].to_numpy() for i in (1, 2, 3)], axis=1)
        # the other layout placed at each measured triplet's frame: position reflector at the measured
        # one's xy, rear -> front along the measured heading (4.47)-(4.50), level
        q = other[side]
        h = np.arctan2(*(meas[:, 0, 1::-1] - meas[:, 1, 1::-1]).T)
        c, s_ = np.cos(h), np.sin(h)
        d = q - q[2]
        new = np.empty_like(meas)
        new[..., 0] = meas[:, 2, None, 0] + c[:, None] * d[None, :, 0] - s_[:, None] * d[None, :, 1]
        new[..., 1] = meas[:, 2, None, 1] + s_[:, None] * d[None, :, 0] + c[:, None] * d[None, :, 1]
        new[..., 2] = meas[:, 2, None, 2] + d[None, :, 2]
        for i in (1, 2, 3):
            leica[[f"x{i}", f"y{i}", f"z{i}"]] = new[:, i - 1]
        tables["/leica/reflectors"] = leica
        write_bag(out / bag.name, {OTHER_TOPICS[t]: (df.attrs["msgtype"], df) for t, df in tables.items()})
    doc = _doc()
    doc["topics"] = {JACKAL_DOC_ROLE[t]: n for t, n in OTHER_TOPICS.items() if t in JACKAL_DOC_ROLE}
    doc["reference"]["topic"] = "/tracker/triplet"
    doc["reference"]["reflectors"] = {s: r.tolist() for s, r in other.items()}
    doc["name"] = "other-lab"
    setup_file = tmp_path / "other.yaml"
    setup_file.write_text(yaml.safe_dump(doc))
    lists = sorted(out.glob("*.baglist"))
    default_legs = extract_legs(sorted(small_sim.glob("*.baglist")))
    other_legs = extract_legs(lists, setup=setup_file)
    cols = [c for c in default_legs.columns if c not in ("vive_x", "vive_y", "vive_theta")]
    np.testing.assert_array_equal(other_legs[["leg", "loop", "vx", "vtheta", "imu_ok"]], default_legs[["leg", "loop", "vx", "vtheta", "imu_ok"]])
    num = [c for c in cols if default_legs[c].dtype.kind == "f"]
    np.testing.assert_allclose(other_legs[num].to_numpy(), default_legs[num].to_numpy(), rtol=0, atol=1e-9)
    assert other_legs["vive_x"].isna().all()  # the other lab has no Vive
    with pytest.raises(JouError, match="topic missing from the bag"):
        extract_legs(lists)
    # the other topics with the default layout: every triplet is refused as not the setup's
    doc["reference"]["reflectors"] = JACKAL_DOC["reference"]["reflectors"]
    setup_file.write_text(yaml.safe_dump(doc))
    with pytest.raises(JouError, match="is not the setup's"):
        extract_legs(lists, setup=setup_file)


JACKAL_DOC_ROLE = {topic: role for role, topic in JACKAL_DOC["topics"].items()}


def test_simulate_with_another_setup_round_trips(tmp_path):
    """jou simulate uncertainty --setup writes that setup's topics and reflectors; extracting with
    the same setup recovers the legs the simulator drew."""
    jackal = load_setup()
    doc = _doc()
    doc["topics"] = {"odom_filtered": "/ekf/odom", "odom_raw": "/wheels/odom", "cmd_vel": "/teleop/cmd"}
    doc["reference"]["topic"] = "/tracker/triplet"
    doc["reference"]["reflectors"] = {s: _other_layout(jackal.reference.triplet(s)).tolist() for s in ("LEFT", "RIGHT")}
    doc.pop("vive")
    f = tmp_path / "other.yaml"
    f.write_text(yaml.safe_dump(doc))
    sim = tmp_path / "sim"
    assert cli.main(["simulate", "uncertainty", "--loops", "2", "--seed", "5", "--setup", str(f), "--out", str(sim)]) == 0
    bag = sorted(sim.glob("*.bag"))[0]
    assert set(list_topics(bag)) == {"/ekf/odom", "/wheels/odom", "/teleop/cmd", "/tracker/triplet"}
    assert cli.main(["extract", *map(str, sorted(sim.glob("*.baglist"))), "--setup", str(f), "--out", str(tmp_path / "L.csv")]) == 0
    legs = read_legs(tmp_path / "L.csv")
    import pandas as pd

    truth = pd.read_csv(sim / "truth_legs.csv")
    both = legs.merge(truth, left_on=["bag", "t_start_ns"], right_on=["bag", "leica_start_ns"], suffixes=("", "_truth"))
    assert len(both) == len(legs) == len(truth)
    # the Leica's noise (≈ 20 µm per coordinate, so ≈ 5e-5 rad of heading over 0.6 m, ≈ 0.15 mm
    # at the leg end) is all that separates the extracted errors from the drawn ones (spread: cm)
    for c in ("e_x", "e_y", "e_theta"):
        assert np.max(np.abs(both[c] - both[f"{c}_truth"])) < 1e-3
        assert np.std(both[f"{c}_truth"]) > 5 * np.std(both[c] - both[f"{c}_truth"])


def test_simulate_refuses_a_pose_setup_naming_the_key(tmp_path, capsys):
    """The simulator's truth is per stop-to-stop leg measured by triplets: a pose setup is a one-line
    error naming reference.kind, and nothing is written."""
    doc = _doc()
    doc["reference"] = {"kind": "pose", "topic": "/vicon/robot/pose", "clock_offset": 0.0}
    doc["legs"] = {"split": "distance", "length": 1.0}
    f = tmp_path / "mocap.yaml"
    f.write_text(yaml.safe_dump(doc))
    out = tmp_path / "sim"
    assert cli.main(["simulate", "uncertainty", "--loops", "1", "--setup", str(f), "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("jou: error: ") and "mocap.yaml" in err[0] and "reference.kind" in err[0]
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["mocap.yaml"]


def test_jobs_do_not_change_the_result(small_sim):
    """jou extract over many bags in worker processes gives what one process gives."""
    lists = sorted(small_sim.glob("*.baglist"))
    one = extract_legs(lists, jobs=1)
    two = extract_legs(lists, jobs=2)
    import pandas as pd

    pd.testing.assert_frame_equal(one, two, check_exact=True)
    assert one.attrs["notes"] == two.attrs["notes"] and one.attrs["skipped"] == two.attrs["skipped"]
    # the first bad bag in input order is the error reported, whichever worker met it first
    broken = small_sim.parent / "broken"
    broken.mkdir(exist_ok=True)
    (broken / "x.bag").write_bytes(b"not a bag")
    with pytest.raises(JouError, match="x.bag"):
        extract_legs([*lists, broken / "x.bag"], jobs=2)
