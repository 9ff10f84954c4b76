"""``jou calibrate`` for a car-like robot (a setup with ``kinematics: {type: car-like}``): the bicycle
model's speed scale, steering scale and steering offset (:mod:`jou_lib.studies.car_calibration`),
written as the parameters a car's software reads, and a report.

:func:`calibrate_car` is called by :func:`jou_lib.workflows.calibrate.calibrate` with the legs it
read, and writes into ``out_dir``, all files together (a failure leaves the folder as it was):

=========================================  ==========================================================
``index.html``                             the report, self-contained
``car_calibration.yaml``                   σ, k, δ₀ (and the slip c where determined) with their cluster-robust standard errors and
                                           intervals, the corrected ``kinematics`` for the setup, the
                                           held-out systematic error before and after
``bicycle_steering_controller.ros2.yaml``  ros2_controllers' bicycle steering controller: its
                                           ``wheelbase`` (nominal: not fitted) and, with a nominal
                                           ``kinematics.wheel_radius``, the corrected traction radius
``legs.csv``                               every leg: its errors with the nominal and the corrected odometry
``MODEL.yaml``                             the corrected odometry's noise model (the better one held out; only
                                           where one is supported), as for a differential drive
=========================================  ==========================================================

A differential drive's multipliers (diff_drive_controller's wheel radius and separation multipliers)
are not written: a car has no wheel separation that steers it, and its heading follows the steering
angle, not a difference of wheel speeds. No robot_localization file is written; MODEL.yaml's model
gives the car's odometry covariances.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from ..errors import JouError
from .calibration_text import _f, heldout_doc, heldout_summary, model_doc, model_summary, write_noise_model

__all__ = ["CAR_OUTPUTS", "car_kinematics_of", "calibrate_car", "car_summary_line"]

#: The files :func:`calibrate_car` writes (``MODEL.yaml`` only when a noise model is supported).
CAR_OUTPUTS = ("index.html", "car_calibration.yaml", "bicycle_steering_controller.ros2.yaml", "legs.csv", "MODEL.yaml")
_LABEL = {"speed_scale": ("speed scale", 1.0, ".4f", ""), "steering_scale": ("steering scale", 1.0, ".4f", ""),
          "steering_offset": ("steering offset", 1e3, "+.2f", " mrad"), "slip": ("slip", 1e3, "+.2f", " mrad per m/s²")}  # fmt: skip


def car_kinematics_of(sessions, track_width: float | None) -> dict | None:
    """The sessions' car-like kinematics (None for another robot), checked before any bag is read.

    Raises
    ------
    JouError
        Sessions stating different kinematics; ``--track-width`` for a car-like robot.
    """
    from ..studies.car_calibration import car_kinematics

    kin = car_kinematics([s.setup for s in sessions])
    if kin is not None and track_width is not None:
        raise JouError("--track-width", "the setup's robot is car-like (kinematics.type): a bicycle model has a wheelbase, "
                                        "not a track width; leave --track-width out")  # fmt: skip
    return kin


def _estimates(res) -> list[str]:
    inf = res.inference.set_index("parameter")
    G = len(res.units)
    out = []
    for name, (label, f, fmt, u) in _LABEL.items():
        r = inf.loc[name]
        if not r["fitted"]:
            continue
        v, se = float(r["estimate"]) * f, float(r["se"]) * f
        if math.isfinite(se):
            out.append(f"{label} {v:{fmt}} ± {se:{fmt.lstrip('+')}}{u} [{float(r['lo']) * f:{fmt}}, {float(r['hi']) * f:{fmt}}]")
        else:
            out.append(f"{label} {v:{fmt}}{u} (no SE with {G} {res.unit}s)")
    return out


def car_summary_line(res, out_dir: str | os.PathLike = "") -> str:
    """``jou calibrate: …``: the numbers that matter, on one line."""
    G = len(res.units)
    unit = res.unit if G == 1 else f"{res.unit}s"
    c = res.corrected
    parts = [f"car-like (bicycle model, wheelbase {res.kinematics['wheelbase']:g} m fixed: not identifiable beside the steering scale): {res.calibration.n_legs} legs of "
             f"{int(res.cl.bags.shape[0])} bag(s), {G} {unit} as the units", ", ".join(_estimates(res)),
             f"corrected kinematics: steering_factor {c['steering_factor']:.4g}, steering_offset {c['steering_offset']:+.5f} rad, "
             f"speed_scale {c['speed_scale']:.5f}"]  # fmt: skip
    parts.append(heldout_summary(res))
    parts.append(model_summary(res))
    parts.append("no diff-drive multipliers (a car)")
    where = f" -> {Path(out_dir) / 'index.html'}" if out_dir != "" else ""
    return "jou calibrate: " + "; ".join(parts) + where


def _calibration_doc(res) -> dict:
    cal = res.calibration
    inf = res.inference.set_index("parameter")
    k = res.kinematics
    doc: dict = {"kinematics_nominal": {n: (_f(v) if isinstance(v, float) else v) for n, v in k.items() if v is not None},
                 "units": {"kind": res.unit, "count": len(res.units)}, "legs": int(cal.n_legs)}  # fmt: skip
    for name in inf.index:
        r = inf.loc[name]
        doc[name] = {"value": _f(r["estimate"]), "fitted": bool(r["fitted"])}
        if r["fitted"]:
            doc[name].update(se=_f(r["se"]), interval_95=[_f(r["lo"]), _f(r["hi"])], dof=_f(r["dof"]), method=str(r["method"]),
                             se_cr1=_f(r["se_cr1"]), se_jackknife=_f(r["se_jackknife"]))  # fmt: skip
            if "se_jackknife_refit" in r:
                doc[name]["se_jackknife_refit"] = _f(r["se_jackknife_refit"])
    doc["steering_offset"]["unit"] = "rad of road-wheel angle, relative to the odometry's (the angle it reports when the car drives straight)"
    doc["slip"]["unit"] = ("rad of base_link's sideslip (outward of the turn) per m/s² of lateral acceleration; "
                           "not part of the kinematics (the odometry has no lateral velocity)")
    doc["wheelbase"] = {"value": _f(k["wheelbase"]), "fitted": False,
                        "why": "not identifiable beside the steering scale: at small angles a wheelbase is a steering scale"}
    doc["kinematics"] = {"type": "car-like", "wheelbase": _f(k["wheelbase"]), **{n: _f(v) for n, v in res.corrected.items()}}
    if k.get("wheel_radius"):
        doc["kinematics"]["wheel_radius"] = _f(k["wheel_radius"])
    if k.get("steering_factor"):  # the offset as the steering wheel reads it (what a steering sensor's zero is set by)
        doc["steering_wheel_offset_rad"] = _f(res.corrected["steering_offset"] * res.corrected["steering_factor"])
    if res.systematic is not None:
        doc["heldout"] = heldout_doc(res)
    doc["residual_per_m"] = [[_f(v) for v in row] for row in cal.q_per_m]
    doc["model"] = model_doc(res)
    doc["limitations"] = list(res.limitations)
    return doc


def _texts(res) -> dict[str, str]:
    """car_calibration.yaml and the ROS 2 bicycle steering controller's parameters."""
    import yaml

    head = ("# jou calibrate: a car-like robot's odometry, the bicycle model of jou_lib.models.bicycle (B2), SI units.\n"
            "# 'kinematics' is the setup's key corrected: paste it into the setup (jou import steering integrates with it).\n"
            "# No diff_drive_controller multipliers: a car is steered by its road-wheel angle, not by a wheel separation.\n")  # fmt: skip
    out = {"car_calibration.yaml": head + yaml.safe_dump(_calibration_doc(res), sort_keys=False, allow_unicode=True, width=110)}
    k = res.kinematics
    params: dict = {"wheelbase": _f(k["wheelbase"])}
    lines = ["# jou calibrate: ros2_controllers' bicycle_steering_controller (ROS 2, --params-file).",
             "# wheelbase: the setup's nominal one (not fitted: beside the steering scale it is not identifiable, at small angles a wheelbase is a steering scale)."]  # fmt: skip
    if k.get("wheel_radius"):
        r = k["wheel_radius"] * res.corrected["speed_scale"] / k.get("speed_scale", 1.0)
        params.update(traction_wheel_radius=_f(r), rear_wheel_radius=_f(r))
        lines.append(f"# traction (rear) wheel radius: the nominal {k['wheel_radius']:g} m times the speed scale "
                     f"{res.calibration.correction.speed_scale:.6f} (traction_wheel_radius; rear_wheel_radius in older releases).")  # fmt: skip
    else:
        lines.append(f"# No wheel radius: the setup gives no kinematics.wheel_radius; multiply the controller's traction wheel radius "
                     f"by the speed scale {res.calibration.correction.speed_scale:.6f}.")  # fmt: skip
    c = res.corrected
    lines.append(f"# The controller has no steering factor or offset: set them where the steering angle is measured (the hardware "
                 f"interface): road-wheel angle = steering / {c['steering_factor']:.6g} - ({c['steering_offset']:+.6g} rad).")  # fmt: skip
    doc = {"bicycle_steering_controller": {"ros__parameters": params}}
    out["bicycle_steering_controller.ros2.yaml"] = "\n".join(lines) + "\n" + yaml.safe_dump(doc, sort_keys=False)
    return out


def calibrate_car(cl, kinematics: dict, out_dir, *, heldout: str = "bag", n_boot: int = 2000, figures: bool = True) -> tuple:
    """The car's calibration of the legs ``cl`` (module docstring): the study's result, the files written
    (name → path; none with ``out_dir`` None), the parameter texts, the one-line summary."""
    from ..studies.car_calibration import car_calibration_study

    res = car_calibration_study(cl, kinematics, unit=heldout, n_boot=n_boot)
    texts = _texts(res)
    summary = car_summary_line(res, out_dir if out_dir is not None else "")
    if out_dir is None:
        return res, {}, texts, summary
    from ..io.common import staged_folder

    files = staged_folder(out_dir, lambda tmp: _write_all(tmp, res, texts, car_summary_line(res), figures))
    return res, files, texts, summary


def _write_all(tmp: Path, res, texts: dict, summary: str, figures: bool) -> dict:
    from ..io.common import atomic_write
    from ..plotting.car_calibration import car_calibration_html

    files = {}
    for name, text in texts.items():
        with atomic_write(tmp / name, "w", encoding="utf-8") as fh:
            fh.write(text)
        files[name] = tmp / name
    cols = ["session", "bag", "leg", "trajectory", "direction", "t_start_ns", "t_end_ns", "duration_s", "vx_ref", "vtheta_ref", "in_group"]
    table = res.cl.legs[cols].reset_index(drop=True).copy()
    from ..models.kinematics import leg_errors

    e0 = leg_errors(res.cl.T_odo, res.cl.T_ref)
    for k, c in enumerate(("x", "y", "theta")):
        table[f"nominal_e_{c}"] = e0[:, k]
        table[f"corrected_e_{c}"] = res.legs[f"e_{c}"].to_numpy()
    with atomic_write(tmp / "legs.csv", "w", newline="", encoding="utf-8") as fh:
        table.to_csv(fh, index=False, float_format="%.9g", lineterminator="\n")
    files["legs.csv"] = tmp / "legs.csv"
    files.update(write_noise_model(tmp, res, "car odometry"))
    with atomic_write(tmp / "index.html", "w", encoding="utf-8") as fh:
        fh.write(car_calibration_html(res, texts, summary, figures=figures))
    files["index.html"] = tmp / "index.html"
    return files
