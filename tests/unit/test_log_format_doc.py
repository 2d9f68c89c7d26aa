"""docs/log-format.md's column tables are the telemetry schema's (one source), and the
schema is what the writers and the bus use."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from spacearm.telemetry import schema
from spacearm.telemetry.bus import BusLayout
from spacearm.telemetry.runlog import STANDARD_EXTRAS, base_columns, column_units, dynamic_columns

DOC = (Path(__file__).resolve().parents[2] / "docs" / "log-format.md").read_text()


def test_doc_tables_are_the_schema():
    tables = {
        "mandatory": schema.markdown_table(("state", "ee", "central"),
                                           stop=schema.MANDATORY_END),
        "standard extras": schema.markdown_table(("central", "momentum"), frame=False,
                                                 start="R1"),
        "dynamic": schema.markdown_table("dynamic", frame=False),
    }
    for what, table in tables.items():
        assert table in DOC, f"docs/log-format.md: the {what} table differs from the schema:\n" \
                             f"{table}"


def test_column_lists_come_from_the_schema():
    for n in (1, 3, 7, 12):
        assert base_columns(n) + STANDARD_EXTRAS + dynamic_columns(n) == schema.columns(n)
        assert len(base_columns(n)) == 31 + 2 * n
        units = column_units(schema.columns(n))
        assert "" not in units.values()
        assert units == schema.units(n)


def test_layout_slices_tile_the_row():
    L = schema.layout(7)
    covered = np.zeros(L.width, dtype=int)
    for f in schema.FIELDS:
        covered[L[f.name]] += 1
        assert list(L.names[L[f.name]]) == f.names(7)
    assert np.all(covered == 1)
    c = L.central
    assert list(L.names[c])[0] == "cmd_vx" and list(L.names[c])[-1] == "replan"


def test_bus_sized_by_the_schema():
    b = BusLayout.for_joints(7, ring_rows=4)
    assert b.row_width == len(schema.columns(7))
    c = schema.layout(7).central
    assert b.central_row == c.stop - c.start == 34  # bus layout version 2 (issue 22: replan)
