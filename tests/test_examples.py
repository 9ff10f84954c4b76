"""The examples in the README and the documentation pages, checked so that a renamed flag breaks the
suite, not a reader.

Two checks:

* **every** ``jou`` command line in a shell block (```` ```sh ````, ``bash``, ``console``) or after a
  ``$`` prompt in a ``text`` block, of the README and of every page under docs/, is parsed against
  the command line's own parser: the subcommand exists, every ``--flag`` is one of its options, and a
  literal value of an option with choices is one of them (synopsis lines with ``[--seed N]`` and
  placeholders count too: only the flags and literal choices are checked);
* every shell and Python block of the documentation pages is **run**, page by page in one temporary
  folder (a page's blocks in order, as a reader types them) holding a link to the repository's
  ``data/``, with ``.venv/bin`` first on ``PATH``. A block is skipped only when the line before its
  fence says ``<!-- example: skip (why) -->``, and the reason is printed.

The README's shell examples name the reader's own files (``runs/monday``, ``my-lab.yaml``,
``/data/run.bag``): they are parsed, not run.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted((ROOT / "docs").rglob("*.md"))
SHELL = ("sh", "bash", "console", "shell")
FENCE = re.compile(r"^```([A-Za-z]*)\s*$")
SKIP = re.compile(r"<!--\s*example:\s*skip\s*\((.+)\)\s*-->")


@dataclass(frozen=True)
class Block:
    """A fenced block: its file, first line number, language, text, and the skip reason (or None)."""

    path: Path
    line: int
    lang: str
    text: str
    skip: str | None

    @property
    def where(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}"


def blocks(path: Path) -> list[Block]:
    """The fenced blocks of a Markdown file, in order."""
    out, lines = [], path.read_text(encoding="utf-8").splitlines()
    k = 0
    while k < len(lines):
        m = FENCE.match(lines[k])
        if m and m.group(1):
            end = next(j for j in range(k + 1, len(lines)) if lines[j].startswith("```"))
            prev = next((lines[j] for j in range(k - 1, -1, -1) if lines[j].strip()), "")
            skip = SKIP.search(prev)
            out.append(Block(path, k + 1, m.group(1), "\n".join(lines[k + 1 : end]), skip.group(1) if skip else None))
            k = end
        k += 1
    return out


def _commands(block: Block) -> list[list[str]]:
    """The ``jou`` invocations of a block, each as its words (continuations joined, comments cut)."""
    text = block.text.replace("\\\n", " ")
    found = []
    for raw in text.splitlines():
        line = raw.strip()
        if block.lang == "text":
            if not line.startswith("$ "):
                continue
            line = line[2:]
        try:
            words = shlex.split(line, comments=True)
        except ValueError:
            words = line.split()
        for k, w in enumerate(words):
            if w in ("jou", ".venv/bin/jou") or (w.endswith("python") and words[k + 1 : k + 3] == ["-m", "jou_lib"]):
                found.append(words[k + (3 if w.endswith("python") else 1) :])
                break
    return found


def _subparser(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser | None:
    for a in parser._actions:  # argparse keeps its subcommands here; there is no public accessor
        if isinstance(a, argparse._SubParsersAction):
            return a.choices.get(name)
    return None


def _check_words(words: list[str], where: str) -> None:
    from jou_lib.cli import build_parser

    clean = [w.strip("[]()|") for w in words]
    clean = [w for w in clean if w and w != "..."]
    assert clean, f"{where}: jou without a command"
    sub = _subparser(build_parser(), clean[0])
    assert sub is not None, f"{where}: no command 'jou {clean[0]}'"
    rest = clean[1:]
    inner = _subparser(sub, rest[0]) if rest else None
    if inner is not None:
        sub, rest = inner, rest[1:]
    options = {o: a for a in sub._actions for o in a.option_strings}
    for k, w in enumerate(rest):
        if not w.startswith("--"):
            continue
        flag, _, value = w.partition("=")
        assert flag in options, f"{where}: jou {clean[0]} has no option {flag}"
        action = options[flag]
        value = value or (rest[k + 1] if k + 1 < len(rest) else "")
        if not action.choices or action.nargs == 0:
            continue
        for alt in value.split("|"):  # a synopsis' bag|session: each alternative must be a choice
            if alt and alt == alt.lower() and not alt.startswith("-") and "…" not in alt:
                assert alt in [str(c) for c in action.choices], f"{where}: {flag} {alt}: not one of {list(action.choices)}"


ALL = [b for p in [ROOT / "README.md", *DOCS] for b in blocks(p) if b.lang in (*SHELL, "text")]


@pytest.mark.parametrize("block", [b for b in ALL if _commands(b)], ids=lambda b: b.where)
def test_every_jou_command_line_parses(block):
    for words in _commands(block):
        _check_words(words, block.where)


def test_a_renamed_flag_is_caught():
    """The check itself, on lines it must refuse and lines it must accept."""
    ok = ["jou calibrate my.yaml runs/ --out calib/ --heldout session --jobs 2",
          "jou simulate uncertainty --out sim/ [--seed N] [--loops N]",
          "jou import ticks T.csv --ticks-per-rev N (--radius R | --radii L R) --track M --time-unit s|ms|us|ns"]  # fmt: skip
    for line in ok:
        _check_words(shlex.split(line)[1:], "ok")
    for line, why in (("jou calibrate my.yaml --output calib/", "no option --output"),
                      ("jou calibrat my.yaml --out calib/", "no command"),
                      ("jou calibrate my.yaml --out c/ --heldout trial", "not one of"),
                      ("jou import ticks T.csv --ticks-per-revolution 1024", "no option")):  # fmt: skip
        with pytest.raises(AssertionError, match=why):
            _check_words(shlex.split(line)[1:], "bad")


def _pages() -> list[Path]:
    return [p for p in DOCS if any(b.lang in (*SHELL, "python") for b in blocks(p))]


@pytest.mark.skipif(not (ROOT / "data" / "imported").is_dir() or not (ROOT / "data" / "sim").is_dir(),
                    reason="make data has not been run")  # fmt: skip
@pytest.mark.parametrize("page", _pages(), ids=lambda p: str(p.relative_to(ROOT)))
def test_the_documentation_examples_run(page, tmp_path):
    (tmp_path / "data").symlink_to(ROOT / "data")
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    ran = 0
    for b in blocks(page):
        if b.lang not in (*SHELL, "python"):
            continue
        if b.skip is not None:
            print(f"{b.where}: skipped: {b.skip}")
            continue
        argv = ["bash", "-euo", "pipefail", "-c", b.text] if b.lang in SHELL else [sys.executable, "-c", b.text]
        res = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, f"{b.where}: exit {res.returncode}\n{res.stderr[-3000:]}"
        assert "Traceback" not in res.stderr, f"{b.where}: {res.stderr[-3000:]}"
        ran += 1
    assert ran, f"{page}: every example is skipped"


@pytest.mark.skipif(not (ROOT / "data" / "imported").is_dir(), reason="make data has not been run")
def test_the_readmes_quick_start_runs(tmp_path):
    """The README's quick start — jou inspect writing a draft setup, then jou calibrate with it, no edit —
    run as a reader types it in a clone whose data is made (``make data`` itself is left out: the suite
    runs after it)."""
    text = (ROOT / "README.md").read_text()
    block = text.split("## Quick start", 1)[1].split("```sh\n", 1)[1].split("```", 1)[0]
    lines = [ln for ln in block.splitlines() if ln.strip() and ln.strip() != "make data"]
    assert any("jou inspect" in ln and "--write-setup" in ln for ln in lines) and any("jou calibrate" in ln for ln in lines)
    (tmp_path / "data").symlink_to(ROOT / "data")
    (tmp_path / ".venv").symlink_to(Path(sys.executable).parents[1])
    res = subprocess.run(["bash", "-euo", "pipefail", "-c", "\n".join(lines)], cwd=tmp_path, capture_output=True, text=True,
                         timeout=600)  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    assert "Traceback" not in res.stderr
    assert (tmp_path / "my.yaml").is_file() and (tmp_path / "calib" / "calibration.yaml").is_file()
    assert "jou calibrate: " in res.stdout and " legs of 6 bag(s)" in res.stdout, res.stdout
