"""Files from users, read with limits: size, nesting depth and node count (YAML aliases
expanded) are checked before a parser recurses or a validator walks the data.

Nothing from outside is trusted: a 388-byte YAML "billion laughs" (anchors of anchors) expands
to gigabytes in any code that walks the composed document, and a 100,000-deep JSON or YAML
document is a RecursionError in the standard parsers. Every user file of the ground tools
(scenario YAML, QGC ``.plan`` JSON, WPL missions, parameter files) comes through here, so each
of those is one line of error (:class:`InputFileError`, a ValueError) before any work grows.

The limits are far above any real file: a scenario is a few kB with a depth under 10, a
500-item ``.plan`` (the vehicle's mission capacity) is about 150 kB.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import yaml

__all__ = ["InputFileError", "MAX_FILE_BYTES", "MAX_DEPTH", "MAX_NODES", "read_text", "load_json",
           "check_yaml"]

MAX_FILE_BYTES = 8 << 20
"""Largest user file read [bytes]."""
MAX_DEPTH = 64
"""Deepest nesting of mappings and sequences accepted."""
MAX_NODES = 200_000
"""Most nodes in a document, every alias counted as the node it stands for."""


class InputFileError(ValueError):
    """A user file refused before it was parsed or walked: one line, naming the file."""


def read_text(path: str | os.PathLike, what: str = "file", max_bytes: int = MAX_FILE_BYTES) -> str:
    """The text of a regular file of at most `max_bytes`, as UTF-8.

    Raises
    ------
    InputFileError
        Missing, a directory, unreadable, too large or not text, naming the path.
    """
    p = Path(path)
    try:
        if p.is_dir():
            raise InputFileError(f"{what} {str(p)!r} is a directory, not a file")
        size = p.stat().st_size
        if size > max_bytes:
            raise InputFileError(f"{what} {str(p)!r}: {size} bytes, more than the {max_bytes} accepted")
        with open(p, "rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as e:
        raise InputFileError(f"{what} {str(p)!r}: {e.strerror or e}") from None
    if len(data) > max_bytes:
        raise InputFileError(f"{what} {str(p)!r}: more than the {max_bytes} bytes accepted")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise InputFileError(f"{what} {str(p)!r}: not UTF-8 text (byte {e.start})") from None


def _check_tree(doc, where: str, max_depth: int, max_nodes: int) -> None:
    """Depth and node count of parsed JSON data, iteratively."""
    stack, nodes = [(doc, 1)], 0
    while stack:
        node, depth = stack.pop()
        nodes += 1
        if nodes > max_nodes:
            raise InputFileError(f"{where}: more than {max_nodes} values")
        if isinstance(node, dict | list):
            if depth > max_depth:
                raise InputFileError(f"{where}: nested deeper than {max_depth} levels")
            stack.extend((v, depth + 1) for v in (node.values() if isinstance(node, dict) else node))


def load_json(text: str, where: str = "<json>", max_depth: int = MAX_DEPTH, max_nodes: int = MAX_NODES):
    """``json.loads(text)`` within the depth and node limits.

    Raises
    ------
    InputFileError
        Not JSON (with line and column), nested too deep, too many values.
    """
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputFileError(f"{where}: not valid JSON at line {e.lineno}, column {e.colno}: {e.msg}") from None
    except RecursionError:  # the C decoder's own guard, far past MAX_DEPTH
        raise InputFileError(f"{where}: nested deeper than {max_depth} levels") from None
    _check_tree(doc, where, max_depth, max_nodes)
    return doc


def check_yaml(text: str, where: str = "<yaml>", max_depth: int = MAX_DEPTH, max_nodes: int = MAX_NODES) -> None:
    """Refuse a YAML text nested deeper than `max_depth` or expanding to more than `max_nodes`
    nodes (aliases expanded), reading only its event stream (libyaml's parser, or PyYAML's
    without it, keeps a stack of its own and does not recurse; libyaml's scanner also does not
    look ahead over a whole nested line), before anything composes or walks it.

    Raises
    ------
    InputFileError
        The limit passed and the line where it was (a YAML syntax error is left to the loader).
    """
    sizes: dict[str, int] = {}  # anchor -> nodes it stands for
    open_: list[list] = []  # [nodes so far, anchor] of each open mapping / sequence
    total = 0
    try:
        for ev in yaml.parse(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
            if isinstance(ev, yaml.CollectionStartEvent):
                if len(open_) >= max_depth:
                    raise InputFileError(f"{where}:{ev.start_mark.line + 1}: nested deeper than {max_depth} levels")
                open_.append([1, ev.anchor])
                total += 1
            elif isinstance(ev, yaml.CollectionEndEvent):
                n, anchor = open_.pop()
                if anchor is not None:
                    sizes[anchor] = n
                if open_:
                    open_[-1][0] += n
            elif isinstance(ev, yaml.ScalarEvent | yaml.AliasEvent):
                n = sizes.get(ev.anchor, 1) if isinstance(ev, yaml.AliasEvent) else 1
                if isinstance(ev, yaml.ScalarEvent) and ev.anchor is not None:
                    sizes[ev.anchor] = 1
                if open_:
                    open_[-1][0] += n
                total += n
            else:
                continue
            if total > max_nodes:
                raise InputFileError(f"{where}:{ev.start_mark.line + 1}: expands to more than {max_nodes} nodes "
                                     "(YAML aliases of aliases?)")
    except yaml.YAMLError:
        return  # the loader reports it with its line
