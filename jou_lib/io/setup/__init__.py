"""Setup files: one recording setup — which topics play which role, what the reference is, how a
recording is cut into legs and how legs are grouped (SPEC §5).

The thesis's Jackal is one setup, ``data/setups/jackal_thesis.yaml``, and the default: every
function that reads or simulates bags takes a :class:`Setup` (or the path of a setup file) and uses
the default when given none. A setup is data passed in; nothing in jou_lib reads topic names or a
reflector layout from a module constant.

Keys (SPEC §5; the jou additions are marked):

``name``
    a label.
``topics``
    role → topic. Roles: ``odom_filtered`` (the odometry under test, required), ``odom_raw`` (the
    raw encoder odometry; without it the IMU-state rule of §7 cannot be applied and every leg
    counts as IMU-initialised), ``imu``, ``cmd_vel`` (needed for ``groups.by: command``), and the
    jou additions ``vive`` (an HTC Vive tracker's pose, geometry_msgs/PoseStamped, experiment 2)
    and ``guidance`` (the guidance tool's estimated reflectors, geometry_msgs/PoseArray).
``reference``
    ``kind: triplets`` — reflector positions measured at stops (§4.6.1): ``topic`` (a
    geometry_msgs/PoseArray of the facing triplet's three reflectors), ``reflectors`` (side →
    three ``[x, y, z]`` in base_link, m: front, rear, position reflector; the vector from the
    second to the first gives the heading, the third the position, eqs. 4.47–4.50) and the jou
    addition ``layout_tolerance`` (m, default 0.005: a measured triplet whose pairwise distances
    differ from the layout's by more than this is not the facing triplet, and its legs are
    skipped). ``kind: pose`` — a trajectory: ``topic`` (geometry_msgs/PoseStamped,
    nav_msgs/Odometry or geometry_msgs/TransformStamped) or ``file`` (a TUM file; a relative path
    is taken from the bag's folder, ``{stem}`` is replaced by the bag's file stem),
    ``body_in_base`` (``[x, y, yaw]``, m, m, rad: the tracked body's pose in base_link, default
    0; or ``auto``: estimated per bag from the motion, :mod:`jou_lib.pipeline.body_offset`, and
    reported with its precision; a component the bag's motion cannot determine is said, set to 0,
    and the legs whose error would depend on it are skipped), ``clock_offset`` (s added to the
    reference's stamps to put them on the odometry's clock, or ``auto``: estimated from the motion,
    :func:`jou_lib.pipeline.clock.estimate_clock`, and reported; default 0), ``clock_search`` (s,
    default 5: ``auto`` searches this far either side of 0, or of the coarse offset from the
    motions' onsets where the two clocks share no epoch) and ``clock_rate`` (the reference's clock
    rate relative to the odometry's, default 1, within 1 ± 0.2; or ``auto``: a linear clock, offset
    and rate, fitted and reported in ppm; needs ``clock_offset: auto``). With a stated rate the
    offset applies at the reference's first stamp: ``t_odo = t_ref + offset + (1/rate − 1)(t_ref − t_first)``;
    with ``auto`` and a given rate, a drift of the offset along the run beyond its precision is an error.
    ``kind: position`` — a point without orientation (jou addition, :class:`PositionReference`): an
    RTK-GNSS antenna or a prism. ``topic`` (sensor_msgs/NavSatFix, nmea_msgs/Sentence with GGA
    sentences, or geometry_msgs/PointStamped) or ``file`` (a TUM file; its orientations are ignored);
    ``point_in_base`` (``[x, y]``, m, the antenna or prism in base_link, default 0; or ``auto``:
    estimated per bag from the track against the odometry, a component the motion does not fix is
    said and set to 0); ``clock_offset``, ``clock_search``, ``clock_rate`` as for a pose (aligned on
    the speed alone); ``fix`` (``rtk_fixed``, the default, or ``float``: which NMEA GGA fix qualities
    are kept); ``max_sigma`` (m: fixes whose stated horizontal 1σ is larger are dropped; NavSatFix with
    a covariance); ``origin`` (``[lat, lon, h]``, deg, deg, m: the tangent plane's origin; default each
    bag's first fix); ``heading_window`` (m of path either side of a sample over which the heading
    is reconstructed, default half of ``legs.length``). Latitude and longitude go to a local
    east-north-up plane (:mod:`jou_lib.core.geodesy`). The heading of base_link is not measured:
    it is the odometry's heading rotated by the best fit of the odometry's track of the point onto
    the reference's over the window (:mod:`jou_lib.pipeline.track`), with its precision from the
    position noise; a leg's heading error is reported only where that precision is within the
    limits, else left empty and said.
``legs``
    ``split: events`` — a leg runs from one reference message to the next (triplets);
    ``split: distance`` — consecutive, non-overlapping legs, each ending at the first reference
    sample where the reference's path length since the leg start reaches ``length``. ``length``
    (m) is d0 of the model in both cases. jou addition: ``min_step`` (m, default 0): the path
    length is accumulated over displacements of at least this much, so a noisy reference
    standing still does not count its noise as distance.
``groups``
    ``by: command`` — the leg's median cmd_vel, rounded (the thesis); ``by: measured`` — bins of
    the leg's mean vx (signed path length / duration) and vθ (heading change / duration) with the
    edges ``vx_edges`` and ``vtheta_edges``; the leg's vx, vtheta in LEGS.csv are then the bin
    centres. Legs outside the bins, or in a vx bin that contains vx = 0 inside it (neither forward
    nor backward: the two directions are fitted apart), are skipped and reported.
``vive`` (jou addition)
    ``tracker_in_base: [x, y, z, roll, pitch, yaw]`` (m, rad): the Vive tracker's mount.
``session`` (what several bags share)
    A session is a set of runs that share what ``auto`` estimates of a pose reference — the tracked
    body's pose in base_link (``body_in_base: auto``: the marker body does not move on the robot
    within a session) and the reference's clock rate (``clock_rate: auto``: a crystal's rate); each
    bag keeps its own clock offset. ``by`` (default ``input``): a folder or a baglist given is one
    session, a bag given alone its own; ``bag``: every bag alone (nothing shared); ``pattern``: bags
    whose file names give the same session name by the regular expression ``pattern`` (its first
    group, else the whole match; a bag it does not match is a session of its own); ``all``: every bag
    given is one session (named after the setup; an entry of a sessions list is one, unless its setup
    says ``bag`` or ``pattern``). ``alone``: bag
    file names estimated alone (their own body and rate, said so); ``leave_out``: bag file names
    left out (said so); ``one_clock`` (default false): the reference and the odometry are stamped by
    one clock, so one latency holds for every bag of a session — each bag's offset is estimated alone,
    pooled (needs ``clock_offset: auto`` and ``clock_rate`` 1), and every bag uses the session's.
    Each bag's own estimate is tested against its session's, and a bag that
    disagrees is named with the size of the disagreement (:mod:`jou_lib.pipeline.alignment`).
``wheels`` (jou addition)
    the wheel odometry's nominal kinematics, which ``jou calibrate``'s multipliers refer to:
    ``track`` (m, the distance between the wheels' contact points), optionally ``radii`` ``[left,
    right]`` (m), ``ticks_per_rev`` and ``imported_by`` (``jou import ticks`` or ``jou import
    turtlebot``: the odometry was integrated from wheel ticks by jou, so it can be imported again with
    corrected wheels). ``jou import ticks|turtlebot --setup-out`` writes it.
``kinematics`` (jou addition)
    the robot's kinematics, which ``jou calibrate`` fits (:func:`_kinematics`): ``type``
    ``differential`` (the default when the key is absent), ``skid-steer`` (calibrated as a
    differential drive's effective kinematics) or ``car-like`` (a bicycle model,
    :mod:`jou_lib.models.bicycle`), and for a car ``wheelbase`` (m, required), ``steering_factor``
    (steering-wheel angle per road-wheel angle, > 0; absent: the steering reading is the road-wheel
    angle), ``steering_offset`` (rad of road-wheel angle, default 0: ``δ = steering/factor − offset``),
    ``speed_scale`` (> 0, default 1: the speed reading's multiplier) and ``wheel_radius`` (m, the
    traction wheel's, optional: for the ROS 2 steering controller's radius). ``jou import steering``
    integrates speed and steering with them.

What goes together (:func:`_check_combination`): triplets are measured only at the stops, so their
legs are ``split: events`` and their groups ``by: command`` (a distance split needs the path between
two stops; the mean velocity between two measurements includes the standstills); a pose reference
streams samples, so its legs are ``split: distance`` and it needs a ``legs`` section. Any other
combination is refused naming the key.

Unknown or misspelt keys, wrong types and impossible values are :class:`~jou_lib.errors.JouError`
naming the file and the key (``jackal.yaml: topics.odom_filterd``).

Modules: :mod:`.records` (the records a setup is read into, the roles and sides),
:mod:`.fields` (one value read, its error naming file and key), :mod:`.references` (the reference
kinds read), :mod:`.sections` (the other sections read) and :mod:`.reader` (a whole setup from a
mapping or a file, what goes together checked). Each name is imported from its module when first
used (:mod:`jou_lib.lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ...lazy import lazy_namespace

if TYPE_CHECKING:  # for type checkers and editors; at run time each name is imported when first used
    from .records import (
        DEFAULT_SETUP, ROLES, SIDES, POSE_MSGTYPES, Topics, TripletReference, PoseReference, PositionReference,
        POSITION_MSGTYPES, LegRule, GroupRule, SessionRule, Setup, triplet_indices
    )
    from .reader import load_setup, setup_from_dict, default_setup, as_setup

_EXPORTS = {
    "DEFAULT_SETUP": ".records",
    "ROLES": ".records",
    "SIDES": ".records",
    "POSE_MSGTYPES": ".records",
    "Topics": ".records",
    "TripletReference": ".records",
    "PoseReference": ".records",
    "PositionReference": ".records",
    "POSITION_MSGTYPES": ".records",
    "LegRule": ".records",
    "GroupRule": ".records",
    "SessionRule": ".records",
    "Setup": ".records",
    "triplet_indices": ".records",
    "FIX_CHOICES": ".records",  # not in __all__; importable from here as before the split
    "load_setup": ".reader",
    "setup_from_dict": ".reader",
    "default_setup": ".reader",
    "as_setup": ".reader",
    "MAX_CLOCK_RATE_ERROR": ".references",  # not in __all__; importable from here as before the split
    "MAX_CLOCK_OFFSET_S": ".references",  # not in __all__; importable from here as before the split
    "SESSION_BY": ".sections",  # not in __all__; importable from here as before the split
    "IMPORTERS": ".sections",  # not in __all__; importable from here as before the split
    "KINEMATICS": ".sections",  # not in __all__; importable from here as before the split
}
__getattr__, __dir__ = lazy_namespace(__name__, _EXPORTS)

__all__ = [
    "DEFAULT_SETUP",
    "ROLES",
    "SIDES",
    "POSE_MSGTYPES",
    "Topics",
    "TripletReference",
    "PoseReference",
    "PositionReference",
    "POSITION_MSGTYPES",
    "LegRule",
    "GroupRule",
    "SessionRule",
    "Setup",
    "load_setup",
    "setup_from_dict",
    "default_setup",
    "as_setup",
    "triplet_indices",
]
