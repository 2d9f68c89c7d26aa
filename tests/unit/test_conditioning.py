"""The zero-momentum task matrix G (issue 20): its singular values in base and world axes, the
global planner's bounded feedback near G's singularities and the log's ``task`` flag."""

from __future__ import annotations

import numpy as np
import pytest

from spacearm.maths.attitude import quat_from_euler_zyx
from spacearm.model.conditioning import task_length, task_singular_values
from spacearm.model.robot import SpaceRobot
from spacearm.planners.base import SINGULARITY_TASK
from spacearm.planners.optimal.planner import OptimalPlanner

Q0 = np.radians([0, -90, 0, 0, 0, 0, 0])


class _Rest:
    """A path at rest (the feedback alone moves the joints), with zero momentum."""

    momentum = False

    def __init__(self, n):
        self.n = n

    def dq(self, t):
        return np.zeros(self.n)

    def omega(self, t):
        return np.zeros(3)

    def velocity(self, t):
        return np.zeros(3)


def _ws(robot, q, att=(0.0, 0.0, 0.0)):
    st = robot.state(q=q, base_quat_wxyz=quat_from_euler_zyx(*att))
    ws = robot.workspace()
    ws.compute(st)
    return ws


def test_singular_values_do_not_depend_on_the_base_attitude():
    robot = SpaceRobot.builtin("zhou2017", q0=tuple(Q0))
    L = task_length(robot)
    s0 = task_singular_values(_ws(robot, Q0), L)
    s1 = task_singular_values(_ws(robot, Q0, (0.4, -0.3, 1.1)), L)
    np.testing.assert_allclose(s0, s1, rtol=1e-10)
    assert s0[-1] > 0 and s0[0] >= s0[-1]


@pytest.mark.parametrize("ratio", [0.5, 0.05, 1e-3])
def test_feedback_is_bounded_below_the_conditioning_bound(ratio):
    """Below the bound the feedback's joint rate stays within |d| / sigma_thr; the row reads
    singularity 3 (task)."""
    robot = SpaceRobot.builtin("zhou2017", q0=tuple(Q0))
    pl = OptimalPlanner(robot.n)
    pl.trajectory = _Rest(robot.n)
    pl.length_m = task_length(robot)
    ws = _ws(robot, Q0)
    smin = task_singular_values(ws, pl.length_m)[-1]
    pl.sigma_thr = smin / ratio  # the configuration is `ratio` of the way to the bound
    rng = np.random.default_rng(1)
    for _ in range(20):
        w_b = rng.normal(size=3) * 0.01
        x_dot = rng.normal(size=3) * 0.01
        d = np.concatenate([w_b * pl.length_m, x_dot])
        res = pl.step(ws, w_b, x_dot)
        assert np.linalg.norm(res.dq) <= np.linalg.norm(d) / pl.sigma_thr * (1 + 1e-9)
        assert res.singularity == SINGULARITY_TASK
        assert res.inverse_engaged
    # without the bound: the undamped inverse, unbounded as sigma -> 0 (what the bound stops)
    pl.sigma_thr = 0.0
    res = pl.step(ws, w_b, x_dot)
    assert res.singularity != SINGULARITY_TASK and not res.inverse_engaged


def test_above_the_bound_the_feedback_is_the_least_squares_one():
    robot = SpaceRobot.builtin("zhou2017", q0=tuple(Q0))
    pl = OptimalPlanner(robot.n)
    pl.trajectory = _Rest(robot.n)
    pl.length_m = task_length(robot)
    ws = _ws(robot, Q0)
    smin = task_singular_values(ws, pl.length_m)[-1]
    pl.sigma_thr = 0.5 * smin
    w_b, x_dot = np.array([0.01, -0.02, 0.005]), np.array([0.003, 0.0, -0.004])
    res = pl.step(ws, w_b, x_dot)
    G = pl._task_matrix(ws).copy()
    d = np.concatenate([w_b * pl.length_m, x_dot])
    # the tasks met (to the relative damping 1e-3)
    np.testing.assert_allclose(G @ res.dq, d, rtol=0, atol=1e-3 * np.linalg.norm(d))
    assert res.singularity != SINGULARITY_TASK and not res.inverse_engaged
