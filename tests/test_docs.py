"""The documentation site: it builds with no warning (MkDocs --strict: a broken link, a missing page
or a docstring mkdocstrings cannot read fails), and its setup reference names every key the setup
reader accepts (``jou_lib/io/setup.py``'s ``_check_keys`` lists), so a new key cannot go undocumented.
"""

from __future__ import annotations

import argparse
import ast
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

from docs_hooks import commands_markdown, readme_section  # noqa: E402


@pytest.mark.skipif(importlib.util.find_spec("mkdocs") is None, reason="mkdocs is not installed (environment.txt pins it)")
def test_the_site_builds_with_no_warning(tmp_path):
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    res = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                         cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "WARNING" not in res.stderr, res.stderr
    commands = (tmp_path / "site" / "commands.html").read_text()
    assert "jou inspect" in commands and "--write-setup" in commands
    assert "jou: error: nope.csv: no such file" in (tmp_path / "site" / "troubleshooting.html").read_text()
    assert "extract_legs" in (tmp_path / "site" / "api" / "pipeline.html").read_text()


def _setup_keys() -> set[str]:
    """Every dotted key ``jou_lib.io.setup`` accepts: the tuples given to ``_check_keys`` with the
    f-string prefix of their place (``f"{where}topics."`` → ``topics.``), read function by function."""
    tree = ast.parse((ROOT / "jou_lib" / "io" / "setup.py").read_text())
    top = {n.targets[0].id: n.value for n in tree.body if isinstance(n, ast.Assign) and isinstance(n.targets[0], ast.Name)}
    keys: set[str] = set()
    for fn in (n for n in tree.body if isinstance(n, ast.FunctionDef)):
        local = dict(top)
        local |= {n.targets[0].id: n.value for n in ast.walk(fn) if isinstance(n, ast.Assign) and isinstance(n.targets[0], ast.Name)}
        for call in ast.walk(fn):
            if not (isinstance(call, ast.Call) and getattr(call.func, "id", "") == "_check_keys"):
                continue
            known, where = (local.get(a.id, a) if isinstance(a, ast.Name) else a for a in call.args[1:3])
            prefix = "".join(v.value for v in getattr(where, "values", []) if isinstance(v, ast.Constant))
            keys |= {prefix.split(": ")[-1] + e.value for e in known.elts}
    return keys


def test_every_setup_key_is_in_the_setup_reference():
    keys = _setup_keys()
    assert {"topics.odom_filtered", "reference.clock_rate", "wheels.imported_by", "legs", "groups.vtheta_edges"} <= keys
    page = (ROOT / "docs" / "setup.md").read_text()
    missing = sorted(k for k in keys if f"`{k}`" not in page)
    assert not missing, f"docs/setup.md does not describe {missing}"


def test_the_command_reference_has_every_subcommand_and_option():
    """The generated page against the parser, walked independently (argparse's help of each command)."""
    from jou_lib.cli import build_parser

    text = commands_markdown()
    subs = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for name, sub in subs.choices.items():
        assert f"## `jou {name}`" in text
        for opt in (o for a in sub._actions for o in a.option_strings if o not in ("-h", "--help")):
            assert f"`{opt}" in text or f", {opt}" in text, (name, opt)


def test_a_readme_section_is_read_whole():
    body = readme_section("When things go wrong")
    assert body.lstrip().startswith("Every user error is one line") and "\n## " not in body
    with pytest.raises(ValueError, match="no section"):
        readme_section("No such section")
