"""Model files: ``MODEL.yaml`` (the quadratic model, SPEC §4) and the physical model's YAML
(``kind: physical``, :mod:`jou_lib.physics`).
"""

from __future__ import annotations

import math
import os
from dataclasses import fields
from pathlib import Path

import numpy as np
import yaml

from ..errors import JouError
from ..model import COMPONENTS, SIDES, THESIS_D0_M, QuadraticModel, SideFit
from ..physics import NOISE_PARAMETERS, PhysicalFit, PhysicalModel, PhysicsParams
from .common import atomic_write, read_yaml

__all__ = ["write_model", "read_model", "write_physical_model", "read_physical_model", "read_any_model"]


# --- MODEL.yaml ----------------------------------------------------------------------------


class _FlowList(list):
    """A list that YAML writes on one line, ``[a, b, c]``; mappings stay in block style."""


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(_FlowList, lambda d, v: d.represent_sequence("tag:yaml.org,2002:seq", v, flow_style=True))


def _side_to_dict(fit: SideFit) -> dict:
    return {
        "coefficients": {k: _FlowList(float(x) for x in fit.coefficients[:, i]) for i, k in enumerate(COMPONENTS)},
        "residuals": {k: float(fit.residuals[i]) for i, k in enumerate(COMPONENTS)},
        "vtheta": _FlowList(float(v) for v in fit.vtheta),
    }


def write_model(model: QuadraticModel, path: str | os.PathLike, comment: str = "") -> None:
    """Write ``MODEL.yaml`` (SPEC §4) atomically; floats in full precision (repr)."""
    doc = {"d0": float(model.d0)}
    if model.meta:
        doc["meta"] = dict(model.meta)
    for side in SIDES:
        doc[side] = _side_to_dict(getattr(model, side))
    text = yaml.dump(doc, Dumper=_Dumper, sort_keys=False, default_flow_style=False, width=120)
    header = "".join(f"# {ln}\n" for ln in comment.splitlines()) if comment else ""
    header += "# Y = a*vtheta**2 + b*vtheta + c per d0 (m); forward: vx >= 0, backward: vx < 0\n"
    with atomic_write(path, "w", encoding="utf-8") as fh:
        fh.write(header + text)


def _number(value, where: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise JouError(where, f"expected a number, got {value!r}") from None
    if not math.isfinite(x):
        raise JouError(where, f"value is not finite ({value!r})")
    return x


def read_model(path: str | os.PathLike) -> QuadraticModel:
    """Read a ``MODEL.yaml``. Errors name the file and the key."""
    path = Path(path)
    doc = read_yaml(path)
    if not isinstance(doc, dict):
        raise JouError(str(path), "expected a mapping with d0, forward, backward")
    if "d0" not in doc:
        raise JouError(f"{path}: d0", "missing")
    d0 = _number(doc["d0"], f"{path}: d0")
    if d0 <= 0:
        raise JouError(f"{path}: d0", f"must be > 0, got {d0}")
    sides = {}
    for side in SIDES:
        sec = doc.get(side)
        if not isinstance(sec, dict) or not isinstance(sec.get("coefficients"), dict):
            raise JouError(f"{path}: {side}", "missing, or without a 'coefficients' mapping")
        X = np.empty((3, len(COMPONENTS)))
        res = np.full(len(COMPONENTS), np.nan)
        for i, k in enumerate(COMPONENTS):
            where = f"{path}: {side}.coefficients.{k}"
            abc = sec["coefficients"].get(k)
            if not isinstance(abc, list) or len(abc) != 3:
                raise JouError(where, "expected a list [a, b, c]")
            X[:, i] = [_number(x, where) for x in abc]
            r = (sec.get("residuals") or {}).get(k)
            if r is not None:
                res[i] = _number(r, f"{path}: {side}.residuals.{k}")
        vts = tuple(_number(v, f"{path}: {side}.vtheta") for v in sec.get("vtheta") or ())
        sides[side] = SideFit(X, res, vts)
    return QuadraticModel(d0=d0, meta=dict(doc.get("meta") or {}), **sides)


# --- the physical model's file --------------------------------------------------------------------------


def write_physical_model(fit: PhysicalFit | PhysicsParams, path: str | os.PathLike, d0: float = THESIS_D0_M, comment: str = "") -> None:
    """Write a physical model as YAML (``kind: physical``; SI units), atomically."""
    params = fit.params if isinstance(fit, PhysicalFit) else fit
    d0 = fit.d0 if isinstance(fit, PhysicalFit) else d0
    doc = {"kind": "physical", "d0": float(d0)}
    for f in fields(PhysicsParams):
        v = getattr(params, f.name)
        doc[f.name] = [float(x) for x in v] if isinstance(v, tuple) else float(v)
    if isinstance(fit, PhysicalFit):
        doc["stderr"] = {k: float(v) for k, v in fit.stderr.items()}
        doc["fit"] = {"lever": fit.lever, "chi2_mean": fit.chi2_mean, "dof_mean": fit.dof_mean,
                      "chi2_cov": fit.chi2_cov, "dof_cov": fit.dof_cov}  # fmt: skip
    header = "".join(f"# {ln}\n" for ln in comment.splitlines()) if comment else ""
    header += "# jou physical model (jou_lib.physics): lever arms m, scale 1, drift and turn_bias rad/m, q per metre, r per leg\n"
    with atomic_write(path, "w", encoding="utf-8") as fh:
        fh.write(header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=120))


def read_physical_model(path: str | os.PathLike) -> PhysicalModel:
    """Read a physical model YAML (``kind: physical``). Errors name the file and the key."""
    path = Path(path)
    doc = read_yaml(path)
    if not isinstance(doc, dict) or doc.get("kind") != "physical":
        raise JouError(str(path), "not a physical model (expected 'kind: physical')")
    kw = {}
    for f in fields(PhysicsParams):
        if f.name not in doc:
            continue
        v = doc[f.name]
        try:
            if isinstance(f.default, tuple):
                if not isinstance(v, list) or len(v) != 2:
                    raise ValueError("expected [x, y]")
                kw[f.name] = (float(v[0]), float(v[1]))
            else:
                kw[f.name] = float(v)
        except (TypeError, ValueError) as err:
            raise JouError(f"{path}: {f.name}", str(err) if "expected" in str(err) else f"expected a number, got {v!r}") from None
        vals = kw[f.name] if isinstance(kw[f.name], tuple) else (kw[f.name],)
        if not all(math.isfinite(x) for x in vals):
            raise JouError(f"{path}: {f.name}", "value is not finite")
    for k in NOISE_PARAMETERS:
        if kw.get(k, 0.0) < 0:
            raise JouError(f"{path}: {k}", "a variance must be >= 0")
    d0 = doc.get("d0", THESIS_D0_M)
    try:
        d0 = float(d0)
    except (TypeError, ValueError):
        raise JouError(f"{path}: d0", f"expected a number, got {d0!r}") from None
    if not d0 > 0:
        raise JouError(f"{path}: d0", "must be > 0")
    return PhysicalModel(PhysicsParams(**kw), d0, {"source": path.name})


def read_any_model(path: str | os.PathLike) -> QuadraticModel | PhysicalModel:
    """A MODEL.yaml (the quadratic model, SPEC §4) or a physical model (``kind: physical``)."""
    doc = read_yaml(path)
    if isinstance(doc, dict) and doc.get("kind") == "physical":
        return read_physical_model(path)
    return read_model(path)
