"""docs/scenario.md's key tables, read once for the tests that hold them to the code."""

from __future__ import annotations

import re
from pathlib import Path

DOC = (Path(__file__).resolve().parents[2] / "docs" / "scenario.md").read_text()


def documented_rows() -> list[tuple[str, str, str, str, str]]:
    """(table, key, type, unit, default) of every row of the tables under '### `[table]`'."""
    out = []
    for m in re.finditer(r"^### `\[(\w+)\]`.*?\n(.*?)(?=^### |^## |\Z)", DOC, re.M | re.S):
        table, body = m.group(1), m.group(2)
        for line in body.splitlines():
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if len(cells) != 5 or not cells[0].startswith("`") or cells[0] == "key":
                continue
            for key in re.findall(r"`(\w+)`", cells[0]):
                out.append((table, key, cells[1], cells[2], cells[3]))
    return out
