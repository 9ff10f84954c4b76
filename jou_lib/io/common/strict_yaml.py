"""YAML read strictly: the safe loader with YAML 1.2 numbers and no key given twice, within bounds of
size, depth and expanded values, errors naming the file and the line.
"""

from __future__ import annotations

import math
import os
import re

import yaml

from ...errors import JouError
from .inputs import read_text, require_regular_file

__all__ = ["read_yaml"]


# --- YAML ------------------------------------------------------------------------------------

_INT = "tag:yaml.org,2002:int"
_FLOAT = "tag:yaml.org,2002:float"


class _StrictLoader(yaml.SafeLoader):
    """The safe loader with YAML 1.2 numbers (``1_0``, ``1:30``, ``010`` octal are not numbers
    of YAML 1.2; ``1e-3`` is one) and mappings that refuse a key given twice."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    hash(key)
                except TypeError:  # an unhashable key: the base class says so
                    continue
                if key in seen:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"key {key!r} given twice (first on line {seen[key]})", key_node.start_mark
                    )
                seen[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node):
        value = str(self.construct_scalar(node))
        if "_" in value or ":" in value:
            raise yaml.constructor.ConstructorError(None, None, f"not an integer: {value!r}", node.start_mark)
        text = value.lower().lstrip("+")
        neg = text.startswith("-")
        text = text.lstrip("-")
        base = 16 if text.startswith("0x") else 8 if text.startswith("0o") else 2 if text.startswith("0b") else 10
        digits = text[2:] if base != 10 else text
        try:
            n = int(digits, base)
        except ValueError:
            raise yaml.constructor.ConstructorError(None, None, f"not an integer: {value!r}", node.start_mark) from None
        return -n if neg else n

    def construct_yaml_float(self, node):
        value = str(self.construct_scalar(node))
        low = value.lower()
        if low in (".inf", "+.inf"):
            return math.inf
        if low == "-.inf":
            return -math.inf
        if low == ".nan":
            return math.nan
        if "_" in value or ":" in value:
            raise yaml.constructor.ConstructorError(None, None, f"not a number: {value!r}", node.start_mark)
        try:
            return float(value)
        except ValueError:
            raise yaml.constructor.ConstructorError(None, None, f"not a number: {value!r}", node.start_mark) from None


_StrictLoader.yaml_implicit_resolvers = {
    k: [(tag, rx) for tag, rx in v if tag not in (_INT, _FLOAT)] for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_StrictLoader.add_implicit_resolver(_INT, re.compile(r"^(?:[-+]?[0-9]+|0x[0-9a-fA-F]+|0o[0-7]+)$"), list("-+0123456789"))
_StrictLoader.add_implicit_resolver(
    _FLOAT,
    re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"),
    list("-+.0123456789"),
)
_StrictLoader.add_constructor(_INT, _StrictLoader.construct_yaml_int)
_StrictLoader.add_constructor(_FLOAT, _StrictLoader.construct_yaml_float)


#: Bounds of the YAML files jou reads (setups, models, parameters: a few kB and a few hundred
#: values each). Beyond them a file is refused with the bound named: a 1 kB "billion laughs" alias
#: bomb expands to 10⁹ values, and nesting 100 000 deep exhausts the parser's recursion.
MAX_YAML_BYTES = 1 << 20  # 1 MiB
MAX_YAML_DEPTH = 64  # nested mappings and sequences
MAX_YAML_VALUES = 100_000  # nodes, every alias counted as the whole value it repeats


def _yaml_depth_and_values(text: str, where: str) -> None:
    """Refuse, before anything is built, YAML nested deeper than :data:`MAX_YAML_DEPTH` (the event
    stream is read iteratively: no recursion) or expanding, aliases included, to more than
    :data:`MAX_YAML_VALUES` nodes (each anchored value's size is counted once and added at every
    alias, so the count costs no more than the file)."""
    depth, sizes, stack = 0, {}, [[0, None]]  # per open collection: [nodes so far, its anchor]
    for event in yaml.parse(text, Loader=_StrictLoader):
        if isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
            depth += 1
            if depth > MAX_YAML_DEPTH:
                raise JouError(where, f"YAML nested deeper than {MAX_YAML_DEPTH} levels: refused (MAX_YAML_DEPTH)")
            stack.append([1, event.anchor])
        elif isinstance(event, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
            depth -= 1
            n, anchor = stack.pop()
            stack[-1][0] += n
            if anchor is not None:
                sizes[anchor] = n
        elif isinstance(event, (yaml.ScalarEvent, yaml.AliasEvent)):
            n = 1 if isinstance(event, yaml.ScalarEvent) else sizes.get(event.anchor, 1)
            if isinstance(event, yaml.ScalarEvent) and event.anchor is not None:
                sizes[event.anchor] = 1
            stack[-1][0] += n
        if sum(level[0] for level in stack) > MAX_YAML_VALUES:  # at most MAX_YAML_DEPTH + 1 terms
            raise JouError(where, f"YAML expands to more than {MAX_YAML_VALUES} values (aliases repeat whole values): "
                                  "refused (MAX_YAML_VALUES)")  # fmt: skip


def read_yaml(path: str | os.PathLike):
    """A YAML document (safe loader, YAML 1.2 numbers, a key given twice refused); a missing file
    or bad YAML is a :class:`JouError` naming the file and, where known, the line. Files beyond
    :data:`MAX_YAML_BYTES`, :data:`MAX_YAML_DEPTH` or :data:`MAX_YAML_VALUES` are refused."""
    size = require_regular_file(path).stat().st_size
    if size > MAX_YAML_BYTES:
        raise JouError(str(path), f"{size} bytes: larger than jou's YAML files can be ({MAX_YAML_BYTES} bytes, MAX_YAML_BYTES)")
    text = read_text(path)
    try:
        _yaml_depth_and_values(text, str(path))
        return yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else str(path)
        problem = getattr(err, "problem", None)
        msg = problem or (str(err).splitlines()[0] if str(err) else type(err).__name__)
        raise JouError(where, f"cannot read YAML: {msg}") from None
