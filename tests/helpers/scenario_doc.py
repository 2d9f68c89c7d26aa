"""docs/scenario.md's key tables, read once for the tests that hold them to the code."""

from __future__ import annotations

import re
from pathlib import Path

DOC = (Path(__file__).resolve().parents[2] / "docs" / "scenario.md").read_text()

#: a section of key tables: '### `[table]`', or the obstacles' ('[[obstacles]]' items)
_SECTION = re.compile(r"^### (?:`\[(\w+)\]`|(Obstacles) and clearances).*?\n(.*?)(?=^### |^## |\Z)",
                      re.M | re.S)


def _cells(line: str) -> list[str]:
    """A table line's cells: split at the ``|`` outside inline code (`` `|x|` `` is one)."""
    parts = re.split(r"(`[^`]*`)", line)
    cells, cur = [], ""
    for i, part in enumerate(parts):
        if i % 2:  # inline code: kept whole
            cur += part
            continue
        pieces = part.split("|")
        cur += pieces[0]
        for piece in pieces[1:]:
            cells.append(cur)
            cur = piece
    cells.append(cur)
    return cells


def _rows() -> list[tuple[str, str, str, str, str, str]]:
    """(table, key, type, unit, default, meaning) of every row of the key tables (table
    ``obstacles`` for the ``[[obstacles]]`` items)."""
    out = []
    for m in _SECTION.finditer(DOC):
        table, body = m.group(1) or m.group(2).lower(), m.group(3)
        for line in body.splitlines():
            cells = [c.strip() for c in _cells(line.strip().strip("|"))]
            if len(cells) != 5 or not cells[0].startswith("`") or cells[0] == "key":
                continue
            for key in re.findall(r"`(\w+)`", cells[0]):
                out.append((table, key, cells[1], cells[2], cells[3], cells[4]))
    return out


def documented_rows() -> list[tuple[str, str, str, str, str]]:
    """(table, key, type, unit, default) of every row of the tables under '### `[table]`'."""
    return [r[:5] for r in _rows() if r[0] != "obstacles"]


def every_row() -> dict[str, tuple[str, str, str, str]]:
    """``"table.key"``: (type, unit, default, meaning), the obstacles' keys included."""
    return {f"{t}.{k}": (ty, unit, d, meaning) for t, k, ty, unit, d, meaning in _rows()}
