"""The two outputs of every ``jou import``: the bag and its setup, checked first, written together.

:func:`check_import_outputs` runs before any work: each output is a usable file path
(:func:`jou_lib.io.common.check_output`), the bag is named ``*.bag``, the setup is not the bag, and
neither is one of the inputs (:func:`jou_lib.io.common.refuse_inputs`: the raw log, the mocap
export, the ``.mat``, under their names or a link). :func:`write_import_outputs` writes both into
temporary folders beside their targets and renames them into place only when both are complete
(interrupts wait for the renames), so a failure — a setup that cannot be written, a full disk,
a signal — leaves every earlier file as it was and no temporary file. What is not covered: the
renames themselves, one per output folder, after both files are complete (a bag and a setup in two
folders, the second folder's rename failing after the first succeeded).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterable
from pathlib import Path

from ..errors import JouError
from ..io.common import check_output, deferred_interrupts, publish_folder, refuse_inputs, temporary_folder

__all__ = ["check_import_outputs", "check_tables", "write_import_outputs"]


def _same(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.abspath(a) == os.path.abspath(b)


def check_import_outputs(
    out_bag: str | os.PathLike, setup_out: str | os.PathLike | None, inputs: Iterable[str | os.PathLike | None]
) -> None:
    """Refuse unusable outputs before any work (see the module docstring).

    Raises
    ------
    JouError
        naming ``--out`` / ``--setup-out`` (an empty path) or the output path.
    """
    for flag, p in (("--out", out_bag), ("--setup-out", setup_out)):
        if p is not None and os.fspath(p) == "":
            raise JouError(flag, "an empty path; give a file name")
    check_output(out_bag)
    if Path(out_bag).suffix != ".bag":
        raise JouError(os.fspath(out_bag), "a ROS1 bag must be named *.bag")
    outputs = [out_bag]
    if setup_out is not None:
        check_output(setup_out)
        if _same(Path(setup_out), Path(out_bag)):
            raise JouError(os.fspath(setup_out), f"is also the bag's output (--out {os.fspath(out_bag)}); give the setup another name")
        outputs.append(setup_out)
    refuse_inputs(outputs, list(inputs))


def check_tables(topics: dict, source: str | os.PathLike) -> None:
    """Every number a bag would hold is finite, and every position within
    :data:`~jou_lib.core.geometry.MAX_POSITION_M`: else a :class:`JouError` naming ``source`` (the input),
    the topic, the column and the message. ``topics``: topic → (msgtype, table), as
    :func:`jou_lib.io.bags.write_bag` takes them. (Huge values in an input are computed with
    the floating-point warnings silenced; this is where they are refused.)"""
    import numpy as np

    from ..core.geometry import MAX_POSITION_M

    for topic, (_, df) in topics.items():
        for col in df.columns:
            if col in ("stamp_ns", "time_ns") or df[col].dtype.kind not in "fiu":
                continue
            v = df[col].to_numpy(dtype=float)
            limit = MAX_POSITION_M if col in ("x", "y", "z") else np.inf
            with np.errstate(invalid="ignore"):
                bad = np.flatnonzero(~(np.abs(v) <= limit) | ~np.isfinite(v))
            if len(bad):
                k = int(bad[0])
                why = "not finite" if not np.isfinite(v[k]) else f"beyond {MAX_POSITION_M:g} m (MAX_POSITION_M)"
                raise JouError(os.fspath(source), f"{topic}: {col} of message {k + 1} is {v[k]:.3g}: {why}; the input holds "
                                                  f"absurd values (or the options scale it so: --radius, --ticks-per-rev, units)")  # fmt: skip


def write_import_outputs(
    out_bag: str | os.PathLike,
    write_bag: Callable[[Path], None],
    setup_out: str | os.PathLike | None = None,
    write_setup: Callable[[Path], None] | None = None,
) -> None:
    """Write the bag (and the setup) all-or-nothing.

    Parameters
    ----------
    out_bag : path
    write_bag : called with the temporary path to write the bag to
    setup_out : path, optional
    write_setup : called with the temporary path to write the setup to (with ``setup_out``)
    """
    jobs = [(Path(out_bag), write_bag)]
    if setup_out is not None:
        if write_setup is None:
            raise ValueError("setup_out needs write_setup")
        jobs.append((Path(setup_out), write_setup))
    with contextlib.ExitStack() as stack:
        staged: dict[Path, Path] = {}  # target folder -> its temporary folder
        for target, _ in jobs:
            folder = Path(os.path.abspath(target)).parent
            if folder not in staged:
                staged[folder] = stack.enter_context(temporary_folder(target, os.fspath(target)))
        names: dict[Path, list[str]] = {f: [] for f in staged}
        for target, write in jobs:
            folder = Path(os.path.abspath(target)).parent
            tmp = staged[folder]
            staged_path = tmp / target.name
            try:
                write(staged_path)
            except JouError as err:  # name the output as given, not its temporary path
                if err.where.startswith(str(staged_path)):
                    raise JouError(os.fspath(target) + err.where[len(str(staged_path)) :], err.what) from err
                raise
            names[folder].append(target.name)
        with deferred_interrupts():  # both renamed, or (on an interrupt before this) neither
            for folder, tmp in staged.items():
                publish_folder(tmp, folder, names[folder])
