"""Benchmark: extracting the topics of a ROS1 bag into tables (GitHub issue "Speed: bag extraction
near the I/O limit"). Not a test: it only measures and prints.

Generates (or takes, ``--bag``) Jackal bags of 15 min and 1 h with five topics — raw and filtered
odometry (nav_msgs/Odometry, 50 + 50 Hz), the IMU (sensor_msgs/Imu, 76 Hz), cmd_vel
(geometry_msgs/Twist, 20 Hz) and the Vive tracker pose (geometry_msgs/PoseStamped, 130 Hz), about
326 messages/s, 449 MB/h uncompressed — written by ``jou_lib.io.bags.write_bag`` uncompressed, lz4
and bz2. Then it times, in one run and alternating (each contender in a fresh process, the order
rotated from round to round):

=================  ===========================================================================
``cat``            ``cat BAG > /dev/null`` (the I/O floor)
``python read``    ``open(BAG, 'rb').read()``: the whole file into memory in Python
``decompress x2``  compressed bags: every chunk decompressed by two threads (the chunks located
                   beforehand, untimed) — the floor for bz2
``jou``            ``jou_lib.io.bags.read_topics``: all five topics into DataFrames
``jou arrays``     ``jou_lib.io.bags.read_columns``: the same into numpy arrays (no pandas)
``jou odom``       the same, one topic (``/jackal_velocity_controller/odom``)
``jou rosbags``    ``read_topics`` with ``FAST_READER = False``: jou's rosbags path
``rosbags``        ``rosbags.rosbag1.Reader`` + ``deserialize_ros1`` of every message of the topics
``AnyReader``      ``rosbags.highlevel.AnyReader`` + ``deserialize`` of every message
``bagpy``          ``bagreader(BAG).message_by_topic(topic)`` (a CSV per topic), when installed
``evo``            ``evo.tools.file_interface.read_bag_trajectory`` of the odometry, when installed
=================  ===========================================================================

and prints a table of wall time (median over the rounds), messages/s, MB/s, peak memory (the
process's peak resident set, VmHWM, imports included, and that peak less the resident set
just before the timed part) and the ratios, then the issue's goals, met or not.

Those time the reading inside a process that has already imported what it needs (pandas included:
the reader imports it only to make the tables). A user starts a
process (``jou export``, a script, a ``--jobs`` worker), so the *process* contenders time whole
fresh processes, from the start of the interpreter to its exit, with their CPU time and peak resident set
(``ru_maxrss`` of the process, read by a small launcher that starts it and is not timed):

=========================  =====================================================================
``proc python start``      ``python -c pass``: the interpreter alone
``proc import pandas``     ``python -c "import pandas"``: what the array reader does not pay
``proc import reader``     ``python -c "from jou_lib.io.bags import read_columns"``: the array
                           reader's start-up (numpy and the reader's modules)
``proc python read``       ``python -c "open(BAG, 'rb').read()"``
``proc jou read_columns``  ``python -c "from jou_lib.io.bags import read_columns; read_columns(BAG,
                           [the five topics])"`` → numpy arrays, no pandas
``proc jou read_topics``   ``python -c "from jou_lib.io.bags import read_topics; read_topics(BAG,
                           [the five topics])"`` → DataFrames (of those arrays)
``proc jou export``        ``python -m jou_lib export BAG --out DIR`` (what ``jou export`` runs):
                           every supported topic to Parquet, into a new folder each time
``proc rosbags``           ``python -c`` with rosbags' ``Reader`` + ``deserialize_ros1`` of every
                           message of the five topics (the baseline of the ratios)
=========================  =====================================================================

``proc jou read_columns, 1 BLAS thread`` is ``proc jou read_columns`` with ``OPENBLAS_NUM_THREADS=1``:
numpy's OpenBLAS otherwise starts a thread per CPU when numpy is imported, which spins for a while
(≈ 0.08 s of CPU here) beside the reader's two threads, though nothing in the process uses BLAS.

The jou process contenders run once per ``--tree NAME=PATH`` (``PYTHONPATH=PATH``: say ``before``,
a ``git worktree`` of an older commit, against ``after``, this checkout, the default), alternating
with the others in the same rounds, so "before" and "after" share the machine's load. A tree whose
``jou_lib.io.bags`` does not export ``read_columns`` is run with ``jou_lib.io.bags.reader``'s (it
fails where there is none). Each tree's ``jou_lib`` is byte-compiled first (untimed), as an installed
package is, so that no process pays for compiling it (``PYTHONDONTWRITEBYTECODE`` would otherwise
make every process compile it again).

    .venv/bin/python benchmarks/bench_extract.py                 # generate into build/bench/, run
    .venv/bin/python benchmarks/bench_extract.py --rounds 5 --slow-rounds 2
    .venv/bin/python benchmarks/bench_extract.py --bag my.bag --contenders jou rosbags
    git worktree add --detach ../jou-before 5f64f0f     # an older commit, outside this checkout
    .venv/bin/python benchmarks/bench_extract.py --durations 3600 --compressions none \
        --contenders "proc python read" "proc jou read_topics" "proc jou export" "proc rosbags" \
        --tree before=../jou-before --tree after=. --rounds 5 --slow-rounds 2
    .venv/bin/python benchmarks/bench_extract.py --durations 3600 --compressions none --rounds 5 \
        --slow-rounds 2 --contenders "proc python start" "proc import pandas" "proc import reader" \
        "proc jou read_columns" "proc jou read_topics" "proc rosbags"   # arrays, DataFrames, rosbags

The slow contenders (rosbags, AnyReader, jou rosbags, bagpy, evo, proc rosbags) run in the first
``--slow-rounds`` rounds only (default 1), still alternating with the others.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

ODOM = "/jackal_velocity_controller/odom"
TOPICS = {  # topic: (msgtype, rate Hz, frame_id, child_frame_id)
    ODOM: ("nav_msgs/msg/Odometry", 50.0, "odom", "base_link"),
    "/odometry/filtered": ("nav_msgs/msg/Odometry", 50.0, "odom", "base_link"),
    "/imu/data": ("sensor_msgs/msg/Imu", 76.0, "imu_link", ""),
    "/cmd_vel": ("geometry_msgs/msg/Twist", 20.0, "", ""),
    "/vive/pose": ("geometry_msgs/msg/PoseStamped", 130.0, "vive", ""),
}
FAST = ["cat", "python read", "decompress x2", "jou", "jou arrays", "jou odom"]
SLOW = ["jou rosbags", "rosbags", "AnyReader", "bagpy", "evo"]
ONE_BLAS_THREAD = "proc jou read_columns, 1 BLAS thread"
PROC_FAST = ["proc python start", "proc import pandas", "proc import reader", "proc python read",
             "proc jou read_columns", ONE_BLAS_THREAD, "proc jou read_topics", "proc jou export"]  # fmt: skip
PROC_SLOW = ["proc rosbags"]
PROC = PROC_FAST + PROC_SLOW
PER_TREE = ["proc import reader", "proc jou read_columns", ONE_BLAS_THREAD, "proc jou read_topics", "proc jou export"]
T0 = 1_700_000_000 * 10**9


# ---------------------------------------------------------------------------------------------
# The bags
# ---------------------------------------------------------------------------------------------


def make_tables(duration_s: float, seed: int = 0) -> dict:
    """Random-valued tables of the five topics (stamps a few ms before the receive times)."""
    import numpy as np
    import pandas as pd

    from jou_lib.io import bags

    rng = np.random.default_rng(seed)
    out = {}
    for k, (topic, (msgtype, hz, frame_id, child)) in enumerate(TOPICS.items()):
        n = int(duration_s * hz)
        t = T0 + 100_000 * k + np.round(np.arange(n) * (1e9 / hz)).astype(np.int64) + rng.integers(0, 200_000, n)
        data = {"stamp_ns": t if msgtype.endswith("/Twist") else t - rng.integers(100_000, 5_000_000, n), "time_ns": t}
        for c in bags.columns(msgtype)[2:]:
            data[c] = rng.normal(size=n)
        df = pd.DataFrame(data)
        df.attrs.update(frame_id=frame_id, child_frame_id=child)
        out[topic] = (msgtype, df)
    return out


def make_bags(out: Path, durations: list[float], compressions: list[str]) -> list[Path]:
    from jou_lib.io import bags

    paths = []
    for duration in durations:
        tables = None
        for comp in compressions:
            path = out / f"jackal_{_label(duration)}_{comp}.bag"
            if not path.exists():
                tables = tables or make_tables(duration)
                t = time.perf_counter()
                bags.write_bag(path, tables, compression=None if comp == "none" else comp)
                mb, s = path.stat().st_size / 1e6, time.perf_counter() - t
                print(f"wrote {path} ({mb:.0f} MB) in {s:.0f} s", flush=True)
            paths.append(path)
    return paths


def _label(duration: float) -> str:
    return f"{duration / 3600:g}h" if duration >= 3600 else f"{duration / 60:g}min"


# ---------------------------------------------------------------------------------------------
# The contenders (each run in a child process: python bench_extract.py --child NAME BAG)
# ---------------------------------------------------------------------------------------------


def _status_mb(field: str) -> float:
    """VmRSS (now) or VmHWM (the peak since this process started: unlike ``ru_maxrss`` it does
    not carry the parent's peak over ``exec``) of this process, in MB."""
    with open("/proc/self/status") as fh:
        line = next(line for line in fh if line.startswith(field + ":"))
    return int(line.split()[1]) * 1024 / 1e6


def _rss_mb() -> float:
    return _status_mb("VmRSS")


def _topics(bag: Path) -> list[str]:
    from jou_lib.io import bags

    return [t for t, mt in bags.list_topics(bag).items() if mt in bags.SUPPORTED_MSGTYPES]


def child(name: str, bag: Path) -> dict:
    """Run one contender once; return wall time, messages and memory."""
    topics = _topics(bag) if name not in ("cat", "python read") else []
    if name == "python read":
        start, base = time.perf_counter(), _rss_mb()
        with open(bag, "rb") as fh:
            n = len(fh.read())
        return _result(start, base, 0, bytes_read=n)
    if name == "decompress x2":
        from concurrent.futures import ThreadPoolExecutor

        from rosbags.rosbag1 import Reader

        with Reader(bag) as reader:  # locate the chunks (untimed)
            chunks = list(reader.chunks.values())
            start, base = time.perf_counter(), _rss_mb()
            fd = os.open(bag, os.O_RDONLY)

            def one(c: object) -> int:
                return len(c.decompressor(os.pread(fd, c.datasize, c.datapos)))  # type: ignore[attr-defined]

            with ThreadPoolExecutor(2) as pool:
                n = sum(pool.map(one, chunks))
            os.close(fd)
        return _result(start, base, 0, bytes_out=n)
    if name == "jou arrays":  # no pandas: it is neither imported nor needed
        from jou_lib.io import bags

        start, base = time.perf_counter(), _rss_mb()
        cols = bags.read_columns(bag, topics, progress=False)
        assert "pandas" not in sys.modules
        return _result(start, base, sum(len(c.data["time_ns"]) for c in cols.values()))
    if name in ("jou", "jou odom", "jou rosbags"):
        import pandas  # noqa: F401 - imported before the timer: in-process is reading, not starting (proc … is)

        from jou_lib.io import bags

        bags.reader.FAST_READER = name != "jou rosbags"
        want = [ODOM] if name == "jou odom" else topics
        start, base = time.perf_counter(), _rss_mb()
        tables = bags.read_topics(bag, want, progress=False)
        return _result(start, base, sum(len(df) for df in tables.values()))
    if name == "rosbags":
        from rosbags.rosbag1 import Reader
        from rosbags.typesys import Stores, get_typestore

        ts = get_typestore(Stores.ROS1_NOETIC)
        start, base = time.perf_counter(), _rss_mb()
        n = 0
        with Reader(bag) as reader:
            conns = [c for c in reader.connections if c.topic in topics]
            for conn, _, raw in reader.messages(connections=conns):
                ts.deserialize_ros1(raw, conn.msgtype)
                n += 1
        return _result(start, base, n)
    if name == "AnyReader":
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        start, base = time.perf_counter(), _rss_mb()
        n = 0
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as reader:
            conns = [c for c in reader.connections if c.topic in topics]
            for conn, _, raw in reader.messages(connections=conns):
                reader.deserialize(raw, conn.msgtype)
                n += 1
        return _result(start, base, n)
    if name == "bagpy":
        import bagpy  # noqa: F401 - fail early if missing
        import pandas as pd

        with tempfile.TemporaryDirectory() as tmp:  # bagpy writes its CSVs in a folder beside the bag
            link = Path(tmp) / bag.name
            link.symlink_to(bag.resolve())
            start, base = time.perf_counter(), _rss_mb()
            reader = bagpy.bagreader(str(link), verbose=False)
            n = sum(len(pd.read_csv(reader.message_by_topic(t), usecols=[0])) for t in topics)
            return _result(start, base, n)
    if name == "evo":
        from evo.tools import file_interface
        from rosbags.rosbag1 import Reader

        start, base = time.perf_counter(), _rss_mb()
        with Reader(bag) as reader:
            traj = file_interface.read_bag_trajectory(reader, ODOM)
        return _result(start, base, traj.num_poses)
    raise SystemExit(f"unknown contender {name}")


def _result(start: float, base: float, messages: int, **extra: int) -> dict:
    wall = time.perf_counter() - start
    peak = _status_mb("VmHWM")
    return {"wall": wall, "messages": messages, "peak_mb": peak, "base_mb": base, **extra}


# ---------------------------------------------------------------------------------------------
# The process contenders (a fresh interpreter each, timed from its start to its exit)
# ---------------------------------------------------------------------------------------------

ROSBAGS_CODE = """\
import sys
from rosbags.rosbag1 import Reader
from rosbags.typesys import Stores, get_typestore
ts = get_typestore(Stores.ROS1_NOETIC)
with Reader(sys.argv[1]) as reader:
    conns = [c for c in reader.connections if c.topic in sys.argv[2:]]
    for conn, _, raw in reader.messages(connections=conns):
        ts.deserialize_ros1(raw, conn.msgtype)
"""


def _bags_module(tree: Path) -> str:
    """The bag package of a checkout: ``jou_lib.io.bags`` since the layers, ``jou_lib.bags`` before."""
    return "jou_lib.io.bags" if (tree / "jou_lib" / "io" / "bags").is_dir() else "jou_lib.bags"


def proc_command(name: str, bag: Path, topics: list[str], tree: Path | None, out: Path) -> list[str]:
    py = sys.executable
    if name == "proc python start":
        return [py, "-c", "pass"]
    if name == "proc import pandas":
        return [py, "-c", "import pandas"]
    if name in ("proc import reader", "proc jou read_columns"):
        assert tree is not None
        mod = _bags_module(tree)
        code = f"import sys\ntry:\n    from {mod} import read_columns\nexcept ImportError:\n" \
               f"    from {mod}.reader import read_columns\n"  # fmt: skip
        if name == "proc jou read_columns":
            code += "read_columns(sys.argv[1], sys.argv[2:])\n"
        return [py, "-c", code, str(bag), *topics]
    if name == "proc python read":
        return [py, "-c", "import sys; open(sys.argv[1], 'rb').read()", str(bag)]
    if name == "proc jou read_topics":
        assert tree is not None
        code = f"import sys; from {_bags_module(tree)} import read_topics; read_topics(sys.argv[1], sys.argv[2:])"
        return [py, "-c", code, str(bag), *topics]
    if name == "proc jou export":
        return [py, "-m", "jou_lib", "export", str(bag), "--out", str(out)]
    if name == "proc rosbags":
        return [py, "-c", ROSBAGS_CODE, str(bag), *topics]
    raise SystemExit(f"unknown contender {name}")


def measure(cmd: list[str]) -> dict:
    """Run ``cmd`` (the launcher: ``bench_extract.py --measure CMD…``, itself untimed) and return its
    wall time, CPU time (user + system, all its threads) and peak resident set. ``ru_maxrss`` of the
    children counts the launcher's own few MB too (the child starts as a copy of it), so it is a
    floor of about 10 MB, not an overhead. On a shared machine the CPU time varies less than the
    wall time: a process's CPU seconds do not count the time it waited for a core."""
    start = time.perf_counter()
    proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - start
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    peak = usage.ru_maxrss * 1024 / 1e6  # KiB on Linux
    if proc.returncode:
        return {"error": (proc.stderr.strip().splitlines() or ["?"])[-1][:120]}
    return {"wall": wall, "cpu": usage.ru_utime + usage.ru_stime, "load": os.getloadavg()[0], "messages": 0,
            "peak_mb": peak, "base_mb": float("nan")}  # fmt: skip


def run_process(name: str, bag: Path, topics: list[str], tree: Path | None) -> dict:
    env = dict(os.environ)
    if name == ONE_BLAS_THREAD:  # numpy's OpenBLAS starts a thread per CPU at import, which spins a while
        env["OPENBLAS_NUM_THREADS"] = "1"
        name = "proc jou read_columns"
    if tree is not None:
        env["PYTHONPATH"] = str(tree)  # the checkout's jou_lib before the installed one
    out = Path(tempfile.mkdtemp(prefix="bench_export."))
    try:
        launcher = [sys.executable, __file__, "--measure", *proc_command(name, bag, topics, tree, out / "x")]
        # cwd: a new folder, since `python -c` and `-m` put the working directory first on sys.path
        res = subprocess.run(launcher, capture_output=True, text=True, env=env, cwd=out)
    finally:
        shutil.rmtree(out, ignore_errors=True)
    if res.returncode:
        return {"error": (res.stderr.strip().splitlines() or ["?"])[-1][:120]}
    return json.loads(res.stdout.strip().splitlines()[-1])


def available(name: str) -> bool:
    mod = {"bagpy": "bagpy", "evo": "evo"}.get(name)
    if mod is None:
        return True
    import importlib.util

    return importlib.util.find_spec(mod) is not None


def run(name: str, bag: Path) -> dict:
    if name == "cat":
        start = time.perf_counter()
        subprocess.run(["cat", str(bag)], stdout=subprocess.DEVNULL, check=True)
        return {"wall": time.perf_counter() - start, "messages": 0, "peak_mb": float("nan"), "base_mb": float("nan")}
    proc = subprocess.run([sys.executable, __file__, "--child", name, str(bag)], capture_output=True, text=True)
    if proc.returncode:  # say, bagpy's rosbag on lz4 chunks: "unsupported compression type: lz4"
        return {"error": (proc.stderr.strip().splitlines() or ["?"])[-1][:120]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------------------------


def machine() -> str:
    cpu = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                if line.startswith("model name")), platform.processor())  # fmt: skip
    meminfo = Path("/proc/meminfo").read_text().splitlines()
    mem = int(next(line.split()[1] for line in meminfo if line.startswith("MemTotal")))
    import lz4
    import numpy
    import pandas
    import rosbags

    versions = f"Python {platform.python_version()}, numpy {numpy.__version__}, pandas {pandas.__version__}, " \
               f"rosbags {rosbags.__version__ if hasattr(rosbags, '__version__') else _version('rosbags')}, " \
               f"lz4 {lz4.__version__}"  # fmt: skip
    for pkg in ("bagpy", "evo"):
        if available(pkg):
            versions += f", {pkg} {_version(pkg)}"
    return f"{cpu}, {len(os.sched_getaffinity(0))} CPUs, {mem / 1e6:.0f} GB RAM; {platform.system()} " \
           f"{platform.release()}; {versions}"  # fmt: skip


def _version(pkg: str) -> str:
    from importlib.metadata import version

    return version(pkg)


def report(results: dict, bags_: list[Path], contenders: list[str]) -> list[str]:
    lines = []
    for bag in bags_:
        size = bag.stat().st_size / 1e6
        rows = {name: results[(bag, name)] for name in contenders if results.get((bag, name))}
        if not rows:
            continue
        jou = statistics.median(r["wall"] for r in rows["jou"]) if "jou" in rows else float("nan")
        lines += ["", f"{bag.name}: {size:.0f} MB", "",
                  "| contender | runs | wall s (median) | min s | messages | msg/s | MB/s | peak MB "
                  "| peak − imports MB | × jou |",
                  "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for name, runs in rows.items():
            if "error" in runs[0]:
                lines.append(f"| {name} | failed: {runs[0]['error']} | | | | | | | | |")
                continue
            wall = statistics.median(r["wall"] for r in runs)
            msgs = runs[0]["messages"]
            peak = max(r["peak_mb"] for r in runs)
            above = max(r["peak_mb"] - r["base_mb"] for r in runs)
            rate = f"{msgs / wall:,.0f}" if msgs else ""
            lines.append(f"| {name} | {len(runs)} | {wall:.3f} | {min(r['wall'] for r in runs):.3f} | "
                         f"{msgs or ''} | {rate} | {size / wall:,.0f} | {peak:.0f} | {above:.0f} | "
                         f"{wall / jou:.2f} |")  # fmt: skip
    return lines


def _stat(runs: list[dict], key: str, how: Any = statistics.median) -> float:
    vals = [r[key] for r in runs if "error" not in r and key in r]
    return how(vals) if vals else float("nan")


def report_processes(results: dict, bags_: list[Path], names: list[str]) -> list[str]:
    """The fresh-process table: wall (median, min, max), CPU time (median), peak resident set, and
    rosbags' figure over each: of the median walls, of the minimum walls (the runs least slowed by
    other work) and of the median CPU times."""
    lines = []
    for bag in bags_:
        rows = {n: results[(bag, n)] for n in names if results.get((bag, n))}
        if not rows:
            continue
        ros = rows.get("proc rosbags", [])
        ros_wall, ros_min, ros_cpu = _stat(ros, "wall"), _stat(ros, "wall", min), _stat(ros, "cpu")
        lines += ["", f"{bag.name}, fresh processes (interpreter start to exit):", "",
                  "| contender | runs | wall s (median) | min s | max s | CPU s (median) | peak MB (max) "
                  "| rosbags ÷ this (median wall) | (min wall) | (CPU) |",
                  "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for name, runs in rows.items():
            if "error" in runs[0]:
                lines.append(f"| {name} | failed: {runs[0]['error']} | | | | | | | | |")
                continue
            wall, low, cpu = _stat(runs, "wall"), _stat(runs, "wall", min), _stat(runs, "cpu")
            lines.append(f"| {name} | {len(runs)} | {wall:.3f} | {low:.3f} | {_stat(runs, 'wall', max):.3f} | "
                         f"{cpu:.3f} | {_stat(runs, 'peak_mb', max):.0f} | {ros_wall / wall:.1f} | "
                         f"{ros_min / low:.1f} | {ros_cpu / cpu:.1f} |")  # fmt: skip
    return lines


def goals(results: dict, bags_: list[Path]) -> list[str]:
    def med(bag: Path | None, name: str) -> float:
        runs = [r for r in results.get((bag, name), []) if "error" not in r] if bag else None
        return statistics.median(r["wall"] for r in runs) if runs else float("nan")

    def big(comp: str) -> Path | None:
        cands = [b for b in bags_ if b.name.endswith(f"_{comp}.bag")]
        return max(cands, key=lambda b: b.stat().st_size, default=None)

    def verdict(ok: bool, r: float) -> str:
        return "not run" if r != r else "met" if ok else "NOT met"

    none, bz2 = big("none"), big("bz2")
    out = ["", "Goals (the largest bag of each compression):", ""]
    if none:
        r = med(none, "jou") / med(none, "python read")
        out.append(f"- all five topics within 1.5x of reading the whole file in Python: {r:.2f}x "
                   f"-> {verdict(r <= 1.5, r)}")
        r = med(none, "rosbags") / med(none, "jou")
        out.append(f"- >= 20x rosbags per-message: {r:.1f}x -> {verdict(r >= 20, r)}")
        r = med(none, "bagpy") / med(none, "jou")
        out.append(f"- >= 100x bagpy: {r:.0f}x -> {verdict(r >= 100, r)}")
        runs = [x for x in results.get((none, "jou"), []) if "error" not in x]
        if runs:
            peak = max(x["peak_mb"] for x in runs)
            above = max(x["peak_mb"] - x["base_mb"] for x in runs)
            ok = "met" if peak <= 150 else "met above the imports" if above <= 150 else "NOT met"
            out.append(f"- peak memory <= 150 MB ({none.stat().st_size / 1e6:.0f} MB bag): {peak:.0f} MB resident "
                       f"at most, {above:.0f} MB above the imports -> {ok}")
        base = med(none, "proc rosbags")
        readers = ("proc jou read_columns", "proc jou read_topics", "proc jou export")
        for key in sorted({k for b, k in results if b == none and k.startswith(readers)}):
            runs = [x for x in results[(none, key)] if "error" not in x]
            if not runs:
                continue
            r = base / med(none, key)
            ros = results.get((none, "proc rosbags"), [])
            r_min = _stat(ros, "wall", min) / _stat(runs, "wall", min)
            r_cpu = _stat(ros, "cpu") / _stat(runs, "cpu")
            goal = 10 if "export" in key else 40 if "read_columns" in key else 20
            extra = f" (goal 40x: {'met' if r >= 40 else 'not met'})" if "read_topics" in key else ""
            peak = max(x["peak_mb"] for x in runs)
            out.append(f"- {key}, as a process, >= {goal}x rosbags per-message as a process: {r:.1f}x "
                       f"-> {verdict(r >= goal, r)}{extra} (fastest runs {r_min:.1f}x, CPU time {r_cpu:.1f}x); "
                       f"peak {peak:.0f} MB (goal <= 150: {'met' if peak <= 150 else 'NOT met'})")  # fmt: skip
        for key in sorted({k for b, k in results if b == none and k.startswith("proc jou read_columns")}):
            frames, arrays = med(none, key.replace("read_columns", "read_topics")), med(none, key)
            tree = key[len("proc jou read_columns") :]
            if frames == frames and arrays == arrays:
                out.append(f"- DataFrames as a process cost {frames - arrays:.3f} s more than arrays{tree} "
                           f"({frames:.3f} against {arrays:.3f} s, {frames / arrays:.2f}x); "
                           f"import pandas alone {med(none, 'proc import pandas'):.3f} s")  # fmt: skip
    if bz2:
        r = med(bz2, "jou") / med(bz2, "decompress x2")
        out.append(f"- bz2 within 1.2x of two-thread decompression of the same chunks: {r:.2f}x "
                   f"-> {verdict(r <= 1.2, r)}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--child", nargs=2, metavar=("CONTENDER", "BAG"), help=argparse.SUPPRESS)
    ap.add_argument("--measure", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    ap.add_argument("--bag", action="append", type=Path, help="a bag to use (instead of generating them); repeatable")
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "bench", help="where to generate the bags")
    ap.add_argument("--durations", type=float, nargs="+", default=[900.0, 3600.0], help="bag durations, s")
    ap.add_argument("--compressions", nargs="+", default=["none", "lz4", "bz2"], choices=["none", "lz4", "bz2"])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--slow-rounds", type=int, default=1, help="rounds in which the slow contenders run")
    ap.add_argument("--contenders", nargs="+", default=FAST + SLOW + PROC, choices=FAST + SLOW + PROC)
    ap.add_argument("--tree", action="append", default=[], metavar="NAME=PATH",
                    help="a checkout whose jou_lib the process contenders run (PYTHONPATH); repeatable; "
                         "default: after=this checkout")  # fmt: skip
    ap.add_argument("--markdown", type=Path, help="also write the tables to this file")
    args = ap.parse_args(argv)
    if args.measure:
        print(json.dumps(measure(args.measure)))
        return 0
    if args.child:
        print(json.dumps(child(args.child[0], Path(args.child[1]))))
        return 0

    contenders = [c for c in args.contenders if available(c)]
    for c in set(args.contenders) - set(contenders):
        print(f"{c} is not installed: skipped")
    if args.bag:
        bags_ = [b.resolve() for b in args.bag]
    else:
        args.out.mkdir(parents=True, exist_ok=True)
        bags_ = make_bags(args.out, args.durations, args.compressions)
    trees = dict(t.split("=", 1) for t in args.tree) if args.tree else {"after": str(ROOT)}
    trees = {k: Path(v).resolve() for k, v in trees.items()}
    for tree in trees.values():  # as installed: no process compiles jou_lib (untimed)
        compile_all = [sys.executable, "-m", "compileall", "-q", str(tree / "jou_lib")]
        subprocess.run(compile_all, stdout=subprocess.DEVNULL, check=True)
    expanded = [f"{c} [{t}]" if c in PER_TREE else c for c in contenders for t in (trees if c in PER_TREE else [None])]
    topics = {bag: _topics(bag) for bag in bags_}
    results: dict = {}
    started = time.strftime("%Y-%m-%d %H:%M")
    load0 = os.getloadavg()
    loads = [load0[0]]
    for rnd in range(args.rounds):
        for bag in bags_:
            compressed = not bag.name.endswith("_none.bag") and _compressed(bag)
            names = [c for c in expanded
                     if (c.split(" [")[0] in FAST + PROC_FAST or rnd < args.slow_rounds)
                     and (c != "decompress x2" or compressed)]  # fmt: skip
            k = rnd % len(names)
            for name in names[k:] + names[:k]:  # rotated from round to round
                base, _, tree = name.partition(" [")
                if base in PROC:
                    res = run_process(base, bag, topics[bag], trees[tree.rstrip("]")] if tree else None)
                else:
                    res = run(name, bag)
                loads.append(os.getloadavg()[0])
                results.setdefault((bag, name), []).append(res)
                what = res["error"] if "error" in res else f"{res['wall']:8.3f} s  peak {res['peak_mb']:6.0f} MB"
                print(f"round {rnd + 1} {bag.name:28s} {name:14s} {what}", flush=True)
    head = [f"bench_extract.py, {started}; {machine()}",
            f"load average (1 min) at the start {load0[0]:.2f}, at the end {os.getloadavg()[0]:.2f}, "
            f"median over the runs {statistics.median(loads):.2f} (min {min(loads):.2f}, max {max(loads):.2f}); "
            f"{args.rounds} rounds, slow contenders in {args.slow_rounds}"]  # fmt: skip
    head += [f"trees: {', '.join(f'{k} = {_describe(v)}' for k, v in trees.items())}"]
    inproc = [c for c in contenders if c not in PROC]
    procs = [c for c in expanded if c.split(" [")[0] in PROC]
    lines = head + report(results, bags_, inproc) + report_processes(results, bags_, procs) + goals(results, bags_)
    print("\n".join(lines))
    if args.markdown:
        args.markdown.write_text("\n".join(lines) + "\n")
    return 0


def _describe(tree: Path) -> str:
    """A checkout as its commit (and whether it has changes), not its path."""
    try:
        sha = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, check=True).stdout.strip()  # fmt: skip
        dirty = subprocess.run(["git", "-C", str(tree), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True).stdout.strip()  # fmt: skip
        return sha + (" with uncommitted changes" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "a checkout (no git)"


def _compressed(bag: Path) -> bool:
    from jou_lib.io.bags import fast

    index = fast._read_ros1_index(bag)
    fd = os.open(bag, os.O_RDONLY)
    try:
        return fast._chunk_layout(fd, index.chunks[0], {}).compression != "none"
    finally:
        os.close(fd)


if __name__ == "__main__":
    sys.exit(main())
