"""Reading YAML files a user supplies, safely: the one way the package reads YAML.

``yaml.safe_load`` builds no objects, but it still expands aliases (a "billion laughs" file
of a few hundred bytes becomes gigabytes: at filing it died of MemoryError after 70-80 s),
reads a file of any size, recurses as deep as the file nests (RecursionError), accepts
duplicate keys (the last one silently wins) and decodes whatever bytes it gets.  So a design
file here is refused, with a one-line ParameterError naming the file and the rule, when it is
larger than ``MAX_BYTES``, not UTF-8 text, nests deeper than ``MAX_DEPTH``, uses an anchor or
alias, or repeats a key.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from .errors import ParameterError

__all__ = ['MAX_BYTES', 'MAX_DEPTH', 'load_yaml_file']

MAX_BYTES = 1 << 20        # a design file is a few hundred bytes; 1 MiB is plenty
MAX_DEPTH = 32             # sections of keys of short lists: a design nests 3 deep


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader without aliases, duplicate keys or deep nesting."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.YAMLError(f'an alias (*{event.anchor}) at line {event.start_mark.line + 1}:'
                                 ' anchors and aliases are not allowed')
        event = self.peek_event()
        if getattr(event, 'anchor', None):
            raise yaml.YAMLError(f'an anchor (&{event.anchor}) at line '
                                 f'{event.start_mark.line + 1}: anchors and aliases are not '
                                 'allowed')
        self._depth = getattr(self, '_depth', 0) + 1
        try:
            if self._depth > MAX_DEPTH:
                raise yaml.YAMLError(f'nested deeper than {MAX_DEPTH} levels at line '
                                     f'{event.start_mark.line + 1}')
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
            except TypeError:                  # an unhashable key: SafeLoader names it
                break
            if duplicate:
                raise yaml.YAMLError(f'duplicate key {key!r} at line '
                                     f'{key_node.start_mark.line + 1}')
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def load_yaml_file(path: str | Path, field: str = 'config') -> Any:
    """The YAML document in ``path``; ParameterError(field, path, rule) for a missing, too
    large, non-UTF-8 or malformed file, or one with aliases, duplicate keys or deep nesting."""
    p = Path(path)
    if not p.is_file():
        raise ParameterError(field, str(p), 'an existing YAML file')
    size = p.stat().st_size
    if size > MAX_BYTES:
        raise ParameterError(field, str(p), f'a YAML file of at most {MAX_BYTES} bytes '
                             f'(it has {size})')
    try:
        text = p.read_bytes().decode('utf-8')
    except UnicodeDecodeError as exc:
        raise ParameterError(field, str(p), f'UTF-8 text (byte {exc.start} is not)') from None
    if '\x00' in text:
        raise ParameterError(field, str(p), 'UTF-8 text (it holds NUL bytes: a binary file?)')
    try:
        return yaml.load(text, Loader=_StrictLoader)     # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        first = ' '.join(str(exc).split())[:200]
        raise ParameterError(field, str(p), f'valid YAML without aliases or duplicate keys '
                             f'({first})') from None
    except RecursionError:
        raise ParameterError(field, str(p), f'YAML nested at most {MAX_DEPTH} deep') from None
