"""Do the stated precisions of the body pose and the clock hold? Simulated sessions with a known truth.

A known-answer benchmark of ``body_in_base: auto``, ``clock_offset: auto`` and ``clock_rate: auto``
(jou_lib.pipeline.alignment), not of one draw: each seed is one **session** of a simulated
differential-drive robot against motion capture (tests/synth_robot.py, real ROS1 bags read back by
:func:`jou_lib.pipeline.recording.read_recording`), with its own marker body (x, y, yaw in base_link)
and its own reference clock rate, and per bag its own clock offset and jitter (0.3–1 mm, 1–3 mrad).
A session's bags are drawn from: a calibration run (straight, a circle each way), a steady circle to
the left, one to the right, a straight run there and back — at varied speeds and radii. The table
is followed by the per-bag rows split by drive.

Each bag is aligned **alone** (:func:`jou_lib.pipeline.alignment.align`; a steady circle is refused, as
it should be: its motion cannot fix the body's yaw) and the session **together**
(:func:`jou_lib.pipeline.alignment.align_session`). Per quantity (body x, y, yaw; the clock offset at
the anchor; the rate) the table gives

* ``cover``: the share of estimates whose stated ±1.96σ interval holds the truth (per bag alone, and
  pooled over the session), with the number of draws;
* ``rms z``: the root mean square of (estimate − truth) / stated σ (1 when the stated σ is right);
* ``scatter``: per session, the bags' own estimates' scatter about their weighted mean in units of
  their stated σ (the Birge ratio √(χ²/(n − 1))), pooled over the sessions — what a user sees
  comparing the bags of one session.

It prints; it asserts nothing (tests/test_session_coverage.py asserts on a few seeds).

Usage: ``.venv/bin/python benchmarks/coverage_sessions.py [--seeds 30] [--first 0]``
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

QUANTITIES = ("body x", "body y", "body yaw", "clock offset", "rate")
Z95 = 1.959964


def _drives(rng) -> dict:
    """A session's drives: two calibration runs (at two speeds and radii: each fixes the body alone,
    so that the bags' scatter can be compared with their stated precisions), a steady circle each
    way and a straight run there and back."""
    import synth_robot as S

    v = float(rng.uniform(0.08, 0.15))
    r = float(rng.uniform(0.3, 0.6))
    circle = 2 * math.pi * r / v * float(rng.uniform(1.0, 1.5))  # s: 1–1.5 turns
    return {
        "cal": S.calibration_run(v, r),
        "cal2": S.calibration_run(float(rng.uniform(0.08, 0.15)), float(rng.uniform(0.3, 0.6)), turns=0.75),
        "left": S.Drive(((0.0, 0.0, 3.0), (v, v / r, circle), (0.0, 0.0, 3.0))),
        "right": S.Drive(((0.0, 0.0, 3.0), (v, -v / r, circle), (0.0, 0.0, 3.0))),
        "straight": S.straight_run(float(rng.uniform(0.15, 0.25)), float(rng.uniform(1.5, 2.5))),
    }


def simulate_session(seed: int, folder: Path) -> tuple[dict, dict]:
    """One session's bags written to ``folder``: (bag name → path, truth: ``body``, ``rate``, and per
    bag its :class:`synth_robot.Recording`)."""
    import synth_robot as S

    rng = np.random.default_rng(1000 + seed)
    body = (float(rng.uniform(-0.08, 0.08)), float(rng.uniform(-0.05, 0.05)), float(rng.uniform(-math.pi, math.pi)))
    rate = 1.0 + float(rng.uniform(-2e-3, 2e-3)) * (1.0 if rng.random() < 0.5 else 10.0)  # ±2000 ppm, or ±2 %
    bags, recs = {}, {}
    for k, (name, drive) in enumerate(_drives(rng).items()):
        T = drive.duration
        epoch = S.T0 + int(rng.uniform(-4.0, 4.0) * S.NS)  # the bag's clock offset: ±4 s
        rec = S.record(drive, jitter_m=float(rng.uniform(3e-4, 1e-3)), jitter_rad=float(rng.uniform(1e-3, 3e-3)), rate=rate,
                       ref_epoch_ns=epoch, body=body, odom_span=(float(rng.uniform(0.0, 1.0)), T),
                       mocap_span=(0.0, T), seed=10 * seed + k)  # fmt: skip
        bags[f"s{seed}_{name}.bag"] = rec.write(folder / f"s{seed}_{name}.bag")
        recs[f"s{seed}_{name}.bag"] = rec
    return bags, {"body": body, "rate": rate, "recs": recs}


def setup():
    """The setup of every session: all ``auto`` (tests/synth_robot.py's), a 10 s clock search."""
    import synth_robot as S

    from jou_lib.io.setup import setup_from_dict

    return setup_from_dict(S.pose_setup(clock_search=10.0), "coverage.yaml")


def _rows(a, rec, truth: dict) -> list[tuple[str, float, float]]:
    """(quantity, estimate − truth, stated σ) of one bag's alignment."""
    out = []
    b = a.body_fit
    if b is not None:
        for c, k in (("x", 0), ("y", 1)):
            if c not in a.undetermined:
                out.append((f"body {c}", getattr(b, c) - truth["body"][k], getattr(b, f"sd_{c}")))
        out.append(("body yaw", float(np.angle(np.exp(1j * (b.yaw - truth["body"][2])))), b.sd_yaw))
    m = a.clocks[0]
    true_offset = float(rec.to_odometry_clock(m.anchor_ns) - m.anchor_ns)
    out.append(("clock offset", (m.offset_ns - true_offset) * 1e-9, m.offset_precision_s))
    if math.isfinite(m.rate_precision):  # fitted on the bag, or the session's (stated with it)
        out.append(("rate", m.rate - truth["rate"], m.rate_precision))
    return out


def run_session(seed: int, folder: Path, setup_=None) -> dict:
    """One session aligned bag by bag and together: {"alone": rows, "session": rows, "refused": n};
    the session's body and rate enter its rows once (they are one estimate), the offsets per bag."""
    from jou_lib.errors import JouError
    from jou_lib.pipeline.alignment import align, align_session
    from jou_lib.pipeline.recording import read_recording

    setup_ = setup_ or setup()
    bags, truth = simulate_session(seed, folder)
    streams = {name: read_recording(path, setup_).streams for name, path in bags.items()}
    alone, refused = {}, 0
    for name, s in streams.items():
        try:
            alone[name] = _rows(align(s, setup_), truth["recs"][name], truth)
        except JouError:
            refused += 1
    try:
        found, _ = align_session(streams, setup_, f"s{seed}")
    except JouError as err:  # counted, not hidden: the table says how many sessions were refused
        return {"alone": alone, "session": [], "refused": refused, "session_refused": str(err)}
    together = []
    for i, (name, a) in enumerate(found.items()):
        rows = _rows(a, truth["recs"][name], truth)
        together += [r for r in rows if r[0] == "clock offset" or i == 0]
    return {"alone": alone, "session": together, "refused": refused, "session_refused": None}


def _cover(z: np.ndarray) -> str:
    if not len(z):
        return f"{'—':>6} {0:4d} {'—':>6}"
    return f"{np.mean(np.abs(z) <= Z95):6.3f} {len(z):4d} {math.sqrt(np.mean(z**2)):6.2f}"


def _birge(results: list[dict], q: str) -> float:
    """Per session, the bags' own estimates of ``q`` about their weighted mean in units of their
    stated σ: √(Σ χ² / Σ (n − 1)) over the sessions with two or more."""
    chi2, dof = 0.0, 0
    for r in results:
        est = [(d, s) for rows in r["alone"].values() for name, d, s in rows if name == q]
        if len(est) >= 2:
            d, s = np.array(est).T
            w = 1 / s**2
            chi2 += float(np.sum(w * (d - np.sum(w * d) / np.sum(w)) ** 2))
            dof += len(d) - 1
    return math.sqrt(chi2 / dof) if dof else math.nan


def table(results: list[dict]) -> list[str]:
    """The coverage table's lines (module docstring)."""
    head = f"{'cover':>6} {'n':>4} {'rms z':>6}"
    lines = [f"{'':<13} {'bags alone':^18} {'':>8}   {'sessions together':^18}",
             f"{'quantity':<13} {head} {'scatter':>8}   {head}"]  # fmt: skip
    for q in QUANTITIES:
        z_alone = np.array([d / s for r in results for rows in r["alone"].values() for name, d, s in rows if name == q])
        z_sess = np.array([d / s for r in results for name, d, s in r["session"] if name == q])
        lines.append(f"{q:<13} {_cover(z_alone)} {_birge(results, q):8.2f}   {_cover(z_sess)}")
    refused = sum(r["refused"] for r in results)
    lines.append(f"{len(results)} sessions (seeds), {sum(len(r['alone']) for r in results) + refused} bags; "
                 f"{refused} bags refused alone; {sum(r['session_refused'] is not None for r in results)} sessions refused together")  # fmt: skip
    lines += [f"  a session refused: {r['session_refused']}" for r in results if r["session_refused"] is not None]
    kinds = sorted({name.rsplit("_", 1)[1].removesuffix(".bag") for r in results for name in r["alone"]})
    lines.append("bags alone by drive (cover n rms z):")
    for kind in kinds:
        cells = []
        for q in QUANTITIES:
            z = np.array([d / s for r in results for name, rows in r["alone"].items() if name.endswith(f"_{kind}.bag")
                          for n, d, s in rows if n == q])  # fmt: skip
            cells.append(f"{q} {_cover(z).split()[0]} {len(z)} {_cover(z).split()[-1]}" if len(z) else f"{q} —")
        lines.append(f"  {kind:<9} " + "; ".join(cells))
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=30, help="sessions simulated (one seed is one draw)")
    ap.add_argument("--first", type=int, default=0, help="the first seed")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    s = setup()
    with tempfile.TemporaryDirectory(prefix="jou-coverage-") as tmp:
        results = [run_session(seed, Path(tmp), s) for seed in range(args.first, args.first + args.seeds)]
    print("\n".join(table(results)))
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
