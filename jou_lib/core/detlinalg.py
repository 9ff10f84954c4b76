"""Small linear algebra with the same bits on every machine, for what the simulators write to disk.

numpy's ``@`` on 2-D and stacked arrays, ``linalg.eigh``, ``svd`` and ``det`` go to OpenBLAS/LAPACK,
whose kernels are chosen per CPU (with or without FMA, AVX2 or AVX-512) and whose work is split over
threads: the same 3 × 3 product rounds differently on another machine (:mod:`jou_lib.fpenv`). The
functions here use only IEEE-754 operations that are correctly rounded everywhere — elementwise
``*`` and ``+`` of numpy arrays (never fused into an FMA: each is its own pass), Python's float
arithmetic and ``math.sqrt`` — in a fixed order, so their results do not depend on the CPU, the
thread count or the BLAS. They are meant for small matrices (3 × 3, 4 × 4) and stacks of them.

* :func:`matmul` — ``a @ b`` summed term by term over the inner index;
* :func:`det` — 2 × 2 and 3 × 3 determinants by their cofactor expansion;
* :func:`eigh` — a symmetric eigendecomposition by cyclic Jacobi rotations;
* :func:`svd` — a singular value decomposition by one-sided (Hestenes) Jacobi rotations.

The tests check each against numpy/LAPACK as the oracle (to round-off) and that the results are
bit-identical under another OpenBLAS kernel (``tests/test_detlinalg.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["matmul", "det", "eigh", "svd"]

_EPS = 2.0**-52


def matmul(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """``a @ b`` (numpy's broadcasting rules, 1-D operands included) as ``Σ_k a[..., i, k] b[..., k, j]``,
    summed in the order k = 0, 1, … with one elementwise pass per term."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.ndim == 0 or b.ndim == 0:
        raise ValueError("matmul: scalar operands are not allowed, use *")
    va, vb = a.ndim == 1, b.ndim == 1
    if va:
        a = a[None, :]
    if vb:
        b = b[:, None]
    if a.shape[-1] != b.shape[-2]:
        raise ValueError(f"matmul: shapes {a.shape} and {b.shape} do not match in the inner dimension")
    out = a[..., :, 0, None] * b[..., None, 0, :]
    for k in range(1, a.shape[-1]):
        out = out + a[..., :, k, None] * b[..., None, k, :]
    if va:
        out = out[..., 0, :]
    if vb:
        out = out[..., 0]
    return out


def det(m: ArrayLike) -> NDArray[np.float64] | float:
    """Determinant of 2 × 2 or 3 × 3 matrices (or stacks), by the cofactor expansion along the first row."""
    m = np.asarray(m, dtype=float)
    if m.shape[-2:] == (2, 2):
        return m[..., 0, 0] * m[..., 1, 1] - m[..., 0, 1] * m[..., 1, 0]
    if m.shape[-2:] == (3, 3):
        return (
            m[..., 0, 0] * (m[..., 1, 1] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 1])
            - m[..., 0, 1] * (m[..., 1, 0] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 0])
            + m[..., 0, 2] * (m[..., 1, 0] * m[..., 2, 1] - m[..., 1, 1] * m[..., 2, 0])
        )
    raise ValueError(f"det: 2 x 2 or 3 x 3 matrices, got shape {m.shape}")


def _rotation(app: float, aqq: float, apq: float) -> tuple[float, float]:
    """(c, s) of the Jacobi rotation that zeroes apq (Rutishauser's stable form: |t| ≤ 1)."""
    theta = (aqq - app) / (2.0 * apq)
    if abs(theta) > 1e150:
        t = 0.5 / theta
    else:
        t = math.copysign(1.0, theta) / (abs(theta) + math.sqrt(theta * theta + 1.0))
    c = 1.0 / math.sqrt(t * t + 1.0)
    return c, t * c


def eigh(S: ArrayLike, max_sweeps: int = 60) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eigenvalues (ascending, as ``numpy.linalg.eigh``) and unit eigenvectors (columns) of a symmetric
    n × n matrix, by cyclic Jacobi rotations in Python floats.

    Only the lower triangle's mirror ``(S + Sᵀ)/2`` is used. An eigenvector's sign is that of its
    largest-magnitude component made positive (a fixed rule; LAPACK's sign is arbitrary).
    """
    S = np.asarray(S, dtype=float)
    n = S.shape[0]
    if S.shape != (n, n):
        raise ValueError(f"eigh: a square matrix, got shape {S.shape}")
    a = [[(float(S[i, j]) + float(S[j, i])) / 2.0 for j in range(n)] for i in range(n)]
    v = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
    for _ in range(max_sweeps):
        rotated = False
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = a[p][q]
                if apq == 0.0 or abs(apq) <= _EPS * 1e-3 * math.sqrt(abs(a[p][p] * a[q][q])):
                    a[p][q] = a[q][p] = 0.0  # negligible against the diagonal: converged here
                    continue
                rotated = True
                c, s = _rotation(a[p][p], a[q][q], apq)
                for k in range(n):  # A ← A J (columns p, q)
                    akp, akq = a[k][p], a[k][q]
                    a[k][p], a[k][q] = c * akp - s * akq, s * akp + c * akq
                for k in range(n):  # A ← Jᵀ A (rows p, q)
                    apk, aqk = a[p][k], a[q][k]
                    a[p][k], a[q][k] = c * apk - s * aqk, s * apk + c * aqk
                a[p][q] = a[q][p] = 0.0
                for k in range(n):  # V ← V J
                    vkp, vkq = v[k][p], v[k][q]
                    v[k][p], v[k][q] = c * vkp - s * vkq, s * vkp + c * vkq
        if not rotated:
            break
    lam = np.array([a[i][i] for i in range(n)])
    V = np.array(v)
    order = np.argsort(lam, kind="stable")
    lam, V = lam[order], V[:, order]
    signs = np.where(V[np.argmax(np.abs(V), axis=0), np.arange(n)] < 0, -1.0, 1.0)
    return lam, V * signs


def svd(H: ArrayLike, max_sweeps: int = 60) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``U, s, Vt`` of a real m × n matrix (m ≥ n), ``H = U diag(s) Vt``, s descending, by one-sided
    Jacobi rotations of H's columns in Python floats (U is m × n; a column whose singular value is 0
    is completed to an orthonormal set by Gram–Schmidt on the unit vectors)."""
    H = np.asarray(H, dtype=float)
    if H.ndim != 2 or H.shape[0] < H.shape[1]:
        raise ValueError(f"svd: an m x n matrix with m >= n, got shape {H.shape}")
    m, n = H.shape
    w = [[float(H[i, j]) for i in range(m)] for j in range(n)]  # columns
    v = [[1.0 if i == j else 0.0 for i in range(n)] for j in range(n)]  # columns of V
    for _ in range(max_sweeps):
        rotated = False
        for p in range(n - 1):
            for q in range(p + 1, n):
                wp, wq = w[p], w[q]
                alpha = sum(x * x for x in wp)
                beta = sum(x * x for x in wq)
                gamma = sum(x * y for x, y in zip(wp, wq))
                if gamma == 0.0 or abs(gamma) <= _EPS * math.sqrt(alpha * beta):
                    continue
                rotated = True
                c, s = _rotation(alpha, beta, gamma)
                w[p] = [c * x - s * y for x, y in zip(wp, wq)]
                w[q] = [s * x + c * y for x, y in zip(wp, wq)]
                vp, vq = v[p], v[q]
                v[p] = [c * x - s * y for x, y in zip(vp, vq)]
                v[q] = [s * x + c * y for x, y in zip(vp, vq)]
        if not rotated:
            break
    sig = [math.sqrt(sum(x * x for x in col)) for col in w]
    order = sorted(range(n), key=lambda j: -sig[j])
    s = np.array([sig[j] for j in order])
    V = np.array([v[j] for j in order]).T
    tol = (s[0] if n else 0.0) * max(m, n) * _EPS
    u_cols: list[list[float] | None] = [[x / sig[j] for x in w[j]] if sig[j] > tol else None for j in order]
    for k in range(n):  # complete the columns of zero singular values: Gram–Schmidt on e_0, e_1, …
        if u_cols[k] is not None:
            continue
        for e in range(m):
            u = [1.0 if i == e else 0.0 for i in range(m)]
            for col in u_cols:
                if col is not None:
                    d = sum(x * y for x, y in zip(col, u))
                    u = [y - d * x for x, y in zip(col, u)]
            norm = math.sqrt(sum(x * x for x in u))
            if norm > 0.5:
                u_cols[k] = [x / norm for x in u]
                break
    U = np.array(u_cols, dtype=float).T
    return U, s, V.T
