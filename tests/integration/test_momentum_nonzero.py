"""Nonzero momentum (issue 22; docs/paper-notes.md, "Nonzero momentum"): the global planner's
momentum-conserving attitude integration (Gauss-Legendre collocation on SO(3)) against the
kinematic simulation's RK4 of the same law, its sensitivities against finite differences, on
the shipped robot and a random one; and the initial state a scenario's twist gives."""

from __future__ import annotations

import numpy as np
from helpers.robotgen import random_robot_urdf

from spacearm.maths.attitude import quat_to_matrix
from spacearm.model.robot import SpaceRobot
from spacearm.planners.optimal.basis import PathBasis
from spacearm.planners.optimal.zero_momentum import ZeroMomentumPath, so3_log
from spacearm.runners.kinematic import rk4_zero_momentum

#: an angular momentum about the CoM (kg m^2/s, world): a tumble of the shipped robot's base
#: at about 0.5 deg/s
L_WORLD = np.array([0.6, -0.4, 0.3])


def test_the_path_integration_with_momentum_matches_the_kinematic_simulation():
    robot = SpaceRobot.builtin()
    basis = PathBasis(4)
    C = 0.3 * np.random.default_rng(3).standard_normal((basis.m, robot.n))
    T = 4.0
    zm = ZeroMomentumPath(robot, basis, np.array(robot.q0), T, 40, L_world=L_WORLD)
    phi = so3_log(zm.evaluate(C, derivs=False).R[-1])
    zero = so3_log(ZeroMomentumPath(robot, basis, np.array(robot.q0), T, 40)
                   .evaluate(C, derivs=False).R[-1])
    ws, st = robot.workspace(), robot.state()
    dt = 0.002
    P = np.zeros(3)
    for k in range(int(round(T / dt))):
        dq = zm.joint_path(C, [(k + 0.5) * dt / T], 1)[0]
        rk4_zero_momentum(ws, st, dq, dt, P, L_WORLD)
    ref = so3_log(quat_to_matrix(st.base_quat_wxyz))
    assert np.linalg.norm(phi - zero) > 0.01  # the momentum matters (rad)
    assert np.linalg.norm(phi - ref) < 1e-6
    # the base twist the simulation takes at the end gives back the momentum (eq. 6 with L0)
    st.dq[:] = dq
    ws.compute(st)
    v, w = ws.base_velocity(dq, P, L_WORLD)
    st.base_vel_world[:] = v
    st.base_omega_world[:] = w
    Pk, Lk = ws.momentum(st)
    np.testing.assert_allclose(Lk, L_WORLD, atol=1e-9)
    np.testing.assert_allclose(Pk, 0.0, atol=1e-9)


def test_the_sensitivities_with_momentum_match_finite_differences():
    robot = SpaceRobot(random_robot_urdf(5, n_joints=7), source="random:5", ee_link="ee_link")
    basis = PathBasis(3)
    C = 0.2 * np.random.default_rng(1).standard_normal((basis.m, robot.n))
    zm = ZeroMomentumPath(robot, basis, np.zeros(robot.n), 3.0, 30, L_world=0.2 * L_WORLD)
    ev = zm.evaluate(C)
    R0 = ev.R[-1]
    c = C.ravel()
    eps = 1e-6
    FD = np.zeros_like(ev.dphi[-1])
    for i in range(c.size):
        dc = np.zeros_like(c)
        dc[i] = eps
        Rp = zm.evaluate((c + dc).reshape(C.shape), derivs=False).R[-1]
        Rm = zm.evaluate((c - dc).reshape(C.shape), derivs=False).R[-1]
        FD[:, i] = (so3_log(Rp @ R0.T) - so3_log(Rm @ R0.T)) / (2 * eps)
    scale = np.abs(FD).max()
    assert scale > 1e-3
    assert np.abs(ev.dphi[-1] - FD).max() < 1e-3 * scale


def test_the_base_rates_with_momentum_and_their_jacobian():
    """The ``base_rate`` objective's rates (issue 20) with a momentum: ``w_b`` at the Gauss
    points is ``I_S^-1 (R^T L - I_M dq)`` at the integrated attitude, and its Jacobian (the
    joints' part and the attitude's, ``I_S^-1 R^T [L]x dphi``) matches finite differences
    (to 3e-9 relative; without the attitude's part they differ by 3e-3 of their largest)."""
    robot = SpaceRobot(random_robot_urdf(5, n_joints=7), source="random:5", ee_link="ee_link")
    basis = PathBasis(3)
    C = 0.2 * np.random.default_rng(2).standard_normal((basis.m, robot.n))
    zm = ZeroMomentumPath(robot, basis, np.zeros(robot.n), 3.0, 30, L_world=2.0 * L_WORLD)
    ev = zm.evaluate(C, rates=True)
    assert ev.W is not None and ev.dW.shape == (60, 3, C.size)
    c = C.ravel()
    eps = 1e-6
    FD = np.zeros_like(ev.dW)
    for i in range(c.size):
        dc = np.zeros_like(c)
        dc[i] = eps
        Wp = zm.evaluate((c + dc).reshape(C.shape), rates=True).W
        Wm = zm.evaluate((c - dc).reshape(C.shape), rates=True).W
        FD[:, :, i] = (Wp - Wm) / (2 * eps)
    scale = np.abs(FD).max()
    assert scale > 1e-3
    assert np.abs(ev.dW - FD).max() < 1e-5 * scale


def _tumbling(tmp_path, task_line: str, planner_line: str):
    """A small Example-1-like scenario whose base starts turning at (0.05, -0.03, 0.02) deg/s,
    with one more ``[task]`` and ``[planner]`` line."""
    p = tmp_path / "t.toml"
    p.write_text(f"""
[robot]
builtin = "zhou2017"
[task]
ee_displacement_mm = [10, 0, 0]
base_attitude_deg = [1, 0, 0]
base_rate_deg_s = [0.05, -0.03, 0.02]
{task_line}
[planner]
algorithm = "optimal"
{planner_line}
""", encoding="utf-8")
    return p


def test_the_initial_twist_gives_the_initial_momentum(tmp_path):
    from spacearm.config.scenario import load_scenario

    scen = load_scenario(_tumbling(tmp_path, 'base_velocity_m_s = [0.001, 0.0, -0.002]', ""))
    assert not scen.task.at_rest
    robot = scen.build_robot()
    st = scen.initial_state(robot)
    np.testing.assert_allclose(st.base_omega_world, np.radians([0.05, -0.03, 0.02]), atol=0)
    np.testing.assert_allclose(st.base_vel_world, [0.001, 0.0, -0.002], atol=0)
    assert not np.any(st.dq) and np.allclose(st.q, robot.q0)
    P, L = robot.workspace().momentum(st)
    # the joints at rest: the whole system moves as one rigid body with the base's twist
    M = robot.total_mass
    assert np.linalg.norm(L) > 0.0 and np.linalg.norm(P) > M * 0.001


def test_the_time_objective_from_a_tumble_stops_at_the_edge(tmp_path):
    """The minimum-time solve plans from rest (its free duration would move the momentum's
    drift and the start terms): refused at load with one line naming the key."""
    import pytest

    from spacearm.config.scenario import load_scenario
    from spacearm.errors import InputError
    from spacearm.planners.optimal import OptimalOptions, OptimalProblem, PathStart

    p = _tumbling(tmp_path, "", 'objective = "time"')
    with pytest.raises(InputError, match=r"planner\.objective: \"time\" plans from rest"):
        load_scenario(p)
    robot = SpaceRobot.builtin()
    with pytest.raises(ValueError, match="time objective plans from rest"):
        OptimalProblem(robot, robot.q0, (0.01, 0, 0), (1.0, 0, 0, 0), 5.0, None,
                       OptimalOptions(objective="time"), start=PathStart(L=L_WORLD))
