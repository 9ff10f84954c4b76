"""The documentation site: it builds with no warning (MkDocs --strict: a broken link, a missing page
or a docstring mkdocstrings cannot read fails), and its setup reference names every key the setup
reader accepts (the ``_check_keys`` lists of ``jou_lib/io/setup/``), so a new key cannot go undocumented.
The README, which MkDocs does not build, stays short and its links into the documentation resolve.
"""

from __future__ import annotations

import argparse
import ast
import importlib.util
import os
import re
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
    troubleshooting = (tmp_path / "site" / "troubleshooting.html").read_text()
    assert "jou: error: nope.csv: no such file" in troubleshooting and "Decisions instead of errors" in troubleshooting
    notebooks = (tmp_path / "site" / "notebooks.html").read_text()  # the README's findings, read at build time
    assert "<td>notebook 04, thesis tables</td>" in notebooks
    assert "extract_legs" in (tmp_path / "site" / "api" / "pipeline.html").read_text()
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):  # every notebook rendered with its committed outputs
        page = (tmp_path / "site" / "notebooks-rendered" / f"{nb.stem}.html").read_text()
        assert "data:image/png" in page and nb.stem[:2] in page, nb.name
    assert "A leg's life, stage by stage" in (tmp_path / "site" / "notebooks-rendered" / "06_real_robots.html").read_text()


def _setup_keys() -> set[str]:
    """Every dotted key ``jou_lib.io.setup`` accepts: the tuples given to ``_check_keys`` with the
    f-string prefix of their place (``f"{where}topics."`` → ``topics.``), read function by function over
    the package's modules."""
    body = [n for f in sorted((ROOT / "jou_lib" / "io" / "setup").glob("*.py")) for n in ast.parse(f.read_text()).body]
    top = {n.targets[0].id: n.value for n in body if isinstance(n, ast.Assign) and isinstance(n.targets[0], ast.Name)}
    keys: set[str] = set()
    for fn in (n for n in body if isinstance(n, ast.FunctionDef)):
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
    body = readme_section("Results at a glance")
    assert body.lstrip().startswith("Each row is a finding") and "\n## " not in body
    assert "<!-- findings:start -->" in body and "<!-- findings:end -->" in body
    with pytest.raises(ValueError, match="no section"):
        readme_section("No such section")


def _slug(heading: str) -> str:
    """A heading's anchor as GitHub and MkDocs' toc both make it for these headings: lower case, the
    characters other than letters, digits, spaces and hyphens dropped, spaces as hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def readme_link_problems(readme: str) -> list[str]:
    """The README's relative links whose file is missing, or whose ``#anchor`` no heading of it makes."""
    problems = []
    for target in re.findall(r"\]\(([^)\s]+)\)", readme):
        if re.match(r"[a-z]+://", target):
            continue
        path, _, anchor = target.partition("#")
        file = ROOT / path
        if not file.is_file():
            problems.append(f"{target}: no such file")
        elif anchor:
            headings = re.findall(r"^#+ (.+?)\s*$", file.read_text(encoding="utf-8"), flags=re.M)
            if anchor not in {_slug(h) for h in headings}:
                problems.append(f"{target}: no heading makes #{anchor}")
    return problems


def test_the_readmes_links_resolve():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "](docs/getting-started.md#what-jou-calibrate-does)" in readme
    assert not readme_link_problems(readme), readme_link_problems(readme)
    broken = "[a](docs/setup.md#no-such-heading) [b](docs/no-such-page.md) [c](docs/commands.md#which-to-use)"
    assert readme_link_problems(broken) == ["docs/setup.md#no-such-heading: no heading makes #no-such-heading",
                                            "docs/no-such-page.md: no such file"]  # fmt: skip


def test_the_readme_is_short():
    """What a visitor needs (what jou is, the two commands, jou calibrate in brief, the results, the
    documentation's pages); the reference lives in docs/."""
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 250, f"README.md has {len(lines)} lines; move the reference to docs/"
