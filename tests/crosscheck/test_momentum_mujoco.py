"""Cross-check against MuJoCo (same URDF, free joint, zero gravity): the base velocity that
spacearm derives from zero momentum gives zero total momentum in MuJoCo."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from helpers.mjharness import (
    arm_momentum_scale,
    ee_position,
    mujoco_model_from_urdf,
    set_state,
    total_momentum_world,
)
from helpers.robotgen import random_robot_urdf, random_state
from helpers.robots import robots
from helpers.robots import state_from as our_state

ROBOTS = list(robots())


@pytest.mark.parametrize("name,robot", ROBOTS, ids=[r[0] for r in ROBOTS])
def test_zero_momentum_base_velocity_in_mujoco(name, robot):
    mj = mujoco_model_from_urdf(robot.urdf_text)
    data = mujoco.MjData(mj)
    ws = robot.workspace()
    rng = np.random.default_rng(2024)
    ee_body = robot.ee_link
    for _ in range(10):
        s = our_state(robot, random_state(rng, robot.n))
        ws.zero_momentum_state(s)
        st = {
            "base_pos_world": s.base_pos_world.copy(),
            "base_quat_wxyz": s.base_quat_wxyz.copy(),
            "base_vel_world": s.base_vel_world.copy(),
            "base_omega_world": s.base_omega_world.copy(),
            "q": s.q.copy(),
            "dq": s.dq.copy(),
        }
        set_state(mj, data, st)
        P, L = total_momentum_world(mj, data)
        scale = arm_momentum_scale(mj, data)
        assert scale > 0
        assert np.linalg.norm(P) / scale <= 1e-9, (P, scale)
        assert np.linalg.norm(L) / scale <= 1e-9, (L, scale)
        # same kinematics: end-effector point in both engines
        if np.allclose(robot.ee_offset, 0.0):
            np.testing.assert_allclose(ee_position(mj, data, ee_body), ws.p_ee_world, atol=1e-10)


def test_nonzero_arm_motion_moves_the_base_in_mujoco():
    """A sanity check that the test above can fail: a base at rest is not momentum-free."""
    from spacearm.model.robot import SpaceRobot

    robot = SpaceRobot(random_robot_urdf(9), ee_link="ee_link")
    mj = mujoco_model_from_urdf(robot.urdf_text)
    data = mujoco.MjData(mj)
    s = our_state(robot, random_state(np.random.default_rng(1), robot.n))
    st = {k: getattr(s, k).copy() for k in ("base_pos_world", "base_quat_wxyz", "q", "dq")}
    st["base_vel_world"] = np.zeros(3)
    st["base_omega_world"] = np.zeros(3)
    set_state(mj, data, st)
    P, L = total_momentum_world(mj, data)
    assert np.linalg.norm(L) / arm_momentum_scale(mj, data) > 1e-3
