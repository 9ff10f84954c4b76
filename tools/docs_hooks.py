"""MkDocs hooks of the documentation site (mkdocs.yml): pages made from their sources at build time.

* ``<!-- jou:commands -->`` in a page becomes the command reference, generated from
  :func:`jou_lib.cli.build_parser` (every subcommand, its usage, its arguments with their defaults
  and help), so a flag renamed in the parser is renamed in the docs.
* ``<!-- jou:readme SECTION -->`` becomes the README's section of that title (without its heading),
  so a table kept in the README is not copied by hand: the notebooks page shows "Results at a
  glance", which ``make report`` rewrites in the README.

:func:`commands_markdown` and :func:`readme_section` are plain functions; tests call them too.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:  # argparse keeps its subcommands here; there is no public accessor
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _helps(parser: argparse.ArgumentParser) -> dict[str, str]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return {a.dest: a.help or "" for a in action._choices_actions}
    return {}


def _arguments_table(parser: argparse.ArgumentParser) -> list[str]:
    rows = ["| argument | default | what |", "|---|---|---|"]
    for a in parser._actions:
        if a.help == argparse.SUPPRESS or isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        name = ", ".join(a.option_strings) if a.option_strings else (a.metavar or a.dest)
        if isinstance(a.metavar, tuple):
            name += " " + " ".join(a.metavar)
        elif a.option_strings and a.nargs != 0:
            name += f" {a.metavar or a.dest.upper()}"
        choices = f" (one of {', '.join(map(str, a.choices))})" if a.choices else ""
        default = "" if a.default in (None, argparse.SUPPRESS, False) or a.required else f"`{a.default}`"
        required = " (required)" if a.required and a.option_strings else ""
        rows.append(f"| `{_cell(name)}` | {_cell(default)} | {_cell((a.help or '') + choices + required)} |")
    return rows


def _command(path: str, parser: argparse.ArgumentParser, help_text: str, level: int) -> list[str]:
    out = [f"{'#' * level} `{path}`", ""]
    if help_text:
        out += [help_text[0].upper() + help_text[1:] + ".", ""]
    subs = _subparsers(parser)
    usage = parser.format_usage().strip()
    usage = re.sub(r"^usage: ", "", usage)
    out += ["```text", usage, "```", ""]
    table = _arguments_table(parser)
    if len(table) > 2:
        out += table + [""]
    helps = _helps(parser)
    for name, sub in subs.items():
        out += _command(f"{path} {name}", sub, helps.get(name, ""), level + 1)
    return out


def commands_markdown() -> str:
    """The command reference: every ``jou`` subcommand (and ``jou import``'s kinds), from the parser."""
    from jou_lib.cli import build_parser

    parser = build_parser()
    parser.prog = "jou"
    out: list[str] = []
    helps = _helps(parser)
    for name, sub in _subparsers(parser).items():
        sub.prog = f"jou {name}"
        for kname, k in _subparsers(sub).items():
            k.prog = f"jou {name} {kname}"
        out += _command(f"jou {name}", sub, helps.get(name, ""), 2)
    return "\n".join(out)


def readme_section(title: str, readme: Path = ROOT / "README.md") -> str:
    """The body of the README's ``## title`` section (up to the next ``## ``)."""
    text = readme.read_text(encoding="utf-8")
    m = re.search(rf"^## {re.escape(title)}\s*$", text, flags=re.M)
    if m is None:
        raise ValueError(f"README.md has no section '## {title}'")
    rest = text[m.end():]
    end = re.search(r"^## ", rest, flags=re.M)
    return rest[: end.start()] if end else rest


def on_page_markdown(markdown: str, page, config, files) -> str:
    """MkDocs hook: fill the generated parts of a page (module docstring)."""
    if "<!-- jou:commands -->" in markdown:
        markdown = markdown.replace("<!-- jou:commands -->", commands_markdown())
    for m in re.finditer(r"<!-- jou:readme (.+?) -->", markdown):
        markdown = markdown.replace(m.group(0), readme_section(m.group(1).strip()))
    return markdown
