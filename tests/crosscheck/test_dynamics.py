"""Free-floating forward dynamics (sim/dynamics.py), computed torque and the joint servo:
against MuJoCo as an independent engine, conservation laws, integrator order, closed loops."""

from __future__ import annotations

import functools
import math

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from helpers.mjharness import (
    arm_momentum_scale,
    base_body_id,
    get_state,
    joint_accelerations,
    mujoco_model_from_urdf,
    set_state,
)
from helpers.robotgen import random_robot_urdf, random_state

from spacearm.control.computed_torque import ComputedTorque
from spacearm.control.servo import DEFAULT_KD, DEFAULT_KP, DEFAULT_LAG_S, JointServo
from spacearm.model.robot import SpaceRobot, State
from spacearm.plant.dynamics import FreeFloatingDynamics

SEEDS = [0, 1, 2, 3, 4]
REL = 1e-9


def _robots():
    yield "zhou2017", SpaceRobot.builtin("zhou2017")
    for seed in SEEDS:
        urdf = random_robot_urdf(seed, n_joints=7)
        yield f"random{seed}", SpaceRobot(urdf, source=f"random:{seed}", ee_link="ee_link")


ROBOTS = dict(_robots())
NAMES = list(ROBOTS)


@functools.cache
def _mj(name: str) -> mujoco.MjModel:
    return mujoco_model_from_urdf(ROBOTS[name].urdf_text)


def _state(robot: SpaceRobot, d: dict) -> State:
    return robot.state(
        q=d["q"],
        dq=d["dq"],
        base_pos_world=d["base_pos_world"],
        base_quat_wxyz=d["base_quat_wxyz"],
        base_vel_world=d["base_vel_world"],
        base_omega_world=d["base_omega_world"],
    )


def _as_dict(s: State) -> dict:
    return {
        "base_pos_world": s.base_pos_world.copy(),
        "base_quat_wxyz": s.base_quat_wxyz.copy(),
        "base_vel_world": s.base_vel_world.copy(),
        "base_omega_world": s.base_omega_world.copy(),
        "q": s.q.copy(),
        "dq": s.dq.copy(),
    }


def _mj_base_wrench(model: mujoco.MjModel, data: mujoco.MjData, F_b: np.ndarray) -> None:
    """Our base wrench (world force at the base origin + world torque) as MuJoCo's
    ``xfrc_applied``: a world force at the body CoM ``xipos`` plus the torque about it."""
    b = base_body_id(model)
    F, T = F_b[:3], F_b[3:]
    data.xfrc_applied[b, :3] = F
    data.xfrc_applied[b, 3:] = T + np.cross(data.xpos[b] - data.xipos[b], F)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def _gentle_torques(robot: SpaceRobot, s: State, rng: np.random.Generator, acc: float):
    """Random constant torques giving joint accelerations of order ``acc`` (rad/s^2)."""
    H, _ = ComputedTorque(robot).inertia_bias(s)
    return np.diag(H) * acc * rng.uniform(-1.0, 1.0, robot.n)


# -- accelerations against MuJoCo ---------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("with_wrench", [False, True])
def test_accelerations_match_mujoco(name: str, with_wrench: bool) -> None:
    robot = ROBOTS[name]
    model = _mj(name)
    data = mujoco.MjData(model)
    dyn = FreeFloatingDynamics(robot)
    rng = np.random.default_rng(100 + SEEDS[-1] + NAMES.index(name))
    limits = np.array(robot.effort_limits)
    worst = 0.0
    for _ in range(8):
        d = random_state(rng, robot.n)
        s = _state(robot, d)
        tau = 0.1 * limits * rng.uniform(-1.0, 1.0, robot.n)
        F_b = rng.normal(0.0, 50.0, 6) if with_wrench else None
        acc, alpha, ddq = dyn.accelerations(s, tau, F_b)
        set_state(model, data, d)
        if F_b is not None:
            _mj_base_wrench(model, data, F_b)
        ref = joint_accelerations(model, data, tau)
        errs = (
            _rel(ddq, ref["ddq"]),
            _rel(acc, ref["base_acc_world"]),
            _rel(alpha, ref["base_alpha_world"]),
        )
        worst = max(worst, *errs)
    assert worst <= REL, worst


def test_accelerations_leave_internal_state() -> None:
    robot = ROBOTS["zhou2017"]
    dyn = FreeFloatingDynamics(robot)
    s = _state(robot, random_state(np.random.default_rng(1), robot.n))
    dyn.set_state(s)
    q, v = dyn.q_pin.copy(), dyn.v_pin.copy()
    dyn.accelerations(robot.state(), np.ones(robot.n), np.ones(6))
    assert np.array_equal(q, dyn.q_pin) and np.array_equal(v, dyn.v_pin)


# -- state conversions and the two stepping paths -------------------------------------------------
def test_state_roundtrip_and_pinocchio_coordinates() -> None:
    robot = ROBOTS["random1"]
    dyn = FreeFloatingDynamics(robot)
    s = _state(robot, random_state(np.random.default_rng(2), robot.n))
    dyn.set_state(s, t=1.5)
    assert dyn.t == 1.5
    np.testing.assert_allclose(dyn.q_pin, robot.pin_q(s), rtol=0, atol=1e-15)
    np.testing.assert_allclose(dyn.v_pin, robot.pin_v(s), rtol=0, atol=1e-15)
    np.testing.assert_allclose(dyn.get_state().x, s.x, rtol=0, atol=1e-15)
    s.base_quat_wxyz[:] *= 1.5  # not unit: normalised on the way in
    dyn.set_state(s)
    assert abs(np.linalg.norm(dyn.q_pin[3:7]) - 1.0) < 1e-15


def test_step_on_state_equals_advance() -> None:
    robot = ROBOTS["zhou2017"]
    rng = np.random.default_rng(3)
    s = _state(robot, random_state(rng, robot.n))
    tau = rng.normal(0.0, 1.0, robot.n)
    F_b = rng.normal(0.0, 10.0, 6)
    a, b = FreeFloatingDynamics(robot), FreeFloatingDynamics(robot)
    a.set_state(s)
    s2 = s.copy()
    for k in range(50):
        fb = F_b if k % 2 else None
        a.advance(tau, fb)
        b.step(s2, tau, fb)
    np.testing.assert_allclose(a.get_state().x, s2.x, rtol=0, atol=1e-12)
    assert math.isclose(a.t, 0.05, abs_tol=1e-15)


# -- trajectories ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["zhou2017", "random2"])
@pytest.mark.parametrize("with_force", [False, True])
def test_trajectory_matches_mujoco_rk4(name: str, with_force: bool) -> None:
    """0.5 s at 1 ms against MuJoCo's own RK4 step. The base force is a constant world force
    at the base origin, which MuJoCo takes exactly as ``qfrc_applied[0:3]`` of the free joint
    (its ``xfrc_applied`` would be held at the CoM over a step, a different input)."""
    robot = ROBOTS[name]
    model = _mj(name)
    model.opt.timestep = 1e-3
    data = mujoco.MjData(model)
    rng = np.random.default_rng(4)
    d = random_state(rng, robot.n)
    s = _state(robot, d)
    tau = _gentle_torques(robot, s, rng, 1.0)
    F_b = np.r_[rng.normal(0.0, 50.0, 3), 0.0, 0.0, 0.0] if with_force else None
    dyn = FreeFloatingDynamics(robot)
    dyn.set_state(s)
    set_state(model, data, d)
    data.qfrc_applied[model.jnt_dofadr[1:]] = tau
    if F_b is not None:
        data.qfrc_applied[0:3] = F_b[:3]
    for _ in range(500):
        dyn.advance(tau, F_b)
        mujoco.mj_step(model, data)
    ref = get_state(model, data)
    out = dyn.get_state()
    scale = 1.0 + np.abs(out.velocity).max()
    for key in ("base_pos_world", "q", "base_vel_world", "base_omega_world", "dq"):
        assert np.max(np.abs(getattr(out, key) - ref[key])) <= 1e-10 * scale, key
    assert abs(abs(float(out.base_quat_wxyz @ ref["base_quat_wxyz"])) - 1.0) <= 1e-14


@pytest.mark.parametrize("name", NAMES)
def test_momentum_conserved_10s(name: str) -> None:
    """Zero momentum, zero base wrench, random constant torques: 10,000 steps of 1 ms."""
    robot = ROBOTS[name]
    model = _mj(name)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(5 + NAMES.index(name))
    s = _state(robot, random_state(rng, robot.n))
    ws = robot.workspace()
    ws.zero_momentum_state(s)
    tau = _gentle_torques(robot, s, rng, 0.05)
    dyn = FreeFloatingDynamics(robot)
    dyn.set_state(s)
    P0, L0 = ws.momentum(s)
    out = robot.state()
    scale = 0.0
    drift = 0.0
    for k in range(1, 10_001):
        dyn.advance(tau)
        if k % 1000 == 0:
            dyn.get_state(out)
            P, L = ws.momentum(out)
            drift = max(drift, np.abs(P - P0).max(), np.abs(L - L0).max())
            set_state(model, data, _as_dict(out))
            scale = max(scale, arm_momentum_scale(model, data))
    assert math.isclose(dyn.t, 10.0, abs_tol=1e-9)
    assert scale > 1.0  # the arm really moved (kg m/s + kg m^2/s)
    assert drift <= 1e-9 * scale, (drift, scale)


@pytest.mark.parametrize("name", ["zhou2017", "random3"])
def test_base_wrench_changes_momentum_by_its_impulse(name: str) -> None:
    """From zero momentum, a constant world force (at the base origin, with a torque) changes
    P by exactly F t; a pure world torque changes L (about the system CoM) by T t."""
    robot = ROBOTS[name]
    rng = np.random.default_rng(6)
    d = random_state(rng, robot.n)
    d["dq"] *= 0.2
    s = _state(robot, d)
    ws = robot.workspace()
    ws.zero_momentum_state(s)
    tau = _gentle_torques(robot, s, rng, 0.2)
    for F_b, check in (
        (np.r_[rng.normal(0.0, 100.0, 3), rng.normal(0.0, 10.0, 3)], "P"),
        (np.r_[0.0, 0.0, 0.0, rng.normal(0.0, 10.0, 3)], "L"),
    ):
        dyn = FreeFloatingDynamics(robot)
        dyn.set_state(s)
        P0, L0 = ws.momentum(s)
        for _ in range(2000):
            dyn.advance(tau, F_b)
        P, L = ws.momentum(dyn.get_state())
        impulse = (F_b[:3] if check == "P" else F_b[3:]) * dyn.t
        change = P - P0 if check == "P" else L - L0
        assert np.max(np.abs(change - impulse)) <= 1e-9 * np.max(np.abs(impulse)), check


def test_rest_stays_at_rest() -> None:
    robot = ROBOTS["zhou2017"]
    quat = np.array([0.3, -0.5, 0.7, 0.1])
    s = robot.state(base_pos_world=[0.3, -0.2, 1.0], base_quat_wxyz=quat / np.linalg.norm(quat))
    dyn = FreeFloatingDynamics(robot)
    x0 = s.x.copy()
    for _ in range(1000):
        dyn.step(s, np.zeros(robot.n))
    assert np.max(np.abs(s.x - x0)) <= 1e-15


def _final(robot: SpaceRobot, s: State, tau, F_b, dt: float, T: float):
    dyn = FreeFloatingDynamics(robot, dt=dt)
    dyn.set_state(s)
    for _ in range(round(T / dt)):
        dyn.advance(tau, F_b)
    return dyn.q_pin.copy(), dyn.v_pin.copy()


@pytest.mark.parametrize("with_wrench", [False, True])
def test_integrator_is_fourth_order(with_wrench: bool) -> None:
    """Errors against a fine reference fall as h^4, also for the base pose on SE(3) (a
    frozen-frame RK4 would be 2nd order there)."""
    robot = ROBOTS["zhou2017"]
    rng = np.random.default_rng(3)
    d = random_state(rng, robot.n)
    d["base_omega_world"] *= 4.0
    d["dq"] *= 2.0
    s = _state(robot, d)
    tau = 0.2 * rng.normal(size=robot.n)
    F_b = rng.normal(0.0, 50.0, 6) if with_wrench else None
    T = 1.0
    q_ref, v_ref = _final(robot, s, tau, F_b, 1e-4, T)
    base_err, all_err = [], []
    for dt in (2e-2, 1e-2, 5e-3):
        q, v = _final(robot, s, tau, F_b, dt, T)
        dx = pin.difference(robot.model, q_ref, q)
        base_err.append(np.abs(dx[:6]).max())
        all_err.append(max(np.abs(dx).max(), np.abs(v - v_ref).max()))
    for e in (base_err, all_err):
        orders = np.log2(np.array(e[:-1]) / np.array(e[1:]))
        assert np.all(orders > 3.5), orders


# -- computed torque ------------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_computed_torque_gives_the_acceleration(name: str) -> None:
    robot = ROBOTS[name]
    ct = ComputedTorque(robot, kp=100.0, kd=20.0)
    dyn = FreeFloatingDynamics(robot)
    rng = np.random.default_rng(7 + NAMES.index(name))
    v = np.zeros(robot.model.nv)
    for _ in range(5):
        s = _state(robot, random_state(rng, robot.n))
        a = rng.normal(0.0, 1.0, robot.n)
        q = dyn.pin_q_v(s, v)
        tau = ct.torque_for_acceleration(q, v, a)
        H, c = ct.inertia_bias(s)
        assert np.max(np.abs(tau - (H @ a + c))) <= REL * np.max(np.abs(tau))
        assert np.all(np.linalg.eigvalsh(H) > 0.0)
        _, _, ddq = dyn.accelerations(s, tau)
        assert np.max(np.abs(ddq - a)) <= REL * np.max(np.abs(a))
        # the law itself: the acceleration it asks for is ddq_ref + kd de + kp e
        q_ref, dq_ref, ddq_ref = rng.normal(size=(3, robot.n))
        tau = ct.torque(s, q_ref, dq_ref, ddq_ref)
        want = ddq_ref + 20.0 * (dq_ref - s.dq) + 100.0 * (q_ref - s.q)
        _, _, ddq = dyn.accelerations(s, tau)
        assert np.max(np.abs(ddq - want)) <= REL * np.max(np.abs(want))


def test_computed_torque_tracks_in_closed_loop() -> None:
    """Critically damped error dynamics (omega = 20 rad/s), sampled at 1 kHz."""
    robot = ROBOTS["zhou2017"]
    ct = ComputedTorque(robot, kp=400.0, kd=np.full(robot.n, 40.0))
    dyn = FreeFloatingDynamics(robot)
    q_ref = np.array(robot.q0)
    dyn.set_state(robot.state(q=q_ref + 0.1))
    z = np.zeros(robot.n)
    for _ in range(1000):
        dyn.advance(ct.torque_pin(dyn.q_pin, dyn.v_pin, q_ref, z, z))
    # continuous law: e(1 s) = 0.1 (1 + 20) exp(-20) ~ 4e-8
    assert np.max(np.abs(dyn.q_pin[7:] - q_ref)) < 1e-6


def test_gains_validated() -> None:
    with pytest.raises(ValueError):
        ComputedTorque(ROBOTS["zhou2017"], kp=-1.0, kd=1.0)
    with pytest.raises(ValueError):
        JointServo(3, kp=[1.0, 2.0, 3.0], torque_limit=0.0)


# -- joint servo ----------------------------------------------------------------------------------
def test_servo_defaults_and_limits() -> None:
    robot = ROBOTS["zhou2017"]
    sv = JointServo.for_robot(robot)
    from spacearm.control.gains import design_servo_gains

    d = design_servo_gains(robot, 1e-3, DEFAULT_LAG_S)  # the robot's own, not absolute gains
    np.testing.assert_array_equal(sv.kp, d.kp)
    np.testing.assert_array_equal(sv.kd, d.kd)
    assert JointServo(robot.n).kp[0] == DEFAULT_KP and JointServo(robot.n).kd[0] == DEFAULT_KD
    assert sv.lag_s == DEFAULT_LAG_S == 0.002 and sv.dt == 1e-3
    np.testing.assert_array_equal(sv.torque_limit, robot.effort_limits)
    n = robot.n
    z = np.zeros(n)
    big = np.array([1.0, -1.0, 2.0, -2.0, 0.5, -0.5, 3.0])  # rad: far past the limits
    for _ in range(200):
        tau = sv.step(z, z, big, z, z)
        assert np.all(np.abs(tau) <= sv.torque_limit)
    np.testing.assert_allclose(tau, np.sign(big) * sv.torque_limit, rtol=1e-12)
    sv.reset()
    assert np.all(sv.tau == 0.0)


def test_servo_lag_step_response() -> None:
    n, dt, lag = 3, 1e-3, 0.002
    sv = JointServo(n, kp=0.0, kd=0.0, torque_limit=10.0, lag_s=lag, dt=dt)
    z = np.zeros(n)
    u = np.array([1.0, -2.0, 20.0])  # the last is clipped to 10
    for k in range(1, 21):
        tau = sv.step(z, z, z, z, u)
        expect = np.clip(u, -10.0, 10.0) * (1.0 - math.exp(-k * dt / lag))
        np.testing.assert_allclose(tau, expect, rtol=1e-12, atol=0)
    # PD part and no lag: exactly the clipped law, at once
    sv = JointServo(n, kp=[10.0, 20.0, 30.0], kd=2.0, torque_limit=5.0, lag_s=0.0, dt=dt)
    q, dq = np.array([0.1, 0.2, -0.3]), np.array([1.0, -1.0, 0.5])
    qc, dqc, ff = np.array([0.2, 0.0, 0.0]), np.zeros(n), np.array([0.5, 0.0, 0.0])
    tau = sv.step(q, dq, qc, dqc, ff)
    want = np.clip(ff + sv.kp * (qc - q) + 2.0 * (dqc - dq), -5.0, 5.0)
    np.testing.assert_allclose(tau, want, rtol=1e-15)


def test_servo_closed_loop_holds_setpoint() -> None:
    """Default servo gains alone on the free-floating zhou2017 arm: from 0.05 rad off, the
    joints settle on the setpoint and stay there while the base floats. (The robot-derived
    gains are sized for the lightest inertia each joint sees over the workspace, so at q0,
    where joint 3 carries the whole arm, the slowest mode's time constant is about 1.3 s:
    the computed torque, not the servo alone, tracks the plan.)"""
    robot = ROBOTS["zhou2017"]
    dyn = FreeFloatingDynamics(robot)
    dyn.set_state(robot.state())
    sv = JointServo.for_robot(robot)
    q_cmd = np.array(robot.q0) + 0.05
    z = np.zeros(robot.n)
    for k in range(14000):
        tau = sv.step(dyn.q_pin[7:], dyn.v_pin[6:], q_cmd, z, z)
        dyn.advance(tau)
        if k >= 12000:
            assert np.max(np.abs(dyn.q_pin[7:] - q_cmd)) < 1e-4
    assert np.max(np.abs(dyn.v_pin[6:])) < 1e-3
    assert np.all(np.abs(tau) <= sv.torque_limit)
