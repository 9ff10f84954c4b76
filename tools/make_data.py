"""Make the default datasets under data/ (``make data``); each is skipped when already made by the
same code with the same arguments (its ``.complete`` records both: :func:`jou_lib.simulate.source_fingerprint`).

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
    from jou_lib.simulate import source_fingerprint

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
        fn = getattr(importlib.import_module(module), func)
        t0 = time.perf_counter()
        fn(out, **kwargs)
        marker.write_text(key, encoding="utf-8")
        print(f"make data: {out.resolve().relative_to(ROOT)} in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
