"""The physics simulator's path integration (``jou_lib.models.physical.odometry_paths``, a loop over the
steps of driven distance: each pose is the last one times a step) against its definition written
out — per step ``A·arc``, ``T·arc·se2(n)`` with :func:`jou_lib.core.geometry.compose` — one call per
group, as ``validation.draw_groups`` made them before; in one process, on the groups of the thesis's
design (8 groups, 6–22 legs each, as notebook 05's coverage studies draw them).

Prints a table: the median of ``--rounds`` runs of one draw of every group, the ratio definition /
jou, and whether the two give the same bytes. Not a test: nothing asserts a time.

Usage: ``.venv/bin/python benchmarks/bench_physics_paths.py [--steps 300 60] [--rounds 3]``
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from jou_lib.core.geometry import compose, se2
from jou_lib.io.formats import read_stats
from jou_lib.models.physical import arc, fit_physical_model, odometry_paths

ROOT = Path(__file__).resolve().parents[1]


def definition(params, vx, vtheta, d, rng, n_steps):
    """The paths step by step, with compose (the integration before it was written into buffers)."""
    K = len(vx)
    sg = np.sign(vx)
    kappa = (vtheta / np.abs(vx) + params.turn_bias) * sg
    k_o = (kappa + params.drift * sg) / (1.0 + params.scale)
    delta = np.full(K, d / n_steps)
    noise = rng.standard_normal((n_steps, K, 3)) * np.sqrt([params.q_long, params.q_lat, params.q_theta]) * np.sqrt(delta)[:, None]
    step_true, step_odo = arc(kappa, sg * delta), arc(k_o, (1.0 + params.scale) * sg * delta)
    A = np.empty((K, n_steps + 1, 3, 3))
    T = np.empty((K, n_steps + 1, 3, 3))
    A[:, 0] = T[:, 0] = np.eye(3)
    for k in range(n_steps):
        A[:, k + 1] = compose(A[:, k], step_true)
        T[:, k + 1] = compose(T[:, k], step_odo, se2(noise[k, :, 0], noise[k, :, 1], noise[k, :, 2]))
    return A, T


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, nargs="+", default=[300, 60])
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    groups = [g for g in read_stats(ROOT / "data" / "thesis" / "published_statistics.csv") if g.imu_ok]
    params = fit_physical_model(groups, readout=False).params
    sizes = [g.n for g in groups]
    vx, vtheta = (np.repeat([getattr(g, c) for g in groups], sizes) for c in ("vx", "vtheta"))
    print(f"| steps | groups | legs | definition, a call per group: median s | jou, one call: median s | ratio | same bytes |")
    print("|---|---|---|---|---|---|---|")
    for n in args.steps:
        t_def, t_jou = [], []
        for r in range(args.rounds):
            rng = np.random.default_rng(r)
            t0 = time.perf_counter()
            want = [definition(params, np.full(g.n, g.vx), np.full(g.n, g.vtheta), 3.0, rng, n) for g in groups]
            t_def.append(time.perf_counter() - t0)
            rng = np.random.default_rng(r)
            t0 = time.perf_counter()
            got = odometry_paths(params, vx, vtheta, 3.0, rng, n, blocks=sizes)
            t_jou.append(time.perf_counter() - t0)
            same = all(np.concatenate([w[i] for w in want]).tobytes() == got[i].tobytes() for i in (0, 1))
        md, mj = statistics.median(t_def), statistics.median(t_jou)
        print(f"| {n} | {len(groups)} | {sum(sizes)} | {md:.3f} | {mj:.3f} | {md / mj:.1f} | {'yes' if same else 'NO'} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
