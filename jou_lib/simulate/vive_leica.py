"""Simulator of experiment 2, the HTC Vive tracking system against the Leica (thesis §6.3, §4.5).

The robot is driven by hand to an 8 × 3 grid of floor markers over 3.5 m × 2 m (8 markers
0.5 m apart along the long edge, 3 rows 1 m apart), serpentine, keeping its x axis parallel to
the long edge (it drives backward along the middle row); at each stop the Leica, facing the long
edge from the side, measures the robot's right triplet (reflectors 4–6 of
the setup's layout, default data/setups/jackal_thesis.yaml).

* The Leica: noise σ = (14 µm + 6 µm/m · range) / 2 per coordinate (§3.2.2's ± read as 2σ, as
  in :mod:`jou_lib.simulate.uncertainty`).
* The Vive: the tracker pose ``T_V_T`` with a systematic error field that is zero at the
  calibration pose (the first stop) and grows linearly with the distance from it — mostly a
  similarity (scale + rotation about the vertical) with a 25 % anisotropic part, and an
  orientation error growing by ≈ 0.3°/m — scaled so that the noise-free centroid error at the
  far corner (4.03 m away) is :attr:`ViveLeicaConfig.far_error_m` (90 mm, the thesis's largest);
  plus jitter (0.5 mm, 0.05°). The guidance calibration absorbs whatever error the Vive has at
  the calibration pose, so a field zero there loses no generality.
* The guidance tool (4.42)–(4.44), calibrated at the first stop, publishes its estimates of all
  six reflectors at each stop.

Written: one ROS1 bag (``/vive/pose`` 50 Hz PoseStamped in frame ``vive``, ``/leica/reflectors``
one PoseArray of the 3 measured reflectors per stop, ``/guidance/reflectors`` one PoseArray of the
6 estimated reflectors per stop, both in frame ``leica``), ``reflectors_T.csv`` (the reflectors in
the tracker frame T, ``r_iT = T_R_TRACKER⁻¹ r_iR``, which the analysis needs to calibrate),
``vive_leica.yaml`` (the setup) and ``truth_vive_leica.csv`` (the true stop poses).
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..core.detlinalg import matmul, svd
from ..core.ekf import rotation_from_rpy
from ..errors import JouError
from ..io.common import atomic_write, staged_folder
from ..core.geometry import estimate_reflectors, guidance_calibration, se3, se3_inv, transform_points
from ..io.setup import SIDES, Setup, as_setup, triplet_indices
from .rates import RATES_HZ

__all__ = ["ViveLeicaConfig", "reflectors_in_tracker", "simulate_stops", "simulate_vive_leica", "leica_sigma", "seed_study"]

T0_NS = 1_600_000_000 * 1_000_000_000


@dataclass(frozen=True)
class ViveLeicaConfig:
    """Parameters of the simulated experiment 2 (SI units)."""

    n_x: int = 8  # markers along the long edge
    n_y: int = 3  # rows
    extent_x: float = 3.5  # m
    extent_y: float = 2.0  # m
    side: str = "RIGHT"  # the triplet facing the Leica
    stop_position_sigma: float = 0.02  # m, how well the operator hits a marker
    stop_heading_sigma_deg: float = 1.5  # deg
    far_error_m: float = 0.090  # noise-free centroid error at the far corner
    anisotropy: float = 0.25  # relative anisotropic part of the Vive's position error field
    rot_error_deg_per_m: float = 0.3  # orientation error growth of the Vive
    vive_jitter_m: float = 0.0005
    vive_jitter_deg: float = 0.05
    vive_hz: float = RATES_HZ["vive"]
    stand_s: float = 5.0  # s standing at each stop
    drive_s: float = 5.0  # s driving between stops
    leica_at_s: float = 3.0  # s after arriving, the Leica's measurement (stamp)
    # where the Leica stands, in the grid frame W (x along the long edge, y across, z up)
    leica_xyz: tuple[float, float, float] = (1.75, -3.0, 1.0)
    leica_yaw_deg: float = 75.0
    # the Vive's frame V in W (a lighthouse-defined frame, y up)
    vive_xyz: tuple[float, float, float] = (-1.2, 3.4, 2.3)
    vive_rpy_deg: tuple[float, float, float] = (90.0, 0.0, -35.0)


def leica_sigma(range_m: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """σ per coordinate (m) of a Leica AT403 measurement at ``range_m``: (14 µm + 6 µm/m)/2."""
    return 0.5 * (14e-6 + 6e-6 * np.asarray(range_m, dtype=float))


def _reflectors_R(setup: Setup) -> NDArray[np.float64]:
    """Reflectors 1–6 of the setup in the robot frame (m): LEFT then RIGHT (:func:`~jou_lib.io.setup.triplet_indices`)."""
    refl = setup.reference.reflectors
    missing = [s for s in SIDES if s not in refl]
    if missing:
        raise JouError(setup.where(f"reference.reflectors.{missing[0]}"), "experiment 2 needs both triplets (reflectors 1-6)")
    return np.vstack([refl[s] for s in SIDES])


def _tracker_mount(setup: Setup) -> NDArray[np.float64]:
    if setup.tracker_in_base is None:
        raise JouError(setup.where("vive.tracker_in_base"), "experiment 2 needs the Vive tracker's mount")
    return setup.tracker_in_base


def reflectors_in_tracker(setup: Setup | str | os.PathLike | None = None) -> NDArray[np.float64]:
    """The six reflectors in the tracker frame T (m): ``r_iT = T_R_T⁻¹ r_iR`` (the setup's layout and
    Vive mount, default the thesis's Jackal)."""
    setup = as_setup(setup)
    return transform_points(se3_inv(_tracker_mount(setup)), _reflectors_R(setup))


def _planar(x: float, y: float, yaw: float) -> NDArray[np.float64]:
    return se3(rotation_from_rpy(0.0, 0.0, yaw), (x, y, 0.0))


def _rotvec_matrix(w: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrix of a rotation vector (Rodrigues)."""
    th = math.sqrt(sum(float(x) * float(x) for x in w))
    if th < 1e-15:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * matmul(K, K)


def _matrix_to_quat(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """[qx, qy, qz, qw] of rotation matrices (n, 3, 3), qw ≥ 0."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(R).as_quat()
    q[q[:, 3] < 0] *= -1
    return q


def _stop_order(cfg: ViveLeicaConfig) -> list[tuple[int, int]]:
    """(column, row) of the markers in driving order: serpentine, starting at (0, 0)."""
    order = []
    for j in range(cfg.n_y):
        cols = range(cfg.n_x) if j % 2 == 0 else range(cfg.n_x - 1, -1, -1)
        order += [(i, j) for i in cols]
    return order


class _ViveField:
    """The Vive's systematic error, zero at the calibration position p0 (in W)."""

    def __init__(self, E: NDArray[np.float64], Gr: NDArray[np.float64], p0: NDArray[np.float64],
                 T_R_tracker: NDArray[np.float64]) -> None:  # fmt: skip
        self.E, self.Gr, self.p0, self.T_R_tracker = E, Gr, p0, T_R_tracker

    def apply(self, T_W_T: NDArray[np.float64], scale: float) -> NDArray[np.float64]:
        """The measured pose of a true tracker pose: position error ``scale · E d``, orientation
        error ``exp(Gr d)``, ``d`` the displacement from p0."""
        d = T_W_T[:3, 3] - self.p0
        out = T_W_T.copy()
        out[:3, 3] = T_W_T[:3, 3] + scale * matmul(self.E, d)
        out[:3, :3] = matmul(_rotvec_matrix(matmul(self.Gr, d)), T_W_T[:3, :3])
        return out

    def apply_many(
        self, x: NDArray, y: NDArray, yaw: NDArray, scale: float, jit_p: NDArray, jit_r: NDArray
    ) -> NDArray[np.float64]:
        """:meth:`apply` to the tracker poses of robot poses ``(x, y, yaw)`` in W, plus jitter
        (position ``jit_p`` added, rotation vectors ``jit_r`` applied on the left); (n, 4, 4)."""
        from scipy.spatial.transform import Rotation

        n = len(x)
        T_W_R = np.zeros((n, 4, 4))
        c, s = np.cos(yaw), np.sin(yaw)
        T_W_R[:, 0, 0], T_W_R[:, 0, 1], T_W_R[:, 1, 0], T_W_R[:, 1, 1] = c, -s, s, c
        T_W_R[:, 2, 2] = T_W_R[:, 3, 3] = 1.0
        T_W_R[:, 0, 3], T_W_R[:, 1, 3] = x, y
        T = matmul(T_W_R, self.T_R_tracker)
        d = T[:, :3, 3] - self.p0
        out = T.copy()
        out[:, :3, 3] += scale * matmul(d, self.E.T) + jit_p
        R_err = Rotation.from_rotvec(jit_r) * Rotation.from_rotvec(matmul(d, self.Gr.T))
        out[:, :3, :3] = matmul(R_err.as_matrix(), T[:, :3, :3])
        return out


def simulate_stops(
    seed: int = 0, config: ViveLeicaConfig | None = None, noise: bool = True, setup: Setup | str | os.PathLike | None = None
) -> dict:
    """Simulate experiment 2 (pure, no I/O).

    Parameters
    ----------
    seed : random seed (``numpy.random.default_rng([seed, 2])``)
    config : :class:`ViveLeicaConfig`
    noise : False: no Leica noise and no Vive jitter (the systematic Vive error stays); then the
        calibration recovers the true ``T_L_V`` exactly

    Returns
    -------
    dict with ``vive`` (PoseStamped table), ``leica`` and ``guidance`` (PoseArray tables),
    ``truth`` (one row per stop), ``T_L_V`` (true, 4 × 4), ``T_L_V_hat`` (the guidance tool's),
    ``reflectors_T`` (6, 3) and ``params``.
    """
    cfg = config or ViveLeicaConfig()
    setup = as_setup(setup)
    T_R_tracker = _tracker_mount(setup)
    rng = np.random.default_rng([int(seed), 2])
    order = _stop_order(cfg)
    n = len(order)
    dx = cfg.extent_x / (cfg.n_x - 1)
    dy = cfg.extent_y / (cfg.n_y - 1)
    # true robot poses at the stops (W), hand-driven: near the markers, heading ≈ 0
    xs = np.array([i * dx for i, _ in order]) + rng.normal(0, cfg.stop_position_sigma, n)
    ys = np.array([j * dy for _, j in order]) + rng.normal(0, cfg.stop_position_sigma, n)
    yaws = np.radians(rng.normal(0, cfg.stop_heading_sigma_deg, n))
    T_W_R = np.stack([_planar(x, y, t) for x, y, t in zip(xs, ys, yaws)])
    T_W_T = matmul(T_W_R, T_R_tracker)
    # frames
    T_W_L = se3(rotation_from_rpy(0.0, 0.0, math.radians(cfg.leica_yaw_deg)), cfg.leica_xyz)
    T_W_V = se3(rotation_from_rpy(*np.radians(cfg.vive_rpy_deg)), cfg.vive_xyz)
    T_L_W = se3_inv(T_W_L)
    T_V_W = se3_inv(T_W_V)
    T_L_V = matmul(T_L_W, T_W_V)
    # the Vive's error field (in W), zero at the first stop
    phi = rng.uniform(0, 2 * math.pi)
    c, s = math.cos(phi), math.sin(phi)
    E = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 0.2]]) + cfg.anisotropy * rng.normal(0, 1, (3, 3)) / math.sqrt(2)
    Gr = rng.normal(0, 1, (3, 3))  # rad/m after scaling: largest in-plane growth rot_error_deg_per_m
    Gr *= math.radians(cfg.rot_error_deg_per_m) / float(svd(Gr[:, :2])[1][0])  # its spectral norm
    rT = reflectors_in_tracker(setup)
    tri = list(triplet_indices(cfg.side))
    rT3 = rT[tri]
    # scale the position field so that the noise-free centroid error at the far stop is far_error_m
    far = int(np.argmax(np.hypot(xs - xs[0], ys - ys[0])))

    def centroid_error(scale: float) -> float:
        fld = _ViveField(E, Gr, T_W_T[0, :3, 3], T_R_tracker)
        TV0 = matmul(T_V_W, fld.apply(T_W_T[0], scale))
        TVf = matmul(T_V_W, fld.apply(T_W_T[far], scale))
        rL0 = transform_points(matmul(T_L_W, T_W_T[0]), rT3)
        Tcal = guidance_calibration(rT3, rL0, TV0)
        est = estimate_reflectors(Tcal, TVf, rT3).mean(axis=0)
        true = transform_points(matmul(T_L_W, T_W_T[far]), rT3).mean(axis=0)
        return float(np.linalg.norm(est - true, axis=-1))  # axis: numpy's sum, not BLAS's dot

    d_far = float(np.linalg.norm(T_W_T[far, :3, 3] - T_W_T[0, :3, 3], axis=-1))
    scale = cfg.far_error_m / max(float(np.linalg.norm(matmul(E, T_W_T[far, :3, 3] - T_W_T[0, :3, 3]), axis=-1)), 1e-12)
    for _ in range(6):  # fixed-point steps (the error is ≈ linear in the scale)
        e = centroid_error(scale)
        if e <= 0:
            break
        scale *= cfg.far_error_m / e
    field = _ViveField(E, Gr, T_W_T[0, :3, 3], T_R_tracker)

    # timeline: stand, drive, stand, …; the Leica measures leica_at_s after arriving
    period = cfg.stand_s + cfg.drive_s
    t_arrive = np.arange(n) * period
    t_leica = t_arrive + cfg.leica_at_s
    t_guid = t_arrive + cfg.leica_at_s + np.where(np.arange(n) == 0, 1.0, -1.0)
    duration = t_arrive[-1] + cfg.stand_s
    tv = np.arange(int(math.floor(duration * cfg.vive_hz)) + 1) / cfg.vive_hz
    # the tracker's true pose along the way: still at stops, linear between them
    k = np.clip(np.floor(tv / period).astype(int), 0, n - 1)
    f = np.clip((tv - t_arrive[k] - cfg.stand_s) / cfg.drive_s, 0.0, 1.0)
    f = np.where(k < n - 1, f, 0.0)
    k1 = np.minimum(k + 1, n - 1)
    w = 3 * f**2 - 2 * f**3
    px = xs[k] + w * (xs[k1] - xs[k])
    py = ys[k] + w * (ys[k1] - ys[k])
    pyaw = yaws[k] + w * (yaws[k1] - yaws[k])
    jit_p = rng.normal(0, cfg.vive_jitter_m, (len(tv), 3)) if noise else np.zeros((len(tv), 3))
    jit_r = rng.normal(0, math.radians(cfg.vive_jitter_deg), (len(tv), 3)) if noise else np.zeros((len(tv), 3))
    T_V_T = matmul(T_V_W, field.apply_many(px, py, pyaw, scale, jit_p, jit_r))
    v_ns = T0_NS + np.round(tv * 1e9).astype(np.int64)
    qv = _matrix_to_quat(T_V_T[:, :3, :3])
    vive = pd.DataFrame(
        {"stamp_ns": v_ns, "time_ns": v_ns + 2_000_000,
         "x": T_V_T[:, 0, 3], "y": T_V_T[:, 1, 3], "z": T_V_T[:, 2, 3],
         "qx": qv[:, 0], "qy": qv[:, 1], "qz": qv[:, 2], "qw": qv[:, 3]}
    )
    vive.attrs.update({"topic": setup.topics.vive, "msgtype": "geometry_msgs/msg/PoseStamped", "frame_id": "vive"})

    # the Leica's measurements of the facing triplet
    r_L_true = np.stack([transform_points(matmul(T_L_W, T_W_T[i]), rT3) for i in range(n)])
    rng_m = np.linalg.norm(r_L_true, axis=2)
    r_L = r_L_true + (rng.normal(0, 1, r_L_true.shape) * leica_sigma(rng_m)[..., None] if noise else 0.0)
    l_ns = T0_NS + np.round(t_leica * 1e9).astype(np.int64)
    leica = pd.DataFrame({"stamp_ns": l_ns, "time_ns": l_ns + 5_000_000})
    for j in range(3):
        for a, col in enumerate("xyz"):
            leica[f"{col}{j + 1}"] = r_L[:, j, a]
    leica.attrs.update({"topic": setup.reference.topic, "msgtype": "geometry_msgs/msg/PoseArray", "frame_id": "leica"})

    # the guidance tool: calibrated at the first stop (4.42), estimates all six reflectors (4.44)
    vs = v_ns
    def vive_at(stamp: int) -> NDArray[np.float64]:
        return T_V_T[int(np.searchsorted(vs, stamp, side="right")) - 1]

    T_L_V_hat = guidance_calibration(rT3, r_L[0], vive_at(int(l_ns[0])))
    g_ns = T0_NS + np.round(t_guid * 1e9).astype(np.int64)
    est = np.stack([estimate_reflectors(T_L_V_hat, vive_at(int(s)), rT) for s in g_ns])
    guidance = pd.DataFrame({"stamp_ns": g_ns, "time_ns": g_ns + 1_000_000})
    for j in range(6):
        for a, col in enumerate("xyz"):
            guidance[f"{col}{j + 1}"] = est[:, j, a]
    guidance.attrs.update({"topic": setup.topics.guidance, "msgtype": "geometry_msgs/msg/PoseArray", "frame_id": "leica"})

    # truth per stop
    T_L_R = matmul(T_L_W, T_W_R)
    c_true = r_L_true.mean(axis=1)
    truth = pd.DataFrame(
        {
            "stop": np.arange(n), "marker_col": [i for i, _ in order], "marker_row": [j for _, j in order],
            "stamp_ns": l_ns, "x_W": xs, "y_W": ys, "theta_W": yaws,
            "x_L": T_L_R[:, 0, 3], "y_L": T_L_R[:, 1, 3], "theta_L": np.arctan2(T_L_R[:, 1, 0], T_L_R[:, 0, 0]),
            "c_x": c_true[:, 0], "c_y": c_true[:, 1], "c_z": c_true[:, 2],
        }
    )
    params = {
        "seed": int(seed),
        "noise": bool(noise),
        "n_stops": n,
        "far_stop": far,
        "far_distance_m": d_far,
        "vive_error_scale": float(scale),
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()},
    }
    return {
        "vive": vive, "leica": leica, "guidance": guidance, "truth": truth,
        "T_L_V": T_L_V, "T_L_V_hat": T_L_V_hat, "reflectors_T": rT, "params": params,
    }


def simulate_vive_leica(
    out_dir: str | os.PathLike,
    seed: int = 0,
    config: ViveLeicaConfig | None = None,
    setup: Setup | str | os.PathLike | None = None,
) -> dict[str, Path]:
    """Write the data of experiment 2 into ``out_dir``.

    Files: ``vive_leica.bag`` (``/vive/pose``, ``/leica/reflectors``, ``/guidance/reflectors``),
    ``reflectors_T.csv`` (``reflector, x, y, z``: the six reflectors in the tracker frame T),
    ``vive_leica.yaml`` (bag, side, topics, frames, true ``T_L_V``, parameters) and
    ``truth_vive_leica.csv`` (per stop: marker, true robot pose in W and L, true centroid in L).

    The files are written into a temporary folder beside ``out_dir`` and moved into it at the end
    (:func:`jou_lib.io.common.staged_folder`): a failure or an interrupt leaves ``out_dir`` as
    it was.

    Returns
    -------
    dict mapping ``'bag'``, ``'reflectors_T'``, ``'setup'``, ``'truth'`` to the paths written.
    """
    setup = as_setup(setup)
    t = setup.topics
    for role in ("vive", "guidance"):  # errors before any work
        if getattr(t, role) is None:
            raise JouError(setup.where(f"topics.{role}"), "experiment 2 needs the Vive and the guidance topics")
    return staged_folder(out_dir, lambda tmp: _write_vive_leica(tmp, seed, config, setup))


def _write_vive_leica(out_dir: str | os.PathLike, seed: int, config, setup: Setup) -> dict[str, Path]:
    """The files of :func:`simulate_vive_leica`, written into ``out_dir`` (a new temporary folder)."""
    import yaml

    from ..io.bags import write_bag

    cfg = config or ViveLeicaConfig()
    t = setup.topics
    sim = simulate_stops(seed, cfg, setup=setup)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    bag = out / "vive_leica.bag"
    write_bag(
        bag,
        {
            t.vive: ("geometry_msgs/msg/PoseStamped", sim["vive"]),
            setup.reference.topic: ("geometry_msgs/msg/PoseArray", sim["leica"]),
            t.guidance: ("geometry_msgs/msg/PoseArray", sim["guidance"]),
        },
    )
    refl = out / "reflectors_T.csv"
    rT = sim["reflectors_T"]
    with atomic_write(refl, newline="") as fh:
        pd.DataFrame({"reflector": np.arange(1, 7), "x": rT[:, 0], "y": rT[:, 1], "z": rT[:, 2]}).to_csv(
            fh, index=False, float_format="%.9g"
        )
    truth = out / "truth_vive_leica.csv"
    with atomic_write(truth, newline="") as fh:
        sim["truth"].to_csv(fh, index=False, float_format="%.12g")
    meta_path = out / "vive_leica.yaml"
    meta = {
        "experiment": "thesis §6.3: HTC Vive vs Leica AT403, robot stopped at an 8 x 3 marker grid",
        "bag": bag.name,
        "reflectors_T": refl.name,
        "side": cfg.side,
        "triplet": [i + 1 for i in triplet_indices(cfg.side)],
        "calibration_stop": 0,
        "topics": {
            "vive": {"name": t.vive, "type": "geometry_msgs/PoseStamped", "frame_id": "vive",
                     "meaning": "T_V_T, the tracker's pose in the Vive frame"},
            "leica": {"name": setup.reference.topic, "type": "geometry_msgs/PoseArray", "frame_id": "leica",
                      "meaning": "the 3 measured reflectors of the facing triplet, in L, in triplet order"},
            "guidance": {"name": t.guidance, "type": "geometry_msgs/PoseArray", "frame_id": "leica",
                         "meaning": "the guidance tool's estimates of reflectors 1-6 in L (4.44)"},
        },
        "T_R_TRACKER": setup.tracker_in_base.tolist(),
        "T_L_V_true": sim["T_L_V"].tolist(),
        "leica_sigma": "0.5 * (14e-6 + 6e-6 * range_m) m per coordinate",
        "params": sim["params"],
    }
    with atomic_write(meta_path) as fh:
        yaml.safe_dump(meta, fh, sort_keys=False, allow_unicode=True, default_flow_style=None)
    return {"bag": bag, "reflectors_T": refl, "setup": meta_path, "truth": truth}


def seed_study(seeds, config: ViveLeicaConfig | None = None, confidence: float = 0.95, at_m: float | None = None,
               setup: Setup | str | os.PathLike | None = None) -> pd.DataFrame:
    """The analysis of notebook 02 over simulated draws, without writing bags.

    For each seed, :func:`simulate_stops` (the data :func:`simulate_vive_leica` writes), the
    errors of :func:`jou_lib.pipeline.vive.vive_errors` (calibrated at the first stop) and their trend
    :func:`jou_lib.pipeline.vive.error_trend`. Each draw has its own Vive error field (its shape is random;
    its size is scaled to ``far_error_m`` at the far corner) and its own noise.

    Returns
    -------
    DataFrame
        One row per seed: ``seed, stops``, ``largest_error`` (m) and ``largest_at`` (its distance
        from the calibration, m), ``median_error``, ``max_reflector_error`` (m), ``slope`` (m/m)
        with ``slope_lo, slope_hi`` (its ``confidence`` interval), ``intercept`` (m), ``at_leg``
        (the line at ``at_m``, m; default the setup's leg length).
    """
    from ..pipeline.vive import error_trend, vive_errors

    cfg = config or ViveLeicaConfig()
    setup = as_setup(setup)
    at_m = setup.d0 if at_m is None else at_m
    rows = []
    for seed in seeds:
        sim = simulate_stops(int(seed), cfg, setup=setup)
        e = vive_errors({setup.topics.vive: sim["vive"], setup.reference.topic: sim["leica"]}, sim["reflectors_T"], side=cfg.side, setup=setup)
        tr = error_trend(e, confidence=confidence)
        big = int(e["error"].idxmax())
        rows.append({
            "seed": int(seed), "stops": len(e), "largest_error": float(e.loc[big, "error"]),
            "largest_at": float(e.loc[big, "distance"]), "median_error": float(e["error"].median()),
            "max_reflector_error": float(e["max_reflector_error"].max()), "slope": tr.slope,
            "slope_lo": tr.slope_ci[0], "slope_hi": tr.slope_ci[1], "intercept": tr.intercept,
            "at_leg": float(tr.predict(at_m)),
        })  # fmt: skip
    return pd.DataFrame(rows)
