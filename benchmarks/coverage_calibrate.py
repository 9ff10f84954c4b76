"""Do the stated intervals of ``jou calibrate``'s wheel correction cover the truth at their nominal rate?

A known-answer benchmark of the inference, not of one draw: over many seeds, G units (bags) of a
differential drive whose **heading drift κ and body yaw vary from unit to unit**, as real trials do
(a tyre pressure, a re-mounted marker), each unit's legs re-integrated from odometry increments with
the unit's own (σ, κ_u, ψ) of (K1)–(K2) (:mod:`jou_lib.models.kinematics`), slip noise on every
increment and the reference seen through the unit's body yaw φ_u (``R(−φ) T R(φ)``). The target of an
interval is the population's (σ, κ̄, ψ): what a user wants to write for the robot, not for one bag.

Per G the table gives the share of seeds whose 95 % interval holds the truth, for the three intervals
:func:`jou_lib.studies.wheel_choice.wheel_inference` reports — CR1 with t(G − 1) (the fit's own,
what jou printed before), CR2 with Bell–McCaffrey degrees of freedom (what it prints now) and the
cluster jackknife with t(G − 1) — and, for contrast, the legs taken as independent; with the Monte
Carlo standard error of a 95 % rate. Units differ in size (6–30 legs). Pure numpy,
no bags: the legs are built in memory, so 400 seeds take well under a minute.

Usage: ``.venv/bin/python benchmarks/coverage_calibrate.py [--seeds 400] [--units 4 6 10 30]``
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

TRUTH = {"scale": 0.995, "heading_per_m": 0.02, "heading_scale": 0.98}
#: unit-to-unit spread of the heading drift (rad/m) and of the body yaw (rad); per-increment slip (relative)
SPREAD = {"kappa_sd": 0.008, "yaw_sd": 0.01, "slip_sd": 0.03, "jitter_m": 3e-4, "jitter_rad": 1e-3}
B = 0.30  # m, nominal track width


def _legs_of_unit(rng, kappa: float, yaw: float, legs: int = 16, spread: dict = SPREAD):
    """One unit's legs: odometry tracks (n, 3, 3) and the reference's motion over each (3, 3)."""
    from jou_lib.core.geometry import se2
    from jou_lib.models.kinematics import WheelCorrection, integrate_increments

    truth = WheelCorrection(TRUTH["scale"], kappa, TRUTH["heading_scale"], track_width=B)
    R, Rinv = se2(0.0, 0.0, yaw), se2(0.0, 0.0, -yaw)
    T_odo, T_ref = [], []
    for k in range(legs):
        kind = k % 4
        n = 40
        ds = np.full(n, rng.uniform(0.015, 0.03)) * (-1.0 if kind == 1 else 1.0)  # straight back and forth, arcs
        curv = (0.0, 0.0, 1.5, -1.2)[kind]
        dth = np.abs(ds) * curv
        T_odo.append(integrate_increments(ds, dth))
        ds_t, dth_t = truth.apply(ds, dth)
        slip = 1 + spread["slip_sd"] * rng.normal(size=n)
        T_true = integrate_increments(ds_t * slip, dth_t * (1 + spread["slip_sd"] * rng.normal(size=n)))[-1]
        jitter = se2(*rng.normal(0.0, [spread["jitter_m"], spread["jitter_m"], spread["jitter_rad"]]))
        T_ref.append(Rinv @ T_true @ R @ jitter)
    return T_odo, T_ref


def one_seed(seed: int, G: int, spread: dict = SPREAD) -> dict:
    """One draw of G units: for each interval kind, whether it holds each parameter's truth (3,)."""
    from scipy import stats

    from jou_lib.models.kinematics import PARAMETERS, WheelLegs, fit_wheel_correction
    from jou_lib.studies.wheel_choice import wheel_inference

    rng = np.random.default_rng(seed)
    T_odo, T_ref, units = [], [], []
    for u in range(G):
        # units differ in size (6–30 legs), as real trials do: the small-sample corrections matter most then
        o, r = _legs_of_unit(rng, TRUTH["heading_per_m"] + spread["kappa_sd"] * rng.normal(), spread["yaw_sd"] * rng.normal(),
                             legs=int(rng.integers(6, 31)), spread=spread)  # fmt: skip
        T_odo += o
        T_ref += r
        units += [f"unit_{u}"] * len(o)
    wl = WheelLegs(T_odo, T_ref)
    units = np.array(units)
    cal = fit_wheel_correction(wl, None, units, track_width=B)
    inf = wheel_inference(wl, cal, units).set_index("parameter")
    truth = np.array([TRUTH[p] for p in PARAMETERS])
    est = inf["estimate"].to_numpy()
    t1 = stats.t.ppf(0.975, G - 1)
    # the legs as if independent (the ordinary least-squares covariance s²(JᵀJ)⁻¹): what clustering is for
    from jou_lib.studies.wheel_choice import _whitened

    r, Jw = _whitened(wl, cal)
    X, rr = Jw.reshape(-1, 3), r.ravel()
    se_iid = np.sqrt(np.diag(np.linalg.inv(X.T @ X)) * (rr @ rr) / (len(rr) - 3))
    out = {"independent legs, normal": np.abs(est - truth) <= 1.96 * se_iid}
    for name, se, q in (("CR1, t(G-1)", inf["se_cr1"].to_numpy(), t1),
                        ("CR2, Bell-McCaffrey", inf["se_cr2"].to_numpy(), stats.t.ppf(0.975, inf["dof"].to_numpy())),
                        ("jackknife, t(G-1)", inf["se_jackknife"].to_numpy(), t1)):  # fmt: skip
        out[name] = np.abs(est - truth) <= q * se
    # the interval printed is the CR2 one: the same as its row, from the table itself
    out["printed"] = (inf["lo"].to_numpy() <= truth) & (truth <= inf["hi"].to_numpy())
    return out


def coverage(G: int, seeds: int, first_seed: int = 0, spread: dict = SPREAD) -> dict:
    """The share of ``seeds`` draws of G units whose intervals hold the truth: kind → (3,) rates."""
    hits: dict = {}
    for s in range(first_seed, first_seed + seeds):
        for k, v in one_seed(s, G, spread).items():
            hits.setdefault(k, []).append(v)
    return {k: np.mean(v, axis=0) for k, v in hits.items()}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=400)
    ap.add_argument("--units", type=int, nargs="+", default=[4, 6, 10, 30])
    args = ap.parse_args(argv)
    mc = 100 * math.sqrt(0.95 * 0.05 / args.seeds)
    print(f"coverage of the 95 % intervals of (scale, heading drift, heading scale), {args.seeds} seeds per row "
          f"(Monte Carlo SE of a 95 % rate: {mc:.1f} points); κ spread {SPREAD['kappa_sd'] * 1e3:g} mrad/m and body yaw "
          f"{SPREAD['yaw_sd'] * 1e3:g} mrad between units")
    print(f"{'units':>5}  {'interval':<25} {'scale':>7} {'κ':>7} {'ψ':>7}")
    for G in args.units:
        for kind, rate in coverage(G, args.seeds).items():
            if kind == "printed":
                continue
            print(f"{G:>5}  {kind:<25} " + " ".join(f"{100 * r:6.1f}%" for r in rate))


if __name__ == "__main__":
    main()
