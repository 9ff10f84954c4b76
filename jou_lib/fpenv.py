"""The floating-point environment of the report's runs (``make data``, ``make report``, ``make test``).

The pinned wheels of ``environment.txt`` are the same on every machine, but two of them choose their
floating-point code at run time, so the same inputs give results that differ in the last bits:

* **OpenBLAS** (numpy's and scipy's BLAS and LAPACK: ``@`` on 2-D arrays, ``linalg.eigh``, ``svd``,
  ``lstsq``, ``solve``, and everything built on them such as ``scipy.optimize.least_squares``) picks
  its kernels by CPU — Haswell/Zen with FMA, SkylakeX with AVX-512, older ones without FMA — and splits
  large products and reductions over as many threads as there are cores. Even a single 3 × 3 product
  or eigendecomposition rounds differently (``OPENBLAS_CORETYPE=Prescott`` against the default on
  an AVX2 machine changes all of them); an iterative fit amplifies that to its tolerance (1e-9).
* **NumPy** dispatches some float64 ufuncs (``exp``, ``log``, ``arctan2``, ``power``, ``tan``, …) to
  AVX-512 implementations (SVML) on CPUs that have it, which round differently from the AVX2/baseline
  code that runs elsewhere.

:func:`pinned_environment` gives the environment variables that make every x86-64 CPU take the same
code paths: OpenBLAS's Prescott kernels (SSE3, which every CPU that runs numpy 2's X86_V2 baseline
has; slower than the AVX2 ones for large products, which the report does not have) on one thread,
and NumPy's AVX-512 targets off. ``tools/make_data.py`` and ``tools/report.py`` apply it to
themselves (before numpy is imported) and so to every notebook kernel they start; ``conftest.py``
applies it for ``make test``. These three replace a value the caller has set (``override``): the
committed outputs must not depend on the shell they were made from (a machine whose image set
``OPENBLAS_CORETYPE=Haswell`` for every process made notebook 05's physical fit differ at 1e-9 from the
pin's). The ``jou`` command keeps a caller's value (an experiment can choose its kernels). What this cannot pin — another architecture (arm64: other wheels), another libm — is listed in
docs/reproducibility.md. The simulators do not rely on it: what they write is
computed without BLAS/LAPACK (:mod:`jou_lib.core.detlinalg`).

No numpy here: this module must run before numpy is imported.
"""

from __future__ import annotations

import os
import platform
from collections.abc import MutableMapping

__all__ = ["pinned_environment", "apply_pinned_environment", "OPENBLAS_KERNELS", "NPY_AVX512_TARGETS"]

#: The OpenBLAS kernels every x86-64 CPU runs (``OPENBLAS_CORETYPE``; its DYNAMIC_ARCH builds know it).
OPENBLAS_KERNELS = "Prescott"
#: NumPy 2.x's names of its AVX-512 dispatch targets (``numpy.show_runtime()``).
NPY_AVX512_TARGETS = "X86_V4 AVX512_ICL AVX512_SPR"


def pinned_environment(machine: str | None = None) -> dict[str, str]:
    """The variables that pin the floating-point code paths on this machine (see the module docstring).

    ``machine`` defaults to ``platform.machine()`` (a parameter for the tests).
    """
    machine = platform.machine() if machine is None else machine
    env = {"OPENBLAS_NUM_THREADS": "1"}  # one thread: the same partition of every product and reduction
    if machine.lower() in ("x86_64", "amd64"):
        env["OPENBLAS_CORETYPE"] = OPENBLAS_KERNELS
        env["NPY_DISABLE_CPU_FEATURES"] = NPY_AVX512_TARGETS
    return env


def apply_pinned_environment(environ: MutableMapping[str, str] | None = None, *, override: bool = False) -> dict[str, str]:
    """Set the pinned variables in ``environ`` (default ``os.environ``) where they are not set yet, or,
    with ``override``, wherever they differ (the report's runs).

    Call it before numpy is imported: OpenBLAS and NumPy read them once, at load. Returns what was set.
    """
    environ = os.environ if environ is None else environ
    set_now = {k: v for k, v in pinned_environment().items() if (environ.get(k) != v if override else k not in environ)}
    environ.update(set_now)
    return set_now
