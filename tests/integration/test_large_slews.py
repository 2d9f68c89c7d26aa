"""Issue 20's large slews: the satellite turned 20, 45 and 90 deg about (1, 1, 0) by the arm
alone, the end-effector held (scenarios/slewNN.toml). Each is planned from scratch (the 90 deg
solve takes minutes) and met in ``plan`` (0.01 deg, 0.1 mm) and in ``simulate --dynamic``
(0.1 deg, 2 mm; the scenarios' task tolerances) within the joint limits, its clearances and
without a contact; the plan keeps G's conditioning bound."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from spacearm.config.scenario import load_scenario
from spacearm.maths.attitude import attitude_error, quat_from_euler_zyx
from spacearm.runners.dynamic import simulate_dynamic
from spacearm.runners.plan import plan_scenario

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("deg", [20, 45, 90])
def test_a_large_slew_is_met_planned_and_flown(deg, tmp_path):
    sc = load_scenario(ROOT / "scenarios" / f"slew{deg}.toml")
    assert sc.task.ee_displacement_m == (0.0, 0.0, 0.0)
    e, angle = attitude_error(quat_from_euler_zyx(*sc.task.base_attitude_rad), [1, 0, 0, 0])
    assert math.isclose(math.degrees(angle), deg, abs_tol=1e-6)  # deg about (1, 1, 0)
    assert abs(e[0] - e[1]) < 1e-9 and abs(e[2]) < 1e-9
    plan = plan_scenario(sc, tmp_path / "plan.csv")
    assert plan.status == "met", plan.reason
    s = plan.summary
    assert s["target_attitude_error_deg"] <= 0.01 and s["target_ee_error_mm"] <= 0.1
    assert s["clearance_margin_rows"] == 0 and s["min_clearance_mm"] > 0
    assert not s["limit_violations"]
    opt = json.loads((tmp_path / "plan.json").read_text())["optimal"]
    assert opt["min_singular_value_G"] >= opt["singular_value_G_threshold"]
    dyn = simulate_dynamic(sc, tmp_path / "dyn.csv")  # the plan's solve, remembered
    assert dyn.status == "met", dyn.reason
    d = dyn.summary
    assert d["target_attitude_error_deg"] <= 0.1 and d["target_ee_error_mm"] <= 2.0
    assert d["clearance_margin_rows"] == 0 and d["min_clearance_mm"] > 0
    assert not d["limit_violations"]
