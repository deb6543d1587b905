"""Rewrite references to moved modules in the given files, from tools/module_moves.txt.

Usage::

    python tools/rewrite_imports.py FILES...

What is rewritten, for every line ``old new`` of the table (e.g. ``autopilot.vehicle
autopilot.vehicle.vehicle``):

- dotted names, in ``import``/``from`` lines, strings (``"-m autopilot.fc_process"``) and prose:
  a name ``old`` or ``old.attr`` becomes ``new`` or ``new.attr``;
- ``from autopilot import old_name [as alias]`` becomes ``from autopilot.room import old_name``
  (names of different rooms on one line are split into one line per room);
- file paths ``autopilot/old_name.py`` and, for data folders, ``autopilot/old_name/``.

Idempotent: a name that is already a new one (``autopilot.vehicle.vehicle``,
``from autopilot.vehicle import navigator``) is left alone, so running it twice, or on a file
already rewritten, changes nothing. Prints the files it changed.

One old name is also a new room: ``autopilot.vehicle`` (the old module, now the room's folder).
It is rewritten to ``autopilot.vehicle.vehicle`` where it is imported as the module
(``import autopilot.vehicle``, ``from autopilot.vehicle import Vehicle``) or followed by an
attribute (``autopilot.vehicle.Vehicle``); a bare ``autopilot.vehicle`` in prose is read as the
room and left alone. Run it with ``git diff`` at hand; then ``ruff check --fix`` sorts the
rewritten imports.
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

TABLE = Path(__file__).with_name("module_moves.txt")
REPO = Path(__file__).resolve().parents[1]


def load_moves(path: Path = TABLE) -> dict[str, str]:
    """``{old: new}`` from the table (``#`` comments and blank lines skipped)."""
    moves = {}
    for raw in path.read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        if line:
            old, new = line.split()
            moves[old] = new
    return moves


class Rewriter:
    """The rewrite of one text by a table of moves."""

    def __init__(self, moves: dict[str, str]):
        self.moves = moves
        self.new_names = set(moves.values())
        self.rooms = {new.rsplit(".", 1)[0] for new in self.new_names}
        self.by_leaf = {old.rsplit(".", 1)[1]: new for old, new in moves.items()}
        self.root = next(iter(moves)).split(".", 1)[0]
        root = re.escape(self.root)
        self.dotted = re.compile(rf"(?<![\w.]){root}(?:\.\w+)+")
        self.from_root = re.compile(rf"^(?P<indent>[ \t]*)from {root} import (?P<names>[^(\\#\n]+?)"
                                    r"(?P<tail>[ \t]*(?:#.*)?)$", re.M)
        leaves = "|".join(sorted(map(re.escape, self.by_leaf), key=len, reverse=True))
        self.path = re.compile(rf"(?<![\w/.]){root}/(?P<leaf>{leaves})(?P<end>\.py\b|/|(?![\w.]))")

    def _is_new(self, name: str) -> bool:
        """A name of the new layout: a moved module's new name, or a module that exists in a room
        (one added after the move, e.g. ``autopilot.vehicle.authority_monitor``)."""
        parts = name.split(".")
        return any(".".join(parts[:i]) in self.new_names or ".".join(parts[:i - 1]) in self.rooms
                   and (REPO / Path(*parts[:i])).with_suffix(".py").is_file() for i in range(3, len(parts) + 1))

    def _dotted(self, m: re.Match) -> str:
        name = m.group(0)
        if self._is_new(name):
            return name
        parts = name.split(".")
        for i in range(len(parts), 1, -1):
            old = ".".join(parts[:i])
            new = self.moves.get(old)
            if new is None:
                continue
            if old in self.rooms and i == len(parts) and not self._imports_old_module(m):
                return name   # bare `autopilot.vehicle`: the new room, unless an import of the old module
            return ".".join([new] + parts[i:])
        return name

    def _imports_old_module(self, m: re.Match) -> bool:
        """True if the bare name at `m` (an old module that is also a new room) is imported as the
        old module: ``import autopilot.vehicle`` or ``from autopilot.vehicle import Vehicle``, not
        ``from autopilot.vehicle import navigator`` (a module of the room)."""
        text = m.string
        start = text.rfind("\n", 0, m.start()) + 1
        end = text.find("\n", m.end())
        before, after = text[start:m.start()], text[m.end():len(text) if end < 0 else end]
        if re.fullmatch(r"\s*import\s+", before):
            return True
        if not re.fullmatch(r"\s*from\s+", before):
            return False
        names = re.match(r"\s+import\s+\(?([\w\s,]*)", after)
        if names is None:
            return False
        leaves = {n.split()[0] for n in names.group(1).split(",") if n.strip()}
        room = m.group(0)
        return not leaves or not all(f"{room}.{leaf}" in self.new_names for leaf in leaves)

    def _from_root(self, m: re.Match) -> str:
        items = [s.strip() for s in m.group("names").split(",")]
        rooms: dict[str, list[str]] = {}
        for item in items:
            leaf = item.split()[0]
            new = self.by_leaf.get(leaf)
            rooms.setdefault(new.rsplit(".", 1)[0] if new else self.root, []).append(item)
        if list(rooms) == [self.root]:
            return m.group(0)
        indent, tail = m.group("indent"), m.group("tail")
        return "\n".join(f"{indent}from {room} import {', '.join(names)}{tail}" for room, names in rooms.items())

    def _path(self, m: re.Match) -> str:
        leaf, end = m.group("leaf"), m.group("end")
        if end != ".py" and f"{self.root}.{leaf}" in self.rooms:
            return m.group(0)     # autopilot/vehicle (no .py) is the new room's folder
        return self.by_leaf[leaf].replace(".", "/") + end

    def rewrite(self, text: str) -> str:
        text = self.from_root.sub(self._from_root, text)
        text = self.dotted.sub(self._dotted, text)
        return self.path.sub(self._path, text)


def main(argv: list[str] | None = None) -> int:
    files = sys.argv[1:] if argv is None else argv
    if not files:
        print(__doc__.strip().splitlines()[0], file=sys.stderr)
        print("usage: python tools/rewrite_imports.py FILES...", file=sys.stderr)
        return 2
    rewriter = Rewriter(load_moves())
    for name in files:
        path = Path(name)
        if not path.is_file():
            continue
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue          # a binary file: nothing to rewrite
        new = rewriter.rewrite(text)
        if new != text:
            path.write_text(new)
            print(name)
    return 0


if __name__ == "__main__":
    sys.exit(main())
