"""The calibrate report at a lab's batch (issue 29, point 7): one sentence about the odometry said once
with the sessions it applies to, per-unit axes that carry no per-unit tick labels past 20 units, per-bag
detail folded in HTML <details>, the pasted numbers at 6 significant digits."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np


def test_one_odometry_sentence_for_sixty_sessions():
    from jou_lib.plotting.calibration import _odometry_notes

    why = "/wheel/odom (topics.odom_raw): the wheels"
    odo = {f"s{k:02d}": SimpleNamespace(why=why) for k in range(60)}
    html = _odometry_notes(SimpleNamespace(cl=SimpleNamespace(odometry=odo)))
    assert html.count("Odometry calibrated") == 1 and "all 60 sessions" in html
    assert html.count(why.split(":")[0]) == 1 and "<details>" in html and "s59" in html
    # two sentences: each once, with its sessions
    odo["s00"] = SimpleNamespace(why="/odom (topics.odom_filtered): fused")
    html = _odometry_notes(SimpleNamespace(cl=SimpleNamespace(odometry=odo)))
    assert html.count("Odometry calibrated") == 2 and "59 sessions" in html and "(s00)" in html


def test_per_unit_axes_carry_no_tick_labels_at_a_hundred_units():
    from jou_lib.plotting.calibration import MAX_TICKS, _figure, _unit_axis

    for n, labelled in ((MAX_TICKS, True), (120, False)):
        ax = _figure(4, 2).subplots()
        colours = _unit_axis(ax, [f"bag_{k}" for k in range(n)], [f"s{k // 30}" for k in range(n)])
        ticks = [t.get_text() for t in ax.get_xticklabels()]
        assert any(t.startswith("bag_") for t in ticks) == labelled
        assert len(set(colours)) == len({f"s{k // 30}" for k in range(n)})  # one colour per session
        if not labelled:
            assert "held-out unit (1 … 120, colour: session)" == ax.get_xlabel()


def test_the_calibration_numbers_are_written_to_six_significant_digits():
    from jou_lib.workflows.calibrate import _f

    assert _f(1.0489452990204591) == 1.04895 and _f(-0.0231234567) == -0.0231235 and _f(np.nan) is None
    assert len(repr(_f(0.123456789)).replace("0.", "")) == 6


def test_calibration_yaml_holds_each_odometry_sentence_once():
    from jou_lib.workflows.calibrate import odometry_notes

    odo = {f"s{k:02d}": SimpleNamespace(why="the wheels") for k in range(60)}
    odo["s07"] = SimpleNamespace(why="fused")
    notes = odometry_notes(SimpleNamespace(cl=SimpleNamespace(odometry=odo)))
    assert [w for w, _ in notes] == ["the wheels", "fused"] and len(notes[0][1]) == 59 and notes[1][1] == ["s07"]
