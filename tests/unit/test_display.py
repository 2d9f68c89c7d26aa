"""What the monitor page shows comes from the telemetry schema (spacearm.telemetry.display)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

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
    assert plots["errors"]["unit"] == "deg | mm"
    assert plots["sv"]["log"] and plots["sv"]["unit"] == schema.unit_of("sv_JM_1")
    assert all(s["meaning"] for p in plots.values() for s in p["series"])
    # a log without the central block: no attitude reference, no singular values
    few = display.display_columns(schema.columns(2)[:20])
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
