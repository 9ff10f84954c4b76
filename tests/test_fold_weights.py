"""A held-out fold of ``jou calibrate``'s wheel-model choice learns nothing from its held-out legs
(issue 29, point 3): its weights are the training legs' residual covariance at their own fit, and the
pooled estimate (which the held-out legs enter) is only where Gauss–Newton starts. The oracle: the
held-out legs changed — the pooled start moves — and the fold's weights, fits and their scores on the
training legs do not."""

from __future__ import annotations

import numpy as np

from _bench import load_benchmark

from jou_lib.core.geometry import se2
from jou_lib.models.kinematics import PARAMETERS, WheelLegs
from jou_lib.studies.wheel_choice import WITHOUT_DRIFT, fold_fits, starts


def test_a_folds_weights_and_fits_do_not_see_its_held_out_legs():
    bench = load_benchmark("coverage_calibrate")
    rng = np.random.default_rng(4)
    T_odo, T_ref, units = [], [], []
    for u in range(5):
        o, r = bench._legs_of_unit(rng, 0.02 + 0.005 * u, 0.01 * (u - 2))
        T_odo += o
        T_ref += r
        units += [f"u{u}"] * len(o)
    units = np.array(units)
    test, train = np.flatnonzero(units == "u0"), np.flatnonzero(units != "u0")
    bent = [se2(0.01, 0.005, 0.01) @ R if u == "u0" else R for R, u in zip(T_ref, units)]  # the held-out legs: 1 cm, 10 mrad off
    candidates = {"sigma_psi": WITHOUT_DRIFT, "sigma_kappa_psi": PARAMETERS}
    out = []
    for refs in (T_ref, bent):
        wl = WheelLegs(T_odo, refs)
        start = {n: c.correction for n, c in starts(wl, units, candidates, bench.B).items()}
        out.append((start, fold_fits(wl, units, train, test, candidates, start, bench.B)))
    (s0, a), (s1, b) = out
    assert abs(s0["sigma_kappa_psi"].heading_per_m - s1["sigma_kappa_psi"].heading_per_m) > 1e-3  # the start moved
    for name in candidates:
        np.testing.assert_allclose(a[name]["q_per_m"], b[name]["q_per_m"], rtol=1e-7, atol=1e-15)
        ca, cb = a[name]["correction"], b[name]["correction"]
        np.testing.assert_allclose([ca.scale, ca.heading_per_m, ca.heading_scale], [cb.scale, cb.heading_per_m, cb.heading_scale],
                                   rtol=0, atol=1e-9)  # fmt: skip
