"""``jou extract --scheduler local:2`` against ``--jobs 2`` on many small bags: wall time and the peak
memory of the command's process and of its largest worker, as the number of bags grows.

Usage: ``.venv/bin/python benchmarks/bench_dask.py [--bags 100 1000] [--seconds 4]``

The bags are short runs of the synthetic robot (tests/synth_robot.py: a straight run and back against a
mocap, written once into build/bench/dask/). Each contender is a fresh ``jou extract`` process; its
process tree is sampled every 0.1 s (psutil) for the resident memory of the command itself and of its
largest child (a pool worker, or a Dask nanny's worker). What it shows: whether the scheduler's and a
worker's memory grow with the number of bags (the results are released once taken), and the cost of
starting a local cluster against a process pool on the same machine.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
OUT = ROOT / "build" / "bench" / "dask"
SETUP = """name: bench
topics: {odom_filtered: /odom}
reference: {kind: pose, topic: /mocap/robot/pose, body_in_base: [0, 0, 0], clock_offset: 0}
legs: {split: distance, length: 0.2}
groups: {by: measured, vx_edges: [-0.3, -0.05, 0.05, 0.3], vtheta_edges: [-1, 1]}
"""


def _bags(n: int, seconds: float) -> Path:
    import synth_robot as S

    folder = OUT / f"{n}"
    if len(list(folder.glob("*.bag"))) == n:
        return folder
    folder.mkdir(parents=True, exist_ok=True)
    drive = S.straight_run(0.1, 0.1 * seconds / 2, still_s=0.5)
    for k in range(n):
        S.record(drive, jitter_m=3e-4, seed=k).write(folder / f"run{k:04d}.bag")
    return folder


def _run(argv: list[str]) -> tuple[float, float, float]:
    """Wall time (s), peak RSS of the command (MB) and of its largest descendant (MB)."""
    t0 = time.perf_counter()
    p = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    me = psutil.Process(p.pid)
    top, child = 0.0, 0.0
    while p.poll() is None:
        try:
            top = max(top, me.memory_info().rss / 2**20)
            for c in me.children(recursive=True):
                child = max(child, c.memory_info().rss / 2**20)
        except psutil.Error:
            pass
        time.sleep(0.1)
    wall = time.perf_counter() - t0
    if p.returncode:
        raise SystemExit(f"bench_dask: {' '.join(argv)} exited {p.returncode}")
    return wall, top, child


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bags", type=int, nargs="+", default=[100, 1000])
    ap.add_argument("--seconds", type=float, default=4.0, help="length of each run (s)")
    args = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    setup = OUT / "setup.yaml"
    setup.write_text(SETUP)
    jou = [sys.executable, "-m", "jou_lib"]
    print(f"{'bags':>6} {'contender':<22} {'wall s':>8} {'command MB':>11} {'worker MB':>10} {'ratio':>7}")
    for n in args.bags:
        folder = _bags(n, args.seconds)
        base = _run([*jou, "extract", str(folder), "--setup", str(setup), "--out", str(OUT / "jobs.csv"), "--jobs", "2"])
        dask = _run([*jou, "extract", str(folder), "--setup", str(setup), "--out", str(OUT / "dask.csv"),
                     "--scheduler", "local:2"])  # fmt: skip
        same = (OUT / "jobs.csv").read_bytes() == (OUT / "dask.csv").read_bytes()
        for name, (wall, top, child) in (("--jobs 2 (baseline)", base), ("--scheduler local:2", dask)):
            print(f"{n:>6} {name:<22} {wall:8.1f} {top:11.0f} {child:10.0f} {wall / base[0]:7.2f}")
        print(f"{n:>6} {'same legs':<22} {str(same):>8}")


if __name__ == "__main__":
    main()
