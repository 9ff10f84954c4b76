"""Is the lever arm rigid? The mean leg errors fitted with the lever arm of the reference frame common
to both directions of travel or split by direction, and nested tests of such fits under stated error
models — the groups' sampling error alone, or with a between-group (session) variance added.

The mean model is that of :mod:`jou_lib.models.physical` (eq. (L) of its docstring plus the odometry's scale
error ε, heading drift η and turn bias b), with one optional extra, a **heading scale error** k of the
odometry (its heading change is (1 + k) times the true one, e.g. a gyro scale error), and each block of
parameters either common to both directions of travel or one per direction:

* ``lever``: ``'common'`` — one (ℓx, ℓy), mirrored (ℓx, −ℓy) for the right triplet, as a rigid
  frame on a symmetric robot requires; ``'split'`` — (ℓx, ℓy) per direction of travel; ``'none'`` —
  ℓ = 0;
* ``odometry``: ``'common'`` or ``'split'`` — (ε, η, b[, k]) shared or per direction.

The same triplet faces the tracker on the forward and the backward leg of a trajectory, so a rigid
lever arm cannot depend on the direction of travel: ``lever='split'`` against ``'common'`` tests that.

**Error models.** The group means are fitted by weighted least squares with weights ``C_g⁻¹``,
``C_g = V_g + T``: ``V_g`` the sampling covariance of the mean (default the group's own Σ_g/n_g) and
``T = diag(τ²)`` a between-group variance, the same for every group — a random group (session) effect,
as in a random-effects meta-analysis. ``τ²`` is estimated per component by the Paule–Mandel method
(Paule & Mandel 1982; DerSimonian & Kacker 2007): the value at which the weighted residual sum of
squares of that component equals its share of the degrees of freedom, ``G − p/3``.

* Under the **stated** error model (``T = 0``) the likelihood-ratio statistic of two nested fits,
  ``Δχ² = χ²_null − χ²_alt``, is χ²(Δp) only if the larger model fits within sampling error; when
  χ²/dof ≫ 1 its p-value means nothing.
* With ``T`` estimated under the larger model and used in both fits, ``Δχ²`` is χ²(Δp) if the group
  effects are independent Gaussian; a **parametric bootstrap** (data drawn from the null fit with its
  own ``T``, ``T`` re-estimated in every replicate exactly as for the data) calibrates it without the
  χ² approximation and with the uncertainty of ``T`` (:func:`nested_test`).

Pure math: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy import stats as _sps
from scipy.optimize import brentq, least_squares

from .physical import side_of_group
from ..core.statistics import GroupStats

__all__ = [
    "LEVERS",
    "ODOMETRIES",
    "DIRECTIONS",
    "parameter_names",
    "direction_values",
    "predict_means",
    "MeanFit",
    "fit_means",
    "between_group_variance",
    "NestedTest",
    "nested_test",
    "lever_difference",
    "variant_table",
]

LEVERS = ("common", "split", "none")
ODOMETRIES = ("common", "split")
DIRECTIONS = ("forward", "backward")
_ODO = ("scale", "drift", "turn_bias", "heading_scale")
_SCALE = {"lever_x": 0.1, "lever_y": 0.1, "scale": 0.01, "drift": 1e-3, "turn_bias": 1e-3, "heading_scale": 0.01}


def parameter_names(lever: str = "common", odometry: str = "common", turn_bias: bool = True, heading_scale: bool = False) -> tuple[str, ...]:
    """The free parameters of a mean model, e.g. ``('lever_x', 'lever_y', 'scale', 'drift', 'turn_bias')``.

    A parameter of a block split by direction carries the suffix ``_forward`` or ``_backward``.
    """
    if lever not in LEVERS:
        raise ValueError(f"lever must be one of {LEVERS}, got {lever!r}")
    if odometry not in ODOMETRIES:
        raise ValueError(f"odometry must be one of {ODOMETRIES}, got {odometry!r}")
    lev = [] if lever == "none" else ["lever_x", "lever_y"]
    odo = ["scale", "drift"] + (["turn_bias"] if turn_bias else []) + (["heading_scale"] if heading_scale else [])
    names = []
    for block, split in ((lev, lever == "split"), (odo, odometry == "split")):
        names += [f"{n}_{d}" for d in DIRECTIONS for n in block] if split else block
    return tuple(names)


def direction_values(estimate: dict, direction: str) -> dict[str, float]:
    """The six mean parameters (lever_x, lever_y, scale, drift, turn_bias, heading_scale) that apply
    to one direction of travel: ``name_direction`` if fitted per direction, else ``name``, else 0."""
    out = {}
    for k in ("lever_x", "lever_y") + _ODO:
        out[k] = float(estimate.get(f"{k}_{direction}", estimate.get(k, 0.0)))
    return out


def _sinc(x):
    """sin(x)/x (1 at 0), elementwise."""
    small = np.abs(x) < 1e-6
    return np.where(small, 1.0 - x * x / 6.0, np.sin(x) / np.where(small, 1.0, x))


def _mean(v: dict, vx, vtheta, d, side) -> NDArray[np.float64]:
    """Mean errors (G, 3) in closed form, elementwise; ``v``: the six parameters, scalars or per group.

    e = [(R(−φ) − I) ℓ, 0] ⊕ p(A⁻¹ T_O) (physics eq. (L)): A the true arc turning φ = (vθ/|vx| + b) d
    over the signed length σ = ±d, T_O the odometry's arc turning (1 + k) φ + η d over (1 + ε) σ;
    p(A⁻¹ T_O) = [R(−φ)(t_O − t_A), θ_O − φ] with the chord of an arc t = σ [sinc θ, (θ/2) sinc²(θ/2)].
    """
    sigma = np.sign(vx) * d
    phi = (vtheta / np.abs(vx) + v["turn_bias"]) * d
    th_o = phi * (1.0 + v["heading_scale"]) + v["drift"] * d
    s_o = (1.0 + v["scale"]) * sigma
    xa, ya = sigma * _sinc(phi), sigma * (phi / 2) * _sinc(phi / 2) ** 2
    xo, yo = s_o * _sinc(th_o), s_o * (th_o / 2) * _sinc(th_o / 2) ** 2
    c, s = np.cos(phi), np.sin(phi)
    dx, dy = xo - xa, yo - ya
    lx = v["lever_x"]
    ly = np.where(side == "LEFT", v["lever_y"], -v["lever_y"])
    ex = c * dx + s * dy + (c - 1) * lx + s * ly
    ey = -s * dx + c * dy - s * lx + (c - 1) * ly
    return np.stack([ex, ey, th_o - phi], axis=-1)


def predict_means(estimate: dict, vx: ArrayLike, vtheta: ArrayLike, d: ArrayLike, side: ArrayLike) -> NDArray[np.float64]:
    """Mean leg errors (G, 3) of groups at (vx, vθ) over d (m) with the facing triplet ``side``.

    ``estimate``: parameter name → value as :func:`parameter_names` (missing ones are 0). With the
    heading scale 0 this is :func:`jou_lib.models.physical.predict_mean` of the direction's parameters.
    """
    vx, vtheta, d = np.broadcast_arrays(*(np.atleast_1d(np.asarray(a, dtype=float)) for a in (vx, vtheta, d)))
    side = np.broadcast_to(np.asarray(side), vx.shape)
    fwd = vx >= 0
    vf, vb = direction_values(estimate, "forward"), direction_values(estimate, "backward")
    v = {k: np.where(fwd, vf[k], vb[k]) for k in vf}
    return _mean(v, vx, vtheta, d, side)


@dataclass(frozen=True)
class MeanFit:
    """A weighted least-squares fit of the group means (:func:`fit_means`).

    ``estimate``/``stderr``: the parameters (m, 1, rad/m) and their Gauss–Newton standard errors under
    the fit's own error model ``C_g`` (not inflated); ``cov``: their covariance; ``chi2 = Σ rᵀ C⁻¹ r``
    with ``dof = 3G − p``; ``observed``/``predicted`` (G, 3) the means; ``extra_var`` the between-group
    variance τ² (3,) in the weights.
    """

    lever: str
    odometry: str
    names: tuple[str, ...]
    estimate: dict
    stderr: dict
    cov: NDArray[np.float64] = field(repr=False)
    chi2: float
    dof: int
    observed: NDArray[np.float64] = field(repr=False)
    predicted: NDArray[np.float64] = field(repr=False)
    weights: NDArray[np.float64] = field(repr=False)  # C_g (G, 3, 3)
    extra_var: NDArray[np.float64] = field(repr=False)
    vx: NDArray[np.float64] = field(repr=False)
    vtheta: NDArray[np.float64] = field(repr=False)
    side: NDArray[np.str_] = field(repr=False)

    @property
    def x(self) -> NDArray[np.float64]:
        return np.array([self.estimate[n] for n in self.names])

    @property
    def residuals(self) -> NDArray[np.float64]:
        """Observed − predicted means (G, 3), m and rad."""
        return self.observed - self.predicted


def _used(groups: Sequence[GroupStats]) -> list[GroupStats]:
    used = [g for g in groups if g.imu_ok]
    if len(used) < 3:
        raise ValueError(f"{len(used)} IMU-initialised groups; at least 3 needed")
    if len({g.d0 for g in used}) != 1:
        raise ValueError("the groups have different leg lengths d0")
    return used


def _sampling_cov(used: Sequence[GroupStats], mean_cov) -> NDArray[np.float64]:
    if mean_cov is None:
        return np.array([g.cov / g.n for g in used])
    V = np.asarray(mean_cov, dtype=float)
    if V.shape != (len(used), 3, 3):
        raise ValueError(f"mean_cov must have shape ({len(used)}, 3, 3), got {V.shape}")
    return V


class _Design:
    """The groups' velocities, sides and leg lengths and the map from a parameter vector (in the order
    of ``names``) to each group's six direction parameters, for evaluating the model on a batch of
    parameter vectors at once (its Jacobian by central differences costs one evaluation)."""

    def __init__(self, used: Sequence[GroupStats], names: Sequence[str], sides: dict | None = None):
        self.names = list(names)
        self.vx = np.array([g.vx for g in used])
        self.vt = np.array([g.vtheta for g in used])
        self.d = np.array([g.d0 for g in used])
        self.side = np.array([(sides or {}).get(g.trajectory) or side_of_group(g.vx, g.vtheta) for g in used])
        self.mu = np.array([g.mean for g in used])
        fwd = self.vx >= 0
        p = len(self.names)
        self.col = {}
        for k in ("lever_x", "lever_y") + _ODO:
            own = [f"{k}_forward" if f else f"{k}_backward" for f in fwd]
            self.col[k] = np.array([self.names.index(n) if n in self.names else (self.names.index(k) if k in self.names else p) for n in own])
        self.scale = np.array([_SCALE[next(k for k in _SCALE if n.startswith(k))] for n in self.names])
        self.h = self.scale * 1e-6

    def model(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """Means (m, G, 3) for parameter vectors X (m, p); a column p stands for a parameter fixed at 0."""
        Xz = np.concatenate([X, np.zeros((len(X), 1))], axis=1)
        v = {k: Xz[:, c] for k, c in self.col.items()}
        return _mean(v, self.vx[None], self.vt[None], self.d[None], self.side[None])

    def jacobian(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """∂m/∂x (m, G, 3, p) by central differences, all in one evaluation."""
        m, p = X.shape
        E = np.concatenate([np.diag(self.h), -np.diag(self.h)])  # (2p, p)
        M = self.model((X[:, None, :] + E[None]).reshape(-1, p)).reshape(m, 2 * p, *self.mu.shape)
        return np.moveaxis((M[:, :p] - M[:, p:]) / (2 * self.h[None, :, None, None]), 1, -1)


def fit_means(
    groups: Sequence[GroupStats],
    lever: str = "common",
    odometry: str = "common",
    turn_bias: bool = True,
    heading_scale: bool = False,
    mean_cov: ArrayLike | None = None,
    extra_var: ArrayLike | None = None,
    x0: ArrayLike | None = None,
    sides: dict[str, str] | None = None,
) -> MeanFit:
    """Fit the mean model (module docstring) to the IMU-initialised groups' means.

    Minimises ``Σ_g (µ_g − m_g(θ))ᵀ C_g⁻¹ (µ_g − m_g(θ))`` with ``C_g = V_g + diag(extra_var)``
    (``scipy.optimize.least_squares``, Levenberg–Marquardt, on the whitened residuals).

    Parameters
    ----------
    groups : GroupStats
        Groups of one leg length d0; those without ``imu_ok`` are left out.
    lever, odometry : str
        Which blocks are common to both directions of travel or split (:func:`parameter_names`).
    mean_cov : array (G, 3, 3), optional
        Sampling covariance of each used group's mean; default its own Σ_g/n_g.
    extra_var : array (3,), optional
        Between-group variance τ² (m², m², rad²) added to every C_g; default 0.
    x0 : array, optional
        Starting values in the order of :func:`parameter_names` (default ℓ = (0.1, 0), the rest 0).
    sides : dict, optional
        Trajectory → facing triplet; default :func:`jou_lib.models.physical.side_of_group`.
    """
    used = _used(groups)
    names = parameter_names(lever, odometry, turn_bias, heading_scale)
    V = _sampling_cov(used, mean_cov)
    tau = np.zeros(3) if extra_var is None else np.asarray(extra_var, dtype=float)
    C = V + np.diag(tau)
    W = np.linalg.inv(np.linalg.cholesky(C))
    D = _Design(used, names, sides)
    if x0 is None:
        x0 = [0.1 if n.startswith("lever_x") else 0.0 for n in names]
    x0 = np.asarray(x0, dtype=float)

    def residual(x):
        return np.einsum("gij,gj->gi", W, D.mu - D.model(x[None])[0]).reshape(-1)

    def jac(x):
        return -np.einsum("gij,gjp->gip", W, D.jacobian(x[None])[0]).reshape(-1, len(x))

    if names:
        sol = least_squares(residual, x0, jac=jac, x_scale=D.scale, method="lm", xtol=1e-10, ftol=1e-10)
        x, r, J = sol.x, sol.fun, sol.jac
        cov = np.linalg.pinv(J.T @ J)
    else:
        x, r, cov = np.zeros(0), residual(np.zeros(0)), np.zeros((0, 0))
    est = dict(zip(names, map(float, x)))
    return MeanFit(
        lever=lever, odometry=odometry, names=names, estimate=est,
        stderr=dict(zip(names, map(float, np.sqrt(np.diag(cov))))), cov=cov,
        chi2=float(r @ r), dof=int(r.size - len(names)), observed=D.mu,
        predicted=D.model(x[None])[0], weights=C, extra_var=tau, vx=D.vx, vtheta=D.vt, side=D.side,
    )  # fmt: skip


def _batch_fit(D: _Design, mu, C, x0, iterations: int = 60):
    """Levenberg–Marquardt fits of B sets of group means at once.

    ``mu`` (B, G, 3), ``C`` (B, G, 3, 3) their covariances, ``x0`` (B, p). Returns X (B, p), χ² (B,)
    and the residuals µ − m (B, G, 3).
    """
    W = np.linalg.inv(np.linalg.cholesky(C))
    X = np.array(x0, dtype=float)
    B, p = X.shape

    def chi2_of(X):
        r = mu - D.model(X)
        wr = (W @ r[..., None])[..., 0]
        return np.sum(wr * wr, axis=(1, 2)), r

    c2, r = chi2_of(X)
    lam = np.full(B, 1e-3)
    S = np.diag(1 / D.scale**2)
    for _ in range(iterations):
        J = D.jacobian(X)  # (B, G, 3, p)
        WJ = (W @ J).reshape(B, -1, p)  # (B, 3G, p)
        wr = (W @ r[..., None]).reshape(B, -1)
        A = np.swapaxes(WJ, 1, 2) @ WJ
        g = (np.swapaxes(WJ, 1, 2) @ wr[..., None])[..., 0]
        dA = np.einsum("bpp->bp", A)[:, :, None] * np.eye(p)
        step = np.linalg.solve(A + lam[:, None, None] * (dA + 1e-30 * S), g[..., None])[..., 0]
        c2n, rn = chi2_of(X + step)
        ok = c2n <= c2
        X = np.where(ok[:, None], X + step, X)
        r = np.where(ok[:, None, None], rn, r)
        done = ok & (c2 - c2n <= 1e-12 * (1 + c2))
        c2 = np.where(ok, c2n, c2)
        lam = np.where(ok, lam / 10, lam * 10)
        if done.all():
            break
    return X, c2, r


def _batch_paule_mandel(r, v, target: float, iterations: int = 80):
    """Vectorised :func:`_paule_mandel`: r (B, G, 3) residuals, v (G, 3) sampling variances → τ² (B, 3)."""
    r2 = r**2
    hi = r2.sum(axis=1) / target  # Q(hi) ≤ target
    lo = np.zeros_like(hi)
    q = lambda t: np.sum(r2 / (v[None] + t[:, None, :]), axis=1) - target  # noqa: E731
    pos = q(lo) > 0
    for _ in range(iterations):
        mid = (lo + hi) / 2
        above = q(mid) > 0
        lo = np.where(above, mid, lo)
        hi = np.where(above, hi, mid)
    return np.where(pos, (lo + hi) / 2, 0.0)


def _batch_random_effects(D: _Design, mu, V, x0, tau0, outer: int = 100, rtol: float = 1e-4):
    """:func:`between_group_variance` for B sets of means at once: (X (B, p), τ² (B, 3), χ² (B,)).

    Alternates three Levenberg–Marquardt steps with a Paule–Mandel update of τ², per set until its τ²
    changes by less than ``rtol``; then fits to convergence with the final τ².
    """
    B = len(mu)
    X = np.broadcast_to(np.asarray(x0, dtype=float), (B, len(D.names))).copy()
    tau = np.broadcast_to(np.asarray(tau0, dtype=float), (B, 3)).copy()
    target = len(D.mu) - len(D.names) / 3
    v = np.einsum("gii->gi", V)
    active = np.arange(B)
    eye = np.eye(3)
    for _ in range(outer):
        if not len(active):
            break
        C = V[None] + tau[active, None, None, :] * eye
        Xa, _, r = _batch_fit(D, mu[active], C, X[active], iterations=3)
        new = _batch_paule_mandel(r, v, target)
        moved = ~np.all(np.isclose(new, tau[active], rtol=rtol, atol=1e-14), axis=1)
        X[active], tau[active] = Xa, new
        active = active[moved]
    C = V[None] + tau[:, None, None, :] * eye
    X, c2, _ = _batch_fit(D, mu, C, X)
    return X, tau, c2


def _paule_mandel(r: NDArray[np.float64], v: NDArray[np.float64], target: float) -> float:
    """τ² ≥ 0 with Σ r²/(v + τ²) = target (0 if already below it at τ² = 0)."""
    q = lambda t: float(np.sum(r**2 / (v + t))) - target  # noqa: E731
    if q(0.0) <= 0:
        return 0.0
    hi = float(np.sum(r**2)) / target
    return float(brentq(q, 0.0, hi, xtol=1e-16, rtol=1e-10))


def between_group_variance(
    groups: Sequence[GroupStats], mean_cov: ArrayLike | None = None, iterations: int = 50, rtol: float = 1e-3,
    x0: ArrayLike | None = None, tau0: ArrayLike | None = None, **model,
) -> tuple[NDArray[np.float64], MeanFit]:  # fmt: skip
    """Paule–Mandel estimate of the between-group variance τ² (3,) of a mean model, and its fit.

    Alternates the weighted fit (weights ``V_g + diag(τ²)``) with, per component c, the τ²_c ≥ 0 that
    makes ``Σ_g r_gc² / (V_g,cc + τ²_c) = G − p/3`` (the fit's degrees of freedom shared equally among
    the three components), until τ² changes by less than ``rtol`` (relative), from ``tau0``
    (default 0) and the starting values ``x0``. ``model``: the options of :func:`fit_means` (lever,
    odometry, turn_bias, heading_scale, sides).
    """
    used = _used(groups)
    V = _sampling_cov(used, mean_cov)
    tau = np.zeros(3) if tau0 is None else np.asarray(tau0, dtype=float)
    fit = fit_means(used, mean_cov=V, extra_var=tau, x0=x0, **model)
    target = len(used) - len(fit.names) / 3
    if target <= 0:
        raise ValueError("no degrees of freedom left for a between-group variance")
    for _ in range(iterations):
        r = fit.residuals
        new = np.array([_paule_mandel(r[:, c], V[:, c, c], target) for c in range(3)])
        done = np.allclose(new, tau, rtol=rtol, atol=1e-300)
        tau = new
        fit = fit_means(used, mean_cov=V, extra_var=tau, x0=fit.x, **model)
        if done:
            break
    return tau, fit


@dataclass(frozen=True)
class NestedTest:
    """A nested comparison of two mean models (:func:`nested_test`).

    ``lr_stated``/``p_stated``: Δχ² under the stated sampling errors and its χ²(df) p-value (not valid
    when the fits are rejected); ``lr``/``p_chi2``: Δχ² with the between-group variance ``tau2`` of the
    larger model in both fits, and its χ²(df) p-value; ``p_boot``: the parametric-bootstrap p-value of
    ``lr`` (``n_boot`` replicates drawn from the null fit ``fits['null_boot']`` with its own τ²
    ``tau2_null``); ``boot_lr``: the replicates' statistics.
    """

    df: int
    lr_stated: float
    p_stated: float
    lr: float
    p_chi2: float
    p_boot: float
    n_boot: int
    tau2: NDArray[np.float64]
    tau2_null: NDArray[np.float64]
    boot_lr: NDArray[np.float64] = field(repr=False)
    fits: dict = field(repr=False, default_factory=dict)


def _with_means(used: Sequence[GroupStats], mu: NDArray[np.float64]) -> list[GroupStats]:
    return [replace(g, e_x=float(m[0]), e_y=float(m[1]), e_theta=float(m[2])) for g, m in zip(used, mu)]


def nested_test(
    groups: Sequence[GroupStats], null: dict, alt: dict, n_boot: int = 200, seed: int = 0, mean_cov: ArrayLike | None = None
) -> NestedTest:
    """Test a mean model ``null`` against a larger one ``alt`` that contains it (options of
    :func:`fit_means`, e.g. ``null=dict(lever='common')``, ``alt=dict(lever='split')``).

    1. Stated errors: ``Δχ² = χ²_null − χ²_alt`` with ``C_g = V_g``, against χ²(df), df = p_alt − p_null.
    2. With a random group effect: τ² estimated under ``alt`` (:func:`between_group_variance`), both
       fitted with ``C_g = V_g + diag(τ²)``; ``Δχ²`` against χ²(df).
    3. Parametric bootstrap of (2): the null fitted with its own τ²_null; ``n_boot`` sets of group
       means drawn from ``N(m_g(θ_null), V_g + diag(τ²_null))``, each analysed exactly as in (2);
       ``p_boot = (1 + #{Δχ²* ≥ Δχ²}) / (n_boot + 1)``.

    The bootstrap is valid if the groups' deviations from the model are independent, Gaussian and of
    one variance per component; groups recorded in one session may share a deviation, which it does
    not model.
    """
    used = _used(groups)
    V = _sampling_cov(used, mean_cov)
    f0s = fit_means(used, mean_cov=V, **null)
    f1s = fit_means(used, mean_cov=V, **alt)
    df = len(f1s.names) - len(f0s.names)
    if df <= 0:
        raise ValueError("alt must have more parameters than null")
    lr_s = f0s.chi2 - f1s.chi2
    tau, f1 = between_group_variance(used, mean_cov=V, x0=f1s.x, **alt)
    f0 = fit_means(used, mean_cov=V, extra_var=tau, x0=f0s.x, **null)
    lr = f0.chi2 - f1.chi2
    tau0, f0b = between_group_variance(used, mean_cov=V, x0=f0s.x, **null)
    rng = np.random.default_rng(seed)
    if n_boot < 1:
        raise ValueError(f"n_boot must be >= 1, got {n_boot}")
    L = np.linalg.cholesky(V + np.diag(tau0))
    mu = f0b.predicted[None] + np.einsum("gij,bgj->bgi", L, rng.standard_normal((n_boot, len(used), 3)))
    D0 = _Design(used, f0.names, alt.get("sides"))
    D1 = _Design(used, f1.names, alt.get("sides"))
    _, tb, c1 = _batch_random_effects(D1, mu, V, f1.x, tau0)
    _, c0, _ = _batch_fit(D0, mu, V[None] + tb[:, None, None, :] * np.eye(3), np.broadcast_to(f0.x, (n_boot, len(f0.x))))
    boot = c0 - c1
    p_boot = (1 + int(np.sum(boot >= lr))) / (n_boot + 1)
    return NestedTest(
        df=df, lr_stated=float(lr_s), p_stated=float(_sps.chi2.sf(lr_s, df)), lr=float(lr),
        p_chi2=float(_sps.chi2.sf(lr, df)), p_boot=float(p_boot), n_boot=int(n_boot), tau2=tau, tau2_null=tau0,
        boot_lr=boot, fits={"null_stated": f0s, "alt_stated": f1s, "null": f0, "alt": f1, "null_boot": f0b},
    )  # fmt: skip


def lever_difference(fit: MeanFit, level: float = 0.95) -> dict:
    """Backward minus forward lever arm of a ``lever='split'`` fit, with its Wald test of ℓ_f = ℓ_b.

    Returns ``diff`` (Δℓx, Δℓy) in m, ``se`` (2,), ``cov`` (2, 2), ``lower``/``upper`` (normal
    ``level`` intervals), ``wald`` = Δᵀ Cov⁻¹ Δ and its χ²(2) p-value ``p`` — under the fit's own
    error model.
    """
    if fit.lever != "split":
        raise ValueError("the fit must have lever='split'")
    names = list(fit.names)
    c = np.zeros((2, len(names)))
    for i, k in enumerate(("lever_x", "lever_y")):
        c[i, names.index(f"{k}_backward")] = 1.0
        c[i, names.index(f"{k}_forward")] = -1.0
    d = c @ fit.x
    C = c @ fit.cov @ c.T
    w = float(d @ np.linalg.solve(C, d))
    se = np.sqrt(np.diag(C))
    z = _sps.norm.ppf(0.5 + level / 2)
    return {"diff": d, "se": se, "cov": C, "lower": d - z * se, "upper": d + z * se, "wald": w, "p": float(_sps.chi2.sf(w, 2))}


def variant_table(groups: Sequence[GroupStats], variants: dict[str, dict], mean_cov: ArrayLike | None = None) -> pd.DataFrame:
    """Fits of several mean models (name → options of :func:`fit_means`), one row each: the number of
    parameters, χ² and χ²/dof under the stated sampling errors, the Paule–Mandel between-group
    standard deviations τ (mm, mm, mrad; :func:`between_group_variance`) the model leaves, and the
    lever arms per direction and the heading scale of the fit with that τ² (m, 1; NaN where the
    model has none)."""
    rows = []
    for name, opts in variants.items():
        f0 = fit_means(groups, mean_cov=mean_cov, **opts)
        tau, f = between_group_variance(groups, mean_cov=mean_cov, x0=f0.x, **opts)
        r = {"model": name, "parameters": len(f.names), "chi2": f0.chi2, "dof": f0.dof, "chi2_dof": f0.chi2 / f0.dof,
             "tau_x_mm": math.sqrt(tau[0]) * 1e3, "tau_y_mm": math.sqrt(tau[1]) * 1e3, "tau_theta_mrad": math.sqrt(tau[2]) * 1e3}
        for direction in DIRECTIONS:
            v = direction_values(f.estimate, direction)
            has = any(n.startswith("lever") for n in f.names)
            r[f"lever_x_{direction}"] = v["lever_x"] if has else math.nan
            r[f"lever_y_{direction}"] = v["lever_y"] if has else math.nan
        r["heading_scale"] = f.estimate.get("heading_scale", math.nan)
        rows.append(r)
    return pd.DataFrame(rows).set_index("model")
