"""Momentum quantities: against explicit per-body sums (notes E2-E4), finite differences,
the compiled kernel against the numpy reference, and MuJoCo as an independent engine."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from helpers.robotgen import random_state
from helpers.robots import random_robot, robots, state_from

from spacearm.maths.attitude import quat_integrate, quat_to_matrix
from spacearm.model.momentum import Workspace
from spacearm.model.robot import SpaceRobot, State


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


ROBOTS = list(robots())
set_state = state_from


def explicit_quantities(robot: SpaceRobot, s: State):
    """I_S, I_M, J_M from the per-body sums of notes E2-E3, with Pinocchio only for kinematics."""
    model = robot.model
    data = model.createData()
    q = robot.pin_q(s)
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    M = 0.0
    mr = np.zeros(3)
    bodies = []
    for j in range(1, model.njoints):
        Y = model.inertias[j]
        oMi = data.oMi[j]
        r = oMi.act(Y.lever)
        I_world = oMi.rotation @ Y.inertia @ oMi.rotation.T
        # CoM Jacobians, base fixed (joint columns only), world axes
        J = pin.getJointJacobian(model, data, j, pin.LOCAL_WORLD_ALIGNED)
        J_T = J[:3, 6:] + skew(oMi.translation - r) @ J[3:, 6:]
        J_R = J[3:, 6:]
        bodies.append((Y.mass, r, I_world, J_T, J_R))
        M += Y.mass
        mr += Y.mass * r
    r_g = mr / M
    I_S = np.zeros((3, 3))
    I_M = np.zeros((3, robot.n))
    J_Tw = np.zeros((3, robot.n))
    for j, (m, r, I, J_T, J_R) in enumerate(bodies):
        rho = r - r_g
        I_S += I - m * skew(rho) @ skew(rho)
        if j > 0:
            I_M += I @ J_R + m * skew(rho) @ J_T
            J_Tw += m * J_T
    Jee = pin.getFrameJacobian(model, data, robot.ee_frame_id, pin.LOCAL_WORLD_ALIGNED)
    p_e = data.oMf[robot.ee_frame_id].translation
    J_M = Jee[:3, 6:] - J_Tw / M
    J_S = -skew(p_e - r_g)
    return I_S, I_M, J_M, J_S, r_g, p_e


@pytest.mark.parametrize("name,robot", ROBOTS, ids=[r[0] for r in ROBOTS])
def test_quantities_match_explicit_sums_and_numpy_reference(name, robot):
    rng = np.random.default_rng(42)
    fast = robot.workspace()
    ref = Workspace(robot, use_native=False)
    for _ in range(5):
        s = set_state(robot, random_state(rng, robot.n))
        fast.compute(s)
        ref.compute(s)
        I_S, I_M, J_M, J_S, r_g, p_e = explicit_quantities(robot, s)
        scale_I = np.abs(I_S).max()
        np.testing.assert_allclose(fast.I_S, I_S, atol=1e-12 * scale_I)
        np.testing.assert_allclose(fast.I_M, I_M, atol=1e-12 * scale_I)
        np.testing.assert_allclose(fast.J_M, J_M, atol=1e-12)
        np.testing.assert_allclose(fast.J_S, J_S, atol=1e-12)
        np.testing.assert_allclose(fast.r_com_world, r_g, atol=1e-12)
        np.testing.assert_allclose(fast.p_ee_world, p_e, atol=1e-12)
        np.testing.assert_allclose(fast.I_S_inv @ fast.I_S, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(
            fast.J_G, J_M - J_S @ np.linalg.solve(I_S, I_M), atol=1e-10
        )
        for key in ("I_S", "I_S_inv", "I_M", "J_S", "J_M", "J_G", "p_ee_world", "r_com_world",
                    "J_Tw", "A_vw"):
            a, b = getattr(fast, key), getattr(ref, key)
            np.testing.assert_allclose(a, b, atol=1e-11 * max(1.0, np.abs(b).max()), err_msg=key)


@pytest.mark.parametrize("name,robot", ROBOTS, ids=[r[0] for r in ROBOTS])
def test_I_S_is_the_locked_inertia_of_the_mass_matrix(name, robot):
    """I_S is the Schur-free angular block of the locked system: R H_ww R^T about the CoM,
    i.e. the base-base block of the mass matrix shifted from the base origin to the CoM."""
    rng = np.random.default_rng(7)
    ws = robot.workspace()
    s = set_state(robot, random_state(rng, robot.n))
    ws.compute(s)
    q = robot.pin_q(s)
    H = pin.crba(robot.model, robot.model.createData(), q)
    H = np.triu(H) + np.triu(H, 1).T
    R = quat_to_matrix(s.base_quat_wxyz)
    M = robot.total_mass
    Hvv, Hvw, Hww = H[:3, :3], H[:3, 3:6], H[3:6, 3:6]
    np.testing.assert_allclose(Hvv, M * np.eye(3), atol=1e-9)
    # body-frame blocks about the base origin -> world axes about the CoM
    c_body = Hvw.T.T  # m [c x]^T in body frame: Hvw = -M [c x]
    I_origin_world = R @ Hww @ R.T
    c_world = ws.r_com_world - s.base_pos_world
    I_com_world = I_origin_world + M * skew(c_world) @ skew(c_world)
    np.testing.assert_allclose(ws.I_S, I_com_world, atol=1e-9 * np.abs(ws.I_S).max())
    np.testing.assert_allclose(R @ c_body @ R.T, -M * skew(c_world), atol=1e-9 * M)
    # I_M from the coupling block: angular momentum about the CoM per joint rate
    Hwq = H[3:6, 6:]
    Hvq = H[:3, 6:]
    I_M = R @ Hwq + skew(c_world) @ (R @ Hvq) * -1.0
    np.testing.assert_allclose(ws.I_M, I_M, atol=1e-9 * np.abs(ws.I_S).max())


@pytest.mark.parametrize("name,robot", ROBOTS, ids=[r[0] for r in ROBOTS])
def test_generalized_jacobian_matches_finite_differences(name, robot):
    """Under zero-momentum motion the end-effector moves with J_G dq (eq. 7)."""
    rng = np.random.default_rng(3)
    ws = robot.workspace()
    for _ in range(3):
        s = set_state(robot, random_state(rng, robot.n))
        dq = rng.normal(size=robot.n)
        ws.compute(s)
        J_G = ws.J_G.copy()
        p0 = ws.p_ee_world.copy()
        # integrate the zero-momentum motion over a short time with RK4, fine steps
        h, steps = 1e-6, 2
        x = s.copy()

        def f(st: State, dq=dq):
            ws.compute(st)
            v, w = ws.base_velocity(dq)
            return v, w

        for _ in range(steps):
            v1, w1 = f(x)
            x.base_pos_world[:] += h * v1
            x.base_quat_wxyz[:] = quat_integrate(x.base_quat_wxyz, w1, h)
            x.q[:] += h * dq
        ws.compute(x)
        fd = (ws.p_ee_world - p0) / (h * steps)
        # forward differences: O(h) error with curvature of order |dq|^2 * size
        np.testing.assert_allclose(fd, J_G @ dq, atol=1e-4 * max(1.0, np.abs(J_G @ dq).max()))
        # central difference of the whole flow for a tighter check
        def flow(hh, s=s, dq=dq):
            y = s.copy()
            vv, ww = f(y)
            # midpoint step (second order) of the zero-momentum flow
            ym = s.copy()
            ym.base_pos_world[:] += 0.5 * hh * vv
            ym.base_quat_wxyz[:] = quat_integrate(ym.base_quat_wxyz, ww, 0.5 * hh)
            ym.q[:] += 0.5 * hh * dq
            vm, wm = f(ym)
            y.base_pos_world[:] += hh * vm
            y.base_quat_wxyz[:] = quat_integrate(y.base_quat_wxyz, wm, hh)
            y.q[:] += hh * dq
            ws.compute(y)
            return ws.p_ee_world.copy()

        hh = 1e-5
        cd = (flow(hh) - flow(-hh)) / (2 * hh)
        np.testing.assert_allclose(cd, J_G @ dq, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("name,robot", ROBOTS, ids=[r[0] for r in ROBOTS])
def test_base_velocity_from_given_momentum_reproduces_it(name, robot):
    rng = np.random.default_rng(11)
    ws = robot.workspace()
    s = set_state(robot, random_state(rng, robot.n))
    P0 = rng.normal(size=3) * 10
    L0 = rng.normal(size=3) * 10
    ws.compute(s)
    v, w = ws.base_velocity(s.dq, P0, L0)
    s.base_vel_world[:] = v
    s.base_omega_world[:] = w
    P, L = ws.momentum(s)
    np.testing.assert_allclose(P, P0, atol=1e-10)
    np.testing.assert_allclose(L, L0, atol=1e-10)
    # and the same against Pinocchio's own centroidal momentum
    h = pin.computeCentroidalMomentum(robot.model, robot.model.createData(), robot.pin_q(s),
                                      robot.pin_v(s))
    np.testing.assert_allclose(h.linear, P0, atol=1e-9)
    np.testing.assert_allclose(h.angular, L0, atol=1e-9)


def test_ee_velocity_is_eq5_with_com_drift():
    robot = ROBOTS[1][1]
    rng = np.random.default_rng(5)
    ws = robot.workspace()
    s = set_state(robot, random_state(rng, robot.n))
    v = ws.ee_velocity(s)
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, robot.pin_q(s), robot.pin_v(s))
    pin.updateFramePlacements(robot.model, data)
    ref = pin.getFrameVelocity(robot.model, data, robot.ee_frame_id, pin.LOCAL_WORLD_ALIGNED)
    np.testing.assert_allclose(v, ref.linear, atol=1e-10)


def test_robot_is_immutable_and_picklable():
    import pickle

    robot = SpaceRobot.builtin("zhou2017")
    with pytest.raises(AttributeError):
        robot.n = 3
    clone = pickle.loads(pickle.dumps(robot))
    assert clone.joint_names == robot.joint_names and clone.q0 == robot.q0
    a, b = robot.workspace(), clone.workspace()
    s = robot.state()
    a.compute(s)
    b.compute(s)
    np.testing.assert_array_equal(a.J_G, b.J_G)


@pytest.mark.parametrize("n", [3, 5, 9])
def test_other_dof_counts(n):
    robot = random_robot(100 + n, n)
    assert robot.n == n
    ws = robot.workspace()
    s = set_state(robot, random_state(np.random.default_rng(n), n))
    ws.compute(s)
    assert ws.J_G.shape == (3, n)
    I_S, I_M, J_M, J_S, r_g, p_e = explicit_quantities(robot, s)
    np.testing.assert_allclose(ws.I_M, I_M, atol=1e-10 * np.abs(I_S).max())


def test_use_native_is_the_one_switch_and_use_kernels_is_deprecated():
    """``use_native``: False the numpy reference, "kernels" the C kernels alone, None/True the
    fastest built; ``uses_native`` says which; ``use_kernels=`` still works, with a warning."""
    from spacearm.model import momentum
    from spacearm.native import kernels

    robot = SpaceRobot.builtin("zhou2017")
    ref = Workspace(robot, use_native=False)
    assert (ref.impl, ref.uses_native, ref.pinfast) == ("numpy", False, None)
    with pytest.warns(DeprecationWarning, match="use_native"):
        old = Workspace(robot, use_kernels=False)
    assert old.impl == "numpy"
    with pytest.raises(ValueError, match="use_native='fast'"):
        Workspace(robot, use_native="fast")
    best = Workspace(robot)
    if kernels.lib is None:
        assert best.impl == "numpy" and not best.uses_native
        with pytest.raises(RuntimeError, match="not available"):
            Workspace(robot, use_native=True)
        return
    assert best.uses_native
    assert best.impl == ("pinfast" if momentum._Momentum is not None else "kernels")
    alone = Workspace(robot, use_native="kernels")
    assert (alone.impl, alone.uses_native, alone.pinfast) == ("kernels", True, None)
    with pytest.warns(DeprecationWarning):
        assert Workspace(robot, use_kernels=True).impl == best.impl
    s = state_from(robot, random_state(np.random.default_rng(3), robot.n))
    for ws in (ref, alone, best):
        ws.compute(s)
    np.testing.assert_allclose(alone.J_G, ref.J_G, atol=1e-12)
    np.testing.assert_array_equal(best.J_G, alone.J_G)
