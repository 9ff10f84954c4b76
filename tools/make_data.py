"""Make the default datasets under data/ (``make data``); each is skipped when already present.

The thesis's published tables (data/thesis/) and the real bags (data/real/) are committed; the
simulated experiments are written here by the same library calls as ``jou simulate``.
"""

from __future__ import annotations

import importlib
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIM = ROOT / "data" / "sim"
sys.path.insert(0, str(ROOT))  # jou_lib from this checkout
from jou_lib.fpenv import apply_pinned_environment  # noqa: E402

apply_pinned_environment()  # before numpy loads: the same floating-point paths on every machine (README)

#: (folder, module, function, keyword arguments): the default datasets, with their seeds.
DATASETS = [
    ("uncertainty", "jou_lib.simulate", "simulate_uncertainty", {"seed": 1}),
    ("sensors", "jou_lib.simulate", "simulate_sensors", {"seed": 2}),
    ("vive_leica", "jou_lib.simulate", "simulate_vive_leica", {"seed": 3}),
    ("../imported", "jou_lib.importers.datasets", "import_datasets", {"source": ROOT / "data" / "real"}),  # real robots' logs as bags
]


def main() -> int:
    for folder, module, func, kwargs in DATASETS:
        out = SIM / folder
        if (out / ".complete").exists():
            continue
        fn = getattr(importlib.import_module(module), func)
        t0 = time.perf_counter()
        fn(out, **kwargs)
        (out / ".complete").write_text("")
        print(f"make data: data/sim/{folder} in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
