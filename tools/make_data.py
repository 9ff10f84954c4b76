"""Make the default datasets under data/ (``make data``); each is skipped when already made by the
same code with the same arguments (its ``.complete`` records both: :func:`jou_lib.simulate.source_fingerprint`).

The thesis's published tables (data/thesis/) and the real bags (data/real/) are committed; the
simulated experiments are written here by the same library calls as ``jou simulate``. The datasets do
not depend on each other: those to be made are made side by side, a process each, as many at a time as
this process may use CPUs (``--jobs``); each is what it would be made alone.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIM = ROOT / "data" / "sim"
sys.path.insert(0, str(ROOT))  # jou_lib from this checkout
from jou_lib.fpenv import apply_pinned_environment  # noqa: E402

apply_pinned_environment(override=True)  # before numpy loads: the same floating-point paths on every machine (docs/reproducibility.md)

#: (folder, module, function, keyword arguments): the default datasets, with their seeds.
DATASETS = [
    ("uncertainty", "jou_lib.simulate", "simulate_uncertainty", {"seed": 1}),
    ("sensors", "jou_lib.simulate", "simulate_sensors", {"seed": 2}),
    ("vive_leica", "jou_lib.simulate", "simulate_vive_leica", {"seed": 3}),
    ("../imported", "jou_lib.importers.datasets", "import_datasets", {"source": ROOT / "data" / "real"}),  # real robots' logs as bags
]


def make(out: Path, module: str, func: str, kwargs: dict) -> float:
    """Make one dataset (in a worker process); its time in seconds."""
    t0 = time.perf_counter()
    getattr(importlib.import_module(module), func)(out, **kwargs)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=len(os.sched_getaffinity(0)), help="datasets made side by side")
    args = ap.parse_args(argv)
    from jou_lib.simulate import source_fingerprint

    todo = []
    for folder, module, func, kwargs in DATASETS:
        out = SIM / folder
        marker = out / ".complete"
        # the code that made it and its arguments: data of an older simulator is made anew
        key = f"{module}.{func} {sorted((k, str(Path(v).relative_to(ROOT)) if isinstance(v, Path) else v) for k, v in kwargs.items())} {source_fingerprint()}"
        if marker.is_file() and marker.read_text(encoding="utf-8") == key:
            continue
        if marker.exists():
            marker.unlink()
            print(f"make data: {out.resolve().relative_to(ROOT)} was made by other code or arguments: making it anew")
        todo.append((out, module, func, kwargs, key))
    if not todo:
        return 0
    with ProcessPoolExecutor(max(1, min(args.jobs, len(todo)))) as pool:
        runs = [(out, key, pool.submit(make, out, module, func, kwargs)) for out, module, func, kwargs, key in todo]
        for out, key, run in runs:
            seconds = run.result()
            (out / ".complete").write_text(key, encoding="utf-8")
            print(f"make data: {out.resolve().relative_to(ROOT)} in {seconds:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
