"""The quadratic velocity model of the mean error and covariance (eqs. 4.57–4.68, 6.31–6.36).
Pure math: its file, ``MODEL.yaml`` (SPEC §4), is :mod:`jou_lib.io.formats.model`.

For each sign of the commanded forward velocity vx, every component
``Y ∈ {e_x, e_y, e_θ, m1 … m6}`` of the group statistics is fitted as
``Y = a_Y vθ² + b_Y vθ + c_Y`` by least squares ``A X = B`` (4.58), with rows
``r_A = [vθ², vθ, 1]`` (4.64) and ``r_B = [e_x e_y e_θ m1 … m6]`` (4.61, 4.65). ``X`` is
3 × 9: rows a, b, c; columns in the order m1 … m6 of (4.59) (eq. 4.66 prints am5 before am4).

**The model's variable** (:data:`VARIABLES`). The thesis fitted in vθ at one speed (vx = ±0.5 m/s).
Its legs have a fixed length d0, so a leg's error depends on the path's shape, and on a differential
drive that is the curvature ``κ = vθ/vx`` (1/m): at the same vθ, a robot at half the speed turns
twice as far per leg. ``variable='curvature'`` fits the same quadratic with rows ``[κ², κ, 1]``
(:func:`curvature`) and is evaluated at the κ of a message; it handles groups at several speeds.
A vθ model is for one speed per side: :func:`fit_model` refuses a side whose groups hold several
(:func:`side_speeds`), rather than pooling what differs. At one speed the two are the same model
(κ = vθ/vx: ``a_κ = a vx²``, ``b_κ = b vx``, ``c_κ = c``).

**Sides.** A model may have one side (a robot that never reverses): the side without groups is None,
and using it raises (:meth:`QuadraticModel.side`); :meth:`QuadraticModel.has_side` tells.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from ..core.detlinalg import matmul, svd
from ..errors import JouError
from ..core.statistics import COV_KEYS, GroupStats, vec_to_cov

__all__ = [
    "COMPONENTS",
    "SIDES",
    "VARIABLES",
    "THESIS_D0_M",
    "THESIS_SPEED_M_S",
    "curvature",
    "bin_range",
    "side_speeds",
    "refuse_standstill",
    "design_matrix",
    "fit_quadratic",
    "SideFit",
    "QuadraticModel",
    "fit_model",
    "side_of",
    "contribution",
    "coefficient_rounding_bound",
    "inputs_reproducing_fit",
    "coefficients_frame",
]

#: The nine fitted components, columns of B (4.65) and X (4.66).
COMPONENTS = ("e_x", "e_y", "e_theta") + COV_KEYS
#: The two model sides: vx ≥ 0 is ``forward``, vx < 0 is ``backward``.
SIDES = ("forward", "backward")
#: The thesis's leg length (m, §6.4.1): d0 of its published model, the default of the analyses of it.
THESIS_D0_M = 3.0
#: The speed (m/s) the thesis's model was fitted at (§6.4.1): a vθ model that records no speed is at it.
THESIS_SPEED_M_S = 0.5
#: The model's variable: ``vtheta`` (the thesis's, rad/s, one speed per side) or ``curvature`` (κ = vθ/vx, 1/m).
VARIABLES = ("vtheta", "curvature")
#: Speeds that differ by less than this (m/s) are one speed (:func:`side_speeds`).
SPEED_TOLERANCE_M_S = 1e-6


def side_of(vx: float) -> str:
    """``'forward'`` for vx ≥ 0, ``'backward'`` for vx < 0 (eq. 6.36's split)."""
    return "forward" if vx >= 0 else "backward"


def curvature(vx: ArrayLike, vtheta: ArrayLike) -> NDArray[np.float64]:
    """The path's curvature ``κ = vθ/vx`` (1/m) of a motion at (vx, vθ); broadcasts.

    Signed as the physical model's (:mod:`jou_lib.models.physical`): κ·σ is the heading change over a
    signed arc length σ = sign(vx)·d. A standstill (vx = vθ = 0) is κ = 0 (no path, no turn); a turn on
    the spot (vx = 0, vθ ≠ 0) is ±inf — no curvature model holds there.
    """
    vx, vtheta = np.broadcast_arrays(np.asarray(vx, dtype=float), np.asarray(vtheta, dtype=float))
    with np.errstate(divide="ignore", invalid="ignore"):
        k = vtheta / vx
    return np.where((vx == 0) & (vtheta == 0), 0.0, k) + 0.0


def bin_range(value: float, edges) -> tuple[float, float] | None:
    """The bin ``[lo, hi)`` of ``edges`` (increasing; the last bin closed) holding ``value``, or None
    outside them: the binning of ``groups.by: measured`` (:mod:`jou_lib.pipeline.legs`)."""
    e = [float(x) for x in edges]
    v = float(value)
    if not (len(e) >= 2 and e[0] <= v <= e[-1]):
        return None
    i = min(int(np.searchsorted(e, v, side="right")) - 1, len(e) - 2)
    return e[i], e[i + 1]


def side_speeds(groups: Iterable[GroupStats], side: str) -> tuple[float, ...]:
    """The distinct speeds |vx| (m/s) of the groups on ``side``, sorted (within :data:`SPEED_TOLERANCE_M_S`)."""
    speeds: list[float] = []
    for v in sorted(abs(g.vx) for g in groups if side_of(g.vx) == side):
        if not speeds or v - speeds[-1] > SPEED_TOLERANCE_M_S:
            speeds.append(float(v))
    return tuple(speeds)


def design_matrix(vtheta: ArrayLike) -> NDArray[np.float64]:
    """Matrix A of eq. (4.64): one row ``r_A(vθ) = [vθ², vθ, 1]`` per group.

    A curvature model uses the same rows in κ (:func:`curvature`): ``[κ², κ, 1]``.
    """
    v = np.asarray(vtheta, dtype=float).reshape(-1)
    return np.column_stack([v**2, v, np.ones_like(v)])


def fit_quadratic(vtheta: ArrayLike, B: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares quadratic fit of every column of B in vθ, eqs. (4.58), (4.66), (4.67).

    Parameters
    ----------
    vtheta : array, shape (N,)
        Commanded angular velocities of the N groups (rad/s), or their curvatures κ (1/m) for a
        curvature model; at least 3 distinct values.
    B : array, shape (N, k)
        One row per group, e.g. ``r_B`` of (4.61).

    Returns
    -------
    X : ndarray, shape (3, k)
        Rows a, b, c of ``Y = a vθ² + b vθ + c`` (4.62), per column of B.
    residuals : ndarray, shape (k,)
        Sum of squared approximation errors per column (4.67); 0 when N = 3.
    """
    A = design_matrix(vtheta)
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B[:, None]
    if len(np.unique(A[:, 1])) < 3:
        raise ValueError(f"a quadratic fit needs at least 3 distinct vθ, got {sorted(set(A[:, 1]))}")
    U, s, Vt = svd(A)  # (4.58) X = A⁺B, through detlinalg's SVD: MODEL.yaml has the same bits on every machine
    X = matmul(Vt.T / s, matmul(U.T, B))
    residuals = np.sum((matmul(A, X) - B) ** 2, axis=0)  # (4.67)
    return X, residuals


def _fit_observed(v: NDArray[np.float64], B: NDArray[np.float64], where: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`fit_quadratic` of every column of B, a column with empty (NaN) rows — the heading's parts
    of groups whose legs did not observe it (a position reference) — fitted on its rows that have
    them; a JouError when those rows hold fewer than 3 distinct values of the variable."""
    has = np.isfinite(B)
    if has.all():
        return fit_quadratic(v, B)
    X = np.empty((3, B.shape[1]))
    res = np.empty(B.shape[1])
    for cols in ({k for k in range(B.shape[1]) if has[:, k].all()}, {k for k in range(B.shape[1]) if not has[:, k].all()}):
        cols = sorted(cols)
        if not cols:
            continue
        rows = np.all(has[:, cols], axis=1)
        distinct = sorted({float(x) for x in v[rows]})
        if len(distinct) < 3:
            raise JouError(where, f"the heading is observed in {int(rows.sum())} group(s) of {len(v)} at {len(distinct)} distinct "
                                  "value(s) of the variable; its parts of the model need 3 (longer legs, a longer "
                                  "reference.heading_window, or a reference with orientation)")  # fmt: skip
        X[:, cols], res[cols] = fit_quadratic(v[rows], B[np.ix_(rows, cols)])
    return X, res


@dataclass(frozen=True)
class SideFit:
    """The fit for one sign of vx: ``coefficients`` X (3 × 9) and ``residuals`` (9,), in the model's
    variable (vθ or κ, :attr:`QuadraticModel.variable`); ``vtheta`` and ``vx`` the velocities of the
    groups that entered the fit (either may be empty: not recorded)."""

    coefficients: NDArray[np.float64]
    residuals: NDArray[np.float64]
    vtheta: tuple[float, ...] = ()  # rad/s: the vθ of the groups that entered the fit
    vx: tuple[float, ...] = ()  # m/s: their vx, in the same order (() : not recorded)

    def evaluate(self, vtheta: ArrayLike) -> NDArray[np.float64]:
        """The nine components per d0 at a value of the model's variable (vθ, or κ for a curvature
        model): ``X(vx)ᵀ [vθ², vθ, 1]ᵀ`` (4.68 with d = d0); shape (..., 9)."""
        v = np.asarray(vtheta, dtype=float)
        return matmul(np.stack([v**2, v, np.ones_like(v)], axis=-1), self.coefficients)

    def mean_cov(self, vtheta: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Model mean error µe (3,) and covariance Σe (3, 3) per d0 at a value of the variable."""
        y = self.evaluate(vtheta)
        return y[..., :3], vec_to_cov(y[..., 3:])

    def points(self, variable: str = "vtheta") -> tuple[float, ...]:
        """The values of the model's variable the fit was made at: the groups' vθ, or their
        κ = vθ/vx (() when not recorded)."""
        if variable == "vtheta":
            return tuple(self.vtheta)
        if len(self.vx) != len(self.vtheta):
            return ()
        return tuple(float(k) for k in curvature(self.vx, self.vtheta))

    def speed(self) -> float | None:
        """The side's speed |vx| (m/s): the median over the groups (one value for a vθ model fitted
        by :func:`fit_model`); None when no vx is recorded."""
        return float(np.median(np.abs(self.vx))) if len(self.vx) else None

    def binned_range(self, variable: str, vx_edges, vtheta_edges) -> tuple[float, float] | None:
        """The range of the variable the side's legs covered when its groups are bins of measured
        velocity (``groups.by: measured``, :mod:`jou_lib.pipeline.legs`): a group at a bin's centre
        stands for legs anywhere in that bin, so the range runs from the lowest bin's lower edge to
        the highest bin's upper edge (:func:`bin_range`) — not from centre to centre, which a robot
        driven at the edge of its range leaves with its own noise and drift. A group whose point lies
        in no bin (a model of another setup) counts with its point; None when nothing is recorded."""
        pts = self.points(variable)
        if not pts:
            return None
        lows, highs = [], []
        for i, pt in enumerate(pts):
            lo = hi = float(pt)
            bt = bin_range(self.vtheta[i], vtheta_edges)
            if variable == "vtheta":
                if bt is not None:
                    lo, hi = bt
            elif len(self.vx) == len(self.vtheta):
                bx = bin_range(self.vx[i], vx_edges)
                if bt is not None and bx is not None and (bx[0] > 0 or bx[1] < 0):  # κ bounded: vx keeps its sign
                    ks = [v / x for v in bt for x in bx]
                    lo, hi = min(ks), max(ks)
            lows.append(min(lo, float(pt)))
            highs.append(max(hi, float(pt)))
        return min(lows), max(highs)


@dataclass(frozen=True)
class QuadraticModel:
    """The thesis's model: ``d0`` (m) and one :class:`SideFit` per sign of vx (None: a side not
    fitted — a robot that never reverses), in the variable ``variable`` (:data:`VARIABLES`:
    ``'vtheta'``, the thesis's, or ``'curvature'``)."""

    d0: float
    forward: SideFit | None
    backward: SideFit | None
    meta: dict = field(default_factory=dict)
    variable: str = "vtheta"

    def __post_init__(self) -> None:
        if self.variable not in VARIABLES:
            raise ValueError(f"variable must be one of {VARIABLES}, got {self.variable!r}")

    @property
    def sides(self) -> tuple[str, ...]:
        """The sides the model has, of :data:`SIDES`."""
        return tuple(s for s in SIDES if getattr(self, s) is not None)

    def has_side(self, vx: float) -> bool:
        """Whether the model has the side of ``vx`` (vx ≥ 0 forward, vx < 0 backward)."""
        return getattr(self, side_of(vx)) is not None

    def side(self, vx: float) -> SideFit:
        fit = self.forward if vx >= 0 else self.backward
        if fit is None:
            raise JouError("model", f"{side_of(vx)} (vx {'>=' if vx >= 0 else '<'} 0) was not fitted")
        return fit

    def argument(self, vx: ArrayLike, vtheta: ArrayLike) -> NDArray[np.float64]:
        """The model's variable at the velocities (vx, vθ): vθ itself, or κ = vθ/vx (:func:`curvature`)."""
        if self.variable == "curvature":
            return curvature(vx, vtheta)
        return np.broadcast_arrays(np.asarray(vx, dtype=float), np.asarray(vtheta, dtype=float))[1] + 0.0

    def fitted_range(self, vx: float, bins: tuple | None = None) -> tuple[float, float] | None:
        """The range of the model's variable (vθ in rad/s, κ in 1/m) the side of ``vx`` was fitted
        on: from its groups' lowest to their highest value, or with ``bins`` (``(vx_edges,
        vtheta_edges)`` of a setup that groups by measured velocity) the bins' edges around them
        (:meth:`SideFit.binned_range`); None when the side records none."""
        side = self.side(vx)
        if bins is not None:
            return side.binned_range(self.variable, *bins)
        pts = side.points(self.variable)
        return (float(min(pts)), float(max(pts))) if pts else None

    def speed(self, vx: float) -> float:
        """The speed (m/s) a vθ model's side of ``vx`` was fitted at (commands are mapped to it keeping
        their curvature): its groups' |vx| if recorded, else the thesis's 0.5 m/s. A curvature model
        holds at every speed; its side's recorded speed is returned alike."""
        return self.side(vx).speed() or THESIS_SPEED_M_S


def refuse_standstill(groups: Iterable[GroupStats], where: str) -> None:
    """A group at vx = 0 (turning on the spot, or standing) is refused: its legs drive no distance,
    and a model is per d0 m driven (its mean and covariance scale with the distance, 4.68)."""
    still = [g for g in groups if g.vx == 0]
    if still:
        g = still[0]
        more = f" (and {len(still) - 1} more)" if len(still) > 1 else ""
        raise JouError(where, f"the group {g.trajectory!r} (vx 0, vtheta {g.vtheta:g}, imu_ok {str(g.imu_ok).lower()}){more} has "
                              f"vx = 0: turning on the spot or standing, its legs drive no distance, and the model is per "
                              f"d0 = {g.d0:g} m driven; leave such groups out of the statistics")  # fmt: skip


def fit_model(
    groups: Iterable[GroupStats],
    source: str = "",
    sides: Iterable[str] | None = None,
    variable: str = "vtheta",
    pool_speeds: bool = False,
) -> QuadraticModel:
    """Fit the quadratic model to the IMU-initialised groups, per sign of vx (§4.6.2, 6.31–6.34).

    Groups with ``imu_ok`` false are left out, as in the thesis. All groups must share one d0.

    Parameters
    ----------
    groups : GroupStats
    source : str
        Where the groups come from, for errors.
    sides : sequence of {'forward', 'backward'}, optional
        The sides to fit. Default: every side that has an IMU-initialised group (a robot that never
        reverses gets a forward-only model); a side left out is None in the model and using it raises.
    variable : {'vtheta', 'curvature'}
        Rows ``[vθ², vθ, 1]`` (4.64, the thesis's) or ``[κ², κ, 1]`` with κ = vθ/vx (module docstring).
    pool_speeds : bool
        A vθ model is for one speed per side: groups at several speeds on a side are refused unless
        this is True (then they are pooled, as if the speed did not matter).

    Raises
    ------
    JouError
        When a fitted side has fewer than three distinct values of the variable, no side has a group,
        a vθ side holds several speeds (unless ``pool_speeds``), a group does not move (vx = 0: no
        distance driven, for either variable; a curvature has none either),
        the d0 differ, or the fit is not finite (absurd statistics, e.g. e_x = 1e308).
    """
    if variable not in VARIABLES:
        raise ValueError(f"variable must be one of {VARIABLES}, got {variable!r}")
    where = source or "statistics"
    used = [g for g in groups if g.imu_ok]
    if not used:
        raise JouError(where, "no group with imu_ok = true to fit")
    if sides is None:
        sides = tuple(s for s in SIDES if any(side_of(g.vx) == s for g in used))
    sides = tuple(sides)
    if not sides or any(s not in SIDES for s in sides):
        raise ValueError(f"sides must be a non-empty subset of {SIDES}, got {sides!r}")
    d0s = sorted({g.d0 for g in used})
    if len(d0s) != 1:
        raise JouError(where, f"groups have different leg lengths d0 {d0s}; fit them separately")
    fits: dict[str, SideFit | None] = {side: None for side in SIDES}
    for side in sides:
        rows = [g for g in used if side_of(g.vx) == side]
        label = f"{side} (vx {'>=' if side == 'forward' else '<'} 0)"
        refuse_standstill(rows, f"{where}: {label}")  # before the speeds: a group that does not move is no second speed
        speeds = side_speeds(rows, side)
        if variable == "vtheta" and len(speeds) > 1 and not pool_speeds:
            raise JouError(
                where,
                f"{label}: the groups hold {len(speeds)} speeds (vx {', '.join(f'{v:g}' for v in speeds)} m/s) "
                f"and a quadratic in vtheta is for one speed: at the same vtheta the error per leg follows the "
                f"curvature vtheta/vx; fit the curvature (jou fit --variable curvature), the physical model "
                f"(--model physical), or each speed's statistics on their own",
            )
        v = np.array([g.vtheta for g in rows]) if variable == "vtheta" else curvature([g.vx for g in rows], [g.vtheta for g in rows])
        distinct = sorted({float(x) for x in v})
        if len(distinct) < 3:
            unit = "" if variable == "vtheta" else " 1/m"
            raise JouError(
                where,
                f"{label}: {len(distinct)} distinct {variable} with imu_ok = true "
                f"({', '.join(f'{x:g}' for x in distinct) + unit if distinct else 'none'}); a quadratic fit needs 3",
            )
        B = np.array([g.b_row for g in rows])
        with np.errstate(over="ignore", invalid="ignore"):
            X, res = _fit_observed(v, B, f"{where}: {label}")
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(res))):
            raise JouError(where, f"{side}: the fit is not finite (statistics up to {np.max(np.abs(B)):.3g}): the statistics hold absurd values")
        fits[side] = SideFit(X, res, tuple(float(g.vtheta) for g in rows), tuple(float(g.vx) for g in rows))
    return QuadraticModel(d0=d0s[0], variable=variable, **fits)


def contribution(model: QuadraticModel, vx: ArrayLike, vtheta: ArrayLike, d: ArrayLike) -> NDArray[np.float64]:
    """Contribution to ``[e_x e_y e_θ m1 … m6]`` of a driven distance d, eqs. (4.68), (6.35)–(6.36).

    ``Δ(d, vx, vθ) = X(vx)ᵀ [vθ², vθ, 1]ᵀ · d / d0``, with X(vx) the forward fit for vx ≥ 0 and
    the backward fit for vx < 0 (a curvature model: ``[κ², κ, 1]``, κ = vθ/vx). Inputs broadcast;
    returns shape (..., 9) in m, rad, m², m·rad, rad².
    """
    vx, vtheta, d = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (vx, vtheta, d)))
    for side, used in (("forward", vx >= 0), ("backward", vx < 0)):
        if getattr(model, side) is None and np.any(used):  # a side not fitted cannot be evaluated
            raise JouError("model", f"{side} (vx {'>=' if side == 'forward' else '<'} 0) was not fitted")
    x = model.argument(vx, vtheta) if isinstance(model, QuadraticModel) else vtheta
    fwd = model.forward.evaluate(x) if model.forward is not None else np.full(vtheta.shape + (9,), np.nan)
    bwd = model.backward.evaluate(x) if model.backward is not None else np.full(vtheta.shape + (9,), np.nan)
    out = np.where((vx >= 0)[..., None], fwd, bwd)
    return out * (d / model.d0)[..., None]


# --- checks of a published fit against its published inputs --------------------------------


def coefficient_rounding_bound(vtheta: ArrayLike, half_ulp: ArrayLike) -> NDArray[np.float64]:
    """Worst-case change of each fitted coefficient when the inputs move within their rounding.

    The coefficients are linear in the inputs, ``X = A⁺ B``, so for input errors
    ``|δB_j| ≤ h_j`` the exact bound is ``|δX_k| ≤ Σ_j |A⁺_kj| h_j``.

    Parameters
    ----------
    vtheta : array, shape (N,)
    half_ulp : array, shape (N,) or (N, k)
        Half of the last printed digit of each input (the rounding error bound).

    Returns
    -------
    bound : ndarray, shape (3,) or (3, k)
    """
    P = np.linalg.pinv(design_matrix(vtheta))
    return np.abs(P) @ np.asarray(half_ulp, dtype=float)


def inputs_reproducing_fit(vtheta: ArrayLike, coefficients: ArrayLike, residual: float) -> NDArray[np.float64]:
    """The input vectors that give exactly these coefficients and this residual (N = 4 groups).

    Every input vector with fit ``X`` and residual ``r`` is ``A X + t n`` with ``n`` the unit
    normal of the column space of A (one-dimensional for N = 4) and ``t² = r``: two candidates.
    Compared with the printed inputs they show which input a published fit must have used.

    Returns
    -------
    candidates : ndarray, shape (2, N)
        For ``t = +√r`` and ``t = −√r``.
    """
    A = design_matrix(vtheta)
    if A.shape[0] != 4:
        raise ValueError("the reconstruction is unique up to sign only for N = 4 groups")
    n = np.linalg.svd(A.T)[2][-1]  # null space of Aᵀ
    base = A @ np.asarray(coefficients, dtype=float)
    t = math.sqrt(max(float(residual), 0.0))
    return np.stack([base + t * n, base - t * n])


def coefficients_frame(model: QuadraticModel) -> pd.DataFrame:
    """The model as a table: one row per (side, component) with a, b, c and the residual (SI units).

    This is X of (4.66) transposed, as the thesis prints it in (6.31) and (6.33).
    """
    rows = []
    for side in SIDES:
        f = getattr(model, side)
        if f is None:  # not fitted
            continue
        for i, comp in enumerate(COMPONENTS):
            a, b, c = f.coefficients[:, i]
            rows.append((side, comp, a, b, c, f.residuals[i]))
    return pd.DataFrame(rows, columns=["side", "component", "a", "b", "c", "residual"]).set_index(["side", "component"])
