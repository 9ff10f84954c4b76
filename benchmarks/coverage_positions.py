"""Do the stated precisions of a position reference hold? Simulated RTK runs with a known truth.

A known-answer benchmark of ``reference: kind: position`` (jou_lib.pipeline.alignment.positions):
``clock_offset: auto`` on the speed alone, ``clock_rate: auto``, ``point_in_base: auto`` and the legs'
``e_theta`` from the reconstructed heading. Each seed is one simulated skid-steer run of about two and a
half minutes (tests/synth_robot.py, a real ROS1 bag with a NavSatFix topic read back): speeds and turns
both ways that change every few seconds, an odometry with a shape error (distance, turning), a GNSS
antenna ahead of the axle (a lever arm of 0.2–0.4 m, ±0.1 m sideways), RTK noise of 1–2 cm at 10 Hz and
a read latency of 30–120 ms. Per seed two bags: one whose reference clock ticks with the robot's
(aligned with ``clock_rate: 1`` — the clock offset, the point, e_θ — and with ``clock_rate: auto``),
one whose clock runs up to ±1000 ppm off (``clock_rate: auto``: its offset and rate). With
``--sessions`` the drifting bags of every five seeds form one session (one rate) aligned together
(:func:`jou_lib.pipeline.alignment.align_session`, a bag whose clock fails even at the session's left out
and counted, as ``jou extract`` does): the session's rate and the bags' offsets at it.

Per quantity the table gives ``cover``, the share of the stated ±1.96σ intervals that hold the truth,
the number of draws, and ``rms z``, the root mean square of (estimate − truth) / stated σ (1 when the
stated σ is right). It prints; it asserts nothing (tests/test_position_coverage.py asserts on a few seeds).

Usage: ``.venv/bin/python benchmarks/coverage_positions.py [--seeds 30] [--first 0] [--sessions]``
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for p in (ROOT, ROOT / "tests"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

QUANTITIES = ("clock offset", "clock offset (rate auto)", "rate", "point x", "point y", "e_theta")
Z95 = 1.959964
ORIGIN = (47.3, 8.5, 400.0)


def _drive(rng):
    """Speeds and turns both ways that change every few seconds (the speed profile the clock aligns on)."""
    import synth_robot as S

    segs = [(0.0, 0.0, 3.0)]
    for _ in range(24):
        segs.append((float(rng.choice([0.2, 0.35, 0.5])), float(rng.choice([0.0, 0.0, 0.3, -0.3, 0.15, -0.15])),
                     float(rng.uniform(3, 8))))  # fmt: skip
    return S.Drive(tuple(segs + [(0.0, 0.0, 3.0)]), ramp_s=1.0)


#: Seeds per session: the drifting bags of seeds ``k·SESSION … (k + 1)·SESSION − 1`` share one clock rate.
SESSION = 5


def session_rate(seed: int) -> float:
    """The drifting reference clock's rate of a seed's session (within ±1000 ppm)."""
    return 1.0 + float(np.random.default_rng(9000 + seed // SESSION).uniform(-1e-3, 1e-3))


def simulate(seed: int, folder: Path) -> dict:
    """One seed's two bags written to ``folder``: {"steady": (path, Recording), "drifting": (path,
    Recording), "point": (x, y)} (module docstring)."""
    import synth_robot as S

    from jou_lib.io.bags import write_bag

    rng = np.random.default_rng(5000 + seed)
    point = (float(rng.uniform(0.2, 0.4)), float(rng.uniform(-0.1, 0.1)))
    out: dict = {"point": point}
    for kind in ("steady", "drifting"):
        rate = 1.0 if kind == "steady" else session_rate(seed)
        noise = float(rng.uniform(0.01, 0.02))
        latency_ns = int(rng.uniform(0.03, 0.12) * S.NS)
        rec = S.record(_drive(rng), scale=float(rng.uniform(-0.02, 0.02)), gain=float(rng.uniform(-0.03, 0.03)), mocap_hz=10,
                       jitter_m=noise, body=(*point, 0.0), rate=rate, ref_epoch_ns=S.T0 + latency_ns,
                       seed=int(rng.integers(1 << 30)))  # fmt: skip
        fix = S.navsat_table(rec, ORIGIN, slice(0, 0), noise)
        path = folder / f"p{seed}_{kind}.bag"
        write_bag(path, {S.ODOM_TOPIC: ("nav_msgs/msg/Odometry", rec.odom), "/fix": ("sensor_msgs/msg/NavSatFix", fix)})
        out[kind] = (path, rec)
    return out


def setup(clock_rate="auto", **session):
    """The setup: a NavSatFix reference, point and clock ``auto``, legs of 4 m."""
    import synth_robot as S

    from jou_lib.io.setup import setup_from_dict

    doc = S.pose_setup(kind="position", topic="/fix", clock_rate=clock_rate)
    doc["reference"].pop("body_in_base")
    doc["reference"]["point_in_base"] = "auto"
    doc["legs"]["length"] = 4.0
    if session:
        doc["session"] = session
    return setup_from_dict(doc, "coverage_positions.yaml")


def _clock_rows(m, rec, prefix: str = "clock offset") -> list[tuple[str, float, float]]:
    true_offset = float(rec.to_odometry_clock(m.anchor_ns) - m.anchor_ns)
    out = [(prefix, (m.offset_ns - true_offset) * 1e-9, m.offset_precision_s)]
    if math.isfinite(m.rate_precision):
        out.append(("rate", m.rate - rec.rate, m.rate_precision))
    return out


def _point_rows(a, point) -> list[tuple[str, float, float]]:
    b = a.body_fit
    return [(f"point {c}", getattr(b, c) - point[k], getattr(b, f"sd_{c}")) for k, c in enumerate("xy") if c not in a.undetermined]


def _theta_rows(recording, alignment, setup_, rec) -> list[tuple[str, float, float]]:
    from jou_lib.pipeline.legs import bag_legs
    from jou_lib.pipeline.track import aligned_track

    legs, _ = bag_legs(recording, aligned_track(recording, alignment, setup_), setup_)
    out = []
    for leg in legs:
        if math.isfinite(leg.get("e_theta", math.nan)):
            e = rec.leg_truth(leg["t_start_ns"], leg["t_end_ns"])["e"]
            out.append(("e_theta", leg["e_theta"] - e[2], leg["heading_sd"]))
    return out


def run_seed(seed: int, folder: Path, setups: dict | None = None, legs: bool = True) -> dict:
    """One seed's bags aligned alone: {"rows": [(quantity, estimate − truth, stated σ)], "refused": [why]}."""
    from jou_lib.errors import JouError
    from jou_lib.pipeline.alignment import align
    from jou_lib.pipeline.recording import read_recording

    setups = setups or {"fixed": setup(1.0), "auto": setup("auto")}
    sim = simulate(seed, folder)
    rows, refused = [], []
    for kind, how in (("steady", "fixed"), ("steady", "auto"), ("drifting", "auto")):
        path, rec = sim[kind]
        recording = read_recording(path, setups[how])
        try:
            a = align(recording.streams, setups[how])
        except JouError as err:
            refused.append(f"seed {seed} {kind} rate {how}: {err}")
            continue
        if how == "fixed":
            rows += _clock_rows(a.clocks[0], rec) + _point_rows(a, sim["point"])
            if legs:
                rows += _theta_rows(recording, a, setups[how], rec)
        else:
            rows += _clock_rows(a.clocks[0], rec, "clock offset (rate auto)")
    return {"rows": rows, "refused": refused, "sim": sim}


def run_session(seeds: list[int], sims: dict, setup_=None) -> dict:
    """The drifting bags of ``seeds`` (one session: one rate, :func:`session_rate`) aligned together:
    rows per bag's offset, the session's rate once."""
    from jou_lib.errors import JouError
    from jou_lib.pipeline.alignment import align_session
    from jou_lib.pipeline.recording import read_recording

    setup_ = setup_ or setup("auto")
    streams = {sims[s]["drifting"][0].name: read_recording(sims[s]["drifting"][0], setup_).streams for s in seeds}
    recs = {sims[s]["drifting"][0].name: sims[s]["drifting"][1] for s in seeds}
    refused: dict = {}  # as jou extract: a bag whose clock fails at the session's is left out, named
    try:
        found, _ = align_session(streams, setup_, f"s{seeds[0]}", refused)
    except JouError as err:
        return {"rows": [], "refused": [f"session of seeds {seeds}: {err}"]}
    rows = []
    for i, (name, a) in enumerate(found.items()):
        r = _clock_rows(a.clocks[0], recs[name], "session clock offset")
        rows += [q for q in r if q[0] != "rate" or i == 0]
    return {"rows": rows, "refused": [f"in a session: {err}" for err in refused.values()]}


def _cover(z: np.ndarray) -> str:
    if not len(z):
        return f"{'—':>6} {0:4d} {'—':>6}"
    return f"{np.mean(np.abs(z) <= Z95):6.3f} {len(z):4d} {math.sqrt(np.mean(z**2)):6.2f}"


def z_scores(results: list[dict], quantity: str) -> np.ndarray:
    """(estimate − truth) / stated σ of ``quantity`` over the results."""
    return np.array([d / s for r in results for q, d, s in r["rows"] if q == quantity])


def table(results: list[dict], sessions: list[dict] = ()) -> list[str]:
    lines = [f"{'quantity':<26} {'cover':>6} {'n':>4} {'rms z':>6}"]
    for q in QUANTITIES:
        lines.append(f"{q:<26} {_cover(z_scores(results, q))}")
    if sessions:
        for q in ("session clock offset", "rate"):
            lines.append(f"{q + ' (pooled)':<26} {_cover(z_scores(sessions, q))}")
    refused = [w for r in list(results) + list(sessions) for w in r["refused"]]
    lines.append(f"{len(results)} seeds; {len(refused)} alignments refused")
    lines += [f"  {w}" for w in refused]
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=30, help="runs simulated (one seed is one draw)")
    ap.add_argument("--first", type=int, default=0, help="the first seed")
    ap.add_argument("--sessions", action="store_true", help=f"also the drifting bags as sessions of {SESSION} seeds")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    setups = {"fixed": setup(1.0), "auto": setup("auto")}
    seeds = list(range(args.first, args.first + args.seeds))
    with tempfile.TemporaryDirectory(prefix="jou-coverage-") as tmp:
        results = [run_seed(s, Path(tmp), setups) for s in seeds]
        sessions = []
        if args.sessions:
            sims = dict(zip(seeds, (r["sim"] for r in results)))
            groups = {}
            for s in seeds:
                groups.setdefault(s // SESSION, []).append(s)
            sessions = [run_session(g, sims, setups["auto"]) for g in groups.values() if len(g) >= 2]
    print("\n".join(table(results, sessions)))
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
