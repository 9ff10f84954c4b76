"""Several recording sessions pooled: each a setup and the recordings made with it.

A session is one setup — its topics, its reference, the body offset and clock of that day — and the
bags recorded with it. A user with several sessions (a mocap's rigid body defined anew each time,
another room, another robot configuration) lists them as (setup, bags) pairs, as the notebooks'
``SESSIONS`` parameter does::

    SESSIONS = [{"setup": "../data/setups/lab_a.yaml", "bags": ["../runs/a/*.bag"]},
                {"setup": "../data/setups/lab_b.yaml", "bags": ["../runs/b"], "name": "day-2"}]

An entry of ``bags`` is a bag, a baglist, a folder (its baglists; without any, its bags) or a glob,
relative to ``base``; ``name`` is optional (default: the setup's name, numbered when two sessions
share it). :func:`sessions` reads such a list (``None``: one session of a given setup and bags, the
notebooks' single-session default); :func:`session_legs` runs
:func:`jou_lib.pipeline.extract.extract_legs` per session, :func:`session_leg_tracks`
:func:`jou_lib.pipeline.pose_tracks.leg_tracks`, and :func:`session_table` any per-bag table (clock or
body offsets), each concatenated with a ``session`` column.

Trajectories: a baglist's title or a bag's stem. ``trajectories='keep'`` pools the same trajectory
over the sessions (the same commanded trajectory driven on two days is one group);
``trajectories='session'`` makes them distinct, ``"{session}/{trajectory}"`` (a trial is the
independent unit of a leave-one-trial-out test, and two sessions may both hold a ``trial_1``). With
one session nothing is renamed: the result is that of the single call.
"""

from __future__ import annotations

import glob
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import pandas as pd

from ..errors import JouError
from ..io.setup import Setup, as_setup

__all__ = ["Session", "TRAJECTORIES", "sessions", "session_runs", "session_legs", "session_leg_tracks", "session_table"]

#: How trajectories of several sessions are named (module docstring).
TRAJECTORIES = ("keep", "session")
_KEYS = {"setup", "bags", "name"}


@dataclass(frozen=True)
class Session:
    """One session: a name, its setup and its inputs (bags and baglists, in order)."""

    name: str
    setup: Setup
    inputs: tuple[Path, ...]


def _expand(entry: str | os.PathLike, base: Path, where: str) -> list[Path]:
    text = os.fspath(entry)
    path = Path(text) if Path(text).is_absolute() else base / text
    if glob.has_magic(text):
        found = sorted(Path(p) for p in glob.glob(str(path)))
    elif path.is_dir():
        found = sorted(path.glob("*.baglist")) or sorted(path.glob("*.bag"))
    else:
        found = [path] if path.exists() else []
    if not found:
        raise JouError(where, f"{text}: no bag, baglist or folder of them")
    return found


def sessions(
    spec: Sequence[Mapping] | None,
    *,
    base: str | os.PathLike = ".",
    setup: Setup | str | os.PathLike | None = None,
    bags: str | os.PathLike | Iterable[str | os.PathLike] | None = None,
) -> list[Session]:
    """The sessions of a ``SESSIONS`` list, or the one session of ``setup`` with ``bags``.

    Parameters
    ----------
    spec : list of dict, or None
        ``{"setup": path, "bags": [entries], "name": optional}`` per session (module docstring);
        ``None``: one session, ``setup`` and ``bags``.
    base : path
        Relative paths are taken from here (a notebook's folder).
    setup, bags
        The single session of ``spec = None`` (``bags``: one entry or several).

    Raises
    ------
    JouError
        A malformed entry (naming it and the key), a setup that cannot be read, an entry of ``bags``
        matching nothing, two sessions of one name.
    """
    base = Path(base)
    explicit = spec is not None
    if spec is None:
        if setup is None or bags is None:
            raise JouError("SESSIONS", "None means one session: give its setup and bags")
        entries = [bags] if isinstance(bags, (str, os.PathLike)) else list(bags)
        spec = [{"setup": setup, "bags": entries}]
    if isinstance(spec, (str, bytes, Mapping)) or not isinstance(spec, Sequence) or not spec:
        raise JouError("SESSIONS", f"a non-empty list of {{'setup': ..., 'bags': [...]}}, got {spec!r}")
    out: list[Session] = []
    for k, item in enumerate(spec, 1):
        where = f"SESSIONS[{k - 1}]"
        if not isinstance(item, Mapping) or not {"setup", "bags"} <= set(item) or set(item) - _KEYS:
            raise JouError(where, f"keys setup, bags and optionally name, got {item!r}")
        s = item["setup"]
        s = as_setup(s if isinstance(s, Setup) else (Path(s) if Path(s).is_absolute() else base / s))
        if explicit and s.session.by == "input":  # an entry of a sessions list is one session, its bags given loose too
            s = replace(s, session=replace(s.session, by="all"))
        entries = item["bags"]
        if isinstance(entries, (str, os.PathLike)) or not entries:
            raise JouError(f"{where}: bags", f"a non-empty list of bags, baglists, folders or globs, got {entries!r}")
        inputs = tuple(p for e in entries for p in _expand(e, base, f"{where}: bags"))
        out.append(Session(str(item.get("name") or ""), s, inputs))
    named = []
    for k, s in enumerate(out):
        name = s.name or s.setup.name
        if not s.name and sum((o.name or o.setup.name) == name for o in out) > 1:
            name = f"{name}-{k + 1}"
        named.append(replace(s, name=name))
    names = [s.name for s in named]
    if len(set(names)) != len(names):
        raise JouError("SESSIONS", f"two sessions named alike: {', '.join(names)}")
    _one_session_per_bag(named)
    return named


def _one_session_per_bag(named: list[Session]) -> None:
    """A bag in two sessions (each with its own setup: body, clock) has no one reading, and pooling
    both would count its legs twice: refused, naming it and both sessions."""
    from .inputs import file_key, read_inputs

    first: dict = {}
    for s in named:
        for bl in read_inputs(list(s.inputs)):
            for entry in bl.entries:
                key = file_key(entry.bag)
                other = first.setdefault(key, s.name)
                if other != s.name:
                    raise JouError("SESSIONS", f"{entry.bag.name} is in two sessions ({other}, {s.name}): a bag belongs to one "
                                               "session (its setup); list it once")  # fmt: skip


def _check(trajectories: str) -> None:
    if trajectories not in TRAJECTORIES:
        raise ValueError(f"trajectories must be one of {TRAJECTORIES}, got {trajectories!r}")


def _rename(several: bool, trajectories: str, session: str) -> Callable[[str], str]:
    if several and trajectories == "session":
        return lambda t: f"{session}/{t}"
    return lambda t: t


def _concat(parts: list[tuple[Session, pd.DataFrame]], trajectories: str) -> pd.DataFrame:
    several = len(parts) > 1
    frames, notes, skipped, offsets = [], [], [], {}
    for s, df in parts:
        name = _rename(several, trajectories, s.name)
        df = df.copy()
        if "trajectory" in df:
            df["trajectory"] = [name(t) for t in df["trajectory"]]
        df["session"] = s.name  # the sessions file's session names its legs (extract's own session within it is replaced)
        frames.append(df)
        prefix = f"{s.name}: " if several else ""
        notes += [prefix + n for n in df.attrs.get("notes", [])]
        skipped += [dict(r, session=s.name) for r in df.attrs.get("skipped", [])]
        offsets |= {name(k): v for k, v in df.attrs.get("clock_offset_s", {}).items()}
    out = pd.concat(frames, ignore_index=True)
    first = parts[0][1].attrs
    out.attrs = dict(first)
    out.attrs.update(notes=notes, skipped=skipped, setup=", ".join(s.setup.name for s, _ in parts),
                     sessions=[s.name for s, _ in parts])  # fmt: skip
    if any("clock_offset_s" in df.attrs for _, df in parts):
        out.attrs["clock_offset_s"] = offsets
    return out


def session_runs(sessions: Sequence[Session], *, trajectories: str = "keep") -> list[tuple[str, Path, Setup]]:
    """``(trajectory, bag, setup)`` of every bag given directly (not through a baglist), its
    trajectory named as :func:`session_leg_tracks` names it: for a per-bag study that needs each bag's
    setup (e.g. :func:`jou_lib.studies.sensitivity.clock_offset_sensitivity`)."""
    _check(trajectories)
    several = len(sessions) > 1
    return [(_rename(several, trajectories, s.name)(p.stem), p, s.setup) for s in sessions for p in s.inputs
            if p.suffix != ".baglist"]  # fmt: skip


def session_legs(sessions: Sequence[Session], *, return_tracks: bool = False, trajectories: str = "keep", **kwargs):
    """:func:`jou_lib.pipeline.extract.extract_legs` of every session with its setup, concatenated.

    ``kwargs`` go to ``extract_legs`` (``progress``, ``jobs``, ``salvage``, …). Returns the legs
    (with ``session``; ``attrs``: the notes prefixed with the session when there are several, the
    skipped legs with their session, ``sessions``) and, with ``return_tracks``, their tracks.
    """
    from .extract import extract_legs

    _check(trajectories)
    parts, tracks = [], []
    for s in sessions:
        res = extract_legs(list(s.inputs), setup=s.setup, return_tracks=return_tracks, **kwargs)
        df, tr = res if return_tracks else (res, [])
        parts.append((s, df))
        tracks += tr
    legs = _concat(parts, trajectories)
    return (legs, tracks) if return_tracks else legs


def session_leg_tracks(sessions: Sequence[Session], *, trajectories: str = "keep", **kwargs):
    """:func:`jou_lib.pipeline.pose_tracks.leg_tracks` of every session (pose references), concatenated:
    ``(legs, tracks)``, the tracks' ``trajectory`` named as the legs'. ``kwargs`` go to ``leg_tracks``
    (``length``, ``every``, ``odometry``)."""
    from .pose_tracks import leg_tracks

    _check(trajectories)
    several = len(sessions) > 1
    parts, tracks = [], []
    for s in sessions:
        df, tr = leg_tracks(list(s.inputs), s.setup, **kwargs)
        name = _rename(several, trajectories, s.name)
        parts.append((s, df))
        tracks += [replace(t, trajectory=name(t.trajectory)) for t in tr]
    return _concat(parts, trajectories), tracks


def session_table(sessions: Sequence[Session], fn: Callable[..., pd.DataFrame], *, trajectories: str = "keep") -> pd.DataFrame:
    """``fn(bags, setup)`` for every session (e.g. :func:`jou_lib.pipeline.pose_tracks.clock_offsets`,
    :func:`jou_lib.pipeline.pose_tracks.body_offsets`), concatenated with a ``session`` column and
    ``trajectory`` named as :func:`session_leg_tracks` names it."""
    _check(trajectories)
    return _concat([(s, fn(list(s.inputs), s.setup)) for s in sessions], trajectories)
