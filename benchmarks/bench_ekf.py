"""The planar EKF (``jou_lib.core.ekf.ekf_fuse``, a Python loop over the odometry intervals: each step's
covariance depends on the last one) against the closed-form fusion of the same inputs
(``fuse_closed_form``, vectorised numpy: the same poses without a covariance), in one process.

Prints a table: the median of ``--rounds`` runs per step count and the ratio EKF / closed form. Not a
test: nothing asserts a time.

Usage: ``.venv/bin/python benchmarks/bench_ekf.py [--steps 20000 200000] [--rounds 5]``
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

from jou_lib.core import ekf


def _inputs(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    dd = np.full(n, 0.01)
    de = rng.normal(0, 0.01, n)
    dg = de + rng.normal(0, 0.001, n)
    return dd, de, dg, np.full(n, 0.02)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, nargs="+", default=[20_000, 200_000])
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args(argv)
    print("| steps | ekf_fuse median s | closed form median s | ratio | ekf µs/step |")
    print("|---|---|---|---|---|")
    for n in args.steps:
        dd, de, dg, dt = _inputs(n)
        heading = np.concatenate([[0.0], np.cumsum(dg)])
        t_ekf, t_cf = [], []
        for _ in range(args.rounds):
            t0 = time.perf_counter()
            ekf.ekf_fuse(dd, de, dg, dt)
            t_ekf.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            ekf.fuse_closed_form(dd, heading)
            t_cf.append(time.perf_counter() - t0)
        me, mc = statistics.median(t_ekf), statistics.median(t_cf)
        print(f"| {n} | {me:.3f} | {mc:.4f} | {me / mc:.0f} | {me / n * 1e6:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
