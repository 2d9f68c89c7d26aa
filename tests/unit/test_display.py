"""What the monitor page shows comes from the telemetry schema (spacearm.telemetry.display)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from spacearm.maths.attitude import euler_zyx_from_quat, quat_from_euler_zyx
from spacearm.telemetry import display, schema
from spacearm.telemetry.mcap import _telemetry_schema

STATIC = Path(display.__file__).resolve().parents[1] / "monitor" / "static"


def test_euler_columns_are_maths_attitude_including_gimbal_lock_and_nan():
    cols = schema.columns(3)
    qs = [quat_from_euler_zyx(0.3, -0.2, 2.9), quat_from_euler_zyx(0.1, math.pi / 2, 0.4),
          np.array([np.nan, 0, 0, 0]), np.zeros(4)]
    rows = np.zeros((len(qs), len(cols)))
    b = schema.layout(3)["base_q"]
    for r, q in zip(rows, qs, strict=True):
        r[b] = q
    out = display.derive(cols, rows)
    dcols = display.display_columns(cols)
    assert out.shape == (len(qs), len(dcols)) and dcols[:len(cols)] == cols
    e = [dcols.index(f"base_euler_{a}") for a in ("roll", "pitch", "yaw")]
    for k in (0, 1):
        np.testing.assert_array_equal(out[k, e], np.degrees(euler_zyx_from_quat(qs[k])))
    assert np.isnan(out[2:, e]).all()
    np.testing.assert_array_equal(out[:, :len(cols)], rows)     # the log's columns untouched


def test_page_has_no_euler_conversion_and_no_column_patterns():
    js = (STATIC / "app.js").read_text() + (STATIC / "replay.js").read_text()
    for banned in ("atan2", "asin", "base_qw", "sv_JM", "ee_x", "att_err_deg", "/^dq"):
        assert banned not in js, banned


def test_plot_units_are_the_schemas():
    cols = display.display_columns(schema.columns(7))
    plots = {p["id"]: p for p in display.plots_for(cols)}
    assert plots["dq"]["unit"] == schema.unit_of("dq1") == "rad/s"
    assert [s["column"] for s in plots["dq"]["series"]] == [f"dq{i}" for i in range(1, 8)]
    assert plots["ee"]["unit"] == "mm" and {s["scale"] for s in plots["ee"]["series"]} == {1e3}
    # the two task errors on their own axes, each in its schema unit
    assert plots["att_err"]["unit"] == schema.unit_of("att_err_deg") == "deg"
    assert plots["ee_err"]["unit"] == schema.unit_of("ee_err_mm") == "mm"
    assert [s["column"] for s in plots["att_err"]["series"]] == ["att_err_deg"]
    assert [s["column"] for s in plots["ee_err"]["series"]] == ["ee_err_mm"]
    # the end-effector as displacement from its start, not as absolute position
    assert [s["column"] for s in plots["ee"]["series"]] == [
        *(f"ee_disp_{a}" for a in "xyz"), *(f"ee_ref_disp_{a}" for a in "xyz")]
    # no plot mixes units on one axis
    assert all(" | " not in p["unit"] for p in plots.values())
    assert plots["sv"]["log"] and plots["sv"]["unit"] == schema.unit_of("sv_JM_1")
    assert all(s["meaning"] for p in plots.values() for s in p["series"])
    # a log without the central block: no attitude reference, no singular values
    few = display.display_columns(schema.columns(2)[:21])     # the state block and ee_*
    assert {p["id"] for p in display.plots_for(few)} == {"attitude", "dq", "ee"}


def test_describe_every_schema_column_and_unknowns():
    cols = schema.columns(4) + ["extra_thing"]
    info = display.describe(cols)
    units = schema.units(4)
    assert [e["name"] for e in info] == cols
    assert all(e["unit"] == units[e["name"]] for e in info[:-1])
    assert all(e["meaning"] for e in info[:-1])
    assert info[-1] == {"name": "extra_thing", "unit": "", "frame": "", "meaning": "",
                        "group": "extra"}


def test_mcap_telemetry_schema_carries_units_and_meanings():
    cols = schema.columns(3)
    props = _telemetry_schema(cols)["properties"]["fields"]["properties"]
    assert list(props) == cols
    assert props["tau2"]["description"] == "joint torques applied [N m; joint]"
    assert props["mom_L_x"]["description"].endswith("[kg m^2/s; world]")
    assert props["t"]["description"] == "simulation time [s]"
    json.dumps(props)


def test_end_effector_displacement_is_from_the_runs_first_row():
    cols = schema.columns(3)
    lay = schema.layout(3)
    rng = np.random.default_rng(3)
    rows = rng.normal(size=(5, len(cols)))
    rows[:, lay["ee"]] += [1.2, -0.4, 0.9]          # far from the origin, as a real arm is
    dcols = display.display_columns(cols)
    ix = [dcols.index(f"ee_disp_{a}") for a in "xyz"]
    ir = [dcols.index(f"ee_ref_disp_{a}") for a in "xyz"]
    out = display.derive(cols, rows)
    np.testing.assert_array_equal(out[:, ix], rows[:, lay["ee"]] - rows[0, lay["ee"]])
    np.testing.assert_array_equal(out[:, ir], rows[:, lay["ee_ref"]] - rows[0, lay["ee"]])
    assert np.all(out[0, ix] == 0)
    # derived in batches, as the live server does: the run's first row is passed with each
    parts = [display.derive(cols, rows[k:k + 2], rows[0]) for k in (0, 2, 4)]
    np.testing.assert_array_equal(np.vstack(parts), out)
    # a batch without its origin would start from zero again: the origin matters
    assert not np.allclose(display.derive(cols, rows[2:])[:, ix], out[2:, ix])
    with pytest.raises(ValueError, match="origin"):
        display.derive(cols, rows, rows[0, :3])


def test_live_server_measures_displacement_from_the_runs_start():
    from helpers.fake_source import FakeSource

    from spacearm.monitor.server import MonitorServer

    src = FakeSource()
    srv = MonitorServer(src)
    cols = srv.columns
    lay = {c: i for i, c in enumerate(cols)}
    ee = [lay[f"ee_{a}"] for a in "xyz"]
    rows = np.zeros((6, len(cols)))
    rows[:, lay["t"]] = np.arange(6) * 0.1
    rows[:, ee] = [[1.0 + 0.01 * k, 2.0, 3.0] for k in range(6)]
    batches = [rows[:3], rows[3:]]
    src.read_new = lambda: batches.pop(0) if batches else np.empty((0, len(cols)))
    srv._ingest()
    srv._ingest()
    pc = srv.page_columns
    got = np.array(list(srv.hub.history), dtype=float)[:, [pc.index(f"ee_disp_{a}") for a in "xyz"]]
    np.testing.assert_allclose(got[:, 0], 0.01 * np.arange(6), atol=1e-12)
    np.testing.assert_allclose(got[:, 1:], 0, atol=0)
    # a new run on the same bus (time goes back): displacements start from its first row
    again = rows.copy()
    again[:, ee[0]] += 5.0
    batches[:] = [again]
    srv._ingest()
    got = np.array(list(srv.hub.history), dtype=float)[-6:, pc.index("ee_disp_x")]
    np.testing.assert_allclose(got, 0.01 * np.arange(6), atol=1e-12)
