"""The map of docs/PIPELINE.md against the code: every setup key is consumed in exactly one stage.

The setups are instrumented: a copy of each whose parts log every read of a key by a module of
jou_lib.pipeline (the caller's module, from its frame). The extraction then runs on a triplet setup
(the thesis's, with the Vive), on the TurtleBot's pose setup (a topic, the clock ``auto``) and on a
synthetic mocap robot (``auto`` body, clock and rate; a TUM file; a session by a pattern, a bag alone, one left out;
and a session of one clock) — every key set. The keys each stage module read must be the table's: one
stage per key (and the further stages a row names with "also in STAGE:"), and none for the keys the
table gives to steps after the extraction (calibration, simulation)."""

from __future__ import annotations

import ast
import copy
import dataclasses
import re
import sys
from pathlib import Path

import numpy as np
import pytest

import synth_robot as S
from jou_lib.core.geometry import yaw_from_quaternion
from jou_lib.io.formats.tum import write_tum
from jou_lib.io.setup import (
    GroupRule, LegRule, PoseReference, PositionReference, SessionRule, Setup, Topics, TripletReference, load_setup,
    setup_from_dict,
)  # fmt: skip
from jou_lib.pipeline.extract import extract_legs

ROOT = Path(__file__).resolve().parents[1]
MAP = ROOT / "docs" / "PIPELINE.md"
STAGES = ("inputs", "recording", "alignment", "track", "legs", "extract", "batch", "groups")
MODULES = {f"jou_lib.pipeline.{s}": s for s in STAGES}
#: Setup fields by their key in the setup file; properties and methods by the key they read (``where``
#: names a key in an error message: not a use of it).
FIELD_KEY = {"tracker_in_base": "vive.tracker_in_base"}
PROPERTY_KEY = {"d0": "legs.length", "triplet": "reference.reflectors", "file_for": "reference.file",
                "point_in_base": "reference.point_in_base"}


def _stage_of(module: str) -> str:
    """The stage of a module of jou_lib.pipeline: itself, or the stage package it is part of."""
    parts = module.split(".")
    return MODULES.get(".".join(parts[:3]), module)


def _stage_files(stage: str) -> list[Path]:
    """A stage's source: its module, or every module of its package."""
    path = ROOT / "jou_lib" / "pipeline" / stage
    return sorted(path.glob("*.py")) if path.is_dir() else [path.with_suffix(".py")]


def _documented() -> dict[str, str]:
    """key -> stage, from the table of docs/PIPELINE.md."""
    rows = re.findall(r"^\| `([\w.]+)` \| (\w+) \|", MAP.read_text(), flags=re.M)
    assert rows, "docs/PIPELINE.md has no key table"
    keys = [k for k, _ in rows]
    assert len(keys) == len(set(keys)), "a key is listed twice"
    return dict(rows)


def _also() -> dict[str, set[str]]:
    """key -> the further stages its row names as also reading it ("also in STAGE: why")."""
    rows = re.findall(r"^\| `([\w.]+)` \| \w+ \| (.*) \|$", MAP.read_text(), flags=re.M)
    return {k: set(re.findall(r"also in (\w+):", what)) for k, what in rows if "also in " in what}


def _setup_keys() -> set[str]:
    """Every key a setup file can hold (the fields of jou_lib.io.setup's dataclasses)."""
    parts = {"topics": [Topics], "reference": [TripletReference, PoseReference, PositionReference], "legs": [LegRule],
             "groups": [GroupRule],
             "session": [SessionRule]}
    out = set()
    for f in dataclasses.fields(Setup):
        if f.name in parts:
            out |= {f"{f.name}.{g.name}" for c in parts[f.name] for g in dataclasses.fields(c)}
        elif f.name != "source":  # the file's name, not a key
            out.add(FIELD_KEY.get(f.name, f.name))
    return out


def _logged(obj, prefix: str, log: dict[str, set[str]]):
    """A copy of a setup (or of a part of it) whose key reads by the stage modules go to ``log``."""
    new = copy.copy(obj)
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            object.__setattr__(new, f.name, _logged(value, f"{prefix}{f.name}.", log))
    names = {f.name for f in dataclasses.fields(obj)} | set(PROPERTY_KEY)

    def __getattribute__(self, name):
        value = object.__getattribute__(self, name)
        if name in names:
            module = sys._getframe(1).f_globals.get("__name__", "")
            is_part = dataclasses.is_dataclass(value) and not isinstance(value, type)
            if module.startswith("jou_lib.pipeline.") and not is_part:
                key = PROPERTY_KEY.get(name) or f"{prefix}{FIELD_KEY.get(name, name)}"
                log.setdefault(key, set()).add(_stage_of(module))
        return value

    cls = type(type(obj).__name__, (type(obj),), {"__getattribute__": __getattribute__, "__module__": type(obj).__module__})
    object.__setattr__(new, "__class__", cls)
    return new


@pytest.fixture(scope="module")
def reads(tmp_path_factory) -> dict[str, set[str]]:
    """key -> the jou_lib.pipeline modules that read it, over the three extractions."""
    log: dict[str, set[str]] = {}
    sim = ROOT / "data" / "sim" / "uncertainty"
    extract_legs([sim / "straight.baglist"], setup=_logged(load_setup(None), "", log))
    tb = ROOT / "data" / "imported" / "turtlebot2_vicon"
    extract_legs([tb / "trial_0.bag"], setup=_logged(load_setup(ROOT / "data" / "setups" / "turtlebot2_vicon.yaml"), "", log))
    root = tmp_path_factory.mktemp("map")
    for k, name in enumerate(("cal_a", "cal_b", "cal_c")):  # one session by the pattern; cal_b alone, cal_c left out
        rec = S.record(S.calibration_run(0.1, 0.4), jitter_m=5e-4, jitter_rad=2e-3, body=(0.04, -0.01, 0.3), rate=1.0005, seed=k)
        rec.write(root / "bags" / f"{name}.bag")
        m = rec.mocap
        yaw = yaw_from_quaternion(*(m[c].to_numpy(float) for c in ("qx", "qy", "qz", "qw")))
        write_tum(root / "bags" / f"{name}.tum", m["stamp_ns"].to_numpy(np.int64), np.column_stack([m["x"], m["y"], yaw]))
    doc = S.pose_setup(file="{stem}.tum", clock_search=3.0)
    del doc["reference"]["topic"]
    doc["legs"]["min_step"] = 0.002
    doc["session"] = {"by": "pattern", "pattern": "^(cal)_", "alone": ["cal_b.bag"], "leave_out": ["cal_c.bag"]}
    extract_legs([root / "bags"], setup=_logged(setup_from_dict(doc, source="lab.yaml"), "", log))
    for k, name in enumerate(("one_a", "one_b")):  # one clock stamps both recordings: one latency for the folder's session
        S.record(S.calibration_run(0.1, 0.4), jitter_m=5e-4, jitter_rad=2e-3, ref_epoch_ns=S.T0 + 70_000_000,
                 seed=10 + k).write(root / "one" / f"{name}.bag")  # fmt: skip
    doc = S.pose_setup(body_in_base=[0.0, 0.0, 0.0], clock_rate=1.0, clock_search=1.0)
    doc["session"] = {"one_clock": True}
    extract_legs([root / "one"], setup=_logged(setup_from_dict(doc, source="one.yaml"), "", log))
    gnss = S.record(S.calibration_run(0.3, 1.0, turns=2.0), mocap_hz=10, jitter_m=0.01, body=(0.3, 0.0, 0.0),
                    ref_epoch_ns=S.T0 + 70_000_000, seed=20)  # an RTK antenna ahead of the axle, every position key set
    from jou_lib.io.bags import write_bag

    write_bag(root / "gnss" / "fix.bag", {S.ODOM_TOPIC: ("nav_msgs/msg/Odometry", gnss.odom),
                                          "/fix": ("sensor_msgs/msg/NavSatFix", S.navsat_table(gnss, drop=slice(40, 45)))})
    write_bag(root / "gnss" / "nmea.bag", {S.ODOM_TOPIC: ("nav_msgs/msg/Odometry", gnss.odom),
                                           "/fix": ("nmea_msgs/msg/Sentence", S.nmea_table(gnss, float_from=100))})
    doc = S.pose_setup(kind="position", topic="/fix", clock_rate=1.0)
    del doc["reference"]["body_in_base"]
    doc["reference"].update(point_in_base="auto", fix="float", max_sigma=0.05, origin=[47.3, 8.5, 400.0], heading_window=1.0)
    doc["legs"]["length"] = 2.0
    extract_legs([root / "gnss" / "fix.bag", root / "gnss" / "nmea.bag"], setup=_logged(setup_from_dict(doc, source="gnss.yaml"), "", log))
    return log


def test_every_setup_key_is_in_the_map():
    documented = _documented()
    assert _setup_keys() <= set(documented), _setup_keys() - set(documented)
    assert set(documented.values()) <= set(STAGES) | {"calibration", "simulation"}


def _kind_checks() -> set[str]:
    """The stage modules that test the reference's kind (an isinstance of a reference class, or its
    ``kind``): the one read a logged attribute cannot see."""
    out = set()
    for stage in STAGES:
        for node in (n for f in _stage_files(stage) for n in ast.walk(ast.parse(f.read_text()))):
            if (isinstance(node, ast.Call) and getattr(node.func, "id", "") == "isinstance" and len(node.args) == 2
                    and any(getattr(n, "id", "") in ("PoseReference", "TripletReference", "PositionReference")
                            for n in ast.walk(node.args[1]))):
                out.add(stage)
            if isinstance(node, ast.Attribute) and node.attr == "kind":
                out.add(stage)
    return out


def test_each_key_is_consumed_in_the_one_stage_the_map_names(reads):
    documented = _documented()
    stage_reads = {k: {m for m in mods if m in STAGES} for k, mods in reads.items()}
    stage_reads["reference.kind"] = _kind_checks()
    also = _also()
    for key, stage in documented.items():
        got = stage_reads.get(key, set())
        if stage in STAGES:
            want = {stage} | also.get(key, set())
            assert got == want, f"{key}: read by {sorted(got) or 'no stage'}, the map says {sorted(want)}"
        else:
            assert not got, f"{key}: the map gives it to {stage}, but {sorted(got)} read it"
    unknown = set(stage_reads) - set(documented)
    assert not unknown, f"keys read but not in the map: {sorted(unknown)}"


def test_the_instrument_sees_a_read():
    """The check can fail: a read of a key by a pipeline module is logged, one by another module is not."""
    log: dict[str, set[str]] = {}
    s = _logged(load_setup(None), "", log)
    _ = s.legs.split  # read here, in a test module: not logged
    assert log == {}
    from jou_lib.pipeline import legs

    legs.takes_loops(legs.ReferenceTrack(np.zeros(0, np.int64), np.zeros((0, 3, 3)), [], True, "", []), s)
    assert log == {"legs.split": {"legs"}}
