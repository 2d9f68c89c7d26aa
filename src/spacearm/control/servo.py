"""Joint servo (the drive controllers), run at 1 kHz around the central controller's command.

Per joint: ``tau_cmd = tau_ff + kp (q_cmd - q) + kd (dq_cmd - dq)``, clipped to
``[-torque_limit, torque_limit]``, then a first-order actuator lag of time constant ``lag_s``
discretised exactly for a command held over the period ``dt`` (zero-order hold)::

    tau_k+1 = tau_k + alpha (tau_cmd_k - tau_k),      alpha = 1 - exp(-dt / lag_s)

(``lag_s = 0``: ``alpha = 1``, no lag). The returned torque ``tau_k+1`` is the actuator torque
at the end of the period, which the dynamics then holds over the next step; a convex
combination of clipped commands, it never exceeds the limit. The servo's whole state is the
lagged torque ``tau`` (n, N m), a small preallocated array.

Gains: :meth:`JointServo.for_robot` (and every scenario run) derives them from the robot,
a bandwidth and damping ratio scaled by its joint-space inertia (:mod:`spacearm.control.gains`).
A bare ``JointServo(n)`` has the placeholders ``kp = 2000 N m/rad``, ``kd = 100 N m s/rad``
(for tests of the servo arithmetic; no arm's numbers), ``lag_s = 0.002 s``, ``dt = 1 ms``;
:meth:`JointServo.for_robot` takes the URDF effort limits as ``torque_limit``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from spacearm.model.robot import SpaceRobot

__all__ = ["JointServo", "DEFAULT_KP", "DEFAULT_KD", "DEFAULT_LAG_S"]

DEFAULT_KP = 2000.0  # N m / rad
DEFAULT_KD = 100.0  # N m s / rad
DEFAULT_LAG_S = 0.002  # s


def _vec(x: float | np.ndarray, n: int, name: str, positive: bool = False) -> np.ndarray:
    a = np.array(np.broadcast_to(np.asarray(x, dtype=float), (n,)))
    if np.any(np.isnan(a)) or np.any(a < 0.0) or (positive and np.any(a <= 0.0)):
        raise ValueError(f"{name} must be {'positive' if positive else 'non-negative'}")
    return a


class JointServo:
    """PD + feed-forward joint servo with torque clipping and a first-order lag.

    ``kp`` (N m/rad), ``kd`` (N m s/rad), ``torque_limit`` (N m, > 0; ``inf`` = none): scalars
    or n-vectors. ``lag_s`` (s, >= 0), ``dt`` (s). State: :attr:`tau` (the lagged torque).
    """

    def __init__(
        self,
        n: int,
        kp: float | np.ndarray = DEFAULT_KP,
        kd: float | np.ndarray = DEFAULT_KD,
        torque_limit: float | np.ndarray = math.inf,
        lag_s: float = DEFAULT_LAG_S,
        dt: float = 1e-3,
    ) -> None:
        if not dt > 0.0:
            raise ValueError("dt must be positive (s)")
        if not lag_s >= 0.0:
            raise ValueError("lag_s must be non-negative (s)")
        self.n = n
        self.kp = _vec(kp, n, "kp")
        self.kd = _vec(kd, n, "kd")
        self.torque_limit = _vec(torque_limit, n, "torque_limit", positive=True)
        self._neg_limit = -self.torque_limit
        self.lag_s = float(lag_s)
        self.dt = float(dt)
        self.alpha = 1.0 if lag_s == 0.0 else -math.expm1(-dt / lag_s)
        self.tau = np.zeros(n)  # the lagged (applied) torque, N m: the servo's state
        self._u = np.zeros(n)
        self._e = np.zeros(n)

    @classmethod
    def for_robot(cls, robot: SpaceRobot, **kwargs: float | np.ndarray) -> JointServo:
        """A servo for ``robot``; ``kp``/``kd`` default to the gains derived from it
        (:func:`spacearm.control.gains.design_servo_gains` for ``dt`` and ``lag_s``),
        ``torque_limit`` to its URDF effort limits (a limit of 0, i.e. none given, means
        unlimited)."""
        if "kp" not in kwargs or "kd" not in kwargs:
            from spacearm.control.gains import design_servo_gains

            d = design_servo_gains(robot, float(kwargs.get("dt", 1e-3)),  # type: ignore[arg-type]
                                   float(kwargs.get("lag_s", DEFAULT_LAG_S)))  # type: ignore
            kwargs.setdefault("kp", np.array(d.kp))
            kwargs.setdefault("kd", np.array(d.kd))
        if "torque_limit" not in kwargs:
            lim = np.array(robot.effort_limits, dtype=float)
            lim[lim <= 0.0] = math.inf
            kwargs["torque_limit"] = lim
        return cls(robot.n, **kwargs)  # type: ignore[arg-type]

    def reset(self, tau: np.ndarray | None = None) -> None:
        """Set the lagged torque (default zero, N m)."""
        if tau is None:
            self.tau.fill(0.0)
        else:
            np.clip(tau, self._neg_limit, self.torque_limit, out=self.tau)

    def step(
        self,
        q: np.ndarray,
        dq: np.ndarray,
        q_cmd: np.ndarray,
        dq_cmd: np.ndarray,
        tau_ff: np.ndarray | None = None,
    ) -> np.ndarray:
        """One servo period: measured ``q`` (rad), ``dq`` (rad/s), commands ``q_cmd``,
        ``dq_cmd``, feed-forward ``tau_ff`` (N m). Returns the applied torque (N m): the
        internal state array :attr:`tau` itself (copy it to keep it)."""
        u = self._u
        e = self._e
        np.subtract(q_cmd, q, out=u)
        u *= self.kp
        np.subtract(dq_cmd, dq, out=e)
        e *= self.kd
        u += e
        if tau_ff is not None:
            u += tau_ff
        np.minimum(u, self.torque_limit, out=u)
        np.maximum(u, self._neg_limit, out=u)
        y = self.tau
        u -= y
        u *= self.alpha
        y += u
        return y
