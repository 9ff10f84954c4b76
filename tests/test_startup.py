"""Start-up: what a fresh process imports (an import-graph check, not a timing).

``jou`` is started many times (one bag at a time, in scripts, in ``--jobs`` workers), so the
command line's start and the bag reader import only what they use: no scipy, matplotlib, pandas or
analysis module before a command needs one. Each case runs in a fresh interpreter and reads
``sys.modules`` after the import.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("scipy", "matplotlib", "pandas", "pyarrow")
ANALYSIS = ("jou_lib.models", "jou_lib.pipeline", "jou_lib.studies", "jou_lib.simulate", "jou_lib.importers", "jou_lib.plotting")


def _loaded(code: str) -> set[str]:
    probe = code + "\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))\n"
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    return set(json.loads(res.stdout.splitlines()[-1]))


def _under(modules: set[str], prefixes) -> list[str]:
    return sorted(m for m in modules if any(m == p or m.startswith(p + ".") for p in prefixes))


HELP = "import contextlib, io\nfrom jou_lib.cli import main\nwith contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n    main({argv!r})\n"


@pytest.mark.parametrize("argv", [["--help"], ["extract", "--help"], ["stats", "--help"], ["annotate", "--help"], ["calibrate", "--help"],
                                  ["inspect", "--help"]])
def test_the_command_line_starts_without_numpy(argv):
    mods = _loaded(HELP.format(argv=argv))
    assert "jou_lib.cli" in mods  # the probe ran the command line
    assert not _under(mods, ("numpy", *HEAVY, *ANALYSIS)), _under(mods, ("numpy", *HEAVY, *ANALYSIS))


@pytest.mark.parametrize("code", ["import jou_lib.io.bags", "from jou_lib.io.bags import read_topics, write_bag, export_bag",
                                  "from jou_lib.io.formats import read_legs, read_model, read_stats"])  # fmt: skip
def test_the_io_layer_imports_no_analysis(code):
    mods = _loaded(code)
    heavy = ("scipy", "matplotlib") if "formats" in code else HEAVY  # the formats' readers return DataFrames
    assert not _under(mods, (*heavy, "jou_lib.pipeline", "jou_lib.studies", "jou_lib.simulate", "jou_lib.plotting")), \
        _under(mods, (*heavy, "jou_lib.pipeline", "jou_lib.studies", "jou_lib.simulate", "jou_lib.plotting"))


def test_a_package_namespace_loads_one_module_per_name():
    mods = _loaded("from jou_lib.io.bags import read_topics")
    assert "jou_lib.io.bags.reader" in mods and "jou_lib.io.bags.writer" not in mods and "jou_lib.io.bags.rewrite" not in mods


def test_extract_needs_no_scipy_to_start():
    """A ``--jobs`` worker imports the leg extraction: pandas for its tables, no scipy (the clock and
    body-offset estimators load it when a setup asks for ``auto``)."""
    mods = _loaded("from jou_lib.pipeline.extract import extract_legs")
    assert not _under(mods, ("scipy", "matplotlib", "jou_lib.studies", "jou_lib.plotting", "jou_lib.simulate"))


def test_the_probe_sees_an_import():
    """The check can fail: importing a module that loads scipy shows it."""
    assert _under(_loaded("import jou_lib.models.lever_arm"), ("scipy",))


def test_export_to_parquet_needs_no_pandas(tmp_path):
    """``jou export`` hands the fast reader's arrays to pyarrow: pandas (0.5 s, 80 MB) is not loaded."""
    from pathlib import Path

    bag = Path(__file__).resolve().parents[1] / "data" / "real" / "husky_robot_localization_test1.bag"
    mods = _loaded(f"from jou_lib.cli import main\nassert main(['export', {str(bag)!r}, '--out', {str(tmp_path)!r}]) == 0")
    assert "pyarrow.parquet" in mods and "jou_lib.io.bags.fast" in mods  # the probe exported
    assert not _under(mods, ("pandas", "scipy", "matplotlib", "rosbags")), _under(mods, ("pandas", "scipy", "matplotlib", "rosbags"))
    assert len(list(tmp_path.glob("*.parquet"))) == 3
