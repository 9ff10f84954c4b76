"""The reference of an imported recording (a mocap export or a TUM file), its clock, and the setup.

:class:`ReferenceSource` names a reference file and how to read it; :func:`read_reference` reads
it (:mod:`.motive`, :mod:`.vicon`, :mod:`.tum_pair`) and turns it into jou's Z-up frame;
:func:`write_import` writes the odometry and the reference into one bag and, on request, a setup
(SPEC §5) — both outputs all-or-nothing (:mod:`._outputs`).

**Clocks.** A mocap export counts time from its own zero (a take's first frame), on the mocap
PC's clock: it shares no epoch with the robot's log. Its stamps are placed at the odometry's first
stamp plus the export's own time — a convention, not a measurement — and the setup says
``clock_offset: auto`` with ``clock_search`` as wide as the longer of the two recordings, so that
jou's extraction finds the true offset from the two motions wherever the clocks started. A TUM
reference whose stamps overlap the odometry's is taken to share its clock (``clock_offset:
auto`` within the default search); one that does not is placed like a mocap export.

**The setup.** ``topics: {odom_filtered: /odom}`` (the wheel odometry is the odometry under test;
no ``odom_raw``, so jou's IMU-state rule does not apply), ``reference: {kind: pose, topic:
/reference/pose, body_in_base: auto}`` unless the body's pose is given, legs of
:data:`LEG_LENGTH_M` by distance, groups by measured velocity in bins drawn from this recording's
own speeds (:func:`measured_bins`; edit them for an experiment of several runs).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import JouError
from ._mocap import UP_AXES, MocapTrack, planar, pose_table, to_z_up
from ._outputs import check_tables, write_import_outputs

__all__ = [
    "REFERENCE_TOPIC",
    "REFERENCE_KINDS",
    "LEG_LENGTH_M",
    "ReferenceSource",
    "parse_reference",
    "read_reference",
    "measured_bins",
    "ImportResult",
    "write_import",
    "import_mocap",
]

#: The reference's topic in the bags of the generic importers.
REFERENCE_TOPIC = "/reference/pose"
#: The reference files the importers read.
REFERENCE_KINDS = ("motive", "vicon", "tum")
#: ``legs.length`` of a written setup unless stated (m).
LEG_LENGTH_M = 0.5


@dataclass(frozen=True)
class ReferenceSource:
    """A reference file and how to read it.

    Attributes
    ----------
    kind : {'motive', 'vicon', 'tum'}
    path : str
    object : str or None
        The rigid body / object (default: the export's only one).
    up : {'y', 'z'} or None
        The export's up axis (default: Motive Y, Vicon and TUM Z).
    angles : {'helical', 'euler-xyz'} or None
        Vicon only: how RX RY RZ are read (default helical).
    euler : {'intrinsic', 'extrinsic'}
        How Euler angles are read (Motive Euler rotation types, Vicon euler-xyz).
    length_unit : {'m', 'cm', 'mm'} or None
        Motive only, for an export without ``Length Units``.
    time_unit : {'s', 'ms', 'us', 'ns'} or None
        TUM only (default s, the format's unit).
    """

    kind: str
    path: str
    object: str | None = None
    up: str | None = None
    angles: str | None = None
    euler: str = "intrinsic"
    length_unit: str | None = None
    time_unit: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in REFERENCE_KINDS:
            raise JouError("--reference", f"unknown kind {self.kind!r}; expected {', '.join(REFERENCE_KINDS)} (KIND:FILE)")
        if self.up is not None and self.up not in UP_AXES:
            raise JouError("--up", f"expected y or z, got {self.up!r}")
        if self.euler not in ("intrinsic", "extrinsic"):
            raise JouError("--euler", f"expected intrinsic or extrinsic, got {self.euler!r}")
        if self.angles is not None and self.kind != "vicon":
            raise JouError("--angles", f"applies to Vicon exports only, not to {self.kind}")
        if self.length_unit is not None and self.kind != "motive":
            raise JouError("--length-unit", f"applies to Motive exports only (Vicon states its units), not to {self.kind}")
        if self.object is not None and self.kind == "tum":
            raise JouError("--object", "a TUM file holds one trajectory: --object applies to mocap exports")


def parse_reference(text: str, **options) -> ReferenceSource:
    """``'motive:take.csv'`` → a :class:`ReferenceSource` (``options`` as its attributes)."""
    kind, sep, path = text.partition(":")
    if not sep or not path:
        raise JouError("--reference", f"expected KIND:FILE with KIND one of {', '.join(REFERENCE_KINDS)}, got {text!r}")
    return ReferenceSource(kind=kind, path=path, **{k: v for k, v in options.items() if v is not None})


def read_reference(src: ReferenceSource) -> MocapTrack:
    """Read a reference file; its positions and orientations turned into a Z-up world."""
    if src.kind == "motive":
        from .motive import read_motive_csv

        tr = read_motive_csv(src.path, src.object, up=src.up or "y", euler=src.euler, length_unit=src.length_unit)
    elif src.kind == "vicon":
        from .vicon import read_vicon_track

        tr = read_vicon_track(src.path, src.object, up=src.up or "z", angles=src.angles or "helical", euler=src.euler)
    else:
        from ._tumfile import read_tum_track

        tr = read_tum_track(src.path, time_unit=src.time_unit or "s", up=src.up or "z")
    pos, rot = to_z_up(tr.position_m, tr.rotation, tr.up)
    return MocapTrack(tr.path, tr.object, tr.t_ns, pos, rot, "z", tr.own_zero, tr.missing, tr.notes, tr.lines)


def _round2(v: float) -> float:
    """``v`` rounded up to two significant digits (a bin edge)."""
    if v <= 0 or not math.isfinite(v):
        return v
    e = math.floor(math.log10(v)) - 1
    return math.ceil(v / 10**e) * 10**e


def measured_bins(vx: np.ndarray, wz: np.ndarray) -> tuple[list[float], list[float]]:
    """Bin edges for ``groups: {by: measured}`` from a recording's own velocities.

    ``v`` = 1.25 × the 98th percentile of |vx| while moving, ``w`` likewise of |wz|; vx edges
    ``[−v, −v/5, v/5, v]`` (the bin around 0, turning on the spot, is skipped by the extraction;
    only ``[−v/5, v/5, v]`` if the robot never drives backward faster than v/5), vθ edges
    ``[−w, −w/3, −w/10, w/10, w/3, w]``, each rounded up to two digits. A starting point, said so
    in the setup: a study of several runs fixes its bins once for all of them.
    """
    vx, wz = np.asarray(vx, dtype=float), np.asarray(wz, dtype=float)
    moving = (np.abs(vx) > 0.05 * np.percentile(np.abs(vx), 98)) | (np.abs(wz) > 0.05 * np.percentile(np.abs(wz), 98))
    if not moving.any():
        moving = np.ones_like(vx, dtype=bool)
    v = _round2(1.25 * float(np.percentile(np.abs(vx[moving]), 98))) or 1.0
    w = _round2(1.25 * float(np.percentile(np.abs(wz[moving]), 98))) or 1.0
    backward = float(np.mean(vx[moving] < -v / 5)) > 0.02
    vx_edges = ([-v] if backward else []) + [-_round2(v / 5), _round2(v / 5), v]
    vt = [_round2(w / 10), _round2(w / 3), w]
    return vx_edges, [-vt[2], -vt[1], -vt[0], *vt]


@dataclass(frozen=True)
class ImportResult:
    """What a generic importer wrote.

    Attributes
    ----------
    bag : Path
    setup : Path or None
    topics : dict, topic → message type
    setup_doc : dict or None, the setup written
    notes : list of str, one line each for stderr
    """

    bag: Path
    setup: Path | None
    topics: dict[str, str]
    setup_doc: dict | None
    notes: list[str]


def _duration_s(t_ns: np.ndarray) -> float:
    return float((int(t_ns[-1]) - int(t_ns[0])) * 1e-9)


def write_import(
    out_bag: str | os.PathLike,
    odom,
    reference: ReferenceSource | MocapTrack | None,
    *,
    setup_out: str | os.PathLike | None = None,
    body_in_base: Sequence[float] | None = None,
    leg_length_m: float | None = None,
    compression: str | None = None,
    notes: list[str] | None = None,
    source: str = "jou import",
    wheels: dict | None = None,
    odom_input: str | os.PathLike | None = None,
) -> ImportResult:
    """Write the odometry (``/odom``) and the reference (:data:`REFERENCE_TOPIC`) into a bag, and a setup.

    Parameters
    ----------
    out_bag : path
    odom : DataFrame, a nav_msgs/Odometry table (the odometry under test)
    reference : ReferenceSource (read here), MocapTrack (already read, Z up) or None
    setup_out : path, optional; needs a reference
    body_in_base : [x, y, yaw], optional (default ``auto``)
    leg_length_m : float, optional (default :data:`LEG_LENGTH_M`)
    compression : None, 'bz2' or 'lz4'
    notes : the importer's notes so far (extended and returned)
    source : what wrote the files, for the setup's header
    wheels : the odometry's nominal wheels for the setup's ``wheels`` (an odometry integrated from ticks)
    odom_input : the file the odometry was made from (named when its numbers are absurd)
    """
    from ..io.bags import write_bag
    from .setup_yaml import pose_setup, setup_text

    notes = list(notes or [])
    odom_topic = odom.attrs.get("topic", "/odom")
    topics = {odom_topic: ("nav_msgs/msg/Odometry", odom)}
    setup = header = None
    if body_in_base is not None:
        b = [float(v) for v in body_in_base]
        if len(b) != 3 or not all(math.isfinite(v) for v in b):
            raise JouError("--body-in-base", f"must be three finite numbers [x, y, yaw] (m, m, rad), got {list(body_in_base)}")
    if leg_length_m is not None and not (math.isfinite(leg_length_m) and leg_length_m > 0):
        raise JouError("--leg-length", f"must be a finite number > 0 (m), got {leg_length_m!r}")
    if reference is not None:
        tr = read_reference(reference) if isinstance(reference, ReferenceSource) else reference
        notes += tr.notes
        t_odo = odom["stamp_ns"].to_numpy()
        rname = Path(tr.path).name
        overlap = tr.t_ns[0] <= t_odo[-1] and t_odo[0] <= tr.t_ns[-1]
        if tr.own_zero or not overlap:
            shift = int(t_odo[0]) - int(tr.t_ns[0])
            t_ref = tr.t_ns + shift
            search = float(max(10, math.ceil(max(_duration_s(t_odo), _duration_s(tr.t_ns)))))
            why = "counts from its own zero" if tr.own_zero else "does not overlap the odometry's time"
            clock_note = (
                f"{rname}: the reference's clock {why}: it is on another clock than the robot's. Its first sample is "
                f"stamped at the odometry's first stamp (a convention; shift {shift * 1e-9:+.9f} s); the setup says "
                f"clock_offset: auto, clock_search: {search:g} s (the longer recording's duration, at least 10 s), for jou extract to find the offset"
            )
        else:
            t_ref, search = tr.t_ns, None
            clock_note = (
                f"{rname}: the reference's stamps overlap the odometry's: taken to share its clock; the setup says "
                "clock_offset: auto (the residual offset is estimated and reported by jou extract)"
            )
        notes.append(clock_note)
        ref = pose_table(t_ref, tr.position_m, tr.rotation, frame_id="reference")
        if ref["stamp_ns"].iloc[-1] >= 2**32 * 1_000_000_000:
            raise JouError(tr.path, "the reference's stamps, placed after the odometry's start, pass the ROS1 time range (2**32 s)")
        topics[REFERENCE_TOPIC] = ("geometry_msgs/msg/PoseStamped", ref)
        xyyaw = planar(tr.position_m, tr.rotation)
        tilt = np.degrees(np.max(np.arccos(np.clip(tr.rotation.apply([0.0, 0.0, 1.0])[:, 2], -1.0, 1.0))))
        notes.append(
            f"{rname}: reference {REFERENCE_TOPIC}: {len(ref)} poses over {_duration_s(t_ref):.2f} s, "
            f"{float(np.sum(np.hypot(*np.diff(xyyaw[:, :2], axis=0).T))):.3f} m of path; the body's z axis is at most "
            f"{tilt:.1f} deg from vertical" + ("" if tilt < 20 else " — is the up axis right (--up)?")
        )
        if setup_out is not None:
            vx_edges, vt_edges = measured_bins(odom["vx"].to_numpy(), odom["wz"].to_numpy())
            d0 = LEG_LENGTH_M if leg_length_m is None else float(leg_length_m)
            bib = "auto" if body_in_base is None else [float(v) for v in body_in_base]
            setup = pose_setup(
                Path(out_bag).stem, {"odom_filtered": odom_topic}, REFERENCE_TOPIC, bib, "auto", d0, vx_edges, vt_edges,
                clock_search=search, wheels=wheels,
            )  # fmt: skip
            header = (
                f"Setup of {Path(out_bag).name}, written by {source} and {rname}.\n"
                f"odom_filtered: the odometry under test ({odom_topic}); no odom_raw, so the IMU-state rule does not apply.\n"
                + clock_note.split(": ", 1)[1] + ".\n"
                + ("body_in_base: auto (estimated per bag from the motion by jou extract).\n" if body_in_base is None else "body_in_base: stated.\n")
                + f"legs.length {d0:g} m ({'stated' if leg_length_m is not None else 'the default'}); groups: bins from this "
                "recording's own velocities (jou_lib.importers.reference.measured_bins): fix them once for a study of several runs."
            )
    elif setup_out is not None:
        raise JouError("--setup-out", "a setup needs a reference in the bag")

    check_tables({odom_topic: topics[odom_topic]}, odom_input if odom_input is not None else out_bag)
    check_tables({t: v for t, v in topics.items() if t != odom_topic}, tr.path if reference is not None else out_bag)

    def _bag(p: Path) -> None:
        write_bag(p, topics, compression=compression)

    def _setup(p: Path) -> None:
        from ..io.common import atomic_write

        with atomic_write(p, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(setup_text(setup, header))

    write_import_outputs(out_bag, _bag, setup_out, _setup if setup_out is not None else None)
    return ImportResult(
        bag=Path(out_bag), setup=Path(setup_out) if setup_out is not None else None,
        topics={t: mt for t, (mt, _) in topics.items()}, setup_doc=setup, notes=notes,
    )  # fmt: skip


def import_mocap(
    kind: str,
    export: str | os.PathLike,
    out_bag: str | os.PathLike,
    *,
    object_name: str | None = None,
    up: str | None = None,
    angles: str | None = None,
    euler: str = "intrinsic",
    length_unit: str | None = None,
    setup_out: str | os.PathLike | None = None,
    compression: str | None = None,
) -> ImportResult:
    """A motion-capture export alone (``kind`` 'motive' or 'vicon') → a bag with its PoseStamped.

    The poses are in jou's Z-up frame on the export's own clock (from its own zero). A setup needs
    the odometry in the same bag, so ``setup_out`` is refused, saying what to do instead
    (:func:`jou_lib.importers.ticks.import_ticks` with the export as its reference).
    """
    from ._outputs import check_import_outputs

    if kind not in ("motive", "vicon"):
        raise JouError("jou import", f"not a motion-capture export kind: {kind!r} (motive or vicon)")
    if setup_out is not None:
        raise JouError(
            "--setup-out",
            f"a setup needs the odometry under test in the same bag: give the export as the reference of the "
            f"wheel log (jou import ticks TICKS.csv … --reference {kind}:{os.fspath(export)} --setup-out …)",
        )
    check_import_outputs(out_bag, None, [export])
    src = ReferenceSource(kind, os.fspath(export), object=object_name, up=up, angles=angles, euler=euler, length_unit=length_unit)
    tr = read_reference(src)
    notes = list(tr.notes)
    ref = pose_table(tr.t_ns, tr.position_m, tr.rotation, frame_id="reference")
    notes.append(f"{Path(tr.path).name}: {REFERENCE_TOPIC}: {len(ref)} poses, stamped from the export's own zero (t = 0)")
    from ..io.bags import write_bag

    check_tables({REFERENCE_TOPIC: ("geometry_msgs/msg/PoseStamped", ref)}, tr.path)
    write_import_outputs(out_bag, lambda p: write_bag(p, {REFERENCE_TOPIC: ("geometry_msgs/msg/PoseStamped", ref)}, compression=compression))
    return ImportResult(Path(out_bag), None, {REFERENCE_TOPIC: "geometry_msgs/msg/PoseStamped"}, None, notes)
