"""The casadi + IPOPT baseline of the global planner (tests/helpers/casadi_planner.py) solves the
project's problem: its symbolic model equals the project's momentum quantities
(:class:`~spacearm.model.momentum.Workspace`), its discrete attitude integration equals the
project's (:class:`~spacearm.planners.optimal.zero_momentum.ZeroMomentumPath`), and its solve
of paper Example 1 meets the targets by the project's own fine check, at the project's
smoothness optimum. (benchmarks/global_planner.py times it beside the project's solve.)"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from helpers.robots import random_robot

from spacearm.config.scenario import load_scenario
from spacearm.maths.attitude import quat_from_euler_zyx
from spacearm.model.robot import SpaceRobot
from spacearm.planners.optimal import OptimalOptions, OptimalProblem, solve_optimal
from spacearm.planners.optimal.basis import PathBasis
from spacearm.planners.optimal.solve import problems_of
from spacearm.planners.optimal.zero_momentum import ZeroMomentumPath

pytest.importorskip("casadi", reason="casadi is not installed (pip install -e '.[test]' or "
                                     "'.[bench]'; make test installs it)")
from helpers.casadi_planner import CasadiPlanner, SymbolicModel  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def _robots():
    return [("zhou2017", lambda: SpaceRobot.builtin("zhou2017")),
            ("random3", lambda: random_robot(3)),
            ("random5_4dof", lambda: random_robot(5, 4))]


@pytest.mark.parametrize("name,make", _robots(), ids=[r[0] for r in _robots()])
def test_symbolic_model_equals_the_workspace(name, make):
    """I_S, I_M (kg m^2), the system CoM and the end-effector (m), base at the identity, at
    random joint angles: to 1e-10 of their size; the zero-momentum base rate as well."""
    robot = make()
    sm = SymbolicModel(robot)
    ws = robot.workspace()
    rng = np.random.default_rng(21)
    worst = dict.fromkeys(("I_S", "I_M", "r_com", "p_ee", "w"), 0.0)
    for _ in range(12):
        q = rng.uniform(-np.pi, np.pi, robot.n)
        dq = rng.normal(0.0, 0.5, robot.n)
        ws.compute(robot.state(q=q))
        got = sm.evaluate(q)
        ref = {"I_S": ws.I_S, "I_M": ws.I_M, "r_com": ws.r_com_world, "p_ee": ws.p_ee_world}
        for k, r in ref.items():
            worst[k] = max(worst[k], float(np.max(np.abs(got[k] - r)))
                           / max(1.0, float(np.max(np.abs(r)))))
        _, w_ref = ws.base_velocity(dq)
        w = np.array(sm.w_zero(q, dq), dtype=float).ravel()
        worst["w"] = max(worst["w"], float(np.max(np.abs(w - w_ref))))
    assert max(worst.values()) < 1e-10, worst


def _example(ex: str):
    scen = load_scenario(ROOT / "scenarios" / f"paper-example{ex}.toml")
    robot = scen.build_robot()
    task = scen.task
    args = (robot, robot.q0, task.ee_displacement_m,
            quat_from_euler_zyx(*task.base_attitude_target_rad), task.duration_s,
            scen.robot.joint_rate_limit_rad_s)
    return robot, args


def test_attitude_integration_equals_the_projects():
    """The same discrete kinematics: the final attitude and end-effector of a random path by
    the casadi Magnus chain equal ZeroMomentumPath's (40 intervals) to rounding."""
    robot, args = _example("1")
    cp = CasadiPlanner(*args)
    zm = ZeroMomentumPath(robot, PathBasis(4), np.array(robot.q0), args[4], 40)
    rng = np.random.default_rng(7)
    for _ in range(3):
        C = rng.normal(0.0, 0.3, (cp.m, cp.n))
        ev = zm.evaluate(C, derivs=False)
        got = cp.final(C)
        assert np.max(np.abs(got["R"] - ev.R[-1])) < 1e-12
        p_ref = cp.r_g0 + ev.R[-1] @ ev.d_T
        assert np.max(np.abs(got["p"] - p_ref)) < 1e-12


def test_casadi_solve_of_example1_meets_its_targets():
    """From rest, IPOPT meets Example 1 by the project's fine check (200 intervals), within
    the rate and joint limits, at the smoothness optimum of the project's solve (whose cost
    adds a small conditioning term: its smoothness is a little higher, never lower)."""
    robot, args = _example("1")
    cp = CasadiPlanner(*args)
    cp.build("mx")
    res = cp.solve()
    assert res.success, res.status
    own = cp.final(res.C)
    assert np.max(np.abs(own["e_att"])) < 1e-9 and np.max(np.abs(own["e_ee"])) < 1e-9
    pr = OptimalProblem(*args, OptimalOptions())
    chk = pr.check(res.C)
    assert problems_of(pr, chk) == [], chk
    assert chk["e_att"] < math.radians(0.01) and chk["e_ee"] < 1e-4
    assert chk["rate_ratio"] < 1.0 and chk["limit_margin"] > 0.0
    ours = solve_optimal(OptimalProblem(*args, OptimalOptions()))
    assert ours.success
    x = ours.C.ravel()
    smooth_ours = float(x @ pr.Hx @ x)
    assert abs(res.cost - float(res.C.ravel() @ pr.Hx @ res.C.ravel())) < 1e-9 * res.cost
    assert smooth_ours * (1 - 1e-3) < res.cost <= smooth_ours * (1 + 1e-6)
