"""Conditioning of the two tasks at zero momentum: the task matrix ``G`` and its singular values.

With zero momentum, a joint rate ``dq`` gives the base angular velocity ``w_b = -I_S^-1 I_M dq``
(eq. 6) and the end-effector velocity ``x_dot = J_G dq`` (eq. 7). The 6 x n task matrix

    G = [ L (-I_S^-1 I_M) ;  J_G ]       (m/rad; world axes)

stacks both, the attitude rows scaled by the length ``L`` (:func:`task_length`) so that both
rows are in m/s per rad/s and its singular values compare (docs/optimal.md). Where its smallest
singular value vanishes the two tasks cannot be moved independently: a singularity of the
zero-momentum task (the dynamic singularities of ``J_G`` and of ``I_M`` included), whatever the
planner. Rotating both rows by the base attitude leaves the singular values unchanged, so base
axes (the global planner's) and world axes (the logs') give the same values.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

__all__ = ["task_length", "task_matrix", "task_singular_values"]

#: the smallest length (m) :func:`task_length` returns
MIN_LENGTH_M = 0.1


def task_length(robot, q0=None) -> float:
    """``L`` (m): the end-effector point's distance from the system CoM at ``q0`` (default the
    robot's), at least :data:`MIN_LENGTH_M`."""
    model = robot.model
    data = model.createData()
    qp = pin.neutral(model)
    qp[7:] = robot.q0 if q0 is None else q0
    pin.framesForwardKinematics(model, data, qp)
    com = pin.centerOfMass(model, data, qp, False)
    d = data.oMf[robot.ee_frame_id].translation - com
    return max(float(np.linalg.norm(d)), MIN_LENGTH_M)


def task_matrix(ws, length_m: float, out: np.ndarray | None = None) -> np.ndarray:
    """``G`` (6 x n, module doc) from a :class:`~spacearm.model.momentum.Workspace` computed
    at the state."""
    n = ws.n
    G = np.empty((6, n)) if out is None else out
    np.matmul(ws.I_S_inv, ws.I_M, out=G[0:3])
    G[0:3] *= -length_m
    G[3:6] = ws.J_G
    return G


def task_singular_values(ws, length_m: float, out: np.ndarray | None = None) -> np.ndarray:
    """The six singular values of ``G`` (m/rad), largest first."""
    s = np.linalg.svd(task_matrix(ws, length_m), compute_uv=False)
    if out is None:
        return s
    out[:] = s
    return out
