"""``jou inspect``: what a folder of bags holds, and a draft setup for it.

Per bag, every topic's type, message count, rate, duration, gaps and header-stamp vs receive-time
offset and jitter (:func:`jou_lib.studies.bag_survey.timing`); the topics that could play each role
of a setup, by type and content (:func:`~jou_lib.studies.bag_survey.candidate_roles`); and the
sessions ``jou calibrate SETUP INPUT…`` would form of the inputs (one per input,
:func:`jou_lib.pipeline.calibration_legs.calibration_inputs`).

With ``write_setup``, a draft setup (:func:`jou_lib.studies.setup_draft.draft_setup`) is written —
``auto`` where jou estimates a value from the motion, a comment on every key — and checked: the
legs of the first bag are extracted with it (:func:`jou_lib.pipeline.extract.extract_legs`) and the
alignment's result (the clock and body offsets found, the legs) or the one-line reason it fails is
reported. The file is never written over: an existing file, or one of the bags, is refused before
any bag is read.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import JouError
from ..pipeline.inputs import folder_bags, is_bag_path

__all__ = ["BagSurvey", "Inspection", "bags_of", "survey_bag", "inspect", "report_lines"]

@dataclass(frozen=True)
class BagSurvey:
    """One bag's topics, surveyed."""

    path: Path
    topics: tuple  # of jou_lib.studies.bag_survey.TopicSurvey


@dataclass
class Inspection:
    """What :func:`inspect` found: the bags, the sessions, the draft, the check."""

    bags: list[BagSurvey]
    sessions: list[tuple[str, list[Path]]]
    draft: object  # jou_lib.studies.setup_draft.Draft
    roles: dict
    written: Path | None = None
    check: list[str] = field(default_factory=list)
    check_ok: bool = False
    next_command: str = ""  # the arguments of the jou calibrate the draft is written for

    def text(self) -> str:
        """The report, as ``jou inspect`` prints it."""
        return "\n".join(report_lines(self))


def bags_of(inputs: Sequence[str | os.PathLike]) -> list[Path]:
    """The bags of the inputs, in order, each once: a bag; a baglist's bags; a folder's baglists'
    bags, or without baglists its bags (as ``jou calibrate`` reads a folder)."""
    from ..io.baglist import parse_baglist

    out: list[Path] = []
    for item in inputs:
        p = Path(item)
        if not p.exists():
            raise JouError(str(item), "no such bag, baglist or folder")
        if is_bag_path(p):
            found = [p]
        elif p.is_dir():
            lists = sorted(p.glob("*.baglist"))
            found = [e.bag for bl in lists for e in parse_baglist(bl).entries] if lists else folder_bags(p)
            if not found:
                raise JouError(str(item), "a folder with no bag or baglist in it")
        else:
            found = [e.bag for e in parse_baglist(p).entries]
        out += [b for b in found if b not in out]
    return out


def survey_bag(path: str | os.PathLike) -> BagSurvey:
    """Every topic of one bag, surveyed (:func:`jou_lib.studies.bag_survey.survey_topic`); a 3-point
    PoseArray also gets each odometry's path between its measurements."""
    from ..io.bags import SUPPORTED_MSGTYPES, list_topics
    from ..io.bags.reader import read_columns
    from ..studies.bag_survey import ODOMETRY, paths_between, survey_topic

    path = Path(path)
    try:
        present = list_topics(path)
        readable = [t for t, m in present.items() if m in SUPPORTED_MSGTYPES]
        cols = read_columns(path, readable) if readable else {}
    except JouError as err:
        if "cannot read" in err.what and path.suffix == ".bag":
            raise JouError(err.where, f"{err.what.rstrip('.')}; a bag cut short: jou extract --salvage reads it up to its last "
                                      "complete chunk, rosbag reindex mends one without its index") from None  # fmt: skip
        if "cannot read" in err.what and Path(err.where).suffix == ".mcap":  # the file itself, or one in a folder
            raise JouError(err.where, f"{err.what.rstrip('.')}; an MCAP cut short (a recording killed) has no summary: "
                                      "mcap recover (the MCAP command-line tool) writes a readable copy") from None  # fmt: skip
        raise
    out = []
    for topic, msgtype in present.items():
        c = cols.get(topic)
        s = survey_topic(topic, msgtype, c.data if c is not None else None, c.attrs if c is not None else None)
        if s.triplets is not None:
            from dataclasses import replace

            import numpy as np

            ev = c.data["time_ns"]
            ref_chord = np.hypot(np.diff(c.data["x3"]), np.diff(c.data["y3"]))  # the position reflector
            legs = {o: (*paths_between(cols[o].data["time_ns"], cols[o].data["x"], cols[o].data["y"], ev), ref_chord)
                    for o in cols if present[o] == ODOMETRY}  # fmt: skip
            s = replace(s, legs_m=legs)
        out.append(s)
    return BagSurvey(path, tuple(out))


def _layouts() -> dict:
    """The triplet layouts of the setups jou carries (data/setups), by file name."""
    from ..io.setup import DEFAULT_SETUP, TripletReference, load_setup

    out = {}
    for p in sorted(DEFAULT_SETUP.parent.glob("*.yaml")):
        try:
            s = load_setup(p)
        except JouError:
            continue
        if isinstance(s.reference, TripletReference):
            out[f"data/setups/{p.name}"] = s.reference
    return out


def _check_target(target: str | os.PathLike, bags: Sequence[Path], inputs: Sequence[str | os.PathLike]) -> Path:
    from ..io.common import check_output, refuse_inputs

    if os.fspath(target) == "":
        raise JouError("--write-setup", "an empty path; give a file name (SETUP.yaml)")
    refuse_inputs([target], [*inputs, *bags])
    p = Path(target)
    if p.exists() or p.is_symlink():
        raise JouError(str(target), "exists; jou inspect never writes over a file (give a new name, or remove it)")
    return check_output(p)


def _leg_path(bags: Sequence[BagSurvey], roles: dict) -> tuple[float, str] | None:
    """Triplets: the median path between two measurements in the reference's scale
    (:func:`jou_lib.studies.bag_survey.reference_leg_length`), over every bag."""
    import numpy as np

    from ..studies.bag_survey import reference_leg_length

    if not roles.get("triplets") or not roles.get("odom_filtered"):
        return None
    tri, odo = roles["triplets"][0].topic, roles["odom_filtered"][0].topic
    parts = [s.legs_m[odo] for b in bags for s in b.topics if s.topic == tri and odo in s.legs_m]
    if not parts:
        return None
    d, how = reference_leg_length(*(np.concatenate([p[k] for p in parts]) for k in range(3)))
    return (d, how) if math.isfinite(d) else None


def _name(inputs: Sequence[str | os.PathLike]) -> str:
    p = Path(inputs[0]).resolve()
    return (p.name if p.is_dir() else p.stem) or "robot"


def inspect(inputs: Sequence[str | os.PathLike], write_setup: str | os.PathLike | None = None) -> Inspection:
    """Survey the bags of ``inputs`` and (``write_setup``) write and check a draft setup (module
    docstring).

    Raises
    ------
    JouError
        No input, an unreadable bag, a ``write_setup`` that exists or is an input; with
        ``write_setup``, bags that give no odometry or no reference (nothing is written then).
    """
    from ..io.setup import default_setup
    from ..pipeline.calibration_legs import calibration_inputs
    from ..studies.setup_draft import draft_setup, session_roles

    if not inputs:
        raise JouError("inspect", "no bag, baglist or folder given")
    bags = bags_of(inputs)
    target = _check_target(write_setup, bags, inputs) if write_setup is not None else None
    surveys = [survey_bag(b) for b in bags]
    topics = [s for b in surveys for s in b.topics]
    roles = session_roles(topics)
    draft = draft_setup(_name(inputs), topics, layouts=_layouts(), leg_path_m=_leg_path(surveys, roles))
    sessions = [(s.name, [b for b in bags_of(s.inputs)]) for s in calibration_inputs(default_setup(), inputs)]
    res = Inspection(surveys, sessions, draft, roles)
    if target is None:
        return res
    fatal = [p for p in draft.problems if p.startswith(("topics.odom_filtered", "reference:"))] + _not_everywhere(draft, surveys)
    if fatal:
        where = str(inputs[0]) if len(inputs) == 1 else f"{len(bags)} bags"
        raise JouError(where, f"{fatal[0]}; no setup written")
    res.next_command = f"{os.fspath(write_setup)} {' '.join(os.fspath(i) for i in inputs)} --out calib/"
    _write(res, target, inputs)
    res.check, res.check_ok = _check(target, bags[0])
    return res


def _not_everywhere(draft, surveys: Sequence[BagSurvey]) -> list[str]:
    """The draft's topics that some bags lack: one setup cannot read those bags."""
    doc = draft.doc
    used = [*doc.get("topics", {}).values(), doc.get("reference", {}).get("topic")]
    out = []
    for t in (u for u in used if u):
        lacking = [b.path.name for b in surveys if t not in {s.topic for s in b.topics}]
        if lacking:
            out.append(f"{t} is missing from {', '.join(lacking)}: these bags need a setup of their own (inspect them apart)")
    return out


def _write(res: Inspection, target: Path, inputs: Sequence[str | os.PathLike]) -> None:
    from ..io.common import atomic_write
    from ..studies.setup_draft import render_yaml

    names = " ".join(Path(i).name for i in inputs)
    header = [f"A draft setup (SPEC §5) written by jou inspect from {names}: check every value, then",
              f"jou calibrate {res.next_command}"]  # fmt: skip
    text = render_yaml(res.draft, header)
    with atomic_write(target) as fh:
        fh.write(text)
    res.written = target


def _check(setup_path: Path, bag: Path) -> tuple[list[str], bool]:
    """Legs of one bag extracted with the draft: the notes (clock and body offsets) and the count,
    or the one-line reason it fails."""
    from ..io.setup import load_setup
    from ..pipeline.extract import extract_legs

    try:
        setup = load_setup(setup_path)
        legs = extract_legs(bag, setup=setup, jobs=1)
    except JouError as err:
        return [f"check on {bag.name}: fails: {err}"], False
    lines = [f"check: {note}" for note in legs.attrs.get("notes", [])]
    lines.append(f"check on {bag.name}: {len(legs)} legs extracted with {setup_path.name}")
    return lines, True


def _f(x: float, fmt: str) -> str:
    return format(x, fmt) if math.isfinite(x) else "-"


def _topic_line(s) -> str:
    kind = s.msgtype.replace("/msg/", "/")
    if s.timing is None:
        return f"  {s.topic:<34} {kind:<34} (not read by jou)"
    t = s.timing
    gaps = f"{t.gaps} gaps (max {_f(t.max_gap_s, '.3f')} s)"
    off = f"receive - stamp {_f(t.stamp_offset_s, '+.3f')} s, jitter {_f(t.jitter_s, '.3f')} s"
    back = f", {t.stamps_back} stamps back" if t.stamps_back else ""
    move = f", path {s.motion.path_m:.2f} m" if s.motion is not None else ""
    return (f"  {s.topic:<34} {kind:<34} {t.count:>7} msgs {_f(t.rate_hz, '7.1f')} Hz {_f(t.duration_s, '8.1f')} s  "
            f"{gaps}, {off}{back}{move}")  # fmt: skip


def report_lines(res: Inspection) -> list[str]:
    """The report's lines: bags and topics, candidate roles, sessions, the draft and its check."""
    lines = []
    for b in res.bags:
        lines.append(f"{b.path.name}: {len(b.topics)} topics")
        lines += [_topic_line(s) for s in b.topics]
    lines.append("candidate roles:")
    for role, cands in res.roles.items():
        if cands:
            lines += [f"  {role:<13} {c.topic}: {c.why}" for c in cands]
    missing = [r for r in ("odom_filtered", "pose", "triplets") if not res.roles.get(r)]
    if "odom_filtered" in missing:
        lines.append("  no odometry: no nav_msgs/Odometry topic that moves")
    if "pose" in missing and "triplets" in missing and not res.roles.get("position"):
        lines.append("  no reference: no pose or triplet topic that moves with the odometry")
    lines.append(f"sessions (jou calibrate SETUP {' '.join(n for n, _ in res.sessions)}):")
    for name, bags in res.sessions:
        lines.append(f"  {name}: {len(bags)} bag(s): {', '.join(b.name for b in bags)}")
        lines += [f"  {name}: note: {n}" for n in _differences([b for b in res.bags if b.path in bags])]
    for p in res.draft.problems:
        lines.append(f"draft setup: to do: {p}")
    if res.written is not None:
        lines.append(f"draft setup -> {res.written}")
        lines += res.check
        if res.check_ok and not res.draft.problems:
            lines.append(f"next: read {res.written.name}, then jou calibrate {res.next_command}")
    return lines


def _differences(bags: Sequence[BagSurvey]) -> list[str]:
    """The topics (or types) that not every bag of a session has: one setup may not fit them all."""
    seen: dict[str, set[str]] = {}
    for b in bags:
        for s in b.topics:
            seen.setdefault(f"{s.topic} ({s.msgtype.replace('/msg/', '/')})", set()).add(b.path.name)
    names = {b.path.name for b in bags}
    return [f"{t} is missing from {', '.join(sorted(names - have))}" for t, have in seen.items() if have != names]
