"""The physics simulator's path integration (jou_lib.models.physical.odometry_paths) is the textbook
step-by-step product, bit for bit, and one call over many groups (``blocks``) draws and integrates
as one call per group would."""

from __future__ import annotations

import numpy as np
import pytest

from _bench import load_benchmark
from jou_lib.core.geometry import p, se2, se2_inv
from jou_lib.models.physical import PhysicsParams, odometry_paths, side_of_group, simulate_leg_errors

PARAMS = PhysicsParams(scale=0.004, drift=-0.003, turn_bias=0.01, r_x=1e-6, r_y=4e-6, r_theta=1e-5)
GROUPS = [(0.5, 0.0, 5), (-0.5, 0.0, 3), (0.5, 0.2, 4), (-0.5, -0.1, 6), (0.5, -0.2, 1)]


@pytest.mark.parametrize("vx, vtheta", [(0.5, 0.0), (-0.5, 0.0), (0.5, 0.2), (-0.5, -0.1)])
def test_the_paths_are_the_step_by_step_products_bit_for_bit(vx, vtheta):
    # the definition, per step A ← A·arc(κ, ±Δ), T ← T·arc(κ_o, ±(1 + ε)Δ)·se2(n) with n ~ N(0, QΔ), by compose
    definition = load_benchmark("bench_physics_paths").definition
    want = definition(PARAMS, np.full(6, vx), np.full(6, vtheta), 3.0, np.random.default_rng(2), 40)
    got = odometry_paths(PARAMS, np.full(6, vx), np.full(6, vtheta), 3.0, np.random.default_rng(2), 40)
    for g, w in zip(got, want):
        assert g.shape == w.shape == (6, 41, 3, 3)
        assert g.tobytes() == w.tobytes()


def _legs():
    vx = np.repeat([g[0] for g in GROUPS], [g[2] for g in GROUPS])
    vtheta = np.repeat([g[1] for g in GROUPS], [g[2] for g in GROUPS])
    side = np.repeat([side_of_group(g[0], g[1]) for g in GROUPS], [g[2] for g in GROUPS])
    return vx, vtheta, side, [g[2] for g in GROUPS]


def test_blocks_of_legs_are_drawn_as_one_call_per_block():
    vx, vtheta, side, sizes = _legs()
    r1, r2 = np.random.default_rng(7), np.random.default_rng(7)
    one = [simulate_leg_errors(PARAMS, np.full(n, a), np.full(n, b), 3.0, side_of_group(a, b), r1, checkpoints=(1 / 3,), n_steps=30)
           for a, b, n in GROUPS]  # fmt: skip
    e, at = simulate_leg_errors(PARAMS, vx, vtheta, 3.0, side, r2, checkpoints=(1 / 3,), n_steps=30, blocks=sizes)
    assert np.concatenate([o[0] for o in one]).tobytes() == e.tobytes()
    assert np.concatenate([o[1] for o in one]).tobytes() == at.tobytes()
    assert r1.standard_normal() == r2.standard_normal()  # the generators are left in one state
    r1, r2 = np.random.default_rng(8), np.random.default_rng(8)
    paths = [odometry_paths(PARAMS, np.full(n, a), np.full(n, b), 2.0, r1, 20) for a, b, n in GROUPS]
    A, T = odometry_paths(PARAMS, vx, vtheta, 2.0, r2, 20, blocks=sizes)
    assert np.concatenate([q[0] for q in paths]).tobytes() == A.tobytes()
    assert np.concatenate([q[1] for q in paths]).tobytes() == T.tobytes()
    # without blocks the legs' noise is one draw: other numbers, the same law
    e1, _ = simulate_leg_errors(PARAMS, vx, vtheta, 3.0, side, np.random.default_rng(7), n_steps=30)
    assert e1.shape == e.shape and e1.tobytes() != e.tobytes()


def test_the_errors_are_the_reference_against_the_odometry():
    vx, vtheta, side, sizes = _legs()
    params = PhysicsParams(scale=0.004, drift=-0.003, turn_bias=0.01)  # no readout noise: e is p(T_L⁻¹ T_O)
    e, _ = simulate_leg_errors(params, vx, vtheta, 3.0, side, np.random.default_rng(5), n_steps=30)
    A, T = odometry_paths(params, vx, vtheta, 3.0, np.random.default_rng(5), 30)
    lev = np.array([params.lever(s) for s in side])
    G = se2(lev[:, 0], lev[:, 1], 0.0)
    want = p(se2_inv(G) @ np.linalg.inv(A[:, -1]) @ G @ T[:, -1])
    np.testing.assert_allclose(e, want, rtol=0, atol=1e-12)


def test_blocks_that_do_not_add_up_are_refused():
    vx, vtheta, side, sizes = _legs()
    with pytest.raises(ValueError, match="blocks"):
        odometry_paths(PARAMS, vx, vtheta, 3.0, np.random.default_rng(0), 10, blocks=sizes[:-1])
