"""docs/scenario.md's defaults are the code's: every default the tables print (a number, a
quoted string or a boolean) equals the value a minimal scenario resolves to (the dataclass
defaults, or the parser's where it resolves them, e.g. gains broadcast to n joints)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from spacearm.config.scenario import load_scenario

DOC = (Path(__file__).resolve().parents[2] / "docs" / "scenario.md").read_text()
MINIMAL = """[robot]
builtin = "zhou2017"

[task]
ee_displacement_mm = [10.0, 0.0, 0.0]
base_attitude_deg = [1.0, 0.0, 0.0]

[planner]
algorithm = "ctp"
"""


def documented_defaults() -> list[tuple[str, str, str]]:
    """(table, key, default cell) of every row of the tables under '### `[table]`'."""
    out = []
    for m in re.finditer(r"^### `\[(\w+)\]`.*?\n(.*?)(?=^### |^## |\Z)", DOC, re.M | re.S):
        table, body = m.group(1), m.group(2)
        for line in body.splitlines():
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if len(cells) != 5 or not cells[0].startswith("`") or cells[0] == "key":
                continue
            for key in re.findall(r"`(\w+)`", cells[0]):
                out.append((table, key, cells[3]))
    return out


def parse_default(cell: str):
    cell = cell.strip()
    if cell in ("true", "false"):
        return cell == "true"
    m = re.fullmatch(r'`"([^"]*)"`', cell)
    if m:
        return m.group(1)
    try:
        return float(cell)
    except ValueError:
        return None  # prose ("required", "the URDF's ...", "= `sigma0`")


DEFAULTS = [(t, k, v) for t, k, c in documented_defaults()
            if (v := parse_default(c)) is not None]


def test_tables_found():
    tables = {t for t, _, _ in documented_defaults()}
    assert {"robot", "task", "planner", "simulation", "servo"} <= tables
    assert len(DEFAULTS) >= 20


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    p = tmp_path_factory.mktemp("defaults") / "minimal.toml"
    p.write_text(MINIMAL)
    return load_scenario(p)


@pytest.mark.parametrize("table,key,value", DEFAULTS, ids=[f"{t}.{k}" for t, k, _ in DEFAULTS])
def test_documented_default_is_the_code_default(scenario, table, key, value):
    got = getattr(getattr(scenario, table), key)
    if isinstance(got, tuple):
        assert got and all(g == value for g in got), (got, value)
    else:
        assert got == value, f"docs/scenario.md says [{table}] {key} = {value!r}, code: {got!r}"
