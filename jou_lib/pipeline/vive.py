"""Accuracy of the HTC Vive tracking system against the Leica laser tracker (thesis §6.3, §4.5).

At each stop of the robot the Leica measures the triplet of retroreflectors facing it; the Vive
gives the tracker's pose ``T_V_T``. The guidance calibration (4.37)–(4.42) from the first stop
yields ``T̂_LV``; at every stop the triplet is estimated from the Vive pose (4.43)–(4.44) and
compared with the Leica's: the error vector between the centroids (4.30) is
``v = ĉ − c`` (eq. 6.2 draws it ×25), its length is the Vive's error, growing with the distance
from the calibration pose (≈ 90 mm at most in the thesis).

Pure apart from :func:`load_vive_leica` / a path given to :func:`vive_errors`, which read the
files that :func:`jou_lib.simulate.vive_leica.simulate_vive_leica` writes (and the same layout of
real data): a bag with ``/vive/pose`` and ``/leica/reflectors``, ``reflectors_T.csv`` and
``vive_leica.yaml``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from ..errors import JouError
from ..io.common import read_yaml, require_regular_file
from ..core.geometry import estimate_reflectors, guidance_calibration
from ..io.setup import Setup, as_setup, triplet_indices

__all__ = [
    "pose_table_to_matrices",
    "read_reflectors_T",
    "load_vive_leica",
    "vive_errors",
    "vive_triplets",
    "transform_difference",
    "ErrorTrend",
    "error_trend",
    "VIVE_ERRORS_COLUMNS",
]

VIVE_ERRORS_COLUMNS = [
    "stop", "stamp_ns", "c_x", "c_y", "c_z", "chat_x", "chat_y", "chat_z",
    "v_x", "v_y", "v_z", "error", "error_xy", "distance", "max_reflector_error",
]


def _quat_to_matrix(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrices (n, 3, 3) of quaternions (n, 4) ``[qx, qy, qz, qw]`` (normalised here)."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def pose_table_to_matrices(df: pd.DataFrame) -> NDArray[np.float64]:
    """4 × 4 transforms (n, 4, 4) of a PoseStamped table (``x y z qx qy qz qw``)."""
    q = df[["qx", "qy", "qz", "qw"]].to_numpy(dtype=float)
    T = np.zeros((len(df), 4, 4))
    T[:, :3, :3] = _quat_to_matrix(q)
    T[:, :3, 3] = df[["x", "y", "z"]].to_numpy(dtype=float)
    T[:, 3, 3] = 1.0
    return T


def read_reflectors_T(path: str | os.PathLike) -> NDArray[np.float64]:
    """The reflectors' positions in the tracker frame T from ``reflectors_T.csv``.

    Columns ``reflector, x, y, z`` (m), reflectors numbered 1 … 6 as in the thesis; returns (6, 3)
    rows in reflector order.
    """
    path = require_regular_file(path)  # also refuses a device (read forever) or a folder
    try:
        df = pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as err:
        raise JouError(str(path), f"not a CSV table: {err}") from err
    need = ["reflector", "x", "y", "z"]
    missing = [c for c in need if c not in df.columns]
    if missing:
        raise JouError(str(path), f"missing column(s) {', '.join(missing)}")
    df = df.sort_values("reflector")
    if list(df["reflector"]) != list(range(1, len(df) + 1)) or len(df) not in (3, 6):
        raise JouError(str(path), "reflectors must be numbered 1 … 6 (or 1 … 3), one row each")
    vals = df[["x", "y", "z"]].to_numpy(dtype=float)
    if not np.all(np.isfinite(vals)):
        raise JouError(str(path), "non-numeric or missing reflector coordinates")
    return vals


def load_vive_leica(data_dir: str | os.PathLike) -> tuple[Path, NDArray[np.float64], str]:
    """The bag, the reflectors in T and the measured side of an experiment-2 data folder.

    Reads ``vive_leica.yaml`` (keys ``bag``, ``side``, ``reflectors_T``: the CSV's file name)
    if present; otherwise takes the folder's only ``*.bag``, ``reflectors_T.csv`` and side RIGHT
    (the thesis's setup).
    """
    d = Path(data_dir)
    if not d.is_dir():
        raise JouError(str(d), "not a directory")
    meta_path = d / "vive_leica.yaml"
    meta: dict = {}
    if meta_path.exists():
        meta = read_yaml(meta_path) or {}  # errors name the file and line
        if not isinstance(meta, dict):
            raise JouError(str(meta_path), "expected a mapping")
    if "bag" in meta:
        bag = d / str(meta["bag"])
    else:
        bags = sorted(d.glob("*.bag"))
        if len(bags) != 1:
            raise JouError(str(d), f"expected exactly one *.bag, found {len(bags)}")
        bag = bags[0]
    refl = read_reflectors_T(d / str(meta.get("reflectors_T", "reflectors_T.csv")))
    side = str(meta.get("side", "RIGHT")).upper()
    if side not in ("LEFT", "RIGHT"):
        raise JouError(str(meta_path), f"side must be LEFT or RIGHT, got {side!r}")
    return bag, refl, side


def _triplet(reflectors_T: NDArray[np.float64], side: str) -> NDArray[np.float64]:
    r = np.asarray(reflectors_T, dtype=float)
    if r.shape == (3, 3):
        return r
    if r.shape == (6, 3):
        return r[list(triplet_indices(side))]
    raise ValueError(f"reflectors_T must have shape (6, 3) or (3, 3), got {r.shape}")


def _vive_at(vive: pd.DataFrame, stamps: NDArray[np.int64], window_s: float) -> NDArray[np.float64]:
    """Vive pose per stamp: the last sample at or before it, or the mean over a window before it."""
    vs = vive["stamp_ns"].to_numpy(dtype=np.int64)
    order = np.argsort(vs, kind="stable")
    vive = vive.iloc[order]
    vs = vs[order]
    T_all = pose_table_to_matrices(vive)
    q_all = vive[["qx", "qy", "qz", "qw"]].to_numpy(dtype=float)
    p_all = vive[["x", "y", "z"]].to_numpy(dtype=float)
    out = np.empty((len(stamps), 4, 4))
    for i, s in enumerate(stamps.tolist()):
        j = int(np.searchsorted(vs, s, side="right")) - 1
        if j < 0:
            raise JouError(vive.attrs.get("topic") or "vive", "no Vive pose before a Leica measurement")
        if window_s <= 0:
            out[i] = T_all[j]
            continue
        j0 = int(np.searchsorted(vs, s - int(window_s * 1e9), side="left"))
        q = q_all[j0 : j + 1].copy()
        q[np.sum(q * q[-1], axis=1) < 0] *= -1  # one hemisphere
        qm = q.mean(axis=0)
        out[i] = np.eye(4)
        out[i, :3, :3] = _quat_to_matrix(qm[None])[0]
        out[i, :3, 3] = p_all[j0 : j + 1].mean(axis=0)
    return out


def _measure(
    bag_or_tables: str | os.PathLike | dict[str, pd.DataFrame],
    reflectors_T: ArrayLike | str | os.PathLike | None,
    side: str,
    calibration_stop: int,
    vive_window_s: float,
    setup: Setup | str | os.PathLike | None = None,
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], str]:
    """Stamps, measured triplets r_L (n, 3, 3), estimated triplets r̂_L (n, 3, 3), T̂_LV, side."""
    setup = as_setup(setup)
    topic_vive, topic_leica = setup.topics.vive, setup.reference.topic
    if topic_vive is None:
        raise JouError(setup.where("topics.vive"), "the setup records no Vive")
    if isinstance(bag_or_tables, dict):
        tables = bag_or_tables
        where = "tables"
    else:
        path = Path(bag_or_tables)
        if path.is_dir():
            bag, refl_dir, side_dir = load_vive_leica(path)
            if reflectors_T is None:
                reflectors_T, side = refl_dir, side_dir
            path = bag
        from ..io.bags import read_topics

        tables = read_topics(path, [topic_vive, topic_leica])
        where = path.name
    if reflectors_T is None:
        raise ValueError("reflectors_T is required unless a data folder is given")
    if isinstance(reflectors_T, (str, os.PathLike)):
        reflectors_T = read_reflectors_T(reflectors_T)
    rT = _triplet(np.asarray(reflectors_T, dtype=float), side)
    for topic in (topic_vive, topic_leica):
        if topic not in tables:
            raise JouError(f"{where}: {topic}", "topic missing")
    vive, leica = tables[topic_vive], tables[topic_leica]
    cols = [f"{c}{i}" for i in (1, 2, 3) for c in "xyz"]
    if any(c not in leica.columns for c in cols):
        raise JouError(f"{where}: {topic_leica}", "expected 3 reflectors (x1 … z3) per message")
    leica = leica.sort_values("stamp_ns", kind="stable")
    r_L = leica[cols].to_numpy(dtype=float).reshape(-1, 3, 3)
    ok = np.all(np.isfinite(r_L), axis=(1, 2))
    if not np.all(ok):
        raise JouError(f"{where}: {topic_leica}", f"{int((~ok).sum())} measurement(s) lack a reflector")
    n = len(r_L)
    if n == 0 or not 0 <= calibration_stop < n:
        raise JouError(f"{where}: {topic_leica}", f"no measurement {calibration_stop} to calibrate from ({n} stops)")
    if len(vive) == 0:
        raise JouError(f"{where}: {topic_vive}", "no Vive poses")
    stamps = leica["stamp_ns"].to_numpy(dtype=np.int64)
    T_V_T = _vive_at(vive, stamps, vive_window_s)
    T_L_V = guidance_calibration(rT, r_L[calibration_stop], T_V_T[calibration_stop])  # (4.42)
    r_hat = estimate_reflectors(T_L_V, T_V_T, rT)  # (4.43)–(4.44), (n, 3, 3)
    return stamps, r_L, r_hat, T_L_V, side


def vive_errors(
    bag_or_tables: str | os.PathLike | dict[str, pd.DataFrame],
    reflectors_T: ArrayLike | str | os.PathLike | None = None,
    side: str = "RIGHT",
    calibration_stop: int = 0,
    vive_window_s: float = 0.0,
    *,
    setup: Setup | str | os.PathLike | None = None,
) -> pd.DataFrame:
    """Vive errors at every stop: calibrate from one stop, compare estimated and measured triplets.

    Parameters
    ----------
    bag_or_tables : a data folder (see :func:`load_vive_leica`; then ``reflectors_T`` and ``side``
        default to the folder's), a bag path, or ``{topic: table}`` with the setup's Vive topic
        (``/vive/pose``: PoseStamped ``T_V_T``) and reference topic (``/leica/reflectors``:
        PoseArray of the measured triplet in L, one message per stop, in the triplet's order).
    reflectors_T : (6, 3) all reflectors in the tracker frame T (the triplet is chosen by ``side``),
        (3, 3) the measured triplet only, or a path to ``reflectors_T.csv``.
    side : ``'RIGHT'`` (the thesis's §6.3) or ``'LEFT'``: which triplet the Leica measured.
    calibration_stop : index of the stop the guidance calibration (4.42) uses (the first).
    vive_window_s : 0: the last Vive pose at or before each Leica stamp; > 0: the mean Vive pose
        over that many seconds before it (the robot stands still).
    setup : the topics (default: the thesis's Jackal).

    Returns
    -------
    DataFrame, one row per stop (:data:`VIVE_ERRORS_COLUMNS`): measured centroid ``c`` and
    estimated centroid ``ĉ`` in L (m), ``v = ĉ − c`` (eq. 6.2, unscaled), ``error = ‖v‖``,
    ``error_xy``, ``distance`` (m, ‖c − c_calibration‖ in xy) and the largest single-reflector
    error. ``attrs['T_L_V']`` holds the calibrated transform (nested lists).
    """
    stamps, r_L, r_hat, T_L_V, side = _measure(bag_or_tables, reflectors_T, side, calibration_stop, vive_window_s, setup)
    n = len(r_L)
    c = r_L.mean(axis=1)  # (4.30)
    c_hat = r_hat.mean(axis=1)
    v = c_hat - c  # (6.2) without the ×25
    dist = np.linalg.norm((c - c[calibration_stop])[:, :2], axis=1)
    out = pd.DataFrame(
        {
            "stop": np.arange(n), "stamp_ns": stamps,
            "c_x": c[:, 0], "c_y": c[:, 1], "c_z": c[:, 2],
            "chat_x": c_hat[:, 0], "chat_y": c_hat[:, 1], "chat_z": c_hat[:, 2],
            "v_x": v[:, 0], "v_y": v[:, 1], "v_z": v[:, 2],
            "error": np.linalg.norm(v, axis=1), "error_xy": np.linalg.norm(v[:, :2], axis=1),
            "distance": dist, "max_reflector_error": np.linalg.norm(r_hat - r_L, axis=2).max(axis=1),
        }
    )
    out.attrs.update({"T_L_V": T_L_V.tolist(), "calibration_stop": int(calibration_stop), "side": side})
    return out


def vive_triplets(
    bag_or_tables: str | os.PathLike | dict[str, pd.DataFrame],
    reflectors_T: ArrayLike | str | os.PathLike | None = None,
    side: str = "RIGHT",
    calibration_stop: int = 0,
    vive_window_s: float = 0.0,
    *,
    setup: Setup | str | os.PathLike | None = None,
) -> pd.DataFrame:
    """The measured and the estimated triplet at every stop, one row per stop and reflector.

    Same inputs and calibration as :func:`vive_errors`. Besides the coordinates in L, each
    reflector is given in the triplet's own frame at that stop — origin the measured centroid,
    ``along`` the horizontal direction from the measured rear to the front reflector (the robot's
    x axis), ``up`` L's z, ``cross`` = up × along (the robot's left) — the view the Leica has
    from the side; the estimate is expressed in the same frame, so its offset is the Vive's error.

    Returns
    -------
    DataFrame ``stop, reflector`` (thesis numbering: 4–6 for RIGHT) ``, x, y, z`` (measured, m)
    ``, x_hat, y_hat, z_hat`` (estimated, m) ``, error`` (m) ``, along, cross, up,
    along_hat, cross_hat, up_hat`` (m).
    """
    stamps, r_L, r_hat, _, side = _measure(bag_or_tables, reflectors_T, side, calibration_stop, vive_window_s, setup)
    n = len(r_L)
    c = r_L.mean(axis=1, keepdims=True)
    u = r_L[:, 0] - r_L[:, 1]  # front − rear of the triplet (4.49)
    u[:, 2] = 0.0
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    z = np.broadcast_to([0.0, 0.0, 1.0], u.shape)
    w = np.cross(z, u)
    B = np.stack([u, w, z], axis=1)  # (n, 3, 3): rows along, cross, up
    loc = np.einsum("nij,nkj->nki", B, r_L - c)
    loc_hat = np.einsum("nij,nkj->nki", B, r_hat - c)
    ids = np.array(triplet_indices(side)) + 1
    return pd.DataFrame(
        {
            "stop": np.repeat(np.arange(n), 3), "reflector": np.tile(ids, n),
            "x": r_L[..., 0].ravel(), "y": r_L[..., 1].ravel(), "z": r_L[..., 2].ravel(),
            "x_hat": r_hat[..., 0].ravel(), "y_hat": r_hat[..., 1].ravel(), "z_hat": r_hat[..., 2].ravel(),
            "error": np.linalg.norm(r_hat - r_L, axis=2).ravel(),
            "along": loc[..., 0].ravel(), "cross": loc[..., 1].ravel(), "up": loc[..., 2].ravel(),
            "along_hat": loc_hat[..., 0].ravel(), "cross_hat": loc_hat[..., 1].ravel(), "up_hat": loc_hat[..., 2].ravel(),
        }
    )  # fmt: skip


def transform_difference(
    T_a: ArrayLike, T_b: ArrayLike, points: ArrayLike | None = None
) -> tuple[float, float]:
    """How far apart two rigid transforms are: the angle (rad) of ``R_aᵀ R_b`` and a distance (m).

    The distance is ``‖t_a − t_b‖`` or, with ``points`` (k, 3), the largest ``‖T_a p − T_b p‖``
    over them — for a calibration such as ``T̂_LV`` the displacement it causes where it is used
    (a translation alone depends on where the frame's origin happens to lie).
    """
    A, B = np.asarray(T_a, dtype=float), np.asarray(T_b, dtype=float)
    Rd = A[:3, :3].T @ B[:3, :3]
    angle = float(np.arccos(np.clip((np.trace(Rd) - 1.0) / 2.0, -1.0, 1.0)))
    if points is None:
        return angle, float(np.linalg.norm(A[:3, 3] - B[:3, 3]))
    P = np.atleast_2d(np.asarray(points, dtype=float))
    d = (P @ A[:3, :3].T + A[:3, 3]) - (P @ B[:3, :3].T + B[:3, 3])
    return angle, float(np.linalg.norm(d, axis=1).max())


@dataclass(frozen=True)
class ErrorTrend:
    """Least-squares line ``error = slope · distance + intercept`` with its uncertainty.

    ``slope_ci`` and ``intercept_ci`` are the two-sided ``confidence`` intervals from Student's t
    with n − 2 degrees of freedom; ``residual_sd`` the residuals' standard deviation (n − 2);
    ``spearman`` the rank correlation (monotonic growth without assuming a line).
    """

    slope: float
    intercept: float
    slope_stderr: float
    intercept_stderr: float
    slope_ci: tuple[float, float]
    intercept_ci: tuple[float, float]
    rvalue: float
    pvalue: float
    spearman: float
    residual_sd: float
    n: int
    confidence: float
    x_mean: float
    sxx: float

    def predict(self, x: ArrayLike) -> NDArray[np.float64]:
        """The fitted line at ``x``."""
        return self.slope * np.asarray(x, dtype=float) + self.intercept

    def band(self, x: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Lower and upper ``confidence`` band of the fitted mean at ``x`` (the line's own uncertainty)."""
        from scipy import stats

        x = np.asarray(x, dtype=float)
        q = stats.t.ppf(0.5 + self.confidence / 2, self.n - 2)
        h = q * self.residual_sd * np.sqrt(1.0 / self.n + (x - self.x_mean) ** 2 / self.sxx)
        y = self.predict(x)
        return y - h, y + h


def error_trend(
    errors: pd.DataFrame, column: str = "error", exclude_calibration: bool = True, confidence: float = 0.95
) -> ErrorTrend:
    """The Vive's error against the distance from the calibration pose: a line and its uncertainty.

    ``scipy.stats.linregress`` of ``errors[column]`` on ``errors['distance']`` (a
    :func:`vive_errors` table). The calibration stop is left out by default: its error is zero by
    construction (the calibration maps its centroid onto the measured one), not a measurement.
    """
    from scipy import stats

    df = errors
    if exclude_calibration and "calibration_stop" in errors.attrs:
        df = errors[errors["stop"] != errors.attrs["calibration_stop"]]
    x = df["distance"].to_numpy(dtype=float)
    y = df[column].to_numpy(dtype=float)
    n = len(x)
    if n < 3:
        raise ValueError(f"need at least 3 stops for a trend with an uncertainty, got {n}")
    r = stats.linregress(x, y)
    q = stats.t.ppf(0.5 + confidence / 2, n - 2)
    resid = y - (r.slope * x + r.intercept)
    return ErrorTrend(
        slope=float(r.slope), intercept=float(r.intercept),
        slope_stderr=float(r.stderr), intercept_stderr=float(r.intercept_stderr),
        slope_ci=(float(r.slope - q * r.stderr), float(r.slope + q * r.stderr)),
        intercept_ci=(float(r.intercept - q * r.intercept_stderr), float(r.intercept + q * r.intercept_stderr)),
        rvalue=float(r.rvalue), pvalue=float(r.pvalue), spearman=float(stats.spearmanr(x, y).statistic),
        residual_sd=float(np.sqrt(np.sum(resid**2) / (n - 2))), n=n, confidence=float(confidence),
        x_mean=float(x.mean()), sxx=float(np.sum((x - x.mean()) ** 2)),
    )  # fmt: skip
