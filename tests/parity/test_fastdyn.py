"""The C++ dynamics step (spacearm.native._pinfast via plant/dynamics_native.py) against the
Python path (plant/dynamics.py, control/servo.py): step-by-step equality, long runs, the base
wrench, the servo, momentum conservation, argument checks. Skipped when the extension is not built
(``python build_pinfast.py``)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.robotgen import random_robot_urdf, random_state

from spacearm.control.computed_torque import ComputedTorque
from spacearm.control.servo import JointServo
from spacearm.model.robot import SpaceRobot, State
from spacearm.plant import dynamics_native
from spacearm.plant.dynamics import FreeFloatingDynamics
from spacearm.plant.dynamics_native import FastFreeFloatingDynamics

NATIVE_REQUIRED = (dynamics_native.AVAILABLE, "spacearm.native._pinfast")

STEP_REL = 1e-12  # per step, relative
RUN_REL = 1e-10  # after 1000 steps, relative to the state's size


def _robots() -> dict[str, SpaceRobot]:
    out = {"zhou2017": SpaceRobot.builtin("zhou2017")}
    for seed in (0, 3):
        out[f"random{seed}"] = SpaceRobot(
            random_robot_urdf(seed), source=f"random:{seed}", ee_link="ee_link"
        )
    return out


ROBOTS = _robots()
NAMES = list(ROBOTS)
F_B = np.array([3.0, -2.0, 1.5, 0.4, -0.3, 0.2])


def _start(robot: SpaceRobot, seed: int) -> State:
    rng = np.random.default_rng(seed)
    d = random_state(rng, robot.n)
    return robot.state(
        q=d["q"],
        dq=d["dq"],
        base_pos_world=d["base_pos_world"],
        base_quat_wxyz=d["base_quat_wxyz"],
        base_vel_world=d["base_vel_world"],
        base_omega_world=d["base_omega_world"],
    )


def _torque(robot: SpaceRobot, k: int) -> np.ndarray:
    lim = np.array(robot.effort_limits, dtype=float)
    lim[lim <= 0.0] = 10.0
    return 0.02 * lim * np.sin(0.013 * k + np.arange(robot.n))


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def test_engine_sizes() -> None:
    robot = ROBOTS["zhou2017"]
    dyn = FastFreeFloatingDynamics(robot)
    assert dyn.uses_native
    assert (dyn._eng.nq, dyn._eng.nv, dyn._eng.n) == (robot.model.nq, robot.model.nv, robot.n)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("with_wrench", [False, True])
def test_1000_steps_match_python(name: str, with_wrench: bool) -> None:
    """Two independent 1000-step runs (Python and C++ steps) stay together."""
    robot = ROBOTS[name]
    s = _start(robot, 11 + NAMES.index(name))
    fb = F_B if with_wrench else None
    ref = FreeFloatingDynamics(robot)
    fast = FastFreeFloatingDynamics(robot)
    for d in (ref, fast):
        d.set_state(s, t=0.0)
    tau = _torque(robot, 0)
    for _ in range(1000):
        ref.advance(tau, fb)
        fast.advance(tau, fb)
    assert _rel(fast.q_pin, ref.q_pin) <= RUN_REL
    assert _rel(fast.v_pin, ref.v_pin) <= RUN_REL
    assert abs(np.linalg.norm(fast.q_pin[3:7]) - 1.0) < 1e-14
    assert fast.t == ref.t
    # State round trip goes through the inherited conversions
    a, b = ref.get_state(), fast.get_state()
    assert _rel(b.x, a.x) <= RUN_REL


def _servo_tick_numpy(sv: JointServo, q, dq, q_cmd, q_ref, dq_ref, tau_ff, t, t_cycle):
    """The numpy branch of JointTask.step: q_cmd = dq_ref (t - t_cycle) + q_ref, one servo."""
    np.multiply(dq_ref, t - t_cycle, out=q_cmd)
    q_cmd += q_ref
    return sv.step(q, dq, q_cmd, dq_ref, tau_ff)


@pytest.mark.parametrize("name", NAMES)
def test_servo_tick_matches_numpy(name: str) -> None:
    """``servo_tick`` (the C++ per-tick servo the rt and offline tasks call) against the numpy
    branch, closed loop over 2 dynamics sub-steps, 500 ticks, with a feed-forward torque, a
    torque limit that is hit, a lag and a base wrench: equal to rounding (the command q_cmd bit
    for bit)."""
    robot = ROBOTS[name]
    s = _start(robot, 21 + NAMES.index(name))
    n = robot.n
    kw = {"kp": 50.0, "kd": np.linspace(2.0, 5.0, n), "torque_limit": 3.0, "lag_s": 0.002}
    sv_ref = JointServo(n, dt=2e-3, **kw)
    sv_fast = JointServo(n, dt=2e-3, **kw)
    ref = FreeFloatingDynamics(robot)
    fast = FastFreeFloatingDynamics(robot)
    ref.set_state(s)
    fast.set_state(s)
    q_ref = np.array(s.q) + 0.3
    dq_ref = np.full(n, 0.1)
    ff = np.linspace(-0.5, 0.5, n)
    qc_ref, qc_fast = np.zeros(n), np.zeros(n)
    clipped = 0
    for k in range(500):
        t, t_cycle = k * 2e-3, (k // 5) * 1e-2
        tau = _servo_tick_numpy(sv_ref, ref.q_pin[7:], ref.v_pin[6:], qc_ref, q_ref, dq_ref,
                                ff, t, t_cycle)
        qf, vf = fast.q_pin[7:].copy(), fast.v_pin[6:].copy()
        dynamics_native.servo_tick(sv_fast.tau, qf, vf, qc_fast, q_ref, dq_ref, ff,
                                   sv_fast.kp, sv_fast.kd, sv_fast.torque_limit,
                                   sv_fast.alpha, t, t_cycle)
        np.testing.assert_array_equal(qc_fast, qc_ref)
        assert _rel(sv_fast.tau, tau) <= (STEP_REL if k == 0 else RUN_REL), k
        for _ in range(2):
            ref.advance(tau, F_B)
            fast.advance(sv_fast.tau, F_B)
        clipped += int(np.any(np.abs(tau) > 2.9))
    assert clipped > 0
    assert _rel(fast.q_pin, ref.q_pin) <= RUN_REL
    assert _rel(fast.v_pin, ref.v_pin) <= RUN_REL


@pytest.mark.parametrize("name", NAMES)
def test_servo_tick_same_state_exact(name: str) -> None:
    """From the same measured state and servo state, ``servo_tick`` and the numpy branch give
    the same command bit for bit and the same torque to rounding, 200 ticks."""
    robot = ROBOTS[name]
    s = _start(robot, 31 + NAMES.index(name))
    sv_ref = JointServo.for_robot(robot)
    sv_fast = JointServo.for_robot(robot)
    ref = FreeFloatingDynamics(robot)
    n = robot.n
    q_ref = np.array(s.q) - 0.05
    dq_ref = np.linspace(-0.1, 0.1, n)
    ff = np.linspace(0.2, -0.2, n)
    qc1, qc2 = np.zeros(n), np.zeros(n)
    ref.set_state(s)
    for k in range(200):
        sv_fast.tau[:] = sv_ref.tau
        q, dq = ref.q_pin[7:].copy(), ref.v_pin[6:].copy()
        t = k * 1e-3
        tau = _servo_tick_numpy(sv_ref, q, dq, qc1, q_ref, dq_ref, ff, t, 0.0)
        dynamics_native.servo_tick(sv_fast.tau, q, dq, qc2, q_ref, dq_ref, ff, sv_fast.kp,
                                   sv_fast.kd, sv_fast.torque_limit, sv_fast.alpha, t, 0.0)
        np.testing.assert_array_equal(qc2, qc1)
        assert _rel(sv_fast.tau, tau) <= STEP_REL, k
        ref.advance(tau)


@pytest.mark.parametrize("name", NAMES)
def test_momentum_conserved(name: str) -> None:
    """Zero momentum, no base wrench, constant torques: 3000 steps keep P = L = 0."""
    robot = ROBOTS[name]
    s = _start(robot, 41 + NAMES.index(name))
    ws = robot.workspace()
    ws.zero_momentum_state(s)
    dyn = FastFreeFloatingDynamics(robot)
    dyn.set_state(s)
    H, _ = ComputedTorque(robot).inertia_bias(s)
    tau = np.diag(H) * 0.05 * np.random.default_rng(7).uniform(-1.0, 1.0, robot.n)
    out = robot.state()
    P0, L0 = ws.momentum(s)
    drift = 0.0
    for k in range(1, 3001):
        dyn.advance(tau)
        if k % 500 == 0:
            P, L = ws.momentum(dyn.get_state(out))
            drift = max(drift, np.abs(P - P0).max(), np.abs(L - L0).max())
    assert np.abs(out.q - s.q).max() > 1e-2  # the arm really moved
    assert drift <= 1e-9, drift


def test_base_wrench_impulse() -> None:
    """From zero momentum a constant world force changes P by F t."""
    robot = ROBOTS["random3"]
    s = _start(robot, 51)
    ws = robot.workspace()
    ws.zero_momentum_state(s)
    dyn = FastFreeFloatingDynamics(robot)
    dyn.set_state(s, t=0.0)
    F = np.array([20.0, -10.0, 5.0, 0.0, 0.0, 0.0])
    tau = _torque(robot, 3)
    for _ in range(1000):
        dyn.advance(tau, F)
    P, _ = ws.momentum(dyn.get_state())
    assert np.max(np.abs(P - F[:3] * dyn.t)) <= 1e-9 * np.max(np.abs(F[:3] * dyn.t))


def test_argument_conversion_and_checks() -> None:
    robot = ROBOTS["zhou2017"]
    n = robot.n
    a, b = FastFreeFloatingDynamics(robot), FastFreeFloatingDynamics(robot)
    s = _start(robot, 61)
    a.set_state(s)
    b.set_state(s)
    tau = _torque(robot, 1)
    a.advance(tau, F_B)
    b.advance(list(tau), tuple(F_B))  # converted, same result
    b_int = FastFreeFloatingDynamics(robot)
    b_int.set_state(s)
    b_int.advance(tau.astype(np.float32).astype(np.float64), F_B.reshape(2, 3))
    np.testing.assert_array_equal(a.q_pin, b.q_pin)
    np.testing.assert_array_equal(a.v_pin, b.v_pin)
    q0, v0 = a.q_pin.copy(), a.v_pin.copy()
    eng = a._eng
    with pytest.raises(ValueError):
        eng.advance(a.q_pin, a.v_pin, np.zeros(n + 1), 1e-3, 1, None)
    with pytest.raises(ValueError):
        eng.advance(a.q_pin, a.v_pin, np.zeros(n), -1e-3, 1, None)
    with pytest.raises(TypeError):
        eng.advance(a.q_pin, a.v_pin, np.zeros(n, dtype=np.float32), 1e-3, 1, None)
    with pytest.raises(TypeError):
        eng.advance(a.q_pin[::-1], a.v_pin, np.zeros(n), 1e-3, 1, None)
    with pytest.raises(ValueError):
        eng.advance(a.q_pin, a.v_pin, np.zeros(n), 1e-3, 1, np.zeros(5))
    with pytest.raises(ValueError):
        a.advance(np.zeros(n + 2))
    # nothing was written by the failed calls
    np.testing.assert_array_equal(a.q_pin, q0)
    np.testing.assert_array_equal(a.v_pin, v0)
    with pytest.raises(ValueError):
        dynamics_native._pinfast.Engine("<robot name='x'>")


def test_python_fallback_matches() -> None:
    """use_native=False runs the inherited Python path."""
    robot = ROBOTS["random0"]
    s = _start(robot, 71)
    slow = FastFreeFloatingDynamics(robot, use_native=False)
    fast = FastFreeFloatingDynamics(robot)
    assert not slow.uses_native and fast.uses_native
    sv1, sv2 = JointServo.for_robot(robot), JointServo.for_robot(robot)
    slow.set_state(s)
    fast.set_state(s)
    q_cmd = np.array(s.q) + 0.1
    z = np.zeros(robot.n)
    for _ in range(100):
        slow.advance(sv1.step(slow.q_pin[7:], slow.v_pin[6:], q_cmd, z, None), F_B)
        fast.advance(sv2.step(fast.q_pin[7:], fast.v_pin[6:], q_cmd, z, None), F_B)
    for _ in range(10):
        slow.advance(sv1.tau)
        fast.advance(sv2.tau)
    assert _rel(fast.q_pin, slow.q_pin) <= RUN_REL
    assert _rel(fast.v_pin, slow.v_pin) <= RUN_REL
    assert fast.t == slow.t
