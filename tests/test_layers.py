"""The layers of jou_lib and the allowed directions between them (``.importlinter``): import-linter
builds the import graph of the package from its source and checks every contract."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_import_contracts_are_kept():
    lint = Path(sys.executable).with_name("lint-imports")
    res = subprocess.run([str(lint), "--config", str(ROOT / ".importlinter"), "--no-cache"], cwd=ROOT,
                         capture_output=True, text=True)  # fmt: skip
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
    assert "0 broken" in res.stdout


def test_a_broken_contract_is_caught(tmp_path):
    """The check can fail: a contract that the code breaks (core importing the pipeline's layer
    above it, stated as a forbidden import that exists) is reported broken."""
    cfg = tmp_path / "broken.ini"
    cfg.write_text("[importlinter]\nroot_package = jou_lib\n\n[importlinter:contract:x]\nname = x\n"
                   "type = forbidden\nsource_modules =\n    jou_lib.pipeline.legs\nforbidden_modules =\n    jou_lib.core\n")  # fmt: skip
    lint = Path(sys.executable).with_name("lint-imports")
    res = subprocess.run([str(lint), "--config", str(cfg), "--no-cache"], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode != 0 and "BROKEN" in res.stdout
