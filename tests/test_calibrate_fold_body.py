"""``jou calibrate``'s held-out test with ``body_in_base: auto``: a held-out bag's reference motion is
expressed with the body in base_link its fold's **training** bags give, not with the one pooled over
every bag of the session (which the held-out bag helped to fix).

The oracle is the synthetic robot's truth (tests/synth_robot.py): the tracked body of bag k sits at
``B_k`` in base_link (bag 0's turned by 3° against the others'), the reference measures ``W T_base B_k``
without jitter, so under an assumed body ``b`` the reference's base frame is ``T_base B_k b⁻¹`` and a
leg's error is, in closed form, ``p(T_L'⁻¹ T_O)`` with ``T_L' = (B_k b⁻¹)⁻¹ T_L (B_k b⁻¹)`` from the
true base motion ``T_L`` and the true odometry motion ``T_O`` of the plan.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).parent))

import synth_robot as sr  # noqa: E402

from jou_lib.core.geometry import p, se2, se2_inv  # noqa: E402

B = 0.30  # m, the nominal track width
WHEELS = (0.992, 1.006, 1.05, B)
BODY = (0.04, -0.02, 0.3)
TURNED = (0.04, -0.02, 0.3 + math.radians(3.0))  # bag 0's marker body, turned by 3 degrees


def _drive(k: int) -> sr.Drive:
    """Straight runs both ways, circles both ways, a turn on the spot (what fixes x, y and the yaw)."""
    v = 0.25 + 0.05 * (k % 3)
    return sr.Drive(((0.0, 0.0, 2.0), (v, 0.0, 2.0 / v), (0.0, 0.0, 1.0), (-v, 0.0, 2.0 / v), (0.0, 0.0, 1.0),
                     (v, v / 0.5, 2 * math.pi * 0.5 / v), (0.0, 0.0, 1.0), (v, -v / 0.8, 2 * math.pi * 0.8 / v),
                     (0.0, 0.0, 1.0), (0.0, 0.8, 4.0), (0.0, 0.0, 2.0)))  # fmt: skip


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fold_body")
    folder = tmp / "day"
    folder.mkdir()
    recs = {}
    for k in range(4):
        rec = sr.record(_drive(k), wheels=WHEELS, body=TURNED if k == 0 else BODY, ref_epoch_ns=sr.T0 + 250_000_000, seed=k)
        recs[f"run_{k}.bag"] = rec
        rec.write(folder / f"run_{k}.bag")
    return tmp, folder, recs


def _setup(tmp: Path, body) -> Path:
    s = sr.pose_setup(body_in_base=body, clock_offset=-0.25, clock_rate=1.0)
    s["name"] = "fold-body"
    s["groups"] = {"by": "measured", "vx_edges": [-0.5, -0.1, 0.1, 0.5], "vtheta_edges": [-1.0, -0.2, 0.2, 1.0]}
    path = tmp / f"setup_{'auto' if body == 'auto' else 'stated'}.yaml"
    path.write_text(yaml.safe_dump(s, sort_keys=False))
    return path


def _study(setup: Path, inputs, unit: str = "bag"):
    from jou_lib.io.setup import as_setup
    from jou_lib.pipeline.calibration_legs import calibration_inputs, calibration_legs
    from jou_lib.studies.calibration import calibration_study

    cl = calibration_legs(calibration_inputs(as_setup(setup), inputs), jobs=1)
    return calibration_study(cl, unit=unit, track_width=B, n_boot=0, jobs=1)


def _closed_form(rec: sr.Recording, t0_ns: int, t1_ns: int, b) -> np.ndarray:
    """A leg's error (4.54) of the nominal odometry against the reference's base frame under body ``b``."""
    a, z = (t0_ns - sr.T0) / sr.NS, (t1_ns - sr.T0) / sr.NS
    A, O = rec._at(rec.base, np.array([a, z])), rec._at(rec.odo, np.array([a, z]))
    T_L, T_O = se2_inv(se2(*A[0])) @ se2(*A[1]), se2_inv(se2(*O[0])) @ se2(*O[1])
    M = se2(*rec.body) @ se2_inv(se2(*b))  # the assumed base frame in the true one
    return p(se2_inv(se2_inv(M) @ T_L @ M) @ T_O)


@pytest.fixture(scope="module")
def auto(bags):
    tmp, folder, _ = bags
    return _study(_setup(tmp, "auto"), [folder])


def test_each_fold_takes_its_body_from_its_training_bags(auto):
    res = auto
    bodies = res.bodies.set_index("fold")
    assert len(bodies) == 4 and (bodies["source"] == "training units").all() and (bodies["training_bags"] == 3).all()
    assert (bodies["from_heldout"] == "").all()
    pooled = res.cl.bags["body_yaw"].to_numpy()
    assert np.ptp(pooled) == 0.0  # one body for the session, pooled over its four bags
    # bag 0 held out: the three others share the true BODY; pooled over all four, bag 0's 3 degrees pull it
    f0 = bodies[bodies["bags"] == "run_0.bag"].iloc[0]
    assert abs(f0["yaw"] - BODY[2]) < math.radians(0.05) and abs(f0["x"] - BODY[0]) < 2e-3 and abs(f0["y"] - BODY[1]) < 2e-3
    assert f0["pooled_yaw"] - BODY[2] > math.radians(0.4)  # what the held-out bag did to the pooled body
    for r in bodies[bodies["bags"] != "run_0.bag"].itertuples():  # bag 0 among the training bags: pulled towards it
        assert 0.2 < (r.yaw - BODY[2]) / math.radians(3.0) < 0.5


def test_the_held_out_errors_are_the_closed_form_under_the_training_body(auto, bags):
    _, _, recs = bags
    res = auto
    fold_body = {r.bags: (r.x, r.y, r.yaw) for r in res.bodies.itertuples()}
    pooled = tuple(res.cl.bags[["body_x", "body_y", "body_yaw"]].iloc[0])
    legs = res.cl.legs.set_index(["bag", "leg"])
    dev, dev_pooled = [], []
    for h in res.heldout.itertuples():
        leg = legs.loc[(h.bag, h.leg)]
        got = np.array([h.before_x, h.before_y, h.before_theta])
        dev.append(got - _closed_form(recs[h.bag], int(leg.t_start_ns), int(leg.t_end_ns), fold_body[h.bag]))
        dev_pooled.append(got - _closed_form(recs[h.bag], int(leg.t_start_ns), int(leg.t_end_ns), pooled))
    dev, dev_pooled = np.array(dev), np.array(dev_pooled)
    assert len(dev) >= 40
    assert np.max(np.abs(dev[:, :2])) < 3e-4 and np.max(np.abs(dev[:, 2])) < 1e-4
    # the pooled body, which bag 0 helped to fix, is not the frame of the held-out legs
    zero = res.heldout["bag"].to_numpy() == "run_0.bag"
    assert np.max(np.abs(dev_pooled[zero, :2])) > 2e-3


def test_the_report_says_where_the_held_out_bodies_come_from(auto):
    text = " ".join(auto.notes + auto.limitations)
    assert "held-out body offsets: for the held-out legs of run_0.bag, run_1.bag, run_2.bag, run_3.bag the body (auto) is " \
           "re-estimated in each fold from the training bags alone" in text
    assert "fitted on the held-out" not in text


def test_a_stated_body_is_the_setups_and_said_so(bags):
    tmp, folder, _ = bags
    res = _study(_setup(tmp, list(BODY)), [folder])
    assert (res.bodies["source"] == "setup").all()
    line = next(x for x in res.notes + res.limitations if x.startswith("held-out body offsets"))
    assert "is the setup's body_in_base, fixed (not estimated on the held-out bag" in line


def test_a_body_no_training_bag_shares_is_the_held_out_bags_own_and_said_so(bags):
    tmp, folder, _ = bags
    res = _study(_setup(tmp, "auto"), sorted(folder.glob("*.bag")))  # each bag a session of its own: its own body
    assert (res.bodies["source"] == "held-out unit").all() and (res.bodies["from_heldout"] == "x, y, yaw").all()
    line = next(x for x in res.limitations if x.startswith("held-out body offsets"))
    assert "fitted on the held-out bag itself: the body of run_0.bag, run_1.bag, run_2.bag, run_3.bag " \
           "(no training bag shares this body)" in line


def test_calibration_yaml_and_the_page_say_it(bags):
    from jou_lib.workflows.calibrate import calibrate

    tmp, folder, _ = bags
    out = tmp / "out"
    calibrate(_setup(tmp, "auto"), [folder], out, jobs=1, n_boot=0, figures=False)
    doc = yaml.safe_load((out / "calibration.yaml").read_text())
    held = doc["heldout"]["body_in_base"]
    assert held["sources"] == ["training units"] and "re-estimated in each fold from the training bags alone" in held["note"]
    assert "Held-out body offsets: for the held-out legs of run_0.bag" in (out / "index.html").read_text()


def test_a_component_the_training_bags_cannot_fix_is_the_pooled_one_and_said_so(tmp_path):
    """One bag turns (it fixes the body's x and y), three drive straight (they fix the yaw only): with the
    turning bag held out, its fold's x and y are those every bag together gave — named as fitted on it."""
    from jou_lib.io.setup import as_setup
    from jou_lib.pipeline.calibration_legs import calibration_inputs, calibration_legs, heldout_body_frames
    from jou_lib.pipeline.pose_tracks import body_frame_change
    from jou_lib.studies.fold_bodies import body_line

    folder = tmp_path / "day"
    folder.mkdir()
    sr.record(_drive(0), wheels=WHEELS, body=BODY, ref_epoch_ns=sr.T0 + 250_000_000, seed=0).write(folder / "run_0.bag")
    for k in range(1, 4):
        sr.record(sr.straight_run(0.25, 2.0), wheels=WHEELS, body=BODY, ref_epoch_ns=sr.T0 + 250_000_000,
                  seed=k).write(folder / f"straight_{k}.bag")  # fmt: skip
    cl = calibration_legs(calibration_inputs(as_setup(_setup(tmp_path, "auto")), [folder]), jobs=1)
    held = cl.legs["bag"].to_numpy() == "run_0.bag"
    T_ref, bodies = heldout_body_frames(cl, held)
    (r,) = bodies.itertuples()
    assert r.source == "training units" and r.training_bags == 3 and r.from_heldout == "x, y"
    assert (r.x, r.y) == (r.pooled_x, r.pooled_y) and abs(r.yaw - BODY[2]) < math.radians(0.1)
    D = body_frame_change((r.pooled_x, r.pooled_y, r.pooled_yaw), (r.x, r.y, r.yaw))
    np.testing.assert_allclose(T_ref, se2_inv(D) @ cl.T_ref @ D, atol=1e-12)  # every bag of the session: one frame change
    assert "fitted on the held-out bag itself: the body x, y of run_0.bag (the training bags' motion does not fix x and y)" \
        in body_line(bodies.assign(fold=0), "bag")


def test_the_report_says_the_held_out_clock_offsets_are_the_units_own():
    """Issue: the report says which offsets were fitted on the held-out unit itself: with clock_offset: auto,
    every bag's (its stamps can be aligned with nothing else); none when the offsets are the setup's."""
    import pandas as pd

    from jou_lib.studies.fold_bodies import clock_line

    bags = pd.DataFrame({"bag": ["a.bag", "b.bag", "c.bag"], "clock": ["auto", "auto", "setup"]})
    line = clock_line(bags, "bag")
    assert line.startswith("held-out clock offsets: fitted on each held-out bag's own motion") and "a.bag, b.bag" in line
    assert "c.bag" not in line
    assert clock_line(bags.assign(clock="setup"), "bag") is None
