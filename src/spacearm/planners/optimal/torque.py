"""The joint torques a path asks for: free-floating inverse dynamics at zero momentum.

With the base unactuated and no external wrench (paper eq. 1, ``F_b = 0``, zero gravity), the
base's six rows of ``M(q) a + b(q, v) = [0; tau]`` fix the base acceleration and the joint
rows give the torques: ``tau = r_m - H_bm^T H_b^-1 r_b`` with ``r = RNEA(q, v, [0; ddq])``
(Pinocchio's RNEA on the free-flyer model) and ``H_b``, ``H_bm`` the base and coupling blocks
of ``M`` (CRBA). The base velocity is the zero-momentum one, ``v_b = -H_b^-1 H_bm dq``
(the robot starts at rest: the total momentum stays zero). The base pose does not enter (no
gravity: the dynamics are invariant to it), so the base is put at the identity.

A path with a nonzero momentum (``task.base_rate_deg_s``, a re-plan of such a run;
:class:`.solve.PathStart`) is constrained with these torques too: a linear momentum changes
nothing (the whole system drifts, no gravity), but the angular momentum's own base rate
``I_S^-1 R^T L`` adds gyroscopic torques of order ``|w_L| |dq|`` times the arm's inertia, which
this zero-momentum model leaves out (for the 0.05 deg/s tumble of
``scenarios/offnominal-example1-tumble.toml``: at most 0.0018 N m along its plan, against the
joint motion's own peak of 1.15 N m, with the base momentum of t = 0 held in base axes).

Homogeneity: ``tau`` is linear in ``ddq`` and quadratic in ``dq``, so a path traversed in time
``T`` asks for ``tau_s / T^2``, ``tau_s`` the torque of the normalised path (``s = t / T``,
derivatives in ``s``): :func:`torque` takes the normalised rates and accelerations.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

__all__ = ["FreeFloatingID"]


class FreeFloatingID:
    """Inverse dynamics of one robot's arm at zero momentum (module doc); one per thread."""

    def __init__(self, robot) -> None:
        self.model = robot.model
        self.data = robot.model.createData()
        self.n = robot.n
        self._q = pin.neutral(self.model)
        self._v = np.zeros(self.model.nv)
        self._a = np.zeros(self.model.nv)

    def torque(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """``tau`` (N m) for joint angles ``q`` (rad), rates ``dq`` and accelerations ``ddq``."""
        m, d = self.model, self.data
        qp, v, a = self._q, self._v, self._a
        qp[7:] = q
        M = pin.crba(m, d, qp)  # the upper triangle; the base block is the composite inertia
        Hb = d.Ycrb[1].matrix()
        Hbm = M[:6, 6:]
        v[6:] = dq
        v[:6] = -np.linalg.solve(Hb, Hbm @ dq)
        a[:6] = 0.0
        a[6:] = ddq
        r = pin.rnea(m, d, qp, v, a)
        return r[6:] - Hbm.T @ np.linalg.solve(Hb, r[:6])

    def torque_jacobians(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray,
                         eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                     np.ndarray]:
        """``tau`` and its Jacobians (n x n) in ``q`` (central differences), ``dq`` (exact:
        ``tau`` is quadratic in ``dq``, so a central difference of any step is exact) and
        ``ddq`` (``H*``, exact: ``tau`` is linear in ``ddq``)."""
        n = self.n
        tau = self.torque(q, dq, ddq)
        Jq = np.empty((n, n))
        Jv = np.empty((n, n))
        Ja = np.empty((n, n))
        for j in range(n):
            e = np.zeros(n)
            e[j] = eps
            Jq[:, j] = (self.torque(q + e, dq, ddq) - self.torque(q - e, dq, ddq)) / (2 * eps)
            e[j] = 1.0
            Jv[:, j] = 0.5 * (self.torque(q, dq + e, ddq) - self.torque(q, dq - e, ddq))
            Ja[:, j] = self.torque(q, dq, ddq + e) - self.torque(q, dq, ddq)
        return tau, Jq, Jv, Ja
