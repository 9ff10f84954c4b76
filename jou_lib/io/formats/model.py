"""Model files: ``MODEL.yaml`` (the quadratic model, SPEC §4) and the physical model's YAML
(``kind: physical``, :mod:`jou_lib.models.physical`).

``MODEL.yaml`` beyond SPEC §4's ``d0``, ``forward``, ``backward`` (each with ``coefficients``,
``residuals`` and the groups' ``vtheta``), every addition written only where it applies, so a file of
the thesis's kind (a vθ model with both sides at ±0.5 m/s) keeps its bytes:

* ``variable: curvature`` — the quadratic is in κ = vθ/vx (1/m) instead of vθ; without the key the
  model is the thesis's vθ model;
* ``sides: [forward]`` — the model has one side only (a robot that never reverses); the other side's
  section is absent, and a file without ``sides`` must have both (a lost section is an error, not a
  one-sided model);
* per side ``vx`` — the groups' vx (m/s), in the order of ``vtheta``: always for a curvature model
  (its fitted κ range), and for a vθ model fitted at a speed other than the thesis's 0.5 m/s (the
  speed commands are mapped to); a vθ model without it was fitted at 0.5 m/s.

The physical model's file gains ``sides`` alike (one side only).
"""

from __future__ import annotations

import os
from dataclasses import fields
from pathlib import Path

import numpy as np
import yaml

from ...errors import JouError
from ...models.quadratic import COMPONENTS, SIDES, SPEED_TOLERANCE_M_S, THESIS_D0_M, THESIS_SPEED_M_S, VARIABLES, QuadraticModel, SideFit
from ...models.physical import NOISE_PARAMETERS, PhysicalFit, PhysicalModel, PhysicsParams
from ..common import atomic_write, read_yaml, yaml_number

__all__ = ["write_model", "read_model", "write_physical_model", "read_physical_model", "read_any_model"]


# --- MODEL.yaml ----------------------------------------------------------------------------


class _FlowList(list):
    """A list that YAML writes on one line, ``[a, b, c]``; mappings stay in block style."""


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(_FlowList, lambda d, v: d.represent_sequence("tag:yaml.org,2002:seq", v, flow_style=True))


def _side_to_dict(fit: SideFit, variable: str) -> dict:
    out = {
        "coefficients": {k: _FlowList(float(x) for x in fit.coefficients[:, i]) for i, k in enumerate(COMPONENTS)},
        "residuals": {k: float(fit.residuals[i]) for i, k in enumerate(COMPONENTS)},
        "vtheta": _FlowList(float(v) for v in fit.vtheta),
    }
    other_speed = any(abs(abs(v) - THESIS_SPEED_M_S) > SPEED_TOLERANCE_M_S for v in fit.vx)
    if fit.vx and (variable == "curvature" or other_speed):  # the module docstring: only where it applies
        out["vx"] = _FlowList(float(v) for v in fit.vx)
    return out


def write_model(model: QuadraticModel, path: str | os.PathLike, comment: str = "") -> None:
    """Write ``MODEL.yaml`` (SPEC §4 and the module docstring's additions) atomically; floats in full
    precision (repr). A side the model does not have is left out and ``sides`` says which it has."""
    if not model.sides:
        raise JouError(str(path), "the model has no side to write")
    doc: dict = {"d0": float(model.d0)}
    if model.variable != "vtheta":
        doc["variable"] = model.variable
    if model.sides != SIDES:
        doc["sides"] = _FlowList(model.sides)
    if model.meta:
        doc["meta"] = dict(model.meta)
    for side in model.sides:
        doc[side] = _side_to_dict(getattr(model, side), model.variable)
    text = yaml.dump(doc, Dumper=_Dumper, sort_keys=False, default_flow_style=False, width=120)
    header = "".join(f"# {ln}\n" for ln in comment.splitlines()) if comment else ""
    if model.variable == "curvature":
        header += "# Y = a*kappa**2 + b*kappa + c per d0 (m), kappa = vtheta/vx (1/m); forward: vx >= 0, backward: vx < 0\n"
    else:
        header += "# Y = a*vtheta**2 + b*vtheta + c per d0 (m); forward: vx >= 0, backward: vx < 0\n"
    for side in SIDES:
        if getattr(model, side) is None:
            header += (f"# no {side} side (vx {'>=' if side == 'forward' else '<'} 0): not fitted; jou apply, annotate "
                       f"and rosparam do not apply the model there\n")  # fmt: skip
    with atomic_write(path, "w", encoding="utf-8") as fh:
        fh.write(header + text)


def _number(value, where: str) -> float:
    return yaml_number(value, where)


def _unknown_keys(doc: dict, known, where: str) -> None:
    """A key the file format does not have is an error (a misspelt key would silently be ignored)."""
    import difflib

    for key in doc:
        if key not in known:
            close = difflib.get_close_matches(str(key), [str(k) for k in known], n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f"; expected {', '.join(map(str, known))}"
            raise JouError(f"{where}: {key}", f"unknown key{hint}")


#: Top-level keys of MODEL.yaml (``source``: a free text, as in the thesis's published model).
MODEL_KEYS = ("d0", "variable", "sides", "meta", "source", "forward", "backward")
_SIDE_KEYS = ("coefficients", "residuals", "vtheta", "vx")


def _sides(doc: dict, path: Path) -> tuple[str, ...]:
    """The sides a model file declares (``sides``; without it both), each present, no other one."""
    if "sides" not in doc:
        return SIDES
    sides = doc["sides"]
    where = f"{path}: sides"
    if not isinstance(sides, list) or not sides or any(s not in SIDES for s in sides) or len(set(sides)) != len(sides):
        raise JouError(where, f"expected a list of the model's sides ({', '.join(SIDES)}), got {sides!r}")
    for side in SIDES:
        if side not in sides and doc.get(side) is not None:
            raise JouError(f"{path}: {side}", f"given, but 'sides' lists only {', '.join(sides)}")
    return tuple(s for s in SIDES if s in sides)


def read_model(path: str | os.PathLike) -> QuadraticModel:
    """Read a ``MODEL.yaml``. Errors name the file and the key; a key the format does not have
    (:data:`MODEL_KEYS`, per side ``coefficients``, ``residuals``, ``vtheta``, ``vx``, the components)
    is an error, and numbers must be numbers (not ``true``, not a quoted string, finite, within a
    double: ``10**400`` is refused), residuals sums of squares (>= 0). A side is absent
    only if ``sides`` says so; ``variable`` is ``vtheta`` (the default) or ``curvature``."""
    path = Path(path)
    doc = read_yaml(path)
    if not isinstance(doc, dict):
        raise JouError(str(path), "expected a mapping with d0, forward, backward")
    _unknown_keys(doc, MODEL_KEYS, str(path))
    if "d0" not in doc:
        raise JouError(f"{path}: d0", "missing")
    d0 = _number(doc["d0"], f"{path}: d0")
    if d0 <= 0:
        raise JouError(f"{path}: d0", f"must be > 0, got {d0}")
    if doc.get("meta") is not None and not isinstance(doc["meta"], dict):
        raise JouError(f"{path}: meta", "expected a mapping")
    variable = doc.get("variable", "vtheta")
    if variable not in VARIABLES:
        raise JouError(f"{path}: variable", f"expected {' or '.join(VARIABLES)}, got {variable!r}")
    present = _sides(doc, path)
    sides: dict = {side: None for side in SIDES}
    for side in present:
        sec = doc.get(side)
        if not isinstance(sec, dict) or not isinstance(sec.get("coefficients"), dict):
            raise JouError(f"{path}: {side}", "missing, or without a 'coefficients' mapping")
        for key in sec:
            if key not in _SIDE_KEYS:
                raise JouError(f"{path}: {side}.{key}", f"unknown key; expected {', '.join(_SIDE_KEYS)}")
        residuals = sec.get("residuals") or {}
        if not isinstance(residuals, dict):
            raise JouError(f"{path}: {side}.residuals", "expected a mapping of the components")
        for name, sub in (("coefficients", sec["coefficients"]), ("residuals", residuals)):
            for key in sub:
                if key not in COMPONENTS:
                    raise JouError(f"{path}: {side}.{name}.{key}", f"unknown component; expected {', '.join(COMPONENTS)}")
        X = np.empty((3, len(COMPONENTS)))
        res = np.full(len(COMPONENTS), np.nan)
        for i, k in enumerate(COMPONENTS):
            where = f"{path}: {side}.coefficients.{k}"
            abc = sec["coefficients"].get(k)
            if not isinstance(abc, list) or len(abc) != 3:
                raise JouError(where, "expected a list [a, b, c]")
            X[:, i] = [_number(x, where) for x in abc]
            r = residuals.get(k)
            if r is not None:
                res[i] = _number(r, f"{path}: {side}.residuals.{k}")
                if res[i] < 0:  # (4.67): a sum of squared errors
                    raise JouError(f"{path}: {side}.residuals.{k}", f"a sum of squares must be >= 0, got {r!r}")
        vts = sec.get("vtheta") or ()
        if not isinstance(vts, (list, tuple)):
            raise JouError(f"{path}: {side}.vtheta", "expected a list of the fitted vtheta")
        vts = tuple(_number(v, f"{path}: {side}.vtheta") for v in vts)
        vxs = sec.get("vx") or ()
        if not isinstance(vxs, (list, tuple)):
            raise JouError(f"{path}: {side}.vx", "expected a list of the groups' vx")
        vxs = tuple(_number(v, f"{path}: {side}.vx") for v in vxs)
        if vxs and len(vxs) != len(vts):
            raise JouError(f"{path}: {side}.vx", f"{len(vxs)} values for {len(vts)} vtheta; one per group")
        for v in vxs:
            if (v >= 0) != (side == "forward") or (variable == "curvature" and v == 0):
                want = "> 0" if variable == "curvature" and side == "forward" else (">= 0" if side == "forward" else "< 0")
                raise JouError(f"{path}: {side}.vx", f"{v:g} m/s on the {side} side; expected {want}")
        sides[side] = SideFit(X, res, vts, vxs)
    return QuadraticModel(d0=d0, meta=dict(doc.get("meta") or {}), variable=variable, **sides)


# --- the physical model's file --------------------------------------------------------------------------


def write_physical_model(fit: PhysicalFit | PhysicalModel | PhysicsParams, path: str | os.PathLike, d0: float = THESIS_D0_M,
                         comment: str = "") -> None:  # fmt: skip
    """Write a physical model as YAML (``kind: physical``; SI units), atomically; ``sides`` when it
    was fitted to one side of vx only."""
    params = fit.params if isinstance(fit, (PhysicalFit, PhysicalModel)) else fit
    d0 = fit.d0 if isinstance(fit, (PhysicalFit, PhysicalModel)) else d0
    sides = tuple(getattr(fit, "sides", SIDES))
    doc = {"kind": "physical", "d0": float(d0)}
    if sides != SIDES:  # fitted to one side of vx only (module docstring)
        doc["sides"] = list(sides)
    for f in fields(PhysicsParams):
        v = getattr(params, f.name)
        doc[f.name] = [float(x) for x in v] if isinstance(v, tuple) else float(v)
    if isinstance(fit, PhysicalFit):
        doc["stderr"] = {k: float(v) for k, v in fit.stderr.items()}
        doc["fit"] = {"lever": fit.lever, "chi2_mean": fit.chi2_mean, "dof_mean": fit.dof_mean,
                      "chi2_cov": fit.chi2_cov, "dof_cov": fit.dof_cov}  # fmt: skip
    header = "".join(f"# {ln}\n" for ln in comment.splitlines()) if comment else ""
    header += "# jou physical model (jou_lib.models.physical): lever arms m, scale 1, drift and turn_bias rad/m, q per metre, r per leg\n"
    for side in SIDES:
        if side not in sides:
            header += (f"# no {side} side (vx {'>=' if side == 'forward' else '<'} 0): not fitted; jou apply, annotate "
                       f"and rosparam do not apply the model there\n")  # fmt: skip
    with atomic_write(path, "w", encoding="utf-8") as fh:
        fh.write(header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=120))


#: Keys of a physical model's file besides the parameters of :class:`~jou_lib.models.physical.PhysicsParams`
#: (``stderr`` and ``fit``: what :func:`write_physical_model` records of a fit, not read back).
PHYSICAL_KEYS = ("kind", "d0", "sides", "stderr", "fit") + tuple(f.name for f in fields(PhysicsParams))


def read_physical_model(path: str | os.PathLike) -> PhysicalModel:
    """Read a physical model YAML (``kind: physical``). Errors name the file and the key; a key
    that is not a parameter (:data:`PHYSICAL_KEYS`: a misspelt one) is an error, not the default;
    numbers as in :func:`read_model`, variances >= 0 and ``scale`` > -1 (the odometry counts
    (1 + scale) of a distance)."""
    path = Path(path)
    doc = read_yaml(path)
    if not isinstance(doc, dict) or doc.get("kind") != "physical":
        raise JouError(str(path), "not a physical model (expected 'kind: physical')")
    _unknown_keys(doc, PHYSICAL_KEYS, str(path))
    kw = {}
    for f in fields(PhysicsParams):
        if f.name not in doc:
            continue
        v, where = doc[f.name], f"{path}: {f.name}"
        if isinstance(f.default, tuple):
            if not isinstance(v, list) or len(v) != 2:
                raise JouError(where, "expected [x, y]")
            kw[f.name] = (_number(v[0], where), _number(v[1], where))
        else:
            kw[f.name] = _number(v, where)
    for k in NOISE_PARAMETERS:
        if kw.get(k, 0.0) < 0:
            raise JouError(f"{path}: {k}", "a variance must be >= 0")
    if kw.get("scale", 0.0) <= -1:  # the odometry counts (1 + scale) d for a distance d driven
        raise JouError(f"{path}: scale", f"must be > -1 (the odometry counts (1 + scale) of the distance driven), got {doc['scale']!r}")
    d0 = _number(doc.get("d0", THESIS_D0_M), f"{path}: d0")
    if not d0 > 0:
        raise JouError(f"{path}: d0", "must be > 0")
    return PhysicalModel(PhysicsParams(**kw), d0, {"source": path.name}, _sides(doc, path))


def read_any_model(path: str | os.PathLike) -> QuadraticModel | PhysicalModel:
    """A MODEL.yaml (the quadratic model, SPEC §4) or a physical model (``kind: physical``)."""
    doc = read_yaml(path)
    if isinstance(doc, dict) and doc.get("kind") == "physical":
        return read_physical_model(path)
    return read_model(path)
