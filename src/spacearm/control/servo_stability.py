"""The joint servo's discrete stability limit, checked before the monitor applies new gains.

Per joint ``i``, the servo (``servo.py``) closes a PD loop at the period ``dt`` around a
joint of effective inertia ``m_i``; the torque passes the first-order lag
``tau' = tau + alpha (u - tau)`` and is held over the next period (zero-order hold). Around a
reference (the feed-forward cancels the nominal torque) the error ``e = q - q_cmd`` then obeys,
with ``u = -kp e - kd de``::

    tau' = (1 - alpha) tau - alpha kp e - alpha kd de
    e'   = e + dt de + dt^2 / (2 m) tau'
    de'  = de + dt / m tau'

The loop is stable when the spectral radius of this 3 x 3 map is below 1. ``m_i`` is the
diagonal of the free-floating joint-space inertia ``H*`` (the base unactuated, eq. 1) at
``q0``; the couplings between joints and the torque limit are left out, so this is the bound
of each joint alone: a gain pair beyond it diverges (the run faults), one inside it may still
be poorly damped.
"""

from __future__ import annotations

import numpy as np

from spacearm.control.gains import discrete_radius

__all__ = ["effective_inertia", "spectral_radius", "unstable_joints"]


def effective_inertia(robot) -> np.ndarray:
    """``diag(H*)`` at the robot's ``q0`` (kg m^2), one per joint."""
    from spacearm.control.computed_torque import ComputedTorque

    ct = ComputedTorque(robot, kp=np.zeros(robot.n), kd=np.zeros(robot.n), use_native=False)
    H, _ = ct.inertia_bias(robot.state())
    return np.diag(H).copy()


def spectral_radius(kp: float, kd: float, m: float, dt: float, lag_s: float) -> float:
    """Spectral radius of the servo's discrete closed loop on one joint (see module doc): the
    coupled loop of :func:`spacearm.control.gains.discrete_radius` on a 1 x 1 inertia."""
    return discrete_radius(np.array([[m]]), np.array([kp]), np.array([kd]), dt, lag_s)


def unstable_joints(kp, kd, m, dt: float, lag_s: float) -> list[tuple[int, float]]:
    """``[(joint index, spectral radius)]`` of the joints whose loop diverges (radius > 1)."""
    out = []
    for i, (p, d, mi) in enumerate(zip(kp, kd, m, strict=True)):
        r = spectral_radius(float(p), float(d), float(mi), dt, lag_s)
        if r > 1.0 + 1e-9:
            out.append((i, r))
    return out
