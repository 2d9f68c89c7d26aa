"""Clearances in runs (issue 20): the global planner keeps the collision margin from an
obstacle placed where its unconstrained path passes, in plan and in simulate --dynamic; the
same obstacle on the unconstrained path is a contact that fails the run."""

from __future__ import annotations

from pathlib import Path

import pytest

from spacearm.config.scenario import load_scenario
from spacearm.runners.dynamic import simulate_dynamic
from spacearm.runners.plan import plan_scenario
from spacearm.runners.watch import ClearanceWatch, collision_model

ROOT = Path(__file__).resolve().parents[2]
OBSTACLE = ROOT / "scenarios" / "example1-obstacle.toml"


@pytest.fixture(scope="module")
def planned():
    sc = load_scenario(OBSTACLE)
    return sc, plan_scenario(sc, None, memory=True)


def test_the_planner_keeps_the_margin_from_the_obstacle(planned):
    sc, res = planned
    assert res.status == "met", res.reason
    s = res.summary
    margin_mm = sc.planner.collision_margin_m * 1e3
    assert margin_mm == pytest.approx(20.0)
    assert s["min_obstacle_clearance_pair"] == "'link7' and 'payload'"
    assert margin_mm <= s["min_obstacle_clearance_mm"] < margin_mm + 5.0  # kept, and it binds
    assert s["clearance_margin_rows"] == 0
    side = res.log.sidecar()
    rec = side["optimal"]
    assert rec["success"] and rec["min_clearance_mm"] is not None
    assert side["robot"]["collision"]["obstacles"] == ["payload"]


def test_the_unconstrained_path_hits_the_obstacle_and_fails(planned, tmp_path):
    """Example 1's path without the obstacle passes through the box: fed to the obstacle
    scenario's watch, its rows are a contact (what the constraint prevents)."""
    sc, _ = planned
    free = load_scenario(ROOT / "scenarios" / "paper-example1.toml",
                         {"planner.algorithm": "optimal"})
    res = plan_scenario(free, None, memory=True)
    assert res.status == "met", res.reason
    robot = sc.build_robot()
    w = ClearanceWatch(collision_model(sc, robot), dynamic=False)
    w.update(res.log.data)
    (contact,) = w.contacts()
    assert "'link7' and 'payload' in contact" in contact
    assert w.to_dict()["min_obstacle_clearance_mm"] < -50.0


def test_the_dynamic_run_keeps_the_margin(planned):
    sc, _ = planned
    res = simulate_dynamic(sc, None, memory=True)
    assert res.status == "met", res.reason
    s = res.summary
    assert s["min_obstacle_clearance_mm"] >= sc.planner.collision_margin_m * 1e3
    assert s["target_attitude_error_deg"] < 0.1 and s["target_ee_error_mm"] < 2.0


def test_a_run_closer_than_the_margin_is_missed():
    """The same plan judged with a margin larger than the clearance it kept: missed, the
    reason naming the pair and the time (the planner kept 20 mm, the watch asks for 40)."""
    sc = load_scenario(OBSTACLE, {"planner.collision_margin_mm": 20.0})
    res = plan_scenario(sc, None, memory=True)
    robot = sc.build_robot()
    sc40 = load_scenario(OBSTACLE, {"planner.collision_margin_mm": 40.0})
    w = ClearanceWatch(collision_model(sc40, robot), dynamic=False)
    w.update(res.log.data)
    assert w.contacts() == []
    (miss,) = w.misses()
    assert "'link7' and 'payload'" in miss and "closer than the collision margin 40 mm" in miss
