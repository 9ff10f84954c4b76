"""Simulator of experiment 3, the odometry uncertainty (thesis §6.4, method §4.6.1).

The robot drives 3 m forward at ``(vx, vθ) = (+0.5, vθ)`` and 3 m back at ``(−0.5, −vθ)``
(it retraces its arc), loop after loop, for the five trajectories vθ ∈ {0, +0.1, −0.1, +0.2,
−0.2} rad/s. Before the first start and after each stop the Leica measures the triplet of
retroreflectors on the side facing it. The simulator draws, per leg, the error ``e`` of the
EKF odometry *as the thesis measures it* (eqs. 4.47–4.54) from a known ground truth and builds
the bags so that the thesis's extraction recovers exactly that ``e`` up to the Leica's noise:

1. the true robot motion of a leg is a circular arc with an acceleration-limited trapezoidal
   speed profile and a small left steering bias (:data:`STEERING_BIAS_RAD_S`); the true pose
   is not reset between legs (the Leica sees the drifting "sawtooth" path);
2. the reference poses ``T_LO``, ``T_LF`` come from the noise-free triplets through
   :func:`~jou_lib.core.geometry.pose_from_triplet` (4.47–4.50), ``T_L = T_LO⁻¹ T_LF`` (4.51);
3. the filtered odometry's end pose (reset at the leg start) is ``T_O = T_L · se2(e)``, so that
   ``p(T_L⁻¹ T_O) = e`` (4.54); its path bends smoothly from the true relative motion ``A(s)``
   to that end pose, ``F(s) = A(s) · se2(w(s) c)`` with ``c = p(A(1)⁻¹ T_O)`` and
   ``w(s) = 3s² − 2s³`` over the driven fraction s;
4. the raw encoder odometry is ``F(s) · se2([s δx, s² δy, s δθ])`` with its own encoder error
   δ when the IMU works, and exactly the filtered odometry when the IMU is not initialised;
5. the measured triplets add the Leica's noise, σ = (14 µm + 6 µm/m · range) / 2 per
   coordinate (§3.2.2, the ± read as 2σ).

The triplet frame is reflector 3's position with the robot's heading; it is not the centre of
rotation, so ``T_O`` differs from the true base motion by the lever-arm effect the thesis's
method contains. That is deliberate: the ground truth is the error as the thesis measures it.

**Physics mode** (``physics=PhysicsParams(...)``, :mod:`jou_lib.models.physical`): instead of drawing e,
the filtered odometry is *generated* from physical parameters — a distance scale error, a heading
drift per metre, white noise per metre compounded step by step (300 steps per leg) along the path —
and the robot turns ``turn_bias`` rad/m left of the command; the facing triplet is shifted rigidly
so that reflector 3 sits at the parameters' lever arm. The error e of truth_legs.csv is then what
the thesis's method measures of that odometry (noise-free triplets). The Leica also measures the
facing triplet while the robot drives, at the odometry samples where the leg's driven distance
first reaches each of ``checkpoints`` (default 1 m and 2 m), on the separate topic
:data:`TOPIC_LEICA_INTERMEDIATE` (same type as ``/leica/reflectors``; an idealised tracker that
measures the three reflectors at one instant), so the leg extraction is unchanged; their errors are
in ``truth_checkpoints.csv``. The IMU is always initialised in physics mode.

**IMU outage within a bag** (``imu_outage=ImuOutage(kind, at_leg)``): in every bag driven with
the IMU initialised, the IMU is out for part of the bag — from the bag start until it starts late
(``'late_start'``) or from a failure until the bag end (``'failure'``); the change happens
``at_leg`` legs into the bag (leg k, 0-based, after the fraction f of its distance: ``at_leg = k +
f``). While it is out, robot_pose_ekf passes the encoder odometry through: the filtered
odometry's *increments* are the raw odometry's, so a leg wholly inside the outage has filtered =
raw (reset at the leg start) to float noise, the signature of the §7 rule; no ``/imu/data``
message is written then. A leg that straddles the change is partly fused, partly raw.
``truth_legs.csv`` then records the error e the thesis's method measures of the filtered odometry
actually written, and an extra column ``imu_fraction`` (the fraction of the leg's distance driven
with the IMU working); its ``imu_ok`` is true only for a leg with the IMU working all the way.

Modules: :mod:`.parameters` (the experiment's constants, the Leica's noise, :class:`ImuOutage`),
:mod:`.plan` (trajectories, segments and bags from a truth, and its checks), :mod:`.draw` (the legs'
errors), :mod:`.motion` (one bag's timeline and poses), :mod:`.tables` (one bag's topics as tables)
and :mod:`.simulator` (:func:`simulate_uncertainty`). Each name is imported from its module when
first used (:mod:`jou_lib.lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ...lazy import lazy_namespace

if TYPE_CHECKING:  # for type checkers and editors; at run time each name is imported when first used
    from .simulator import SimulationResult, simulate_uncertainty
    from .parameters import (
        PUBLISHED_STATISTICS, TRUTH_LEGS_COLUMNS, ACCEL_M_S2, STANDSTILL_S, LEICA_DELAY_S, STEERING_BIAS_RAD_S,
        LEICA_DISTANCE_M, LEICA_HEIGHT_M, GUIDANCE_HZ, OUTLIER_SIGMAS, MODEL_LOOPS, MODEL_TRAJECTORIES,
        MAX_LOOPS_PER_BAG, MAX_LOOPS, MAX_RECORDING_H, MAX_LEG_S, MAX_TRUTH_POSITION_ERROR_PER_M,
        MAX_TRUTH_HEADING_ERROR_RAD, T_L_V, leica_sigma, TOPIC_LEICA_INTERMEDIATE, CHECKPOINTS_M, PHYSICS_STEPS,
        TRUTH_CHECKPOINT_COLUMNS, IMU_OUTAGE_KINDS, ImuOutage
    )

_EXPORTS = {
    "SimulationResult": ".simulator",
    "simulate_uncertainty": ".simulator",
    "PUBLISHED_STATISTICS": ".parameters",
    "TRUTH_LEGS_COLUMNS": ".parameters",
    "ACCEL_M_S2": ".parameters",
    "STANDSTILL_S": ".parameters",
    "LEICA_DELAY_S": ".parameters",
    "STEERING_BIAS_RAD_S": ".parameters",
    "LEICA_DISTANCE_M": ".parameters",
    "LEICA_HEIGHT_M": ".parameters",
    "GUIDANCE_HZ": ".parameters",
    "OUTLIER_SIGMAS": ".parameters",
    "MODEL_LOOPS": ".parameters",
    "MODEL_TRAJECTORIES": ".parameters",
    "MAX_LOOPS_PER_BAG": ".parameters",
    "MAX_LOOPS": ".parameters",
    "MAX_RECORDING_H": ".parameters",
    "MAX_LEG_S": ".parameters",
    "MAX_TRUTH_POSITION_ERROR_PER_M": ".parameters",
    "MAX_TRUTH_HEADING_ERROR_RAD": ".parameters",
    "T_L_V": ".parameters",
    "leica_sigma": ".parameters",
    "TOPIC_LEICA_INTERMEDIATE": ".parameters",
    "CHECKPOINTS_M": ".parameters",
    "PHYSICS_STEPS": ".parameters",
    "TRUTH_CHECKPOINT_COLUMNS": ".parameters",
    "IMU_OUTAGE_KINDS": ".parameters",
    "ImuOutage": ".parameters",
    "_Bag": ".motion",  # not public; importable from here as before the split
    "_Legs": ".draw",  # not public; importable from here as before the split
    "_draw_segment": ".draw",  # not public; importable from here as before the split
    "_Segment": ".plan",  # not public; importable from here as before the split
    "_direction_from_group": ".plan",  # not public; importable from here as before the split
    "_plan_from_stats": ".plan",  # not public; importable from here as before the split
}
__getattr__, __dir__ = lazy_namespace(__name__, _EXPORTS)

__all__ = [
    "SimulationResult",
    "simulate_uncertainty",
    "PUBLISHED_STATISTICS",
    "TRUTH_LEGS_COLUMNS",
    "ACCEL_M_S2",
    "STANDSTILL_S",
    "LEICA_DELAY_S",
    "STEERING_BIAS_RAD_S",
    "LEICA_DISTANCE_M",
    "LEICA_HEIGHT_M",
    "GUIDANCE_HZ",
    "OUTLIER_SIGMAS",
    "MODEL_LOOPS",
    "MODEL_TRAJECTORIES",
    "MAX_LOOPS_PER_BAG",
    "MAX_LOOPS",
    "MAX_RECORDING_H",
    "MAX_LEG_S",
    "MAX_TRUTH_POSITION_ERROR_PER_M",
    "MAX_TRUTH_HEADING_ERROR_RAD",
    "T_L_V",
    "leica_sigma",
    "TOPIC_LEICA_INTERMEDIATE",
    "CHECKPOINTS_M",
    "PHYSICS_STEPS",
    "TRUTH_CHECKPOINT_COLUMNS",
    "IMU_OUTAGE_KINDS",
    "ImuOutage",
]
