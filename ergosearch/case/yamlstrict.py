# SPDX-License-Identifier: GPL-3.0-or-later
"""The set-up's YAML, read strictly: YAML 1.2 core-schema scalars, no duplicate keys, bounded
aliases and depth, no tags.

PyYAML reads YAML 1.1, where `1:30` is 90 (base 60), `0100` is 64 (octal), `yes`/`on` are true
and a repeated key silently replaces the first. Here (the file and every `--set` value):

- plain scalars follow the YAML 1.2 core schema: `null`/`~`/empty, `true`/`false`, decimal,
  `0o` octal and `0x` hexadecimal integers, floats (`1e-6` too), `.inf`, `.nan`; everything else
  is text (`yes`, `on`, `1:30`, `2026-07-14T03:30:00Z`, `1_000`);
- an integer with a leading zero (`0100`) is refused naming the key: YAML 1.1 reads it as octal,
  YAML 1.2 as decimal, so what the writer meant cannot be told;
- a key given twice in a mapping is refused, naming the key and both lines;
- explicit tags (`!!python/object`, `!!int`, `!!timestamp`, ...) are refused (`!!str` is taken);
- the nesting depth is bounded (`MAX_DEPTH`) while the document is composed, before any object
  is built, and aliases may add at most `MAX_ALIAS_NODES` nodes in all (no billion laughs), and
  may not refer to the node they are in;
- a file is at most `MAX_BYTES` long.

Errors are `SettingsError` naming the file (or `--set` key), the line and the key.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import yaml
from yaml.composer import Composer
from yaml.events import AliasEvent, MappingEndEvent, SequenceEndEvent
from yaml.nodes import MappingNode, ScalarNode, SequenceNode
from yaml.parser import Parser
from yaml.reader import Reader
from yaml.resolver import BaseResolver
from yaml.scanner import Scanner

from ergosearch.domain.terms import SettingsError

__all__ = ["MAX_DEPTH", "MAX_ALIAS_NODES", "MAX_BYTES", "load_text", "load_file", "parse_value", "dump_text"]

MAX_DEPTH = 50            # nesting levels of mappings and lists (a set-up needs about 10)
MAX_ALIAS_NODES = 10_000  # nodes all aliases together may add when expanded
MAX_BYTES = 8 * 1024 * 1024

_PLAIN = "?plain"  # the tag a plain (unquoted, untagged) scalar gets until the core schema resolves it
_TAG = "tag:yaml.org,2002:"
_TAKEN_TAGS = {_TAG + "str", _TAG + "seq", _TAG + "map", "!"}

_NULL = re.compile(r"^(?:~|null|Null|NULL|)$")
_TRUE = re.compile(r"^(?:true|True|TRUE)$")
_FALSE = re.compile(r"^(?:false|False|FALSE)$")
_INT10 = re.compile(r"^[-+]?[0-9]+$")
_LEADING_ZERO = re.compile(r"^[-+]?0[0-9]+$")
_INT8 = re.compile(r"^0o[0-7]+$")
_INT16 = re.compile(r"^0x[0-9a-fA-F]+$")
_FLOAT = re.compile(r"^[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?$")
_INF = re.compile(r"^[-+]?\.(?:inf|Inf|INF)$")
_NAN = re.compile(r"^\.(?:nan|NaN|NAN)$")


class _Refused(Exception):
    """A strictness rule broken at `line` (1-based), inside `key` (dotted, '' at the top)."""

    def __init__(self, line: int, key: str, message: str):
        super().__init__(message)
        self.line, self.key, self.message = line, key, message


def _line(node_or_event: Any) -> int:
    mark = getattr(node_or_event, "start_mark", None)
    return mark.line + 1 if mark is not None else 0


class _StrictComposer(Composer):
    """PyYAML's composer with a depth bound, an alias budget, no alias loops and no duplicate keys."""

    def __init__(self) -> None:
        super().__init__()
        self._depth = 0
        self._path: list[str] = []
        self._weight: dict[int, tuple[int, int]] = {}  # id(node) -> (nodes, levels) it stands for, once composed
        self._alias_nodes = 0
        self.show_lines = True  # name the lines in messages (not for a one-line --set value)

    def _key(self) -> str:
        return ".".join(self._path)

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(AliasEvent):
            event = self.peek_event()
            node = self.anchors.get(event.anchor)
            if node is not None and id(node) not in self._weight:
                raise _Refused(_line(event), self._key(), f"the alias *{event.anchor} refers to the node it is in "
                                                          "(a loop)")
            node = super().compose_node(parent, index)
            self._alias_nodes += self._weight[id(node)][0]
            if self._alias_nodes > MAX_ALIAS_NODES:
                raise _Refused(_line(event), self._key(), f"aliases expand to more than {MAX_ALIAS_NODES} values "
                                                          "(a set-up needs none; write the values out)")
            if self._depth + self._weight[id(node)][1] > MAX_DEPTH:
                raise _Refused(_line(event), self._key(), f"nested deeper than {MAX_DEPTH} levels (with the alias "
                                                          f"*{event.anchor} expanded)")
            return node
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise _Refused(_line(self.peek_event()), self._key(), f"nested deeper than {MAX_DEPTH} levels")
        try:
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        if isinstance(node, ScalarNode):
            self._weight[id(node)] = (1, 1)
        else:
            children = node.value if isinstance(node, SequenceNode) else [v for pair in node.value for v in pair]
            sizes = [self._weight[id(c)] for c in children]
            self._weight[id(node)] = (1 + sum(n for n, _ in sizes), 1 + max((h for _, h in sizes), default=0))
        return node

    def compose_sequence_node(self, anchor: Any) -> Any:
        start = self.get_event()
        tag = start.tag
        if tag is None or tag == "!":
            tag = self.resolve(SequenceNode, None, start.implicit)
        node = SequenceNode(tag, [], start.start_mark, None, flow_style=start.flow_style)
        if anchor is not None:
            self.anchors[anchor] = node
        while not self.check_event(SequenceEndEvent):
            self._path.append(str(len(node.value)))
            try:
                node.value.append(self.compose_node(node, len(node.value)))
            finally:
                self._path.pop()
        node.end_mark = self.get_event().end_mark
        return node

    def compose_mapping_node(self, anchor: Any) -> Any:
        start = self.get_event()
        tag = start.tag
        if tag is None or tag == "!":
            tag = self.resolve(MappingNode, None, start.implicit)
        node = MappingNode(tag, [], start.start_mark, None, flow_style=start.flow_style)
        if anchor is not None:
            self.anchors[anchor] = node
        seen: dict[str, int] = {}
        while not self.check_event(MappingEndEvent):
            key = self.compose_node(node, None)
            if not isinstance(key, ScalarNode):
                raise _Refused(_line(key), self._key(), "a key must be a plain name, not a list or a mapping")
            name = key.value
            where = ".".join([*self._path, name])
            if name in seen:
                lines = f" (lines {seen[name]} and {_line(key)})" if self.show_lines else ""
                raise _Refused(_line(key), "", f"duplicate key {where}{lines}: the second would silently replace "
                                               "the first; keep one")
            seen[name] = _line(key)
            self._path.append(name)
            try:
                value = self.compose_node(node, key)
            finally:
                self._path.pop()
            node.value.append((key, value))
        node.end_mark = self.get_event().end_mark
        return node


class _Loader(Reader, Scanner, Parser, _StrictComposer, BaseResolver):
    """Reader, scanner and parser of PyYAML (pure Python: no recursion in the parser), the strict
    composer; plain scalars keep a placeholder tag, resolved by `_build` (YAML 1.2 core schema)."""

    def __init__(self, stream: str):
        Reader.__init__(self, stream)
        Scanner.__init__(self)
        Parser.__init__(self)
        _StrictComposer.__init__(self)
        BaseResolver.__init__(self)

    def resolve(self, kind: Any, value: Any, implicit: Any) -> str:
        if kind is ScalarNode and implicit[0]:
            return _PLAIN
        return BaseResolver.resolve(self, kind, value, implicit)


def _plain(text: str, line: int, key: str) -> Any:
    """A plain scalar by the YAML 1.2 core schema (a leading-zero integer refused)."""
    if _NULL.match(text):
        return None
    if _TRUE.match(text):
        return True
    if _FALSE.match(text):
        return False
    if len(text) > 100 and (_INT10.match(text) or _FLOAT.match(text)):
        raise _Refused(line, key, f"a number of {len(text)} digits; at most 100")
    if _LEADING_ZERO.match(text):
        digits = text.lstrip("+-")
        octal = f", YAML 1.1 as octal {int(digits, 8)}" if set(digits) <= set("01234567") else ""
        raise _Refused(line, key, f"{text} has a leading zero (YAML 1.2 reads it as {int(text)}{octal}); "
                                  f"write {int(text)}, or 0o{digits.lstrip('0') or '0'} for an octal number")
    if _INT10.match(text):
        return int(text)
    if _INT8.match(text):
        return int(text[2:], 8)
    if _INT16.match(text):
        return int(text[2:], 16)
    if _FLOAT.match(text):
        return float(text)
    if _INF.match(text):
        return -math.inf if text.startswith("-") else math.inf
    if _NAN.match(text):
        return math.nan
    return text


def _build(node: Any, path: tuple = ()) -> Any:
    """Python values of a composed node (depth bounded by the composer; aliases expanded, their
    size bounded by it too)."""
    key = ".".join(path)
    if node.tag not in _TAKEN_TAGS and node.tag != _PLAIN:
        tag = node.tag.replace(_TAG, "!!")
        raise _Refused(_line(node), key, f"the tag {tag} is not taken (write the value without a tag)")
    if isinstance(node, ScalarNode):
        return _plain(node.value, _line(node), key) if node.tag == _PLAIN else node.value
    if isinstance(node, SequenceNode):
        return [_build(v, (*path, str(i))) for i, v in enumerate(node.value)]
    out = {}
    for k, v in node.value:
        name = _build(k, path)
        if name in out:
            raise _Refused(_line(k), "", f"duplicate key {'.'.join((*path, str(name)))} (written two ways) at line "
                                         f"{_line(k)}")
        out[name] = _build(v, (*path, str(name)))
    return out


def _compose(text: str, root: str = "") -> Any:
    loader = _Loader(text)
    loader._path = [root] if root else []
    loader.show_lines = not root
    try:
        return loader.get_single_node()
    finally:
        loader.dispose()


def _refusal(where: str, exc: _Refused, lines: bool) -> SettingsError:
    parts = exc.key.split(".")
    key = ".".join(parts[:4]) + ("..." if len(parts) > 4 else "")
    named = f"{key}: " if exc.key and not where.endswith(" " + exc.key) else ""
    at = f" (line {exc.line})" if lines and exc.line and "line" not in exc.message else ""
    return SettingsError(f"{where}: {named}{exc.message}{at}")


def load_text(text: str, where: str) -> Any:
    """The values of one YAML document `text`, read strictly; SettingsError naming `where`."""
    try:
        node = _compose(text)
        return None if node is None else _build(node)
    except _Refused as exc:
        raise _refusal(where, exc, lines=True) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f" at line {mark.line + 1}" if mark else ""
        raise SettingsError(f"{where}: not valid YAML{line} ({getattr(exc, 'problem', None) or exc})") from None


def load_file(path: str | Path) -> Any:
    """The values of a set-up YAML file, read strictly; SettingsError naming the file."""
    path = Path(path)
    if path.is_dir():
        raise SettingsError(f"{path}: is a folder, not a set-up file")
    if not path.is_file():
        raise SettingsError(f"{path}: file is missing")
    try:
        size = path.stat().st_size
        if size > MAX_BYTES:
            raise SettingsError(f"{path}: {size:,} bytes; a set-up file is at most {MAX_BYTES:,} bytes")
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SettingsError(f"{path}: cannot be read (not UTF-8 text: byte {exc.start})") from None
    except OSError as exc:
        raise SettingsError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    return load_text(text, str(path))


def parse_value(text: str, where: str, key: str = "") -> Any:
    """A `--set` value of the dotted `key`: YAML read strictly; text that is not YAML at all is
    taken as the text itself (as before), but a broken strictness rule (depth, aliases, tags,
    duplicates, a leading zero) is refused naming `where` and the key."""
    if len(text) > MAX_BYTES:
        raise SettingsError(f"{where}: the value is longer than {MAX_BYTES:,} characters")
    try:
        node = _compose(text, key)
        return None if node is None else _build(node, tuple(key.split(".")) if key else ())
    except _Refused as exc:
        raise _refusal(where, exc, lines=False) from None
    except yaml.YAMLError:
        return text


class _Dumper(yaml.SafeDumper):
    """SafeDumper that also quotes text YAML 1.2 would read as a number (`1e5`, `0o17`)."""


_Dumper.add_implicit_resolver(_TAG + "float", re.compile(r"^[-+]?[0-9]+[eE][-+]?[0-9]+$"), list("-+0123456789"))
_Dumper.add_implicit_resolver(_TAG + "int", re.compile(r"^0o[0-7]+$"), ["0"])


def dump_text(data: Any) -> str:
    """YAML text of plain values that both YAML 1.1 and this strict 1.2 reading read back the same."""
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=None, width=100)
