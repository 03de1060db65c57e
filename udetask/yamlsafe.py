"""YAML read as plain, bounded data.

PyYAML's safe loader builds only plain types, but it lets the last of two equal keys win
silently (two ``controller:`` sections), and it follows aliases without limit, so a small file
of nested anchors (an "alias bomb") expands into more data than memory holds.  This loader
refuses duplicate keys (naming the line), more than :data:`MAX_ALIASES` aliases, data that
expands past :data:`MAX_NODES` values, nesting deeper than :data:`MAX_DEPTH`, files over
:data:`MAX_BYTES`, bytes that are not UTF-8, and NUL.
"""

from __future__ import annotations

import re
from typing import Any

import yaml

MAX_BYTES = 1 << 20
MAX_ALIASES = 100
MAX_DEPTH = 40
MAX_NODES = 200_000   # values after aliases are expanded


#: YAML 1.2's numbers with an exponent that YAML 1.1 reads as text (``5e-4``, ``1E3``,
#: ``4.0e1``, ``.4e2``: PyYAML follows 1.1, which wants a point and a signed exponent); udetask
#: reads them as the numbers they are (a schema field that wants a number refuses text:
#: udetask.strict_numbers)
EXPONENT_FLOAT = re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$")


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


_BoundedLoader.add_implicit_resolver("tag:yaml.org,2002:float", EXPONENT_FLOAT,
                                     list("-+0123456789."))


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
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def dump_text(data: Any) -> str:
    """Plain data as YAML text, keys in their order (``yaml.safe_dump(data, sort_keys=False)``
    with libyaml's emitter)."""
    return yaml.dump(data, Dumper=_DUMPER, sort_keys=False)
