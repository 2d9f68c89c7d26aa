"""The C++ dynamics step (spacearm._pinfast via sim/fastdyn.py) against the Python path
(sim/dynamics.py, sim/servo.py): step-by-step equality, long runs, the base wrench, the servo,
momentum conservation, argument checks. Skipped when the extension is not built
(``python build_pinfast.py``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from robotgen import random_robot_urdf, random_state

from spacearm.model import SpaceRobot, State
from spacearm.sim import fastdyn
from spacearm.sim.computed_torque import ComputedTorque
from spacearm.sim.dynamics import FreeFloatingDynamics
from spacearm.sim.fastdyn import FastFreeFloatingDynamics
from spacearm.sim.servo import JointServo

pytestmark = pytest.mark.skipif(
    not fastdyn.AVAILABLE, reason="spacearm._pinfast not built (python build_pinfast.py)"
)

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
    assert dyn.fast
    assert (dyn._eng.nq, dyn._eng.nv, dyn._eng.n) == (robot.model.nq, robot.model.nv, robot.n)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("with_wrench", [False, True])
def test_each_step_matches_python(name: str, with_wrench: bool) -> None:
    """1000 steps: from the Python path's state before each step, the C++ step lands on the
    Python path's next state to <= 1e-12 relative."""
    robot = ROBOTS[name]
    s = _start(robot, 1 + NAMES.index(name))
    ref = FreeFloatingDynamics(robot)
    fast = FastFreeFloatingDynamics(robot)
    ref.set_state(s)
    fb = F_B if with_wrench else None
    worst_q = worst_v = 0.0
    for k in range(1000):
        fast.set_pin(ref.q_pin, ref.v_pin, t=ref.t)
        tau = _torque(robot, k)
        ref.advance(tau, fb)
        fast.advance(tau, fb)
        worst_q = max(worst_q, _rel(fast.q_pin, ref.q_pin))
        worst_v = max(worst_v, _rel(fast.v_pin, ref.v_pin))
    assert worst_q <= STEP_REL and worst_v <= STEP_REL, (worst_q, worst_v)
    assert fast.t == ref.t


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("with_wrench", [False, True])
def test_1000_steps_match_python(name: str, with_wrench: bool) -> None:
    """Two independent 1000-step runs (single steps, and one advance_n call) stay together."""
    robot = ROBOTS[name]
    s = _start(robot, 11 + NAMES.index(name))
    fb = F_B if with_wrench else None
    ref = FreeFloatingDynamics(robot)
    fast = FastFreeFloatingDynamics(robot)
    bulk = FastFreeFloatingDynamics(robot)
    for d in (ref, fast, bulk):
        d.set_state(s, t=0.0)
    tau = _torque(robot, 0)
    for _ in range(1000):
        ref.advance(tau, fb)
        fast.advance(tau, fb)
    bulk.advance_n(tau, 1000, fb)
    for d in (fast, bulk):
        assert _rel(d.q_pin, ref.q_pin) <= RUN_REL
        assert _rel(d.v_pin, ref.v_pin) <= RUN_REL
        assert abs(np.linalg.norm(d.q_pin[3:7]) - 1.0) < 1e-14
        assert d.t == ref.t
    np.testing.assert_array_equal(bulk.q_pin, fast.q_pin)
    np.testing.assert_array_equal(bulk.v_pin, fast.v_pin)
    # State round trip goes through the inherited conversions
    a, b = ref.get_state(), fast.get_state()
    assert _rel(b.x, a.x) <= RUN_REL


@pytest.mark.parametrize("name", NAMES)
def test_servo_advance_matches_python(name: str) -> None:
    """Closed loop (servo tick then 2 dynamics sub-steps), 500 ticks, with a feed-forward
    torque, a torque limit that is hit, a lag and a base wrench."""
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
    q_cmd = np.array(s.q) + 0.3
    dq_cmd = np.full(n, 0.1)
    ff = np.linspace(-0.5, 0.5, n)
    clipped = 0
    for k in range(500):
        ff_k = ff if k % 2 else None
        tau = sv_ref.step(ref.q_pin[7:], ref.v_pin[6:], q_cmd, dq_cmd, ff_k)
        for _ in range(2):
            ref.advance(tau, F_B)
        out = fast.servo_advance(sv_fast, q_cmd, dq_cmd, ff_k, F_B, substeps=2)
        assert out is sv_fast.tau
        clipped += int(np.any(np.abs(sv_ref.tau) > 2.9))
        assert _rel(sv_fast.tau, sv_ref.tau) <= RUN_REL
    assert clipped > 0
    assert _rel(fast.q_pin, ref.q_pin) <= RUN_REL
    assert _rel(fast.v_pin, ref.v_pin) <= RUN_REL
    assert math.isclose(fast.t, ref.t, rel_tol=0, abs_tol=1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_servo_advance_single_tick_exact_path(name: str) -> None:
    """One tick, one sub-step, from the same state: servo torque and state to <= 1e-12."""
    robot = ROBOTS[name]
    s = _start(robot, 31 + NAMES.index(name))
    sv_ref = JointServo.for_robot(robot)
    sv_fast = JointServo.for_robot(robot)
    ref = FreeFloatingDynamics(robot)
    fast = FastFreeFloatingDynamics(robot)
    q_cmd = np.array(s.q) - 0.05
    z = np.zeros(robot.n)
    ref.set_state(s)
    for k in range(200):
        fast.set_pin(ref.q_pin, ref.v_pin)
        sv_fast.tau[:] = sv_ref.tau
        tau = sv_ref.step(ref.q_pin[7:], ref.v_pin[6:], q_cmd, z, None)
        ref.advance(tau)
        fast.servo_advance(sv_fast, q_cmd, z)
        assert _rel(sv_fast.tau, sv_ref.tau) <= STEP_REL, k
        assert _rel(fast.q_pin, ref.q_pin) <= STEP_REL, k
        assert _rel(fast.v_pin, ref.v_pin) <= STEP_REL, k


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
    dyn.advance_n(_torque(robot, 3), 1000, F)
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
        fastdyn._pinfast.Engine("<robot name='x'>")


def test_python_fallback_matches() -> None:
    """use_fast=False runs the inherited Python path (and servo_advance's Python branch)."""
    robot = ROBOTS["random0"]
    s = _start(robot, 71)
    slow = FastFreeFloatingDynamics(robot, use_fast=False)
    fast = FastFreeFloatingDynamics(robot)
    assert not slow.fast and fast.fast
    sv1, sv2 = JointServo.for_robot(robot), JointServo.for_robot(robot)
    slow.set_state(s)
    fast.set_state(s)
    q_cmd = np.array(s.q) + 0.1
    z = np.zeros(robot.n)
    for _ in range(100):
        slow.servo_advance(sv1, q_cmd, z, None, F_B)
        fast.servo_advance(sv2, q_cmd, z, None, F_B)
    slow.advance_n(sv1.tau, 10)
    fast.advance_n(sv2.tau, 10)
    assert _rel(fast.q_pin, slow.q_pin) <= RUN_REL
    assert _rel(fast.v_pin, slow.v_pin) <= RUN_REL
    assert fast.t == slow.t
