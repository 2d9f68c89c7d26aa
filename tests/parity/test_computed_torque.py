"""The computed torque in one C++ call (``Engine.computed_torque``, what the central task runs)
against the Python route (Pinocchio's Python CRBA / RNEA), on the shipped and random robots."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.robotgen import random_robot_urdf, random_state
from helpers.robots import state_from

from spacearm.control.computed_torque import ComputedTorque
from spacearm.model.robot import SpaceRobot
from spacearm.plant import dynamics_native

NATIVE_REQUIRED = (dynamics_native.AVAILABLE, "spacearm.native._pinfast")

ROBOTS = {"zhou2017": SpaceRobot.builtin("zhou2017")}
for _seed in (0, 3):
    ROBOTS[f"random{_seed}"] = SpaceRobot(random_robot_urdf(_seed), source=f"random:{_seed}",
                                         ee_link="ee_link")


@pytest.mark.parametrize("name", list(ROBOTS))
def test_computed_torque_fast_equals_python(name):
    robot = ROBOTS[name]
    n = robot.n
    rng = np.random.default_rng(5)
    kp, kd = np.linspace(50.0, 150.0, n), 20.0
    fast = ComputedTorque(robot, kp=kp, kd=kd, use_native=True)
    ref = ComputedTorque(robot, kp=kp, kd=kd, use_native=False)
    assert fast.uses_native and not ref.uses_native
    out = np.zeros(n)
    for _ in range(50):
        s = state_from(robot, random_state(rng, n))
        q_ref = s.q + rng.uniform(-0.1, 0.1, n)
        dq_ref, ddq_ref = rng.uniform(-0.5, 0.5, n), rng.uniform(-1.0, 1.0, n)
        a = ref.torque(s, q_ref, dq_ref, ddq_ref)
        b = fast.torque(s, q_ref, dq_ref, ddq_ref)
        scale = max(1.0, float(np.abs(a).max()))
        assert np.abs(b - a).max() <= 1e-12 * scale
        ok = fast.torque_into(s, q_ref, dq_ref, ddq_ref, out)
        assert ok
        np.testing.assert_array_equal(out, b)
        assert ref.torque_into(s, q_ref, dq_ref, ddq_ref, out)
        np.testing.assert_array_equal(out, a)


def test_non_finite_reported():
    robot = ROBOTS["zhou2017"]
    s = robot.state()
    z = np.zeros(robot.n)
    bad = z.copy()
    bad[2] = np.nan
    for use_native in (True, False):
        ct = ComputedTorque(robot, use_native=use_native)
        out = np.zeros(robot.n)
        assert ct.torque_into(s, z, z, z, out)
        assert not ct.torque_into(s, bad, z, z, out)
