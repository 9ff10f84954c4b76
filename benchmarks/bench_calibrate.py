"""``jou calibrate`` on 100 bags of 10 minutes each (issue 22: under 2 minutes on 2 cores).

The bags are made once into ``build/bench/calibrate/bags/`` (kept between runs; remade when the recipe
below changes): a differential drive simulated from the wheels' side (``tests/synth_robot.py``,
``wheels=(c_L, c_R, c_b, b)``, noise on the counts) drives 10 minutes of straight runs both ways,
arcs of several radii and turns on the spot at 0.15–0.5 m/s, its odometry at 50 Hz against a mocap at
100 Hz (0.3 mm jitter) on its own clock (offset 0.2 s, the setup says ``clock_offset: auto``; the
body's pose stated). 100 bags: 2.7 GB of ROS1 bags, 9 million messages.

Each contender runs in a fresh process (``python -m jou_lib …``), in turn, the order rotated from
round to round; the table gives the median wall time. The baseline of the same run is ``jou extract
--jobs 2`` of the same bags (the legs without the calibration); ``jou calibrate --jobs 2`` is timed
in all and with its report's figures. Not a test: nothing asserts a time.

Usage: ``.venv/bin/python benchmarks/bench_calibrate.py [--bags 100] [--minutes 10] [--rounds 2]``
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

WHEELS = (0.994, 1.004, 1.03, 0.30)  # c_L, c_R, c_b, nominal track width (m)
RECIPE = {"wheels": WHEELS, "slip_sd": 0.03, "jitter_m": 3e-4, "odom_hz": 50.0, "mocap_hz": 100.0, "clock_s": 0.2, "v": 4}


def _drive(minutes: float, seed: int):
    """10 minutes of motion: random segments (straight both ways, arcs, turns on the spot), stops."""
    import numpy as np

    import synth_robot as sr

    rng = np.random.default_rng(seed)
    segs, total = [(0.0, 0.0, 3.0)], 3.0
    while total < minutes * 60 - 10:
        kind = rng.choice(["straight", "back", "arc", "spot", "stop"], p=[0.3, 0.15, 0.35, 0.1, 0.1])
        v = float(rng.uniform(0.15, 0.5))
        d = float(rng.uniform(4.0, 15.0))
        if kind == "straight":
            seg = (v, 0.0, d)
        elif kind == "back":
            seg = (-v, 0.0, d)
        elif kind == "arc":
            seg = (v, float(rng.choice([-1, 1]) * v / rng.uniform(0.4, 3.0)), d)
        elif kind == "spot":
            seg = (0.0, float(rng.choice([-1, 1]) * rng.uniform(0.3, 0.8)), float(rng.uniform(2.0, 5.0)))
        else:
            seg = (0.0, 0.0, float(rng.uniform(1.0, 3.0)))
        segs.append(seg)
        total += seg[2]
    segs.append((0.0, 0.0, 3.0))
    return sr.Drive(tuple(segs))


def _make_bag(args: tuple) -> str:
    path, minutes, seed = args
    import synth_robot as sr

    rec = sr.record(_drive(minutes, seed), wheels=WHEELS, slip_sd=RECIPE["slip_sd"], jitter_m=RECIPE["jitter_m"],
                    odom_hz=RECIPE["odom_hz"], mocap_hz=RECIPE["mocap_hz"], body=(0.05, 0.0, 0.0),
                    ref_epoch_ns=sr.T0 + int(RECIPE["clock_s"] * 1e9), seed=seed)  # fmt: skip
    tmp = Path(path).with_name(Path(path).stem + ".partial.bag")
    rec.write(tmp)
    os.replace(tmp, path)
    return str(path)


def _setup(folder: Path) -> Path:
    import yaml

    import synth_robot as sr

    s = sr.pose_setup(body_in_base=[0.05, 0.0, 0.0], clock_rate=1.0)
    s["name"] = "bench-robot"
    s["groups"] = {"by": "measured", "vx_edges": [-0.6, -0.1, 0.1, 0.3, 0.6], "vtheta_edges": [-1.5, -0.3, -0.05, 0.05, 0.3, 1.5]}
    s["wheels"] = {"track": WHEELS[3]}
    path = folder / "setup.yaml"
    path.write_text(yaml.safe_dump(s, sort_keys=False))
    return path


def make_bags(folder: Path, n: int, minutes: float, jobs: int = 2) -> list[Path]:
    """The bags (made once; remade when the recipe, the count or the length changed)."""
    folder.mkdir(parents=True, exist_ok=True)
    stamp = folder / "recipe.json"
    want = json.dumps({**RECIPE, "n": n, "minutes": minutes, "synth": (ROOT / "tests" / "synth_robot.py").read_text()}, sort_keys=True)
    (folder / "bags").mkdir(exist_ok=True)
    bags = [folder / "bags" / f"run_{k:03d}.bag" for k in range(n)]
    if not (stamp.is_file() and stamp.read_text() == want and all(b.is_file() for b in bags)):
        for b in (folder / "bags").glob("*.bag"):  # (a partial one of an interrupted run too)
            b.unlink()
        t0 = time.perf_counter()
        with ProcessPoolExecutor(jobs) as pool:
            list(pool.map(_make_bag, [(b, minutes, k) for k, b in enumerate(bags)]))
        stamp.write_text(want)
        print(f"bench_calibrate: made {n} bags of {minutes:g} min in {time.perf_counter() - t0:.0f} s -> {folder}", file=sys.stderr)
    _setup(folder)
    return bags


def _timed(cmd: list[str]) -> tuple[float, str]:
    t0 = time.perf_counter()
    res = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return time.perf_counter() - t0, res.stdout.strip()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bags", type=int, default=100)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--folder", default=str(ROOT / "build" / "bench" / "calibrate"))
    args = ap.parse_args(argv)
    folder = Path(args.folder)
    bags = make_bags(folder, args.bags, args.minutes, args.jobs)
    setup = folder / "setup.yaml"
    size = sum(b.stat().st_size for b in bags)
    py = [sys.executable, "-m", "jou_lib"]
    out = folder / "out"
    contenders = {
        "jou extract (baseline)": py + ["extract", str(folder / "bags"), "--setup", str(setup), "--jobs", str(args.jobs), "--out", str(folder / "LEGS.csv")],
        "jou calibrate": py + ["calibrate", str(setup), str(folder / "bags"), "--jobs", str(args.jobs), "--out", str(out)],
    }
    times: dict[str, list[float]] = {k: [] for k in contenders}
    summary = ""
    names = list(contenders)
    for r in range(args.rounds):
        for name in names[r % len(names):] + names[: r % len(names)]:
            t, text = _timed(contenders[name])
            times[name].append(t)
            if name == "jou calibrate":
                summary = text
    cpus = len(os.sched_getaffinity(0))
    base = statistics.median(times[names[0]])
    print(f"jou calibrate: {len(bags)} bags of {args.minutes:g} min ({size / 1e9:.2f} GB), --jobs {args.jobs}, {cpus} CPUs, "
          f"{args.rounds} rounds, median wall time (s)\n")  # fmt: skip
    print("| contender | median s | min s | ratio to jou extract |")
    print("|---|---|---|---|")
    for name in names:
        m = statistics.median(times[name])
        print(f"| {name} | {m:.1f} | {min(times[name]):.1f} | {m / base:.2f} |")
    best = statistics.median(times["jou calibrate"])
    print(f"\ntarget: under 120 s for 100 bags of 10 min: {'met' if best < 120 else 'NOT met'} ({best:.1f} s)")
    print(f"\n{summary.replace(str(folder) + os.sep, '')}")
    return 0 if math.isfinite(best) else 1


if __name__ == "__main__":
    sys.exit(main())
