"""A physically parameterised model of the thesis's leg errors: the frame offset of the reference
(the lever arm), a distance scale error, a heading drift per metre, a turn bias, and per-metre noise
compounded on SE(2).

The thesis measures ``e = p(T_L⁻¹ T_O)`` (4.54), where ``T_L`` is the motion of the **triplet frame**
of (4.47)–(4.50) — reflector 3's xy, heading from reflector 2 to 1 — and ``T_O`` the odometry of the
robot's base. The triplet frame is a rigid frame ``G = se2(ℓx, ℓy, 0)`` in the robot frame (its x axis
along the robot's, as 2 → 1 is), so ``T_L = G⁻¹ A G`` for a robot motion A. Writing the odometry as
``T_O = A E`` (E its error seen from the true end pose of the base) gives, exactly,

    e = p(G⁻¹ A⁻¹ G A · E) = [(R(−φ) − I) ℓ, 0] ⊕ p(E),

because ``G⁻¹ A⁻¹ G A`` is a pure translation when G has no rotation (φ: A's heading change;
``⊕``: a pure translation composed with E adds to E's position). So even a perfect odometry
(E = I) shows the **lever-arm error**

    e_x = (cos φ − 1) ℓx + sin φ ℓy,    e_y = −sin φ ℓx + (cos φ − 1) ℓy,    e_θ = 0,     (L)

(:func:`frame_offset_error`), which depends on vθ through φ = (vθ/|vx| + b)·d, and for small φ is
``e_x ≈ φ ℓy − φ² ℓx / 2``, ``e_y ≈ −φ ℓx − φ² ℓy / 2``: a quadratic in vθ, like the thesis's model.
The triplet facing the Leica changes with the trajectory (LEFT for a forward vθ ≥ 0, RIGHT below),
so ℓ is ℓ_LEFT or ℓ_RIGHT (mirrored, ``(ℓx, −ℓy)``, for a symmetric robot). The data cannot tell a
lever arm from an offset of the robot's instantaneous centre of rotation from base_link (a skid-steer
effect): both enter (L) as one ℓ, the reference point's position relative to the centre the
odometry assumes.

The odometry's own error E comes from (:class:`PhysicsParams`):

* ``scale`` ε: the odometry counts (1 + ε) m per metre driven;
* ``drift`` η (rad/m): its heading gains η per metre driven (both directions);
* ``turn_bias`` b (rad/m): the robot turns b per metre more to the left than commanded (the thesis's
  observation, §6.4.3). The odometry sees this turn (it is motion, not error); it changes φ;
* noise per metre, white in the robot frame: ``q_long`` (m²/m), ``q_lat`` (m²/m), ``q_theta``
  (rad²/m), compounded along the path (Smith, Self & Cheeseman 1990): with ``B(s)`` the motion left
  after s, ``Σ(d) = ∫₀ᵈ Ad(B(s)⁻¹) Q Ad(B(s)⁻¹)ᵀ ds``. Heading noise makes the lateral variance grow
  as ``q_θ d³/3`` (Chong & Kleeman 1997), not linearly;
* ``r_x, r_y, r_theta``: a distance-independent (readout) variance per leg — zero in the simulator,
  free in a fit to data whose heading variance does not accumulate.

Pure math: the model's YAML file is :mod:`jou_lib.io.formats.model`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import JouError
from ..core.geometry import compose, p, se2, se2_inv
from .quadratic import SIDES, THESIS_D0_M, refuse_standstill, side_of
from ..core.statistics import GroupStats, cov_to_vec, vec_to_cov


def _nearest_psd(S: ArrayLike) -> NDArray[np.float64]:
    """The nearest positive semi-definite matrix (negative eigenvalues set to 0)."""
    S = np.asarray(S, dtype=float)
    S = (S + S.T) / 2
    lam, V = np.linalg.eigh(S)
    return S if lam[0] >= 0 else (V * np.clip(lam, 0.0, None)) @ V.T

__all__ = [
    "PhysicsParams",
    "MEAN_PARAMETERS",
    "NOISE_PARAMETERS",
    "arc",
    "adjoint",
    "heading_change",
    "side_of_group",
    "frame_offset_error",
    "predict_mean",
    "noise_design",
    "predict_cov",
    "predict_cov_many",
    "predict",
    "odometry_paths",
    "simulate_leg_errors",
    "PhysicalModel",
    "PhysicalFit",
    "LEVERS",
    "fit_physical_model",
    "wishart_cov",
]

#: Default lever arms: the position reflectors (3 and 6) of data/setups/jackal_thesis.yaml, xy (m).
_LEFT3 = (-0.10, 0.22)
_RIGHT3 = (-0.10, -0.22)


@dataclass(frozen=True)
class PhysicsParams:
    """Physical parameters of the leg error (module docstring). SI units; defaults: the simulator's.

    The lever arms default to reflectors 3 and 6 of the thesis's setup (data/setups/jackal_thesis.yaml); the other
    defaults are round numbers of the order the thesis's published statistics show (a 1.5 %
    over-counted distance, −2 mrad/m heading drift, the steering bias of the simulator, 2 mrad/√m
    heading noise), not a fit.
    """

    lever_left: tuple[float, float] = (float(_LEFT3[0]), float(_LEFT3[1]))  # m, triplet frame in R
    lever_right: tuple[float, float] = (float(_RIGHT3[0]), float(_RIGHT3[1]))  # m
    scale: float = 0.015  # distance scale error of the odometry (fraction)
    drift: float = -0.002  # rad/m, heading drift of the odometry per metre driven
    turn_bias: float = 0.004  # rad/m, the robot turns left of the command (0.002 rad/s at 0.5 m/s)
    q_long: float = 1.0e-6  # m²/m, longitudinal noise per metre
    q_lat: float = 0.25e-6  # m²/m, lateral noise per metre
    q_theta: float = 4.0e-6  # rad²/m, heading noise per metre
    r_x: float = 0.0  # m², readout variance per leg
    r_y: float = 0.0  # m²
    r_theta: float = 0.0  # rad²

    def lever(self, side: str) -> tuple[float, float]:
        """ℓ of the triplet facing the Leica: ``'LEFT'`` or ``'RIGHT'``."""
        s = side.upper()
        if s not in ("LEFT", "RIGHT"):
            raise ValueError(f"side must be LEFT or RIGHT, got {side!r}")
        return self.lever_left if s == "LEFT" else self.lever_right

    @property
    def Q(self) -> NDArray[np.float64]:
        """The per-metre noise covariance diag(q_long, q_lat, q_theta)."""
        return np.diag([self.q_long, self.q_lat, self.q_theta])

    @property
    def R(self) -> NDArray[np.float64]:
        """The readout covariance diag(r_x, r_y, r_theta)."""
        return np.diag([self.r_x, self.r_y, self.r_theta])


#: Parameters of the mean model (the lever arm named per side as ``lever_left_x`` …).
MEAN_PARAMETERS = ("lever_left_x", "lever_left_y", "lever_right_x", "lever_right_y", "scale", "drift", "turn_bias")
#: Parameters of the noise model.
NOISE_PARAMETERS = ("q_long", "q_lat", "q_theta", "r_x", "r_y", "r_theta")


def arc(kappa: ArrayLike, sigma: ArrayLike) -> NDArray[np.float64]:
    """Relative pose after a signed arc length σ (m) on a circle of curvature κ (1/m); broadcasts."""
    kappa, sigma = np.broadcast_arrays(np.asarray(kappa, dtype=float), np.asarray(sigma, dtype=float))
    th = kappa * sigma
    x = sigma * np.sinc(th / np.pi)  # sin θ / κ
    y = sigma * (th / 2) * np.sinc(th / (2 * np.pi)) ** 2  # (1 − cos θ) / κ
    return se2(x, y, th)


def adjoint(T: ArrayLike) -> NDArray[np.float64]:
    """Adjoint of SE(2) transforms (…, 3, 3) acting on [x, y, θ]: ``T Exp(ξ) T⁻¹ = Exp(Ad(T) ξ)``."""
    T = np.asarray(T, dtype=float)
    out = np.zeros(T.shape)
    out[..., :2, :2] = T[..., :2, :2]
    out[..., 0, 2] = T[..., 1, 2]
    out[..., 1, 2] = -T[..., 0, 2]
    out[..., 2, 2] = 1.0
    return out


def heading_change(vx: ArrayLike, vtheta: ArrayLike, d: ArrayLike, turn_bias: float = 0.0) -> NDArray[np.float64]:
    """The robot's heading change φ = (vθ/|vx| + b)·d (rad) over a leg of length d (m)."""
    vx, vtheta, d = (np.asarray(a, dtype=float) for a in (vx, vtheta, d))
    return (vtheta / np.abs(vx) + turn_bias) * d


def _curvature(vx, vtheta, turn_bias):
    vx, vtheta = np.asarray(vx, dtype=float), np.asarray(vtheta, dtype=float)
    return (vtheta / np.abs(vx) + turn_bias) * np.sign(vx)  # κ with κ·σ = φ for σ = sign(vx)·d


def side_of_group(vx: float, vtheta: float) -> str:
    """The triplet facing the Leica for a group: LEFT when its trajectory's forward vθ ≥ 0.

    The simulator's rule (the Leica stands on the side the robot turns to); a backward leg at
    (−0.5, −0.1) belongs to the trajectory with forward vθ = +0.1.
    """
    forward_vtheta = vtheta if vx >= 0 else -vtheta
    return "LEFT" if forward_vtheta >= 0 else "RIGHT"


def frame_offset_error(phi: ArrayLike, lever: ArrayLike) -> NDArray[np.float64]:
    """The lever-arm error (L) of a perfect odometry, ``[(R(−φ) − I) ℓ, 0]``; shape (..., 3).

    Parameters
    ----------
    phi : array, rad
        Heading change of the robot over the leg.
    lever : array (..., 2), m
        The reference frame's origin (reflector 3) in the robot frame.
    """
    phi = np.asarray(phi, dtype=float)
    lev = np.asarray(lever, dtype=float)
    c, s = np.cos(phi), np.sin(phi)
    lx, ly = lev[..., 0], lev[..., 1]
    ex = (c - 1) * lx + s * ly
    ey = -s * lx + (c - 1) * ly
    return np.stack(np.broadcast_arrays(ex, ey, np.zeros_like(ex)), axis=-1)


def _odometry_mean(params: PhysicsParams, vx, vtheta, d):
    """(A, T_O): the true motion and the noise-free odometry of the base over a leg."""
    sg = np.sign(np.asarray(vx, dtype=float))
    sigma = sg * np.asarray(d, dtype=float)
    kappa = _curvature(vx, vtheta, params.turn_bias)
    A = arc(kappa, sigma)
    k_o = (kappa + params.drift * sg) / (1.0 + params.scale)  # heading φ + η d over (1 + ε) σ
    T_O = arc(k_o, (1.0 + params.scale) * sigma)
    return A, T_O


def predict_mean(params: PhysicsParams, vx: ArrayLike, vtheta: ArrayLike, d: ArrayLike, side) -> NDArray[np.float64]:
    """Mean leg error ``p(G⁻¹ A⁻¹ G T_O)`` (m, m, rad) of the noise-free odometry; broadcasts.

    ``side``: 'LEFT', 'RIGHT', or an array of them (the triplet facing the Leica).
    """
    vx, vtheta, d = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (vx, vtheta, d)))
    sides = np.broadcast_to(np.asarray(side), vx.shape)
    lev = np.array([params.lever(s) for s in sides.reshape(-1)]).reshape(vx.shape + (2,))
    A, T_O = _odometry_mean(params, vx, vtheta, d)
    G = se2(lev[..., 0], lev[..., 1], 0.0)
    return p(compose(se2_inv(G), se2_inv(A), G, T_O))


_GL_X, _GL_W = np.polynomial.legendre.leggauss(24)


def noise_design(params: PhysicsParams, vx: float, vtheta: float, d: float) -> NDArray[np.float64]:
    """The linear map from the full per-metre noise Q (its six entries m1 … m6) to Σ(d), shape (6, 6).

    ``Σ(d) = ∫₀ᵈ Ad(B(s)⁻¹) Q Ad(B(s)⁻¹)ᵀ ds`` along the noise-free odometry path, B(s) the motion
    left after s (24-point Gauss–Legendre, exact to float precision for these smooth integrands).
    """
    sg = float(np.sign(vx))
    kappa = float(_curvature(vx, vtheta, params.turn_bias))
    k_o = (kappa + params.drift * sg) / (1.0 + params.scale)
    s = (_GL_X + 1) * d / 2
    w = _GL_W * d / 2
    J = adjoint(arc(k_o, -(1.0 + params.scale) * sg * (d - s)))  # Ad(B(s)⁻¹), B⁻¹ the retraced arc
    M = np.empty((6, 6))
    iu, ju = np.triu_indices(3)
    for c, (a, b) in enumerate(zip(iu, ju)):
        E = np.zeros((3, 3))
        E[a, b] = E[b, a] = 1.0
        M[:, c] = cov_to_vec(np.einsum("m,mij,jk,mlk->il", w, J, E, J))
    return M


def predict_cov(params: PhysicsParams, vx: float, vtheta: float, d: float, Q: ArrayLike | None = None) -> NDArray[np.float64]:
    """Covariance (3, 3) of the leg error over distance d: compounded per-metre noise + readout.

    To first order in the odometry's error (the small rotation of E is neglected). ``Q`` overrides
    the per-metre noise diag(q_long, q_lat, q_theta), e.g. with a full covariance.
    """
    Qm = params.Q if Q is None else np.asarray(Q, dtype=float)
    return vec_to_cov(noise_design(params, vx, vtheta, d) @ cov_to_vec(Qm)) + params.R


def predict_cov_many(params: PhysicsParams, vx: ArrayLike, vtheta: ArrayLike, d: ArrayLike) -> NDArray[np.float64]:
    """:func:`predict_cov` of many legs at once, (n, 3, 3): the same quadrature of the compounded
    per-metre noise diag(q_long, q_lat, q_theta) along each leg's arc, plus the readout."""
    vx, vtheta, d = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (vx, vtheta, d))
    sg = np.sign(vx)
    k_o = (_curvature(vx, vtheta, params.turn_bias) + params.drift * sg) / (1.0 + params.scale)
    s = (_GL_X[None, :] + 1) * d[:, None] / 2
    w = _GL_W[None, :] * d[:, None] / 2
    J = adjoint(arc(k_o[:, None], -(1.0 + params.scale) * sg[:, None] * (d[:, None] - s)))  # (n, m, 3, 3)
    return np.einsum("nm,nmij,jk,nmlk->nil", w, J, params.Q, J) + params.R


def predict(params: PhysicsParams, vx: float, vtheta: float, d: float, side: str) -> tuple[NDArray, NDArray]:
    """Mean (3,) and covariance (3, 3) of the leg error of a group."""
    return predict_mean(params, vx, vtheta, d, side), predict_cov(params, vx, vtheta, d)


# --- simulating legs from the physics -------------------------------------------------------


def _compose_into(out: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64], tmp: NDArray[np.float64]) -> None:
    """``matmul(a, b)`` of stacks laid out (3, 3, K), the K matrices last, into ``out``: the terms of
    :func:`jou_lib.core.detlinalg.matmul` in its order. Written out for a path's per-step products:
    with the stack's axis innermost and no temporaries, numpy's loops run over K, not over 3."""
    np.multiply(a[:, 0, None], b[None, 0], out=out)
    for k in (1, 2):
        np.multiply(a[:, k, None], b[None, k], out=tmp)
        out += tmp


def _blocks(K: int, blocks: Sequence[int] | None) -> list[int]:
    """The sizes of the blocks of K legs drawn as one call each (one block when None)."""
    sizes = [K] if blocks is None else [int(b) for b in blocks]
    if sum(sizes) != K or min(sizes, default=0) < 0:
        raise ValueError(f"blocks: {sizes} do not add up to the {K} legs")
    return sizes


def _integrate_paths(params: PhysicsParams, vx, vtheta, d, z: NDArray[np.float64]):
    """:func:`odometry_paths` from the standard normal draws ``z`` (n_steps, K, 3) of its noise."""
    n_steps, K = z.shape[:2]
    sg = np.sign(vx)
    kappa = _curvature(vx, vtheta, params.turn_bias)
    k_o = (kappa + params.drift * sg) / (1.0 + params.scale)
    delta = d / n_steps
    step_true = arc(kappa, sg * delta)  # (K, 3, 3)
    step_odo = arc(k_o, (1.0 + params.scale) * sg * delta)
    sd = np.sqrt(np.array([params.q_long, params.q_lat, params.q_theta]))
    noise = z * sd * np.sqrt(delta)[:, None]
    # the stacks laid out (step, 3, 3, leg); the noise's transforms made at once (elementwise, as per step)
    N = np.ascontiguousarray(se2(noise[..., 0], noise[..., 1], noise[..., 2]).transpose(0, 2, 3, 1))
    S_true, S_odo = (np.ascontiguousarray(S.transpose(1, 2, 0)) for S in (step_true, step_odo))
    A = np.empty((n_steps + 1, 3, 3, K))
    T = np.empty((n_steps + 1, 3, 3, K))
    A[0] = T[0] = np.eye(3)[:, :, None]
    mid, tmp = np.empty((3, 3, K)), np.empty((3, 3, K))
    for k in range(n_steps):
        _compose_into(A[k + 1], A[k], S_true, tmp)
        _compose_into(mid, T[k], S_odo, tmp)
        _compose_into(T[k + 1], mid, N[k], tmp)
    return np.ascontiguousarray(A.transpose(3, 0, 1, 2)), np.ascontiguousarray(T.transpose(3, 0, 1, 2))


def odometry_paths(
    params: PhysicsParams,
    vx: ArrayLike,
    vtheta: ArrayLike,
    d: ArrayLike,
    rng: np.random.Generator,
    n_steps: int = 300,
    blocks: Sequence[int] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """True and odometry paths of K legs on a grid of ``n_steps`` equal steps of driven distance.

    Per step of length Δ = d/n_steps the true base moves ``arc(κ, ±Δ)``; the odometry's increment is
    ``arc(κ_o, ±(1 + ε)Δ) · se2(n)`` with ``n ~ N(0, Q Δ)``, compounded from the leg start (the noise
    is drawn here, so the s³ growth of the lateral variance is real, not modelled).

    ``blocks``: sizes of consecutive blocks of the legs whose noise is drawn as one call per block
    would draw it, so that one call for many groups gives their paths bit for bit.

    Returns
    -------
    A, T_O : ndarray, shape (K, n_steps + 1, 3, 3)
        Poses relative to the leg start at s = 0, Δ, 2Δ, …, d.
    """
    vx, vtheta, d = np.broadcast_arrays(*(np.atleast_1d(np.asarray(a, dtype=float)) for a in (vx, vtheta, d)))
    z = np.concatenate([rng.standard_normal((n_steps, b, 3)) for b in _blocks(vx.shape[0], blocks)], axis=1)
    return _integrate_paths(params, vx, vtheta, d, z)


def simulate_leg_errors(
    params: PhysicsParams,
    vx: ArrayLike,
    vtheta: ArrayLike,
    d: ArrayLike,
    side,
    rng: np.random.Generator,
    checkpoints: ArrayLike = (),
    n_steps: int = 300,
    blocks: Sequence[int] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Leg errors ``e = p(T_L⁻¹ T_O)`` of K simulated legs, without bags (the simulator's physics).

    The reference is noise-free (the Leica's noise, ≤ 0.05 mm, is left out). ``checkpoints``: the
    fractions of each leg (0 < f ≤ 1) at which the error is also returned, e.g. (1/3, 2/3).
    ``blocks``: sizes of consecutive blocks of the legs (e.g. groups) drawn as one call per block
    would draw them (its path noise, then its readout noise): the same errors, bit for bit, for a
    fraction of the cost of the calls.

    Returns
    -------
    e : ndarray (K, 3)
        At the leg end.
    e_at : ndarray (K, len(checkpoints), 3)
        At the checkpoints.
    """
    vx, vtheta, d = np.broadcast_arrays(*(np.atleast_1d(np.asarray(a, dtype=float)) for a in (vx, vtheta, d)))
    sides = np.broadcast_to(np.asarray(side), vx.shape)
    idx = [int(round(f * n_steps)) for f in np.atleast_1d(np.asarray(checkpoints, dtype=float))] + [n_steps]
    readout = bool(params.r_x or params.r_y or params.r_theta)
    z, r = [], []
    for b in _blocks(vx.shape[0], blocks):
        z.append(rng.standard_normal((n_steps, b, 3)))
        if readout:
            r.append(rng.standard_normal((b, len(idx), 3)))
    A, T = _integrate_paths(params, vx, vtheta, d, np.concatenate(z, axis=1))
    lev = np.array([params.lever(s) for s in sides])
    G = se2(lev[:, 0], lev[:, 1], 0.0)[:, None]
    Gi = se2_inv(G)
    sel_A, sel_T = A[:, idx], T[:, idx]
    e_all = p(compose(Gi, se2_inv(sel_A), G, sel_T))
    if readout:
        e_all = e_all + np.concatenate(r, axis=0) * np.sqrt([params.r_x, params.r_y, params.r_theta])
    return e_all[:, -1], e_all[:, :-1]


# --- fitting the physics to group statistics -------------------------------------------------


def wishart_cov(S: ArrayLike, n: int) -> NDArray[np.float64]:
    """Covariance (6, 6) of the entries m1 … m6 of a sample covariance (ddof = 1) of n Gaussian legs
    with covariance S: ``Cov(S_ij, S_kl) = (Σ_ik Σ_jl + Σ_il Σ_jk)/(n − 1)``."""
    S = np.asarray(S, dtype=float)
    iu, ju = np.triu_indices(3)
    V = (S[iu[:, None], iu[None, :]] * S[ju[:, None], ju[None, :]] + S[iu[:, None], ju[None, :]] * S[ju[:, None], iu[None, :]])
    return V / max(n - 1, 1)


#: The covariance entries (of :func:`cov_to_vec`'s six: xx, xy, xθ, yy, yθ, θθ) a group that did not
#: observe the heading has: xx, xy, yy.
_XY_ENTRIES = np.array([0, 1, 3])


def _mean_whitener(C: NDArray[np.float64], heading: bool) -> NDArray[np.float64]:
    """W with W C Wᵀ = I for a group's mean (C its sampling covariance); a group that did not observe
    the heading is whitened on x, y alone (its θ row and column of W zero: its θ residual counts nothing)."""
    if heading:
        return np.linalg.inv(np.linalg.cholesky(C))
    W = np.zeros((3, 3))
    W[:2, :2] = np.linalg.inv(np.linalg.cholesky(C[:2, :2]))
    return W


def _whitener(V: NDArray[np.float64]) -> NDArray[np.float64]:
    """W with W V Wᵀ = I (V made positive definite by a floor on its eigenvalues)."""
    lam, U = np.linalg.eigh((V + V.T) / 2)
    lam = np.maximum(lam, lam[-1] * 1e-10 + 1e-300)
    return (U / np.sqrt(lam)).T


@dataclass(frozen=True)
class PhysicalModel:
    """A physical model ready for use (:class:`~jou_lib.models.accumulator.UncertaintyAccumulator`,
    ``jou apply``): its parameters, the leg length d0 (m) its linear scaling refers to, and the
    ``sides`` of vx (forward: vx ≥ 0, backward: vx < 0) it was fitted on — one for a robot that never
    reverses; ``jou apply``/``annotate`` do not apply it on the other."""

    params: PhysicsParams
    d0: float = THESIS_D0_M
    meta: dict = field(default_factory=dict)
    sides: tuple[str, ...] = SIDES

    def mean_cov(self, vx: float, vtheta: float, d: float | None = None, side: str | None = None):
        """Mean and covariance of the leg error at (vx, vθ) over d (default d0)."""
        return predict(self.params, vx, vtheta, self.d0 if d is None else d, side or side_of_group(vx, vtheta))


@dataclass(frozen=True)
class PhysicalFit:
    """A physical model fitted to group statistics (:func:`fit_physical_model`).

    ``estimate``/``stderr``: the fitted parameters and their standard errors (the mean and the noise
    parameters); ``chi2_mean``/``dof_mean`` and ``chi2_cov``/``dof_cov``: the weighted residual sums
    of squares (weights: the sampling variances of the group statistics) and their degrees of
    freedom; ``inflated``: whether the standard errors were multiplied by √(χ²/dof) because the model
    is rejected at the 1 % level (the spread then exceeds the sampling error).
    """

    params: PhysicsParams
    d0: float
    lever: str
    estimate: dict
    stderr: dict
    chi2_mean: float
    dof_mean: int
    chi2_cov: float
    dof_cov: int
    inflated_mean: bool
    inflated_cov: bool
    cov_mean: NDArray[np.float64] = field(repr=False, default=None)
    meta: dict = field(default_factory=dict)
    sides: tuple[str, ...] = SIDES  # the sides of vx the groups were on (forward: vx >= 0)

    # the accumulator's interface
    def mean_cov(self, vx: float, vtheta: float, d: float | None = None, side: str | None = None):
        """Mean and covariance of the leg error at (vx, vθ) over d (default d0)."""
        d = self.d0 if d is None else d
        side = side or side_of_group(vx, vtheta)
        return predict(self.params, vx, vtheta, d, side)

    def interval(self, name: str, level: float = 0.95) -> tuple[float, float]:
        from scipy import stats as _sps  # here: scipy is for fitting and intervals, not for using a model

        z = _sps.norm.ppf(0.5 + level / 2)
        return self.estimate[name] - z * self.stderr[name], self.estimate[name] + z * self.stderr[name]


#: How the lever arm is fitted (:func:`fit_physical_model`).
LEVERS = ("mirrored", "per_side", "common", "none")


def _mean_free(lever: str, turn_bias: bool) -> list[str]:
    lev = {"mirrored": ["lever_x", "lever_y"], "per_side": list(MEAN_PARAMETERS[:4]), "common": ["lever_x", "lever_y"],
           "none": []}[lever]  # fmt: skip
    return lev + ["scale", "drift"] + (["turn_bias"] if turn_bias else [])


def _with(params: PhysicsParams, names, values, mirrored: bool = True) -> PhysicsParams:
    kw = {}
    v = dict(zip(names, (float(x) for x in values)))
    if "lever_x" in v:
        kw["lever_left"] = (v["lever_x"], v["lever_y"])
        kw["lever_right"] = (v["lever_x"], -v["lever_y"] if mirrored else v["lever_y"])
    if "lever_left_x" in v:
        kw["lever_left"] = (v["lever_left_x"], v["lever_left_y"])
        kw["lever_right"] = (v["lever_right_x"], v["lever_right_y"])
    for k in ("scale", "drift", "turn_bias") + NOISE_PARAMETERS:
        if k in v:
            kw[k] = v[k]
    return replace(params, **kw)


def fit_physical_model(
    groups: list[GroupStats],
    lever: str = "mirrored",
    turn_bias: bool = True,
    readout: bool = False,
    sides: dict[str, str] | None = None,
    start: PhysicsParams | None = None,
    imu_ok_only: bool = True,
    weights: str = "model",
    cov_groups: Sequence[GroupStats] = (),
) -> PhysicalFit:
    """Fit the physical model to group statistics by weighted least squares (scipy).

    1. **Means**: ``scipy.optimize.least_squares`` on the group means, each whitened by its sampling
       covariance Σ_g / n_g, over the lever arm (``lever``, :data:`LEVERS`: ``'mirrored'`` — one
       (ℓx, ℓy), the right triplet at (ℓx, −ℓy); ``'per_side'`` — ℓ_LEFT and ℓ_RIGHT free;
       ``'common'`` — one ℓ for every group, a reference frame that does not change with the
       trajectory (a motion-capture body); ``'none'`` — ℓ = 0, the hypothesis's null), the scale ε,
       the drift η and (``turn_bias``) the turn bias b.
    2. **Noise**: the covariance entries are linear in (q_long, q_lat, q_theta) and the readout
       (r_x, r_y, r_theta, with ``readout``): bounded linear least squares (≥ 0), weighted by the
       Wishart standard deviations of the entries under the fitted covariance (iterated 3 times).

    The means are first weighted by each group's own sampling covariance S_g/n_g, then
    (``weights='model'``, the default) refitted with the fitted model's covariances Σ_g/n_g, which
    pool all groups and so are far less noisy weights than a covariance of 20 legs; ``'sample'``
    stops after the first round. Standard errors from the Jacobian (Gauss–Newton covariance);
    multiplied by √(χ²/dof) when χ² exceeds its 99 % quantile (the model does not explain the
    spread within sampling error).

    Parameters
    ----------
    groups : GroupStats
        Groups with ``imu_ok`` (others are left out unless ``imu_ok_only`` is False); one d0.
    sides : dict, optional
        Trajectory name → 'LEFT'/'RIGHT'; default :func:`side_of_group`.
    cov_groups : GroupStats, optional
        Further groups whose covariances (not means) enter the noise fit, each over its own
        ``d0`` — e.g. the errors at Leica measurements made during the legs, which separate the
        noise that accumulates with distance from the readout.
    start : PhysicsParams, optional
        Starting values and the values of parameters not fitted (default: zero lever arm and errors).
    """
    from scipy import stats as _sps  # here: only a fit needs scipy
    from scipy.optimize import least_squares, lsq_linear

    used = [g for g in groups if g.imu_ok or not imu_ok_only]
    refuse_standstill(used, "physical fit")  # κ = vθ/vx has no value there
    if len(used) < 3:
        raise JouError("physical fit", f"{len(used)} groups; at least 3 needed")
    d0s = sorted({g.d0 for g in used})
    if len(d0s) != 1:  # the means refer to one leg length
        raise JouError("physical fit", f"groups have different leg lengths d0 {d0s}")
    d0 = d0s[0]
    if lever not in LEVERS:
        raise ValueError(f"lever must be one of {LEVERS}, got {lever!r}")
    mirrored = lever != "common"
    base = start or PhysicsParams(lever_left=(0.0, 0.0), lever_right=(0.0, 0.0), scale=0.0, drift=0.0,
                                  turn_bias=0.0, q_long=0.0, q_lat=0.0, q_theta=0.0)  # fmt: skip
    if lever == "none":
        base = replace(base, lever_left=(0.0, 0.0), lever_right=(0.0, 0.0))
    side = [sides.get(g.trajectory) if sides else None for g in used]
    side = [s or side_of_group(g.vx, g.vtheta) for s, g in zip(side, used)]
    vx = np.array([g.vx for g in used])
    vt = np.array([g.vtheta for g in used])
    mu = np.array([g.mean for g in used])
    heading = np.isfinite(mu[:, 2])  # a position reference's group may not observe the heading: x, y alone
    mu[~heading, 2] = 0.0
    W = np.array([_mean_whitener(g.cov / g.n, h) for g, h in zip(used, heading)])
    names = _mean_free(lever, turn_bias)
    x0 = []
    for nm in names:
        if nm in ("lever_x", "lever_y"):
            x0.append(base.lever_left[0 if nm == "lever_x" else 1])
        elif nm.startswith("lever_"):
            lv = base.lever_left if "left" in nm else base.lever_right
            x0.append(lv[0 if nm.endswith("_x") else 1])
        else:
            x0.append(getattr(base, nm))

    x_scale = [{"scale": 0.01, "drift": 1e-3, "turn_bias": 1e-3}.get(nm, 0.1) for nm in names]
    noise_names = ["q_long", "q_lat", "q_theta"] + (["r_x", "r_y", "r_theta"] if readout else [])
    extra = [g for g in cov_groups if g.imu_ok or not imu_ok_only]
    S = np.array([cov_to_vec(g.cov) for g in used + extra])
    x = np.array(x0, dtype=float)
    for rnd in range(2 if weights == "model" else 1):
        # 1. the means, weighted by their sampling covariance (the groups' own, then the model's)
        def residual(x):
            pm = _with(base, names, x, mirrored)
            r = predict_mean(pm, vx, vt, d0, np.array(side)) - mu
            return np.einsum("gij,gj->gi", W, r).reshape(-1)

        sol = least_squares(residual, x, x_scale=x_scale)
        x = sol.x
        params = _with(base, names, x, mirrored)
        # 2. the noise: linear in the variances; generalised least squares with the Wishart
        #    covariance of the six entries at the fit, iterated
        designs = []
        for g in used + extra:
            M = noise_design(params, g.vx, g.vtheta, g.d0)[:, [0, 3, 5]]  # diagonal Q
            if readout:
                M = np.hstack([M, np.eye(6)[:, [0, 3, 5]]])
            designs.append(M)
        pred = S.copy()
        for _ in range(3):
            keep = [_XY_ENTRIES if np.isnan(sv).any() else slice(None) for sv in S]  # the entries a group observed
            Ws = [_whitener(wishart_cov(_nearest_psd(vec_to_cov(pv)), g.n)[np.ix_(*[np.arange(6)[k]] * 2)])
                  for pv, g, k in zip(pred, used + extra, keep)]  # fmt: skip
            Aw = np.vstack([Wc @ M[k] for Wc, M, k in zip(Ws, designs, keep)])
            bw = np.concatenate([Wc @ sv[k] for Wc, sv, k in zip(Ws, S, keep)])
            q = lsq_linear(Aw, bw, bounds=(0.0, np.inf), method="bvls").x
            pred = np.array([M @ q for M in designs])
        # the model's covariances pool all groups: less noisy weights for the second round
        model_cov = [vec_to_cov(pv) / g.n for pv, g in zip(pred[: len(used)], used)]
        if all(np.linalg.eigvalsh(C)[0] > 1e-9 * np.trace(C) for C in model_cov):
            W = np.array([_mean_whitener(C, h) for C, h in zip(model_cov, heading)])
        else:
            break
    chi2_m = float(np.sum(sol.fun**2))
    dof_m = len(sol.fun) - len(names)
    cov_m = np.linalg.pinv(sol.jac.T @ sol.jac)
    infl_m = dof_m > 0 and chi2_m > _sps.chi2.ppf(0.99, dof_m)
    if infl_m:
        cov_m = cov_m * chi2_m / dof_m
    chi2_c = float(np.sum((Aw @ q - bw) ** 2))
    dof_c = len(bw) - len(noise_names)
    cov_q = np.linalg.pinv(Aw.T @ Aw)
    infl_c = dof_c > 0 and chi2_c > _sps.chi2.ppf(0.99, dof_c)
    if infl_c:
        cov_q = cov_q * chi2_c / dof_c
    params = _with(params, noise_names, q)
    est = dict(zip(names, map(float, sol.x))) | dict(zip(noise_names, map(float, q)))
    se = dict(zip(names, map(float, np.sqrt(np.diag(cov_m))))) | dict(zip(noise_names, map(float, np.sqrt(np.diag(cov_q)))))
    return PhysicalFit(
        params=params, d0=d0, lever=lever, estimate=est, stderr=se,
        chi2_mean=chi2_m, dof_mean=dof_m, chi2_cov=chi2_c, dof_cov=dof_c,
        inflated_mean=bool(infl_m), inflated_cov=bool(infl_c), cov_mean=cov_m,
        meta={"groups": len(used), "sides": dict(zip((g.trajectory for g in used), side))},
        sides=tuple(s for s in SIDES if any(side_of(g.vx) == s for g in used)),
    )  # fmt: skip
