"""docs/scenario.md's defaults are the code's: every default the tables print (a number, a
quoted string or a boolean) equals the value a minimal scenario resolves to (the dataclass
defaults, or the parser's where it resolves them, e.g. gains broadcast to n joints)."""

from __future__ import annotations

import re

import pytest
from helpers import scenario_doc

from spacearm.config.scenario import load_scenario

DOC = scenario_doc.DOC
MINIMAL = """[robot]
builtin = "zhou2017"

[task]
ee_displacement_mm = [10.0, 0.0, 0.0]
base_attitude_deg = [1.0, 0.0, 0.0]

[planner]
algorithm = "ctp"
"""


def documented_defaults() -> list[tuple[str, str, str]]:
    """(table, key, default cell) of every row of docs/scenario.md's key tables."""
    return [(t, k, d) for t, k, _, _, d in scenario_doc.documented_rows()]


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
