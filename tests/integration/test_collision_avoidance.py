"""The local planners' optional push apart (issue 20; docs/scenario.md, "Keeping clear"):
TP-RNS on Example 2 ends with links 1 and 3 in contact; the push in the null space of the
attitude task alone keeps the pair outside its margin, the one in the null space of both tasks
leaves both tasks as they were; and the gradient it uses is the distance's."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from spacearm.config.scenario import load_scenario
from spacearm.errors import InputError
from spacearm.runners.plan import build_controller, plan_scenario
from spacearm.runners.watch import collision_model

ROOT = Path(__file__).resolve().parents[2]
EX2 = ROOT / "scenarios" / "paper-example2.toml"


def _run(**planner):
    sc = load_scenario(EX2, {f"planner.{k}": v for k, v in planner.items()})
    return plan_scenario(sc, None, memory=True)


@pytest.fixture(scope="module")
def plain():
    return _run()


def test_without_the_push_tprns_ends_example2_in_contact(plain):
    assert plain.status == "failed"
    assert "'link1' and 'link3' in contact" in plain.reason


def test_the_push_above_the_end_effector_keeps_every_margin(plain):
    res = _run(collision_avoidance=20.0, collision_avoidance_keeps="attitude")
    s = res.summary
    assert res.status == "missed", res.reason
    assert s["clearance_margin_rows"] == 0 and "closer than" not in res.reason
    assert s["target_attitude_error_deg"] < 0.05  # the attitude task kept
    assert "end-effector" in res.reason


def test_the_push_below_both_tasks_changes_neither(plain):
    """Per cycle the push moves neither the base (I_M) nor the end-effector (J_M); over the
    run the attitude is as without it and the end-effector's path (TP-RNS's second task, its
    rates those of the configuration reached) differs by less than a millimetre."""
    sc = load_scenario(EX2, {"planner.collision_avoidance": 20.0})
    robot = sc.build_robot()
    log = plain.log.log()
    k = int(np.searchsorted(log.t, 9.5))  # links 1 and 3 about to touch
    st = robot.state()
    st.x[0:7] = log.data[k, 1:8]
    st.q[:] = log.q[k]
    pushed = build_controller(sc, robot)
    free = build_controller(load_scenario(EX2), robot)
    for c in (pushed, free):
        c.reset(robot.state())
    dq_p = pushed.step(log.t[k], st).copy()
    dq_f = free.step(log.t[k], st).copy()
    delta = dq_p - dq_f
    assert pushed.repel_cycles == 1 and np.linalg.norm(delta) > 1e-6
    ws = pushed.ws
    for A in (ws.I_M, ws.J_M):
        assert np.linalg.norm(A @ delta) < 1e-9 * np.linalg.norm(A) * np.linalg.norm(delta)
    res = _run(collision_avoidance=20.0)
    a, b = log, res.log.log()
    n = min(len(a.t), len(b.t))
    assert np.abs(a.data[:n, 4:8] - b.data[:n, 4:8]).max() < 1e-6  # base attitude
    assert np.abs(a.ee[:n] - b.ee[:n]).max() < 1e-3  # end-effector (m)
    assert res.summary["min_clearance_mm"] > plain.summary["min_clearance_mm"]  # it pushed


def test_the_gradient_is_the_distance_s():
    """The rows the push uses against central differences of coal's distance at the fixed
    system CoM and base attitude (the null space of the attitude task moves neither)."""
    sc = load_scenario(EX2)
    robot = sc.build_robot()
    cws = collision_model(sc, robot).workspace()
    rng = np.random.default_rng(3)
    from spacearm.maths.attitude import quat_to_matrix

    st = robot.state()
    st.q[:] = np.array(robot.q0) + rng.normal(0.0, 0.3, robot.n)
    ws = robot.workspace()
    ws.compute(st)
    com, R = ws.r_com_world.copy(), quat_to_matrix(st.base_quat_wxyz)
    cws.set_configuration(st.base_pos_world, st.base_quat_wxyz, st.q)
    k = np.array([int(np.argmin(cws.lower_bounds() - cws.cm.margins))])
    cws.exact(k)
    g = cws.rows(k)[0][0]

    def d(q):
        cws.set_zero_momentum(q, R, com)
        return cws.exact(k, witness=False)[0][0]

    h = 1e-6
    fd = np.array([(d(st.q + h * e) - d(st.q - h * e)) / (2 * h) for e in np.eye(robot.n)])
    assert np.max(np.abs(fd - g)) < 1e-4 * max(1.0, np.max(np.abs(g)))


def test_a_bad_keeps_stops_at_the_edge():
    with pytest.raises(InputError, match=r"collision_avoidance_keeps: unknown value 'ee'"):
        load_scenario(EX2, {"planner.collision_avoidance_keeps": "ee"})


def test_the_controller_pushes_only_with_a_gain():
    sc = load_scenario(EX2)
    assert build_controller(sc, sc.build_robot()).k_repel == 0.0
    sc = load_scenario(EX2, {"planner.collision_avoidance": 5.0})
    assert build_controller(sc, sc.build_robot()).k_repel == 5.0
