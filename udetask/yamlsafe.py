"""YAML read as plain, bounded data.

PyYAML's safe loader builds only plain types, but it lets the last of two equal keys win
silently (two ``controller:`` sections), and it follows aliases without limit, so a small file
of nested anchors (an "alias bomb") expands into more data than memory holds.  This loader
refuses duplicate keys (naming the line), more than :data:`MAX_ALIASES` aliases, data that
expands past :data:`MAX_NODES` values, nesting deeper than :data:`MAX_DEPTH`, files over
:data:`MAX_BYTES`, bytes that are not UTF-8, and NUL.

Scalars are read by YAML 1.2's core schema, not PyYAML's YAML 1.1: numbers are decimal
(``010`` is 10), ``0o17`` and ``0x1F`` are octal and hex, floats need no point before an
exponent (``5e-4``), ``.inf`` and ``.nan``; YAML 1.1's sexagesimal ``1:00`` (60), its octal
``010`` (8), underscores (``1_0``), ``yes``/``no``/``on``/``off`` and dates are text, so a
schema field that wants a number or a boolean refuses them by name (udetask.strict_numbers)
instead of taking another value than the one written.  The tags that build other than plain
data (``!!set``, whose order changes from one process to the next, ``!!binary``,
``!!timestamp``, ``!!omap``, ``!!pairs``) are refused.
"""

from __future__ import annotations

import math
import re
from typing import Any

import yaml

MAX_BYTES = 1 << 20
MAX_ALIASES = 100
MAX_DEPTH = 40
MAX_NODES = 200_000   # values after aliases are expanded


#: YAML 1.2 core schema (yaml.org/spec/1.2.2, 10.3.2): integers, floats, booleans
INT_12 = re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$")
FLOAT_12 = re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
                      r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$")
BOOL_12 = re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$")
#: digits an integer may have (Python refuses to read more than 4300; a config needs few)
MAX_DIGITS = 400
#: the tags PyYAML's safe loader builds into other than plain data
NOT_PLAIN_TAGS = ("set", "binary", "timestamp", "omap", "pairs")


class YAMLInputError(ValueError):
    """The text is not acceptable YAML; the message says where and why."""


class _BoundedLoader(yaml.SafeLoader):
    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._aliases = 0
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                mark = self.peek_event().start_mark
                raise YAMLInputError(f"more than {MAX_ALIASES} YAML aliases (line "
                                     f"{mark.line + 1}); write the values out")
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise YAMLInputError(f"nested deeper than {MAX_DEPTH} levels at line "
                                     f"{mark.line + 1}")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                hash(key)
            except TypeError:
                raise YAMLInputError(f"a mapping key at line {key_node.start_mark.line + 1} is "
                                     "not a plain value") from None
            if key in seen:
                raise YAMLInputError(f"the key {key!r} appears twice in one mapping (lines "
                                     f"{seen[key] + 1} and {key_node.start_mark.line + 1}); "
                                     "keep one")
            seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)


def _core_resolvers() -> dict[Any, list[tuple[str, Any]]]:
    """PyYAML's implicit resolvers with YAML 1.1's bool, int, float and timestamp replaced by
    YAML 1.2's bool, int and float (module docstring)."""
    replaced = {f"tag:yaml.org,2002:{t}" for t in ("bool", "int", "float", "timestamp")}
    table: dict[Any, list[tuple[str, Any]]] = {
        first: [(tag, rx) for tag, rx in entries if tag not in replaced]
        for first, entries in yaml.SafeLoader.yaml_implicit_resolvers.items()}
    for tag, rx, firsts in (("bool", BOOL_12, "tTfF"), ("int", INT_12, "-+0123456789"),
                            ("float", FLOAT_12, "-+0123456789.")):
        for first in firsts:
            table.setdefault(first, []).append((f"tag:yaml.org,2002:{tag}", rx))
    return table


def _line(node: Any) -> int:
    return node.start_mark.line + 1


def _int_12(loader: yaml.SafeLoader, node: Any) -> int:
    text = loader.construct_scalar(node)
    if not INT_12.match(text):          # an explicit !!int of other text
        raise YAMLInputError(f"{text[:40]!r} at line {_line(node)} is not a YAML 1.2 integer")
    if len(text) > MAX_DIGITS:
        raise YAMLInputError(f"the integer at line {_line(node)} has more than {MAX_DIGITS} "
                             "digits; a config needs far fewer")
    if text.startswith(("0o", "0x")):
        return int(text[2:], 8 if text[1] == "o" else 16)
    return int(text, 10)


def _float_12(loader: yaml.SafeLoader, node: Any) -> float:
    text = loader.construct_scalar(node)
    if not FLOAT_12.match(text):
        raise YAMLInputError(f"{text[:40]!r} at line {_line(node)} is not a YAML 1.2 number")
    special = {".inf": math.inf, "+.inf": math.inf, "-.inf": -math.inf, ".nan": math.nan}
    key = text.lower()
    return special[key] if key in special else float(text)


def _bool_12(loader: yaml.SafeLoader, node: Any) -> bool:
    text = loader.construct_scalar(node)
    if not BOOL_12.match(text):
        raise YAMLInputError(f"{text[:40]!r} at line {_line(node)} is not a YAML 1.2 boolean "
                             "(true or false)")
    return text.lower() == "true"


def _not_plain(loader: yaml.SafeLoader, node: Any) -> Any:
    raise YAMLInputError(f"the tag {node.tag.replace('tag:yaml.org,2002:', '!!')} at line "
                         f"{_line(node)} builds other than plain data; write a list, a "
                         "mapping, a number or text")


_BoundedLoader.yaml_implicit_resolvers = _core_resolvers()
_BoundedLoader.add_constructor("tag:yaml.org,2002:int", _int_12)
_BoundedLoader.add_constructor("tag:yaml.org,2002:float", _float_12)
_BoundedLoader.add_constructor("tag:yaml.org,2002:bool", _bool_12)
for _tag in NOT_PLAIN_TAGS:
    _BoundedLoader.add_constructor(f"tag:yaml.org,2002:{_tag}", _not_plain)
# any other tag (a local !mytag, !!python/object/...: PyYAML's "could not determine a
# constructor", read as a syntax error) is refused the same way
_BoundedLoader.add_constructor(None, _not_plain)


def load_text(text: str) -> Any:
    """Parse ``text`` (str) with the bounded loader."""
    if "\x00" in text:
        raise YAMLInputError("contains a NUL character; it is not a text file")
    if len(text) > MAX_BYTES:
        raise YAMLInputError(f"is larger than {MAX_BYTES // 1024} KiB")
    loader = _BoundedLoader(text)
    try:
        data = loader.get_single_data()
    finally:
        loader.dispose()
    _check_expanded_size(data)
    return data


def _check_expanded_size(data: Any) -> None:
    """Refuse data that aliases expand past :data:`MAX_NODES` values (counted with sharing,
    as every later reader will walk them)."""
    stack, count = [data], 0
    while stack:
        node = stack.pop()
        count += 1
        if count > MAX_NODES:
            raise YAMLInputError(f"expands to more than {MAX_NODES} values (nested aliases?); "
                                 "a config is small")
        if isinstance(node, dict):
            stack.extend(node.keys())
            stack.extend(node.values())
        elif isinstance(node, list):
            stack.extend(node)


def load_bytes(data: bytes) -> Any:
    """Parse UTF-8 ``data`` with the bounded loader."""
    if len(data) > MAX_BYTES:
        raise YAMLInputError(f"is larger than {MAX_BYTES // 1024} KiB; a config is a small "
                             "text file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise YAMLInputError(f"is not UTF-8 text (byte {exc.start} is {data[exc.start]:#04x})"
                             ) from None
    return load_text(text)


#: libyaml's emitter where PyYAML was built with it (its wheels are), 10-20 times faster than
#: the pure-Python SafeDumper (a run's config.yaml: 1-6 ms against 12-39 ms on the 2-core VM);
#: the same text for every shipped config (tests/test_yamlsafe.py), though libyaml folds a
#: long double-quoted string (one with a tab or non-ASCII text) at other places: what is read
#: back is the same data either way
_BASE_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


class _Dumper(_BASE_DUMPER):  # type: ignore[misc, valid-type]
    """Quotes a string that either YAML 1.1 or this module's YAML 1.2 reading would take for
    another type (``'1e3'``, ``'0o17'`` and ``'+.5'`` were written bare by 1.1's rules and
    read back as numbers)."""


_Dumper.yaml_implicit_resolvers = {
    first: [*yaml.SafeDumper.yaml_implicit_resolvers.get(first, []),
            *_BoundedLoader.yaml_implicit_resolvers.get(first, [])]
    for first in {*yaml.SafeDumper.yaml_implicit_resolvers,
                  *_BoundedLoader.yaml_implicit_resolvers}}
_DUMPER = _Dumper


def dump_text(data: Any) -> str:
    """Plain data as YAML text, keys in their order (``yaml.safe_dump(data, sort_keys=False)``
    with libyaml's emitter)."""
    return yaml.dump(data, Dumper=_DUMPER, sort_keys=False)
