"""``jou calibrate`` on many bags: 100 of 10 minutes by default (issue 30: under 20 s on 2 cores), before and after.

The bags are made once into ``build/bench/calibrate/bags/`` (kept between runs; remade when the recipe
below changes): a differential drive simulated from the wheels' side (``tests/synth_robot.py``,
``wheels=(c_L, c_R, c_b, b)``, noise on the counts) drives 10 minutes of straight runs both ways,
arcs of several radii and turns on the spot at 0.15–0.5 m/s, its odometry at 50 Hz against a mocap at
100 Hz (0.3 mm jitter) on its own clock (offset 0.2 s, the setup says ``clock_offset: auto``; the
body's pose stated). 100 bags: 2.7 GB of ROS1 bags, 9 million messages.

Each contender runs in a fresh process (``python -m jou_lib …``), in turn, the order rotated from
round to round; the table gives the median wall time and CPU time (user + system of the process and
its workers). The baseline of the same run is ``jou extract --jobs 2`` of the same bags (the legs
without the calibration); ``jou calibrate --jobs 2`` is timed in all and with its report's figures,
once per ``--tree NAME=PATH`` (``PYTHONPATH=PATH``: an older commit, say ``git archive`` of it, as
``before``, this checkout as ``after``), alternating in the same rounds, so before and after share the
machine's load; the first tree is the baseline of the before/after ratio, and every tree's outputs are
compared with the first's (byte for byte; index.html's figures by their pixels). Not a test: nothing
asserts a time.

Usage: ``.venv/bin/python benchmarks/bench_calibrate.py [--bags 100] [--minutes 10] [--rounds 2]
[--tree before=PATH --tree after=.]`` (other ``--bags``/``--minutes`` are made into
``build/bench/calibrate_BxM/``)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import resource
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


def _timed(cmd: list[str], env: dict | None = None, cwd: Path | None = None) -> dict:
    """One fresh process: its wall time, its CPU time (user + system, children included), the load, its stdout."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=cwd)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode:
        raise SystemExit(f"bench_calibrate: {' '.join(cmd[:4])} … failed: {(res.stderr.strip().splitlines() or ['?'])[-1]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall": wall, "cpu": cpu, "load": load, "stdout": res.stdout.strip()}


#: The files of ``jou calibrate`` compared between the trees (byte for byte; index.html without its figures).
COMPARED = ("calibration.yaml", "diff_drive_controller.ros1.yaml", "diff_drive_controller.ros2.yaml", "robot_localization.ros1.yaml",
            "robot_localization.ros2.yaml", "MODEL.yaml", "legs.csv", "index.html")  # fmt: skip
_PNG = re.compile(rb"data:image/png;base64,[A-Za-z0-9+/=]+")


def same_outputs(a: Path, b: Path) -> list[str]:
    """The files of two ``jou calibrate`` folders that differ (index.html: its text with each figure's PNG data left
    out, then the figures' pixels; the figures' bytes may differ where matplotlib's PNG encoding does)."""
    bad = []
    for name in COMPARED:
        fa, fb = a / name, b / name
        if fa.is_file() != fb.is_file():
            bad.append(name + " (written by one only)")
        elif fa.is_file() and fa.read_bytes() != fb.read_bytes():
            if name != "index.html" or _PNG.sub(b"", fa.read_bytes()) != _PNG.sub(b"", fb.read_bytes()):
                bad.append(name)
            elif not _same_pixels(_PNG.findall(fa.read_bytes()), _PNG.findall(fb.read_bytes())):
                bad.append(name + " (figures' pixels)")
    return bad


def _same_pixels(pa: list[bytes], pb: list[bytes]) -> bool:
    import base64
    import io

    import numpy as np
    from PIL import Image

    def rgba(uri: bytes):
        return np.asarray(Image.open(io.BytesIO(base64.b64decode(uri.split(b",", 1)[1]))).convert("RGBA"))

    return len(pa) == len(pb) and all(np.array_equal(rgba(x), rgba(y)) for x, y in zip(pa, pb))


def _describe(tree: Path) -> str:
    """A checkout as its commit (and whether it has changes), not its path."""
    try:
        sha = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                             check=True).stdout.strip()  # fmt: skip
        dirty = subprocess.run(["git", "-C", str(tree), "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, check=True).stdout.strip()  # fmt: skip
        return sha + (" with uncommitted changes" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "a checkout (no git)"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bags", type=int, default=100)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--folder", default=None, help="where the bags are made (default build/bench/calibrate, or calibrate_BxM "
                    "for another --bags/--minutes)")  # fmt: skip
    ap.add_argument("--tree", action="append", default=[], metavar="NAME=PATH",
                    help="a checkout whose jou_lib `jou calibrate` runs (PYTHONPATH); repeatable, the first is the baseline "
                         "of the before/after ratio (default: after=this checkout)")  # fmt: skip
    args = ap.parse_args(argv)
    default = "calibrate" if (args.bags, args.minutes) == (100, 10.0) else f"calibrate_{args.bags}x{args.minutes:g}"
    folder = Path(args.folder) if args.folder else ROOT / "build" / "bench" / default
    bags = make_bags(folder, args.bags, args.minutes, args.jobs)
    setup = folder / "setup.yaml"
    size = sum(b.stat().st_size for b in bags)
    trees = {k: Path(v).resolve() for k, v in (t.split("=", 1) for t in args.tree)} if args.tree else {"after": ROOT}
    for tree in trees.values():  # as installed: no timed process compiles jou_lib
        subprocess.run([sys.executable, "-m", "compileall", "-q", str(tree / "jou_lib")], check=True, capture_output=True)
    py = [sys.executable, "-m", "jou_lib"]
    run_dir = folder / "runs"
    run_dir.mkdir(exist_ok=True)
    contenders = {"jou extract (baseline)": (py + ["extract", str(folder / "bags"), "--setup", str(setup), "--jobs", str(args.jobs),
                                                   "--out", str(run_dir / "LEGS.csv")], None)}  # fmt: skip
    for name, tree in trees.items():
        env = {**os.environ, "PYTHONPATH": str(tree)}  # the tree's jou_lib before the installed one
        contenders[f"jou calibrate, {name}"] = (py + ["calibrate", str(setup), str(folder / "bags"), "--jobs", str(args.jobs),
                                                      "--out", str(run_dir / name)], env)  # fmt: skip
    runs: dict[str, list[dict]] = {k: [] for k in contenders}
    names = list(contenders)
    for r in range(args.rounds):
        for name in names[r % len(names):] + names[: r % len(names)]:
            cmd, env = contenders[name]
            runs[name].append(_timed(cmd, env, cwd=run_dir))  # cwd: not this checkout, which -m would put first
    cpus = len(os.sched_getaffinity(0))
    loads = [x["load"] for v in runs.values() for x in v]
    print(f"jou calibrate: {len(bags)} bags of {args.minutes:g} min ({size / 1e9:.2f} GB), --jobs {args.jobs}, {cpus} CPUs, "
          f"{args.rounds} rounds, load (1 min) {min(loads):.1f}-{max(loads):.1f} (median {statistics.median(loads):.1f})")  # fmt: skip
    print("trees: " + ", ".join(f"{k} = {_describe(v)}" for k, v in trees.items()) + "\n")
    first = f"jou calibrate, {next(iter(trees))}"
    med = {k: statistics.median(x["wall"] for x in v) for k, v in runs.items()}
    cpu = {k: statistics.median(x["cpu"] for x in v) for k, v in runs.items()}
    print(f"| contender | median s | min s | CPU s (median) | ratio to jou extract | ÷ {first} (wall) | (CPU) |")
    print("|---|---|---|---|---|---|---|")
    for name in names:
        ratio = f"{med[first] / med[name]:.2f}×" if name.startswith("jou calibrate") else ""
        cratio = f"{cpu[first] / cpu[name]:.2f}×" if name.startswith("jou calibrate") else ""
        print(f"| {name} | {med[name]:.1f} | {min(x['wall'] for x in runs[name]):.1f} | {cpu[name]:.1f} | "
              f"{med[name] / med[names[0]]:.2f} | {ratio} | {cratio} |")  # fmt: skip
    ref = run_dir / next(iter(trees))
    for name in list(trees)[1:]:
        bad = same_outputs(ref, run_dir / name)
        print(f"\noutputs of {name} against {next(iter(trees))}: " + ("identical (" + ", ".join(n for n in COMPARED if (ref / n).is_file())
                                                                         + "; index.html's figures by their pixels)" if not bad
                                                                         else "DIFFER: " + ", ".join(bad)))  # fmt: skip
    last = f"jou calibrate, {list(trees)[-1]}"
    target = 20.0 if (args.bags, args.minutes) == (100, 10.0) else None
    if target is not None:
        print(f"\ntarget: under {target:g} s for 100 bags of 10 min: {'met' if med[last] < target else 'NOT met'} ({med[last]:.1f} s)")
    print(f"\n{runs[last][-1]['stdout'].replace(str(run_dir) + os.sep, '')}")
    return 0 if math.isfinite(med[last]) else 1


if __name__ == "__main__":
    sys.exit(main())
