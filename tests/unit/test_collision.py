"""The collision model (issue 20): geometry from the URDF, the pairs checked, signed distances
(coal) against closed forms, their gradients against finite differences, the scenario's
``[[obstacles]]`` and the clearance verdict of every run."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from spacearm.config.scenario import parse_scenario
from spacearm.errors import InputError
from spacearm.model.collision import CollisionModel, Obstacle, default_margin
from spacearm.model.robot import SpaceRobot
from spacearm.planners.optimal.zero_momentum import so3_exp
from spacearm.runners.outcome import Acceptance, RunFacts, decide
from spacearm.runners.watch import ClearanceWatch
from spacearm.telemetry import schema

ROOT = Path(__file__).resolve().parents[2]
URDF = ROOT / "src" / "spacearm" / "models" / "zhou2017_7dof.urdf"
Q0 = np.radians([0, -90, 0, 0, 0, 0, 0])


@pytest.fixture(scope="module")
def robot():
    return SpaceRobot.builtin("zhou2017", q0=tuple(Q0))


def _scenario(tmp_path, extra: str = "", planner: str = "", robot_extra: str = ""):
    import tomllib

    text = f"""
[robot]
builtin = "zhou2017"
q0_deg = [0, -90, 0, 0, 0, 0, 0]
{robot_extra}
[task]
duration_s = 10.0
ee_displacement_mm = [-35.0, 105.0, 70.0]
base_attitude_deg = [3.0, 3.0, 0.0]
[planner]
algorithm = "tprns"
{planner}
{extra}
"""
    return parse_scenario(tomllib.loads(text), str(tmp_path / "s.toml"), tmp_path)


def test_shipped_robot_has_collision_geometry_and_skips_adjacent_pairs(robot):
    cm = CollisionModel(robot)
    assert not any("<visual>" in n for n in cm.notes)
    assert len(cm.owner) == 8  # the base and seven links, each one shape
    labels = {p.label for p in cm.pairs}
    parents = {"link1": "base_link", "link2": "link1", "link3": "link2", "link4": "link3",
               "link5": "link4", "link6": "link5", "link7": "link6"}
    for child, parent in parents.items():
        assert f"'{parent}' and '{child}'" not in labels
    assert "'base_link' and 'link3'" in labels
    assert len(cm.pairs) == 28 - 7
    assert all(p.start_m > 0 for p in cm.pairs)
    # the default margin comes from the robot: 1 % of the arm's reach
    assert cm.margin_m == pytest.approx(default_margin(robot))
    assert 0.02 < cm.margin_m < 0.03


def test_visual_geometry_is_used_with_a_note_without_collision(tmp_path):
    text = re.sub(r"\s*<collision>\s*<origin.*?</collision>", "", URDF.read_text(), flags=re.S)
    assert "</collision>" not in text
    p = tmp_path / "visual_only.urdf"
    p.write_text(text)
    r = SpaceRobot.from_urdf(str(p), q0=tuple(Q0))
    cm = CollisionModel(r)
    assert any("their <visual> geometry is used" in n for n in cm.notes)
    assert len(cm.pairs) == len(CollisionModel(SpaceRobot.builtin("zhou2017", q0=tuple(Q0)))
                                .pairs)


def test_pairs_touching_at_the_start_are_not_checked(tmp_path):
    # link3's cylinder made thick enough to touch link1 at q0
    text = URDF.read_text().replace('<cylinder radius="0.07" length="0.70"/>',
                                    '<cylinder radius="0.40" length="0.70"/>')
    p = tmp_path / "thick.urdf"
    p.write_text(text)
    cm = CollisionModel(SpaceRobot.from_urdf(str(p), q0=tuple(Q0)))
    labels = {x.label for x in cm.pairs}
    assert "'link1' and 'link3'" not in labels and "'base_link' and 'link3'" in labels
    assert any("in contact at q0: 'link1'-'link3'" in n for n in cm.notes)


def test_signed_distances_match_closed_forms(robot):
    # a sphere 0.2 m beyond the base box's +x face (half side 0.5), then 0.05 m into it
    for gap in (0.2, -0.05):
        r = 0.1
        ob = Obstacle("ball", "sphere", position_m=(0.5 + gap + r, 0.0, 0.0), radius_m=r)
        if gap < 0:
            with pytest.raises(InputError, match="obstacle 'ball' touches or intersects"):
                CollisionModel(robot, [ob])
            continue
        cm = CollisionModel(robot, [ob])
        k = [p.label for p in cm.pairs].index("'base_link' and 'ball'")
        ws = cm.workspace()
        ws.set_configuration(np.zeros(3), np.array([1.0, 0, 0, 0]), Q0)
        assert ws.exact(np.array([k]))[0][0] == pytest.approx(gap, abs=1e-9)
        # the base moved 0.25 m towards it: 0.05 m inside
        ws.set_configuration(np.array([0.25, 0.0, 0.0]), np.array([1.0, 0, 0, 0]), Q0)
        assert ws.exact(np.array([k]))[0][0] == pytest.approx(gap - 0.25, abs=1e-6)
        w = ClearanceWatch(cm, dynamic=False)
        assert w.distances(np.array([0.25, 0, 0]), np.array([1.0, 0, 0, 0]), Q0)[k] == \
            pytest.approx(gap - 0.25, abs=1e-6)


def test_clearance_gradients_match_finite_differences(robot):
    """The rows of the distance's change per joint angle and per system rotation about the CoM
    (the zero-momentum motion of docs/optimal.md) against central differences."""
    ob = Obstacle("box", "box", position_m=(0.9, -0.03, 1.95), size_m=(0.15, 0.15, 0.1))
    cm = CollisionModel(robot, [ob])
    ws = cm.workspace()
    rng = np.random.default_rng(3)
    q = Q0 + rng.uniform(-0.3, 0.3, robot.n)
    R = so3_exp(np.array([0.05, -0.03, 0.02]))
    r_g = np.array([0.01, 0.02, -0.03])
    which = np.arange(len(cm.pairs))

    def dist(qq, RR):
        ws.set_zero_momentum(qq, RR, r_g)
        return ws.exact(which, witness=False)[0]

    ws.set_zero_momentum(q, R, r_g)
    d0 = ws.exact(which)[0]
    rq, rphi = ws.rows(which)
    h = 1e-6
    for j in range(robot.n):
        e = np.zeros(robot.n)
        e[j] = h
        fd = (dist(q + e, R) - dist(q - e, R)) / (2 * h)
        np.testing.assert_allclose(rq[:, j], fd, atol=2e-4)
    for a in range(3):
        e = np.zeros(3)
        e[a] = h
        fd = (dist(q, so3_exp(e) @ R) - dist(q, so3_exp(-e) @ R)) / (2 * h)
        np.testing.assert_allclose(rphi[:, a], fd, atol=2e-4)
    assert np.all(np.isfinite(d0))
    assert np.abs(rq).max() > 0.1  # the check would see a wrong row


def _row(robot, t, pos, q):
    L = schema.layout(robot.n, dynamic=False)
    r = np.zeros(len(L.names))
    r[L["t"]] = t
    r[L["base"]] = pos
    r[L["base_q"]] = (1.0, 0.0, 0.0, 0.0)
    r[L["q"]] = q
    return r


def test_clearance_watch_misses_within_the_margin_and_fails_on_contact(robot):
    ob = Obstacle("ball", "sphere", position_m=(0.8, 0.0, 0.0), radius_m=0.1)  # 0.2 m off
    cm = CollisionModel(robot, [ob], margin_m=0.03)
    w = ClearanceWatch(cm, dynamic=False)
    w.update(np.array([_row(robot, 0.0, (0, 0, 0), Q0), _row(robot, 1.0, (0.18, 0, 0), Q0)]))
    assert w.contacts() == []
    (miss,) = w.misses()
    assert "t=1.000 s: 'base_link' and 'ball' 20 mm apart, closer than the collision margin " \
           "30 mm" in miss
    d = w.to_dict()
    assert d["min_obstacle_clearance_mm"] == pytest.approx(20.0, abs=1e-4)
    assert d["min_obstacle_clearance_pair"] == "'base_link' and 'ball'"
    # overall: the wrist's links 5 and 7, 10 mm apart by design (their margin: half of it)
    assert d["min_clearance_mm"] == pytest.approx(10.0, abs=1e-4)
    assert d["min_clearance_pair"] == "'link5' and 'link7'"
    w.update(_row(robot, 2.0, (0.23, 0, 0), Q0))
    (contact,) = w.contacts()
    assert contact.startswith("t=2.000 s: 'base_link' and 'ball' in contact (penetration 30 mm")
    assert w.misses() == []
    acc = Acceptance(math.radians(0.05), 1e-3)
    targets = {"target_attitude_error_deg": 0.0, "target_ee_error_mm": 0.0}
    facts = RunFacts(t_task_s=1.0, t_end_s=1.0, targets=targets, clearance=[miss])
    out = decide(facts, acc)
    assert out.status == "missed" and "closer than the collision margin" in out.reason
    assert decide(RunFacts(t_task_s=1.0, t_end_s=1.0, targets=targets), acc).status == "met"
    facts = RunFacts(t_task_s=1.0, t_end_s=1.0, targets=targets, limits=[contact])
    assert decide(facts, acc).status == "failed"


def test_scenario_obstacles_are_read_in_si(tmp_path):
    sc = _scenario(tmp_path, extra="""
[[obstacles]]
shape = "box"
size_m = [0.15, 0.15, 0.10]
position_m = [0.91, -0.03, 1.90]
rpy_deg = [0, 0, 90]
frame = "world"
[[obstacles]]
name = "antenna"
shape = "cylinder"
radius_m = 0.05
length_m = 0.4
position_m = [0.0, 0.8, 0.0]
frame = "base"
""", planner="collision_margin_mm = 15", robot_extra='ignore_collisions = [["link1", "antenna"]]')
    a, b = sc.obstacles
    assert a.name == "obstacle1" and a.size_m == (0.15, 0.15, 0.10)
    assert a.rpy_rad[2] == pytest.approx(math.pi / 2)
    assert b.frame == "base" and b.radius_m == 0.05 and b.length_m == 0.4
    assert sc.planner.collision_margin_m == pytest.approx(0.015)
    assert sc.robot.ignore_collisions == (("link1", "antenna"),)
    assert sc.to_dict()["obstacles"][1]["name"] == "antenna"
    from spacearm.runners.watch import collision_model

    cm = collision_model(sc, sc.build_robot())
    labels = {p.label for p in cm.pairs}
    assert "'link1' and 'antenna'" not in labels and "'link2' and 'antenna'" in labels
    assert "'base_link' and 'antenna'" not in labels  # fixed to the base: it never moves
    # the default margin is the robot's
    assert _scenario(tmp_path).planner.collision_margin_m == pytest.approx(
        default_margin(sc.build_robot()))


@pytest.mark.parametrize("body, message", [
    ('[[obstacles]]\nshape = "cone"\nposition_m = [1, 0, 0]', "obstacles[0].shape: unknown "
     "obstacle shape 'cone'"),
    ('[[obstacles]]\nshape = "box"\nposition_m = [1, 0, 0]', "obstacles[0].size_m: missing"),
    ('[[obstacles]]\nshape = "box"\nsize_m = [1, 0, 1]\nposition_m = [1, 0, 0]',
     "obstacles[0].size_m: expected 3 numbers > 0"),
    ('[[obstacles]]\nshape = "sphere"\nradius_m = -1\nposition_m = [1, 0, 0]',
     "obstacles[0].radius_m: expected a number > 0"),
    ('[[obstacles]]\nshape = "sphere"\nradius_m = 0.1\nsize_m = [1, 1, 1]\n'
     'position_m = [3, 0, 0]', "obstacles[0].size_m: not a dimension of a sphere"),
    ('[[obstacles]]\nshape = "sphere"\nradius_m = 0.1', "obstacles[0].position_m: missing"),
    ('[[obstacles]]\nshape = "sphere"\nradius_m = 0.1\nposition_m = [3, 0, 0]\nframe = "moon"',
     "obstacles[0].frame: unknown obstacle frame 'moon'"),
    ('[[obstacles]]\nshape = "sphere"\nradius_m = 0.1\nposition_m = [3, 0, 0]\ncolour = 1',
     "obstacles[0].colour: unknown key"),
    ('[[obstacles]]\nname = "link3"\nshape = "sphere"\nradius_m = 0.1\nposition_m = [3, 0, 0]',
     "obstacles[0].name: 'link3' is the name of a link"),
    ('[obstacles]\nshape = "box"', "s.toml: obstacles: expected an array of tables "
     "[[obstacles]]"),
])
def test_bad_obstacles_stop_at_the_edge(tmp_path, body, message):
    with pytest.raises(InputError, match=re.escape(message)):
        _scenario(tmp_path, extra=body)


def test_bad_ignore_collisions_and_margin_stop_at_the_edge(tmp_path):
    with pytest.raises(InputError, match=r"robot.ignore_collisions: 'link9' is neither"):
        _scenario(tmp_path, robot_extra='ignore_collisions = [["link1", "link9"]]')
    with pytest.raises(InputError, match=r"robot.ignore_collisions: expected an array of "
                                         "pairs"):
        _scenario(tmp_path, robot_extra='ignore_collisions = ["link1"]')
    with pytest.raises(InputError, match=r"planner.collision_margin_mm: expected a number >= 0"):
        _scenario(tmp_path, planner="collision_margin_mm = -1")


def test_a_real_arm_with_meshes(tmp_path):
    """The Panda of example-robot-data on its satellite: collision meshes (package://) read
    as convex hulls, the satellite's box, distances at q0 all positive."""
    from spacearm.config.scenario import load_scenario
    from spacearm.runners.watch import collision_model

    sc = load_scenario(ROOT / "scenarios" / "panda-on-satellite.toml")
    robot = sc.build_robot()
    cm = collision_model(sc, robot)
    assert any("convex hulls" in n for n in cm.notes)
    assert not any("not found" in n for n in cm.notes)
    assert "satellite" in cm.owner and len(cm.pairs) > 50
    w = ClearanceWatch(cm, dynamic=False)
    d = w.distances(np.zeros(3), np.array([1.0, 0, 0, 0]), robot.q0)
    assert np.all(d > 0) and np.all(np.isfinite(d))
