"""Paths into a JSON-like tree, for the fuzzers that mutate configs and messages."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any


def json_paths(obj: Any, prefix: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    """Every path below ``obj`` (dict keys and list indices), parents before children;
    the root's own empty path is not one of them."""
    if prefix:
        yield prefix
    if isinstance(obj, dict):
        for key, value in obj.items():
            yield from json_paths(value, (*prefix, key))
    elif isinstance(obj, list):
        for i, value in enumerate(obj):
            yield from json_paths(value, (*prefix, i))


def get_at(obj: Any, path: Sequence[Any]) -> Any:
    """The node of ``obj`` at ``path``."""
    for part in path:
        obj = obj[part]
    return obj
