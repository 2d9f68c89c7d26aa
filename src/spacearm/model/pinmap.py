"""The one map between the project's :class:`~spacearm.model.robot.State` and Pinocchio's
free-flyer coordinates.

``State.x`` holds the pose as ``[p (3), w, x, y, z (quaternion, scalar first), q (n)]`` and
the twist in world axes; Pinocchio's ``q`` is ``[p, x, y, z, w, q]`` (scalar last) and its
``v`` the base twist in base axes, ``[R^T v_world, R^T w_world, dq]``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

if TYPE_CHECKING:
    from spacearm.model.robot import State

__all__ = ["from_pin_index", "state_to_pin", "to_pin_index"]


def to_pin_index(n: int) -> np.ndarray:
    """Indices of ``State.x`` that give Pinocchio's ``q`` (``q_pin = x[to_pin_index(n)]``)."""
    return np.array([0, 1, 2, 4, 5, 6, 3, *range(7, 7 + n)])


def from_pin_index(n: int) -> np.ndarray:
    """Indices of Pinocchio's ``q`` that give the pose part of ``State.x``."""
    return np.array([0, 1, 2, 6, 3, 4, 5, *range(7, 7 + n)])


def state_to_pin(state: State, to_pin: np.ndarray, v_out: np.ndarray | None = None
                 ) -> np.ndarray:
    """Pinocchio's ``q = [p, qx, qy, qz, qw, q]`` of ``state`` (new array; the quaternion
    normalised when it is off by more than 1e-15) and, into ``v_out`` (6 + n) when given, its
    ``v = [R^T v_world, R^T w_world, dq]``. ``to_pin`` is :func:`to_pin_index` of ``n``."""
    x = state.x
    n = state.n
    q = x[to_pin]
    Q = pin.Quaternion(q[3:7])
    if abs(Q.norm() - 1.0) > 1e-15:
        Q.normalize()
        q[3:7] = Q.coeffs()
    if v_out is not None:
        np.dot(x[7 + n : 13 + n].reshape(2, 3), Q.matrix(), out=v_out[:6].reshape(2, 3))
        v_out[6:] = x[13 + n :]
    return q
