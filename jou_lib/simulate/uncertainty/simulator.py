"""The entry point, :func:`simulate_uncertainty`: the checks, the plan drawn and driven bag by bag,
every file written together.
"""

from __future__ import annotations

import csv
import math
import os
import shutil
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ...errors import JouError
from ...io.setup import SIDES, Setup, TripletReference, as_setup
from ...core.geometry import se2
from ...io.formats import read_model
from ...models.physical import PhysicsParams
from ...io.formats import write_physical_model
from ...io.formats import read_stats
from ...io.common import (
    check_output, deferred_interrupts, make_temporary_folder, missing_folders, publish_folder, refuse_inputs,
    relocated, remove_empty_folders, require_regular_file,
)  # fmt: skip
from .draw import _draw_segment, _duration_s
from .motion import _Bag
from .parameters import (
    CHECKPOINTS_M, HEADING_IN_L_RAD, ImuOutage, LEICA_DISTANCE_M, MAX_LEG_S, MAX_LOOPS, MAX_RECORDING_H,
    PUBLISHED_STATISTICS, TRUTH_CHECKPOINT_COLUMNS, TRUTH_LEGS_COLUMNS, _BREAK_S, _EPOCH_NS, _REBOOT_S,
)  # fmt: skip
from .plan import _check_physics, _plan_duration_s, _plan_from_model, _plan_from_physics, _plan_from_stats
from .tables import _bag_tables

__all__ = ["SimulationResult", "simulate_uncertainty"]


@dataclass(frozen=True)
class SimulationResult:
    """What :func:`simulate_uncertainty` wrote (all paths inside ``out_dir``)."""

    out_dir: Path
    bags: tuple[Path, ...]
    baglists: tuple[Path, ...]
    truth: Path  # truth.csv (a STATS.csv) or truth.yaml (a MODEL.yaml)
    truth_legs: Path  # truth_legs.csv, one row per leg
    seed: int
    n_legs: int
    truth_checkpoints: Path | None = None  # physics mode: truth_checkpoints.csv


# --- the entry point -------------------------------------------------------------------------


def _load_truth(truth):
    """(kind, path, content): kind 'default', 'stats' or 'model'."""
    if truth is None:
        path = PUBLISHED_STATISTICS
        if not path.is_file():
            raise JouError(str(path), "the thesis's published statistics are missing; pass a truth file")
        return "default", path, read_stats(path)
    path = require_regular_file(truth)  # a device (/dev/zero) is refused, not read forever
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return "stats", path, read_stats(path)
    if suffix in (".yaml", ".yml"):
        return "model", path, read_model(path)
    raise JouError(str(path), "a truth must be a STATS.csv (.csv) or a MODEL.yaml (.yaml, .yml)")


def _fmt(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return str(v)


def simulate_uncertainty(
    out_dir: str | os.PathLike,
    seed: int = 0,
    truth: str | os.PathLike | None = None,
    loops: int | None = None,
    imu_faults: int | Mapping[str, int] | None = None,
    outliers: bool = True,
    compression: str | None = None,
    progress: bool = False,
    physics: PhysicsParams | None = None,
    checkpoints: tuple[float, ...] = CHECKPOINTS_M,
    imu_outage: ImuOutage | None = None,
    setup: Setup | str | os.PathLike | None = None,
) -> SimulationResult:
    """Simulate experiment 3 (§6.4): bags, baglists and the ground truth into ``out_dir``.

    Parameters
    ----------
    out_dir : path
        Output folder; created, or files in it replaced one by one if it exists.
    seed : int
        Seed of the numpy Generator: the same seed gives byte-identical output.
    truth : path or None
        The error distribution per group. None: the thesis's published statistics
        (:data:`PUBLISHED_STATISTICS`) with the thesis's loop counts, IMU states and bag breaks
        (§6.4.3). A ``STATS.csv``: one normal distribution per group, loops per
        (trajectory, IMU state) = max over the directions of ``n + n_outliers``, the IMU states
        of one trajectory driven consecutively (IMU ok first, unless the trajectory is one of
        the thesis's with both states, then in the thesis's order). A ``MODEL.yaml``: mean and
        covariance quadratic in vθ per d0, scaled by d / d0 (4.68), for the five trajectories
        of :data:`MODEL_TRAJECTORIES` with :data:`MODEL_LOOPS` loops each, IMU always ok unless
        ``imu_faults``.
    loops : int, optional
        Loops of every (trajectory, IMU state) segment, overriding the counts above.
    imu_faults : int or mapping, optional
        MODEL.yaml truth only: the number of loops at the end of every trajectory (or of the
        named ones, ``{name: loops}``) driven after a reboot with the IMU not initialised. Their
        error is the model's composed with the encoder error, ``e = p(se2(e_model) se2(δ))``,
        for both odometries (then equal).
    outliers : bool
        Inject each group's ``n_outliers`` removed outliers (STATS truths) as gross errors,
        :data:`OUTLIER_SIGMAS` σ off in e_y, flagged in ``truth_legs.csv``.
    compression : str, optional
        Bag compression, passed to :func:`jou_lib.io.bags.write_bag`.
    progress : bool
        Show a progress bar (tqdm) over the bags.
    physics : PhysicsParams, optional
        Physics mode (module docstring): the odometry is generated from these parameters for the
        five trajectories of :data:`MODEL_TRAJECTORIES` (``loops`` each, default
        :data:`MODEL_LOOPS`), IMU always ok; ``truth`` must be None and ``truth.yaml`` holds the
        parameters (:func:`jou_lib.io.formats.write_physical_model`).
    checkpoints : tuple of float
        Physics mode: driven distances (m) at which the Leica also measures during each leg
        (:data:`TOPIC_LEICA_INTERMEDIATE`); ``()`` for none.
    imu_outage : ImuOutage, optional
        An IMU that starts late or fails within every bag driven with the IMU initialised
        (module docstring); not with ``physics``. ``truth_legs.csv`` then has the extra last
        column ``imu_fraction``. (``imu_faults`` instead adds whole loops with the IMU not
        initialised after a reboot.)
    setup : Setup or path, optional
        The recording setup the bags are written for (default: the thesis's Jackal): its topics
        (a role it does not record is not written), its reflector layout (both sides: the Leica
        stands on the side the robot turns to) and its leg length (the driven distance of a leg
        with a MODEL.yaml truth or in physics mode; a STATS.csv truth must have the same d0). It
        must have a ``triplets`` reference: the truth is per stop-to-stop leg, which ``distance``
        legs over a continuous ``pose`` reference would cut elsewhere.

    Returns
    -------
    SimulationResult

    Raises
    ------
    JouError
        A missing or invalid truth file (a covariance that is not one: a negative variance, not
        positive semi-definite; an error per leg beyond :data:`MAX_TRUTH_POSITION_ERROR_PER_M` × d or
        :data:`MAX_TRUTH_HEADING_ERROR_RAD`), ``loops`` outside 1 … :data:`MAX_LOOPS`, a simulation longer
        than :data:`MAX_RECORDING_H`, invalid ``imu_faults``, an unusable ``out_dir`` or one
        where the truth file would be overwritten.
    """
    from ...io.bags import write_bag  # only the bag module imports rosbags

    setup = as_setup(setup)
    if not isinstance(setup.reference, TripletReference):
        raise JouError(setup.where("reference.kind"), "the simulator of experiment 3 writes Leica triplets measured at the stops, its truth per "
                       "stop-to-stop leg: it needs a 'triplets' reference (pose references are read, not simulated)")
    missing = [s for s in SIDES if s not in setup.reference.reflectors]
    if missing:
        raise JouError(setup.where(f"reference.reflectors.{missing[0]}"), "the simulator needs both triplets (the Leica stands on the side the robot turns to)")
    d_leg = setup.d0
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise JouError("seed", f"must be an integer >= 0, got {seed!r}")
    if loops is not None and (isinstance(loops, bool) or not isinstance(loops, (int, np.integer)) or loops < 1):
        raise JouError("loops", f"must be an integer >= 1, got {loops!r}")
    if loops is not None and loops > MAX_LOOPS:
        raise JouError("loops", f"at most {MAX_LOOPS} loops per trajectory and IMU state (MAX_LOOPS), got {loops}")
    out = check_output(out_dir, folder=True)
    if physics is not None:
        if truth is not None:
            raise JouError("physics", "give either a truth file or physics parameters, not both")
        if imu_faults is not None:
            raise JouError("imu_faults", "not with physics parameters (the IMU is always initialised there)")
        if imu_outage is not None:
            raise JouError("imu_outage", "not with physics parameters (the IMU is always initialised there)")
        _check_physics(physics)
        checkpoints = tuple(float(c) for c in checkpoints)
        if any(not (math.isfinite(c) and c > 0) for c in checkpoints):
            raise JouError("checkpoints", f"distances must be > 0 m, got {checkpoints}")
        kind, truth_path, content = "physics", None, physics
        plan = _plan_from_physics(loops, d_leg)
    else:
        kind, truth_path, content = _load_truth(truth)
    if imu_outage is not None and not isinstance(imu_outage, ImuOutage):
        raise JouError("imu_outage", f"expected jou_lib.simulate.uncertainty.ImuOutage, got {type(imu_outage).__name__}")
    if imu_faults is not None and kind != "model":
        raise JouError("imu_faults", "only with a MODEL.yaml truth; a STATS truth gives the IMU state per group")
    if kind == "model":
        plan = _plan_from_model(content, loops, imu_faults, d_leg, str(truth_path))
    elif kind != "physics":
        plan = _plan_from_stats(content, str(truth_path), loops, outliers, thesis=kind == "default")
        other = sorted({g.d0 for g in content if g.d0 != d_leg})
        if other:
            raise JouError(str(truth_path), f"the truth's d0 ({', '.join(f'{v:g}' for v in other)} m) is not the setup's leg length ({d_leg:g} m)")

    total_s, longest_s, which = _plan_duration_s(plan)
    hours = total_s / 3600
    if not hours <= MAX_RECORDING_H:
        raise JouError(str(truth_path) if truth_path is not None else "loops",
                       f"the simulation would record {hours:.3g} h of bags (about {hours * 0.55:.3g} GB); the limit is "
                       f"{MAX_RECORDING_H:g} h (MAX_RECORDING_H): fewer loops, or legs that are not so slow or long")  # fmt: skip
    if not longest_s <= MAX_LEG_S:
        raise JouError(str(truth_path) if truth_path is not None else "legs.length",
                       f"{which} would last {longest_s / 3600:.3g} h; the limit is {MAX_LEG_S / 3600:g} h per leg (MAX_LEG_S)")  # fmt: skip
    tmp, made = None, missing_folders(out.parent)
    try:
        with deferred_interrupts():  # the folder is known to the handler below before a signal is taken
            tmp = make_temporary_folder(out)
        truth_name = "truth.yaml" if kind in ("model", "physics") else "truth.csv"
        if kind == "physics":
            write_physical_model(physics, tmp / truth_name, d0=d_leg,
                                 comment="simulated experiment 3, physics mode: the parameters the odometry was generated from")  # fmt: skip
        else:
            shutil.copyfile(truth_path, tmp / truth_name)
        jobs = []  # (trajectory index, trajectory, bag number, legs, t0_ns)
        for ti, traj in enumerate(plan):
            rng_plan = np.random.default_rng(np.random.SeedSequence([int(seed), ti, 0]))
            t0 = _EPOCH_NS + ti * 86_400 * 1_000_000_000
            first_loop, bag_no, prev_state = 1, 0, None
            for seg in traj.segments:
                legs = _draw_segment(rng_plan, seg, first_loop)
                first_loop += seg.loops
                at = 0
                for nl in seg.bag_loops:
                    if prev_state is not None:
                        t0 += (_REBOOT_S if prev_state != seg.imu_ok else _BREAK_S) * 1_000_000_000
                    prev_state = seg.imu_ok
                    bag_no += 1
                    bl = legs.take(slice(2 * at, 2 * (at + nl)))
                    at += nl
                    jobs.append((ti, traj, bag_no, bl, t0))
                    # bag duration, rounded up to whole seconds (the next bag starts after a break)
                    t0 += int(math.ceil(_duration_s(bl))) * 1_000_000_000
        planned = [f"{traj.stem}_{bag_no}.bag" for _, traj, bag_no, _, _ in jobs] + [f"{t.stem}.baglist" for t in plan]
        refuse_inputs([out / n for n in [truth_name, "truth_legs.csv", "truth_checkpoints.csv", *planned]], [truth_path])
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(jobs), unit="bag", desc="simulate uncertainty")
        rows, bag_paths, baglist_paths, cp_rows = [], [], [], []
        listing: dict[int, list[tuple[str, int, str]]] = {}
        for ti, traj, bag_no, bl, t0 in jobs:
            rng = np.random.default_rng(np.random.SeedSequence([int(seed), ti, bag_no]))
            T_L_R0 = _placement(rng, traj.side, d_leg)
            if kind == "physics":
                rng_phys = np.random.default_rng(np.random.SeedSequence([int(seed), ti, bag_no, 1]))
                bag = _Bag(bl, T_L_R0, traj.side, setup.reference.reflectors, physics, rng_phys, checkpoints)
            else:
                bag = _Bag(bl, T_L_R0, traj.side, setup.reference.reflectors, outage=imu_outage)
            tables, leica_ns = _bag_tables(bag, t0, rng, setup)
            name = f"{traj.stem}_{bag_no}.bag"
            write_bag(tmp / name, tables, compression=compression)
            bag_paths.append(name)
            state = "initialised" if bl.imu_ok else "NOT initialised"
            if bag.outage is not None:
                when = f"{imu_outage.at_leg:g} legs into the bag" if math.isfinite(bag.outage[1]) else "never in this bag"
                state = f"starts late: out until {when}" if imu_outage.kind == "late_start" else f"initialised, fails {when}"
            listing.setdefault(ti, []).append((name, len(bl.vx) // 2, state))
            for k in range(len(bl.vx)):
                frac = float(bag.imu_fraction[k])
                rows.append(
                    (
                        traj.name, name, int(bl.loop[k]), "forward" if bl.vx[k] >= 0 else "backward",
                        float(bl.vx[k]), float(bl.vtheta[k]), bl.imu_ok and frac == 1.0, bool(bl.is_outlier[k]),
                        *(float(x) for x in bl.e[k]), float(bl.d[k]), int(leica_ns[k]), int(leica_ns[k + 1]),
                    )
                    + ((frac,) if imu_outage is not None else ())
                )  # fmt: skip
            for k, c, dist, stamp, *e in bag.checkpoint_rows:
                cp_rows.append((traj.name, name, int(bl.loop[k]), "forward" if bl.vx[k] >= 0 else "backward",
                                float(bl.vx[k]), float(bl.vtheta[k]), c, dist, stamp, *e))  # fmt: skip
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
        for ti, traj in enumerate(plan):
            name = f"{traj.stem}.baglist"
            lines = [
                f"# simulated experiment 3 (jou_lib.simulate.uncertainty), seed {int(seed)}, "
                f"truth {truth_name}, legs in truth_legs.csv",
                f"# forward (vx, vtheta) = ({traj.segments[0].forward.vx:+g}, {traj.vtheta:+g}), "
                f"backward ({traj.segments[0].backward.vx:+g}, {traj.segments[0].backward.vtheta:+g})",
                f'{traj.side} "{traj.name}"',
            ]
            for bag_name, nl, state in listing[ti]:
                lines.append(f"# {bag_name}: IMU {state}")
                lines.append(f"{bag_name} {nl}")
            (tmp / name).write_text("\n".join(lines) + "\n", encoding="utf-8")
            baglist_paths.append(name)
        with open(tmp / "truth_legs.csv", "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(TRUTH_LEGS_COLUMNS + (("imu_fraction",) if imu_outage is not None else ()))
            for r in rows:
                w.writerow([_fmt(v) for v in r])
        names = [truth_name, "truth_legs.csv", *baglist_paths, *bag_paths]
        if kind == "physics":
            with open(tmp / "truth_checkpoints.csv", "w", newline="", encoding="utf-8") as fh:
                w = csv.writer(fh, lineterminator="\n")
                w.writerow(TRUTH_CHECKPOINT_COLUMNS)
                for r in cp_rows:
                    w.writerow([_fmt(v) for v in r])
            names.append("truth_checkpoints.csv")
        publish_folder(tmp, out, names)
    except BaseException as err:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        remove_empty_folders(made)
        if isinstance(err, JouError) and tmp is not None:
            raise relocated(err, tmp, out) from err
        raise
    return SimulationResult(
        out_dir=out,
        bags=tuple(out / n for n in bag_paths),
        baglists=tuple(out / n for n in baglist_paths),
        truth=out / truth_name,
        truth_legs=out / "truth_legs.csv",
        seed=int(seed),
        n_legs=len(rows),
        truth_checkpoints=out / "truth_checkpoints.csv" if kind == "physics" else None,
    )


def _placement(rng: np.random.Generator, side: str, d: float) -> NDArray[np.float64]:
    """Start pose of the robot in L for a bag: the Leica (L's origin) on the facing side, 3 m away
    from the middle of the forward leg (of length ``d``)."""
    sg = 1.0 if side == "LEFT" else -1.0
    psi = HEADING_IN_L_RAD + rng.normal(0.0, 0.01)
    c, s = math.cos(psi), math.sin(psi)
    off = np.array([d / 2, sg * LEICA_DISTANCE_M])  # the Leica in the start frame
    xy = -np.array([c * off[0] - s * off[1], s * off[0] + c * off[1]]) + rng.normal(0.0, 0.02, 2)
    return se2(xy[0], xy[1], psi)
