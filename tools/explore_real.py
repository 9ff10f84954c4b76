"""Numbers of the real datasets (data/real): per PHIL trial and per Plaza file, printed as Markdown.

    .venv/bin/python tools/explore_real.py > build/real_data_facts.md

Imports every trial into a temporary folder with the library's importers (the same calls as
``make data``) and reports: durations, path lengths (wheels vs mocap), turns, speed and yaw-rate
ranges, the clock offsets found (navX → Kobuki, mocap → wheels, mocap → filtered odometry, mocap →
gyro, per signal), the body's pose in base_link per trial and pooled, and how many legs of a
distance split (SPEC §5: consecutive legs of a reference path length) fall in the suggested bins.
The leg split here is a stand-in written for counting only; jou's extraction makes the real legs.
These numbers are the ones quoted in data/README.md.
"""

from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path

import numpy as np

from jou_lib.io.bags import read_topics
from jou_lib.pipeline.body_offset import body_motion, solve_body_in_base
from jou_lib.pipeline.clock import align_signals, pose_signals, rate_signals
from jou_lib.core.ekf import odometry_increments, unwrap_yaw
from jou_lib.core.geometry import se2, se2_inv, yaw_from_quaternion
from jou_lib.importers import plaza, turtlebot
from jou_lib.importers.datasets import PHIL_TRIALS, PLAZA_FILES

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT / "data" / "real"


def _planar(df) -> np.ndarray:
    return np.stack([df["x"].to_numpy(), df["y"].to_numpy(), unwrap_yaw(df)], axis=-1)


def _legs(t_ns: np.ndarray, pose: np.ndarray, length: float) -> np.ndarray:
    """(vx, vθ, duration) of consecutive legs of ``length`` m of reference path (SPEC §5 rule)."""
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pose[:, :2], axis=0).T))])
    out = []
    i0 = 0
    while True:
        j = int(np.searchsorted(s, s[i0] + length))
        if j >= len(s):
            break
        dt = (t_ns[j] - t_ns[i0]) * 1e-9
        steps = np.diff(pose[i0 : j + 1, :2], axis=0)
        h = pose[i0:j, 2]
        sign = np.sign(np.sum(steps[:, 0] * np.cos(h) + steps[:, 1] * np.sin(h)))
        out.append((sign * (s[j] - s[i0]) / dt, (pose[j, 2] - pose[i0, 2]) / dt, dt))
        i0 = j
    return np.array(out).reshape(-1, 3)


def _bins(legs: np.ndarray, vx_edges, vt_edges) -> str:
    H, _, _ = np.histogram2d(legs[:, 0], legs[:, 1], bins=[vx_edges, vt_edges])
    head = "| vx \\ vθ | " + " | ".join(f"[{a:g}, {b:g})" for a, b in zip(vt_edges[:-1], vt_edges[1:], strict=True)) + " |"
    sep = "|---" * (len(vt_edges)) + "|"
    rows = [
        f"| [{a:g}, {b:g}) | " + " | ".join(str(int(v)) for v in H[i]) + " |"
        for i, (a, b) in enumerate(zip(vx_edges[:-1], vx_edges[1:], strict=True))
    ]
    outside = len(legs) - int(H.sum())
    return "\n".join([head, sep, *rows]) + f"\n\n{len(legs)} legs, {outside} outside the bins.\n"


def phil(tmp: Path) -> None:
    print("## PHIL TurtleBot 2 + Vicon\n")
    print("| trial | duration kobuki / mocap (s) | path wheels / mocap (m) | mocap/wheels | turn wheels / mocap / gyro / EKF (rad) | speed p98 (m/s) | yaw rate p2…p98 (rad/s) |")
    print("|---|---|---|---|---|---|---|")
    rows_clock = []
    rows_body = []
    motions = {}
    legs_by_len: dict[float, list[np.ndarray]] = {0.5: [], 1.0: [], 1.5: []}
    for k in PHIL_TRIALS:
        res = turtlebot.import_turtlebot(REAL / "phil_turtlebot2_vicon" / f"trial_{k}", tmp / f"trial_{k}.bag")
        f = res.facts
        tabs = read_topics(res.bag, ["/odom", "/odometry/filtered", "/imu/data", turtlebot.MOCAP_TOPIC])
        odom, imu, ref = tabs["/odom"], tabs["/imu/data"], tabs[turtlebot.MOCAP_TOPIC]
        gyro_turn = float(np.trapezoid(imu["wz"], imu["stamp_ns"] * 1e-9))  # across gaps too (trial 8!)
        filt_turn = float(unwrap_yaw(tabs["/odometry/filtered"])[-1] - unwrap_yaw(tabs["/odometry/filtered"])[0])
        # mocap path from a 0.2 s smoothing (the raw 100 Hz sum adds the tracker's jitter)
        from scipy.signal import savgol_filter

        xy = ref[["x", "y"]].to_numpy()
        sm = np.c_[savgol_filter(xy[:, 0], 21, 2), savgol_filter(xy[:, 1], 21, 2)]
        path_sm = float(np.sum(np.hypot(*np.diff(sm, axis=0).T)))
        print(
            f"| {k} | {f['odometry_duration_s']:.1f} / {f['mocap_duration_s']:.1f} | {f['wheel_path_m']:.3f} / "
            f"{f['mocap_path_m']:.3f} (smoothed {path_sm:.3f}) | {path_sm / f['wheel_path_m']:.3f} | "
            f"{f['wheel_turn_rad']:+.3f} / {f['mocap_turn_rad']:+.3f} / {gyro_turn:+.3f} / {filt_turn:+.3f} | {f['mocap_speed_p98_m_s']:.2f} | "
            f"{f['mocap_yaw_rate_p2_rad_s']:+.2f} … {f['mocap_yaw_rate_p98_rad_s']:+.2f} |"
        )
        # mocap against the gyro (on the Kobuki clock after the navX alignment): no wheels involved
        ref_t = ref["stamp_ns"].to_numpy()
        ref_pose = np.stack([xy[:, 0], xy[:, 1], yaw_from_quaternion(ref["qx"], ref["qy"], ref["qz"], ref["qw"])], axis=-1)
        h = res.mocap_alignment.period_s
        try:
            g = align_signals(
                pose_signals(ref_t, ref_pose, h), rate_signals(imu["stamp_ns"].to_numpy(), {"yaw_rate": imu["wz"].to_numpy()}, h),
                where="mocap vs gyro",
            )  # fmt: skip
            gyro_off = f"{g.offset_s:+.4f} (r {g.correlation:.3f})"
        except Exception as err:  # noqa: BLE001 - a report line either way
            gyro_off = f"— ({getattr(err, 'what', err)})"
        a, af = res.mocap_alignment, res.mocap_alignment_filtered
        per = {s.name: s for s in a.signals}
        yaw_only = f"{per['yaw_rate'].offset_ns * 1e-9:+.4f}" if "yaw_rate" in per else "—"
        speed_only = f"{per['speed'].offset_ns * 1e-9:+.4f}" if "speed" in per else "—"
        nav = res.navx_alignment
        nav_txt = f"{(res.navx_offset_ns - nav.initial_offset_ns) * 1e-9:+.4f} ± {nav.precision_s * 1e3:.1f} ms (r {nav.correlation:.3f})" if nav else "not aligned (no turning)"
        rows_clock.append(
            f"| {k} | {nav_txt} | {a.offset_s:+.4f} ± {a.precision_s * 1e3:.1f} ms (r {a.correlation:.3f}) | {yaw_only} | {speed_only} | "
            f"{af.offset_s:+.4f} | {gyro_off} |"
        )
        b = res.body
        x = f"{b.x * 1e3:+.1f} ± {b.sd_x * 1e3:.1f}" if b.x_identified else "n/i"
        y = f"{b.y * 1e3:+.1f} ± {b.sd_y * 1e3:.1f}" if b.y_identified else "n/i"
        rows_body.append(f"| {k} | {x} | {y} | {math.degrees(b.yaw):+.2f} ± {math.degrees(b.sd_yaw):.2f} | {b.lateral_rms * 1e3:.1f} | {b.scale:.4f} |")
        _, dd, _, _ = odometry_increments(odom, "pose")
        motions[k] = body_motion(
            ref_t, ref_pose, odo_t_ns=odom["stamp_ns"].to_numpy(), odo_distance=np.concatenate([[0.0], np.cumsum(dd)]),
            clock_offset_ns=a.offset_ns, where=f"trial {k}",
        )  # fmt: skip
        # legs on the reference, turned into base_link with this trial's yaw estimate (counting only)
        T = se2(ref_pose[:, 0], ref_pose[:, 1], np.unwrap(ref_pose[:, 2])) @ se2_inv(se2(*b.body_in_base))
        base = np.stack([T[:, 0, 2], T[:, 1, 2], np.unwrap(ref_pose[:, 2]) - b.yaw], axis=-1)
        for L in legs_by_len:
            legs_by_len[L].append(_legs(ref_t[::5], base[::5], L))  # 20 Hz: jitter-free path length
    print("\nClock offsets (s; navX: beyond 'both logs started together'; mocap: added to the mocap stamps, "
          "whose epoch is the first Kobuki stamp):\n")  # fmt: skip
    print("| trial | navX → Kobuki | mocap → wheels (combined) | yaw rate alone | speed alone | mocap → filtered | mocap → gyro |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(rows_clock))
    print("\nBody (Vicon object) in base_link, per trial (jackknife sd; n/i: not identified):\n")
    print("| trial | x (mm) | y (mm) | yaw (deg) | lateral residual (mm/s) | mocap/wheel distance scale |")
    print("|---|---|---|---|---|---|")
    print("\n".join(rows_body))
    for label, keys in (("all six trials", PHIL_TRIALS), ("trials 2, 3, 8 (turns on the spot)", (2, 3, 8))):
        pooled = solve_body_in_base([motions[k] for k in keys], where=label)
        print(f"\nPooled, {label}: {pooled.summary()}")
    for L, parts in legs_by_len.items():
        legs = np.vstack(parts)
        print(f"\nLegs of {L:g} m (per trial {[len(p) for p in parts]}), median duration {np.median(legs[:, 2]):.1f} s:\n")
        print(_bins(legs, (-0.5, -0.1, 0.1, 0.5), (-1.0, -0.45, -0.1, 0.1, 0.45, 1.0)))


def mower(tmp: Path) -> None:
    print("\n## CMU Plaza lawn mower\n")
    for name in PLAZA_FILES:
        res = plaza.import_plaza(REAL / "plaza_lawnmower_rtk" / f"{name}.mat", tmp / f"{name}.bag")
        f = res.facts
        print(f"### {name}\n")
        print(", ".join(f"{k} {v:.4g}" for k, v in f.items()) + "\n")
        for n in res.notes:
            print(f"- {n}")
        ref = read_topics(res.bag, [plaza.REFERENCE_TOPIC])[plaza.REFERENCE_TOPIC]
        pose = np.stack([ref["x"].to_numpy(), ref["y"].to_numpy(), unwrap_yaw(ref)], axis=-1)
        for L in (5.0, 10.0, 20.0):
            legs = _legs(ref["stamp_ns"].to_numpy(), pose, L)
            print(f"\nLegs of {L:g} m, median duration {np.median(legs[:, 2]):.1f} s:\n")
            print(_bins(legs, (0.0, 0.5, 1.5, 2.5, 5.0), (-0.8, -0.3, -0.1, -0.03, 0.03, 0.1, 0.4)))


def main() -> int:
    with tempfile.TemporaryDirectory() as d:
        phil(Path(d))
        mower(Path(d))
    return 0


if __name__ == "__main__":
    sys.exit(main())
