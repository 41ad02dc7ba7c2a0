"""Helpers for fuzzing readers of JSON documents: every place in a document, and a copy
with one value replaced or deleted there."""

from __future__ import annotations

import json
from collections.abc import Iterator


def json_paths(node, prefix: tuple = ()) -> Iterator[tuple]:
    """Every path (keys and list indices) into ``node``, the empty one first."""
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from json_paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from json_paths(v, (*prefix, i))


def with_value_at(doc, path: tuple, value, delete: bool = False):
    """A deep copy of ``doc`` with ``value`` at ``path``, or the key deleted (list items are replaced)."""
    doc = json.loads(json.dumps(doc))
    node = doc
    for key in path[:-1]:
        node = node[key]
    if delete and not isinstance(path[-1], int):
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc
