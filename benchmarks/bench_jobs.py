"""``jou extract --jobs``: what worker processes gain over one process, on the 17 default bags and on
50 bags (the default experiment's bags listed three times over, as other trajectories).

Each configuration runs in a fresh process (``python -m jou_lib extract …``), alternating with the
others, the order rotated from round to round; the table gives the median wall time and its ratio
to ``--jobs 1`` of the same bag set, measured in the same command, and the peak resident set of the
largest of its processes (``ru_maxrss``, read by bench_extract.py's untimed launcher). Not a test:
nothing asserts a time.

Usage: ``.venv/bin/python benchmarks/bench_jobs.py [--rounds 3] [--jobs 1 2]``
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIM = ROOT / "data" / "sim" / "uncertainty"
LAUNCHER = ROOT / "benchmarks" / "bench_extract.py"  # its --measure: wall time and peak RSS of a command


def _bag_sets(tmp: Path) -> dict[str, list[Path]]:
    """The default baglists (17 bags) and a set of 50 bags: the 17 three times over, copied (not
    linked: jou counts one file given twice once), each a trajectory of its own, less one."""
    lists = sorted(SIM.glob("*.baglist"))
    if not lists:
        sys.exit("bench_jobs: no data/sim/uncertainty: run `make data` first")
    bags = sorted(SIM.glob("*.bag"))
    many = tmp / "fifty"
    many.mkdir()
    out = []
    for k in range(3):
        for bag in bags:
            copy = many / f"copy{k}_{bag.name}"
            shutil.copyfile(bag, copy)
            out.append(copy)
    return {f"{len(bags)} default bags (baglists)": lists, f"{len(out[:50])} bags": out[:50]}


def _run(inputs: list[Path], jobs: int, out: Path) -> tuple[float, float]:
    """Wall time (s) and the largest process's peak resident set (MB) of one ``jou extract``."""
    cmd = [sys.executable, "-m", "jou_lib", "extract", *map(str, inputs), "--jobs", str(jobs), "--out", str(out)]
    res = subprocess.run([sys.executable, str(LAUNCHER), "--measure", *cmd], check=True, capture_output=True, text=True)
    got = json.loads(res.stdout.strip().splitlines()[-1])
    if "error" in got:
        raise SystemExit(f"bench_jobs: jou extract failed: {got['error']}")
    return got["wall"], got["peak_mb"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--jobs", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="bench_jobs."))
    try:
        sets = _bag_sets(tmp)
        times: dict[tuple[str, int], list[float]] = {}
        peaks: dict[tuple[str, int], list[float]] = {}
        configs = [(name, j) for name in sets for j in args.jobs]
        for r in range(args.rounds):
            order = configs[r % len(configs):] + configs[: r % len(configs)]
            for name, j in order:
                out = tmp / f"legs_{j}.csv"
                wall, peak = _run(sets[name], j, out)
                times.setdefault((name, j), []).append(wall)
                peaks.setdefault((name, j), []).append(peak)
        # the output does not depend on --jobs
        same = {}
        for name in sets:
            texts = set()
            for j in args.jobs:
                _run(sets[name], j, tmp / f"check_{j}.csv")
                texts.add((tmp / f"check_{j}.csv").read_bytes())
            same[name] = len(texts) == 1
        cpus = len(os.sched_getaffinity(0))
        print(f"jou extract --jobs, {args.rounds} rounds, {cpus} CPUs, median wall time (s), load average "
              f"(1 min) at the end {os.getloadavg()[0]:.2f}\n")
        print("| bags | --jobs | median s | min s | ratio to --jobs 1 | peak MB (largest process) | same LEGS.csv |")
        print("|---|---|---|---|---|---|---|")
        for name in sets:
            base = statistics.median(times[(name, args.jobs[0])])
            for j in args.jobs:
                t = times[(name, j)]
                print(f"| {name} | {j} | {statistics.median(t):.2f} | {min(t):.2f} | {statistics.median(t) / base:.2f} | "
                      f"{max(peaks[(name, j)]):.0f} | {same[name]} |")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
