"""``jou calibrate``: from a robot's recordings against a reference to its calibrated wheel odometry,
the noise model that remains, the parameters ROS nodes read, and a report — one call.

:func:`calibrate` reads the bags (:func:`jou_lib.pipeline.calibration_legs.calibration_legs`, on
several processes), calibrates and tests (:func:`jou_lib.studies.calibration.calibration_study`) and
writes into ``out_dir``, all files together (a failure leaves the folder as it was):

=====================================  ==============================================================
``index.html``                         the report, self-contained (figures embedded as PNG)
``calibration.yaml``                   σ, κ, ψ with their cluster-robust standard errors and intervals,
                                       the multipliers, corrected wheels, the held-out factor
``diff_drive_controller.ros1.yaml``    the three multipliers and the covariance diagonals of the model,
``diff_drive_controller.ros2.yaml``    for ``rosparam load`` and ``--params-file``
``robot_localization.ros1.yaml``       an ``odom0`` input of the wheel odometry (what to fuse)
``robot_localization.ros2.yaml``
``MODEL.yaml``                         the noise model after the correction (the better one held out)
``legs.csv``                           every leg: its errors with the nominal and the corrected odometry
=====================================  ==============================================================

A setup whose ``kinematics`` is ``car-like`` is calibrated as a bicycle model instead
(:mod:`jou_lib.workflows.car_calibrate`: other files, never a differential drive's multipliers).

The inputs: one setup and its bags, baglists or folders (each input a **session**, the unit of
``heldout='session'``), or a sessions file (a YAML list of ``{setup, bags, name}``,
:func:`jou_lib.pipeline.sessions.sessions`) in place of the setup.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import JouError
from .calibration_text import DIGITS, _f, heldout_doc, heldout_summary, model_doc, model_summary, write_noise_model

__all__ = ["Calibration", "calibrate", "load_sessions", "summary_line", "OUTPUTS"]

#: The files :func:`calibrate` writes (``MODEL.yaml`` only when a model could be fitted).
OUTPUTS = ("index.html", "calibration.yaml", "diff_drive_controller.ros1.yaml", "diff_drive_controller.ros2.yaml",
           "robot_localization.ros1.yaml", "robot_localization.ros2.yaml", "MODEL.yaml", "legs.csv")  # fmt: skip


@dataclass
class Calibration:
    """What :func:`calibrate` did: the study (:class:`jou_lib.studies.calibration.CalibrationResult`),
    the files written (name → path), the parameter texts (name → YAML text), the one-line summary."""

    result: object
    files: dict = field(default_factory=dict)
    texts: dict = field(default_factory=dict)
    summary: str = ""


def load_sessions(setup, inputs: Sequence[str | os.PathLike]):
    """The sessions of a setup (or its path) and its inputs, or of a sessions file (a YAML list)."""
    from ..io.common import read_yaml
    from ..io.setup import Setup, load_setup
    from ..pipeline.calibration_legs import calibration_inputs
    from ..pipeline.sessions import sessions

    if isinstance(setup, Setup):
        if not inputs:
            raise JouError("calibrate", "no bag, baglist or folder given")
        return calibration_inputs(setup, inputs)
    if isinstance(setup, (list, tuple)):
        if inputs:
            raise JouError("calibrate", "a sessions list names its bags itself: give no other input")
        return sessions(setup)
    path = Path(setup)
    doc = read_yaml(path)
    if isinstance(doc, list):
        if inputs:
            raise JouError(str(path), "a sessions file names its bags itself: give no other input")
        return sessions(doc, base=path.parent)
    if not inputs:
        raise JouError("calibrate", "no bag, baglist or folder given")
    return calibration_inputs(load_setup(path), inputs)




def _rounded(doc):
    """A parameter document with every float at :data:`DIGITS` significant digits (lists and maps too)."""
    if isinstance(doc, dict):
        return {k: _rounded(v) for k, v in doc.items()}
    if isinstance(doc, (list, tuple)):
        return type(doc)(_rounded(v) for v in doc)
    if isinstance(doc, float) and math.isfinite(doc):
        return float(f"{doc:.{DIGITS}g}")
    return doc


def odometry_notes(res) -> list[tuple[str, list[str]]]:
    """Each distinct sentence about the odometry calibrated, once, with the sessions it applies to."""
    out: dict[str, list[str]] = {}
    for s, ch in res.cl.odometry.items():
        out.setdefault(ch.why, []).append(str(s))
    return list(out.items())


def _estimates(res) -> list[str]:
    """The summary's estimates: ± the small-sample SE (CR2) with 3 or more units, none with fewer."""
    cal = res.calibration
    inf = res.inference.set_index("parameter") if res.inference is not None else None
    out = []
    for k, (name, label, f, fmt, u) in enumerate((("scale", "scale", 1, ".4f", ""), ("heading_per_m", "heading drift", 1e3, "+.1f", " mrad/m"),
                                                  ("heading_scale", "heading scale", 1, ".4f", ""))):  # fmt: skip
        if not cal.free[k]:
            if name == "heading_per_m" and res.wheel_choice is not None and len(res.wheel_choice.candidates) > 1:
                tested = bool(res.wheel_choice.test)
                out.append("no heading drift (" + ("not supported held out" if tested else f"not testable on {len(res.units)} {res.unit}s") + ")")
            continue
        v = getattr(cal.correction, name) * f
        se = float(inf.loc[name, "se"]) if inf is not None else math.nan
        out.append(f"{label} {v:{fmt}} ± {se * f:{fmt.lstrip('+')}}{u}" if math.isfinite(se) else f"{label} {v:{fmt}}{u} (no SE with {len(res.units)} {res.unit}s)")
    return out


def _nominal(res) -> tuple[float, float]:
    """The nominal velocity of the covariance diagonals: the median |vx| of the grouped legs on the
    model's forward side (else backward), straight; and the odometry's publish rate (Hz)."""
    legs = res.legs[res.legs["in_group"]]
    col = "vx_odometry" if "vx_odometry" in legs else "vx"
    v = legs[col].to_numpy(float)
    sides = getattr(res.model, "sides", ("forward", "backward"))
    fwd = v[v >= 0] if "forward" in sides else v[v < 0]
    vx = float(np.median(fwd)) if len(fwd) else (0.5 if "forward" in sides else -0.5)
    vx = vx if abs(vx) > 1e-3 else math.copysign(0.5, vx or 1.0)
    period = np.nanmedian(res.cl.bags["odometry_period_s"].to_numpy(float))
    rate = float(round(1.0 / period, 1)) if math.isfinite(period) and period > 0 else 50.0
    return round(vx, 3), rate


def _param_texts(res, setup) -> dict[str, str]:
    """The diff_drive_controller and robot_localization files, ROS 1 and ROS 2."""
    from ..io.formats.rosparam_nodes import node_parameter_file, node_params_text

    out = {}
    model = res.model
    mult = res.multipliers or {}
    choice = next(iter(res.cl.odometry.values()))
    vx, rate = _nominal(res) if model is not None else (0.5, 50.0)
    c = res.calibration.correction
    drift = (f"heading drift {c.heading_per_m * 1e3:+.4f} mrad/m" if res.calibration.free[1] else
             "no heading drift: equal radius multipliers")  # fmt: skip
    head_mult = [f"jou calibrate: the wheel odometry {choice.topic}'s multipliers relative to the parameters it was recorded with",
                 f"(scale {c.scale:.6f}, {drift}, heading scale {c.heading_scale:.6f}; {res.calibration.n_clusters} {res.unit}s, "
                 "see calibration.yaml):", "if the controller already had multipliers, multiply them by these."]  # fmt: skip
    if not mult:
        head_mult.append("No radius multipliers: " + ("no nominal track width (--track-width)" if res.track_width is None else
                                                        "the motion did not determine them") + ".")  # fmt: skip
    elif "wheel_separation_multiplier" not in mult:
        head_mult.append("No wheel_separation_multiplier: the heading scale was not determined (see calibration.yaml).")
    for ros in (1, 2):
        if model is not None:
            doc, header = node_parameter_file("diff_drive_controller", model, ros=ros, setup=setup, vx=vx, rate=rate,
                                              source=f"MODEL.yaml ({res.chosen})")  # fmt: skip
        else:
            from ..io.formats.rosparam_nodes import _controller_name

            doc, header = {_controller_name(setup): ({"ros__parameters": {}} if ros == 2 else {})}, [f"jou calibrate (ROS{ros}): no noise model"]
        node = next(iter(doc))
        inner = doc[node]["ros__parameters"] if ros == 2 else doc[node]
        merged = {k: _f(v) for k, v in mult.items()} | inner
        if ros == 2:
            doc[node]["ros__parameters"] = merged
        else:
            doc[node] = merged
        out[f"diff_drive_controller.ros{ros}.yaml"] = node_params_text(_rounded(doc), head_mult + [""] + header)
        if model is not None:
            doc, header = node_parameter_file("robot_localization", model, ros=ros, setup=setup, vx=vx, rate=rate,
                                              topic=choice.topic, source=f"MODEL.yaml ({res.chosen})")  # fmt: skip
            out[f"robot_localization.ros{ros}.yaml"] = node_params_text(_rounded(doc), header)
    return out


def reimport_command(res) -> str | None:
    """The command that imports the ticks again with the corrected wheels (None without them)."""
    w = res.wheels
    if not w:
        return None
    rl, rr = w["radii"]
    wheels = f"--radii {rl:.6f} {rr:.6f} --track {w['track']:.6f}"
    if w.get("imported_by") == "jou import turtlebot":
        return f"jou import turtlebot TRIAL_DIR {wheels} --out TRIAL.bag"
    tpr = f"--ticks-per-rev {w['ticks_per_rev']:g} " if w.get("ticks_per_rev") else ""
    return f"jou import ticks TICKS.csv {tpr}{wheels} --out RUN.bag   # the other options as in the first import"


def _calibration_doc(res) -> dict:
    cal = res.calibration
    c = cal.correction
    doc: dict = {"odometry": [{"note": why, "sessions": names} for why, names in odometry_notes(res)],
                 "units": {"kind": res.unit, "count": len(res.units)}, "legs": int(cal.n_legs)}  # fmt: skip
    ch = res.wheel_choice
    if ch is not None:
        doc["wheel_model"] = {"written": list(ch.chosen), "why": ch.reason}
    inf = res.inference.set_index("parameter")
    for k, name in enumerate(("scale", "heading_per_m", "heading_scale")):
        r = inf.loc[name]
        doc[name] = {"value": _f(getattr(c, name)), "fitted": bool(cal.free[k])}
        if cal.free[k]:
            doc[name].update(se=_f(r["se"]), interval_95=[_f(r["lo"]), _f(r["hi"])], dof=_f(r["dof"]), method=str(r["method"]),
                             se_cr1=_f(r["se_cr1"]), se_jackknife=_f(r["se_jackknife"]))  # fmt: skip
    doc["track_width"] = {"value": _f(res.track_width), "source": res.track_source} if res.track_width else None
    doc["multipliers"] = {k: _f(v) for k, v in res.multipliers.items()} if res.multipliers else None
    if res.wheels:
        doc["wheels"] = {"radii": [_f(r) for r in res.wheels["radii"]], "track": _f(res.wheels["track"]),
                         "reimport": reimport_command(res)}  # fmt: skip
    doc["residual_per_m"] = [[_f(v) for v in row] for row in cal.q_per_m]
    if res.systematic is not None:
        doc["heldout"] = heldout_doc(res)
        bodies = getattr(res, "bodies", None)
        if bodies is not None and len(bodies):  # where each held-out leg's body in base_link came from
            from ..studies.fold_bodies import body_line

            doc["heldout"]["body_in_base"] = {"sources": sorted(set(bodies["source"])), "note": body_line(bodies, res.unit)}
    doc["model"] = model_doc(res)
    doc["limitations"] = list(res.limitations)
    return doc


def summary_line(res, out_dir: str | os.PathLike = "") -> str:
    """``jou calibrate: …``: the numbers that matter, on one line."""
    cal = res.calibration
    bags = int(res.cl.bags.shape[0])
    G = len(res.units)
    unit = res.unit if G == 1 else f"{res.unit}s"
    parts = [f"{cal.n_legs} legs of {bags} bag(s), {G} {unit} as the units"]
    parts.append(", ".join(_estimates(res)))
    parts.append(heldout_summary(res))
    parts.append(model_summary(res))
    where = f" -> {Path(out_dir) / 'index.html'}" if out_dir != "" else ""
    return "jou calibrate: " + "; ".join(parts) + where


def held_out_unit(heldout: str, cl, sess) -> tuple[str, str]:
    """The independent unit (``--heldout``): ``bag`` or ``session`` as given; ``auto`` (the default) the
    session where the bags of a session share estimated parameters (a pooled body, clock rate or
    latency: :func:`jou_lib.pipeline.alignment.shares`) and there are 3 sessions or more, else the bag.
    With the reason, or "" when there is nothing to say."""
    from ..pipeline.alignment import shares

    if heldout != "auto":
        return heldout, ""
    sizes = cl.bags.groupby("session")["bag"].nunique()
    shared = any(shares(s.setup) for s in sess) and bool((sizes > 1).any())
    if not shared:
        return "bag", ""
    if len(sizes) >= 3:
        return "session", (f"the unit is the session ({len(sizes)} sessions): the bags of a session share parameters estimated "
                           "from all of them (body, clock rate or latency), so they are not independent")  # fmt: skip
    return "bag", (f"the unit is the bag: its session's shared parameters (body, clock rate or latency) are estimated with every "
                   f"bag, but {len(sizes)} session(s) are too few to be the units; a held-out bag's body is estimated without it, "
                   "its clock rate or latency with it")  # fmt: skip


def calibrate(
    setup,
    inputs: Sequence[str | os.PathLike] = (),
    out_dir: str | os.PathLike | None = None,
    *,
    heldout: str = "auto",
    jobs: int | None = None,
    track_width: float | None = None,
    odometry: str = "auto",
    progress: bool | None = None,
    salvage: bool = False,
    n_boot: int = 2000,
    figures: bool = True,
    scheduler: str | None = None,
) -> Calibration:
    """Calibrate a robot from its recordings (module docstring) and write the results to ``out_dir``.

    Parameters
    ----------
    setup : Setup, path, or a sessions list
        One setup (its inputs given in ``inputs``), or a sessions file / list (``inputs`` empty).
    inputs : sequence of paths
        Bags, baglists or folders of them; each is a session.
    out_dir : path, optional
        The folder written (created; existing files of the same names replaced together). None: nothing
        is written (a notebook that wants the numbers only).
    heldout : {'auto', 'bag', 'session'}
        The independent unit: standard errors clustered by it, held out in turn; ``auto``: see
        :func:`held_out_unit`.
    jobs : int or None
        Worker processes reading bags and drawing the report's figures (None: every CPU).
    track_width : float, optional
        The odometry's nominal track width (m), instead of the setup's ``wheels.track``.
    odometry : {'auto', 'raw', 'filtered'}
        The odometry calibrated (:func:`jou_lib.pipeline.calibration_legs.odometry_role`).
    progress : bool or None
        A progress bar over the bags (None: when stderr is a terminal).
    figures : bool
        Draw the report's figures (False: a report without them, faster).
    scheduler : str, optional
        Read the bags on a Dask distributed cluster (its scheduler's address, or ``local:N``) instead of
        ``jobs`` worker processes; the result is the same.

    Returns
    -------
    Calibration
    """
    from ..io.common import check_output, refuse_inputs
    from ..pipeline.calibration_legs import calibration_legs
    from ..studies.calibration import calibration_study

    if jobs is not None and jobs < 1:
        raise JouError("--jobs", f"must be >= 1, got {jobs}")
    if track_width is not None and not (math.isfinite(track_width) and track_width > 0):
        raise JouError("--track-width", f"must be a positive number of metres, got {track_width!r}")
    sess = load_sessions(setup, inputs)
    from .car_calibrate import car_kinematics_of

    car = car_kinematics_of(sess, track_width)  # a car-like robot: the bicycle model (jou_lib.workflows.car_calibrate)
    if out_dir is not None:
        if os.fspath(out_dir) == "":
            raise JouError("--out", "an empty path; give a folder name")
        check_output(out_dir, folder=True)
        refuse_inputs([out_dir], [p for s in sess for p in s.inputs])
    cl = calibration_legs(sess, odometry=odometry, jobs=jobs, progress=progress, salvage=salvage, scheduler=scheduler)
    heldout, why = held_out_unit(heldout, cl, sess)
    if car is not None:
        from .car_calibrate import calibrate_car

        return Calibration(*calibrate_car(cl, car, out_dir, heldout=heldout, n_boot=n_boot, figures=figures))
    res = calibration_study(cl, unit=heldout, track_width=track_width, n_boot=n_boot, jobs=jobs)
    if why:
        res.notes.insert(0, why)
    first_setup = sess[0].setup
    texts = _param_texts(res, first_setup)
    out = Calibration(res, {}, texts, summary_line(res, out_dir if out_dir is not None else ""))
    if out_dir is None:
        return out
    from ..io.common import staged_folder

    def write(tmp: Path) -> dict:
        return _write_all(tmp, res, texts, summary_line(res), figures, jobs)  # the report names no path

    out.files = staged_folder(out_dir, write)
    return out


def _write_all(tmp: Path, res, texts: dict, summary: str, figures: bool, jobs: int | None = 1) -> dict:
    import yaml

    from ..io.common import atomic_write
    from ..plotting.calibration import calibration_html

    files = {}
    for name, text in texts.items():
        with atomic_write(tmp / name, "w", encoding="utf-8") as fh:
            fh.write(text)
        files[name] = tmp / name
    head = "# jou calibrate: the wheel odometry's systematic error ((K1)-(K2) of jou_lib.models.kinematics), SI units\n"
    with atomic_write(tmp / "calibration.yaml", "w", encoding="utf-8") as fh:
        fh.write(head + yaml.safe_dump(_calibration_doc(res), sort_keys=False, allow_unicode=True, width=110))
    files["calibration.yaml"] = tmp / "calibration.yaml"
    files.update(write_noise_model(tmp, res, "wheel odometry"))
    cols = ["session", "bag", "leg", "trajectory", "direction", "t_start_ns", "t_end_ns", "duration_s", "vx_ref", "vtheta_ref",
            "in_group", "vx", "vtheta"]  # fmt: skip
    table = res.cl.legs[cols].copy()
    from ..models.kinematics import leg_errors

    e0 = leg_errors(res.cl.T_odo, res.cl.T_ref)
    for k, c in enumerate(("x", "y", "theta")):
        table[f"nominal_e_{c}"] = e0[:, k]
        table[f"corrected_e_{c}"] = res.legs[f"e_{c}"].to_numpy()
    with atomic_write(tmp / "legs.csv", "w", newline="", encoding="utf-8") as fh:
        table.to_csv(fh, index=False, float_format="%.9g", lineterminator="\n")
    files["legs.csv"] = tmp / "legs.csv"
    html = calibration_html(res, texts, summary, figures=figures, reimport=reimport_command(res), jobs=jobs)  # figures on `jobs` processes
    with atomic_write(tmp / "index.html", "w", encoding="utf-8") as fh:
        fh.write(html)
    files["index.html"] = tmp / "index.html"
    return files
