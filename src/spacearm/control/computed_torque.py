"""Joint-space computed-torque control of the free-floating robot (paper eq. 1, F_b = 0).

With the base unactuated, eliminating the base acceleration from eq. 1 gives the arm's
dynamics ``H* ddq + c* = tau`` with the generalized inertia and bias

    H* = H_m - H_bm^T H_b^-1 H_bm,        c* = c_m - H_bm^T H_b^-1 c_b,

and the control law ``tau = H* (ddq_ref + kd (dq_ref - dq) + kp (q_ref - q)) + c*``.

Pinocchio's blocks are in its local base coordinates (base-frame twist of the base origin);
``H*`` and ``c*`` do not depend on the base coordinates (they are invariant under the change of
base velocity coordinates), so no conversion is needed.

Fast route (:meth:`ComputedTorque.torque_for_acceleration`, ~5 us for 7 joints): we never form
``H*``. For a joint acceleration ``a``, the first six rows of eq. 1 with ``F_b = 0`` give the
base acceleration ``ab = -H_b^-1 (H_bm a + c_b)``, and the joint rows then give
``tau = H_bm^T ab + H_m a + c_m = H* a + c*``. One RNEA with base acceleration zero returns both
``r = [H_bm a + c_b; H_m a + c_m]`` (zero gravity); one CRBA gives ``H_bm`` and the composite
inertia of the whole robot at the base, ``H_b``, as a Pinocchio ``Inertia`` whose analytic
6x6 inverse costs 0.6 us (against 4-5 us for ``np.linalg.solve`` / ``cho_factor`` of a 6x6, and
~2 us for ``computeMinverse`` plus a 7x7 solve for ``H* = ((M^-1)_mm)^-1``). So
``tau = r_m - (H_bm^T H_b^-1) r_b``: CRBA + RNEA + two small matrix products.

The reference route :meth:`ComputedTorque.inertia_bias` forms ``H*`` and ``c*`` explicitly
(CRBA, ``nonLinearEffects``, Cholesky of ``H_b``); the tests check both routes against each
other and against ABA (``ddq = a``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from spacearm.model.pinmap import state_to_pin, to_pin_index

if TYPE_CHECKING:
    from spacearm.model.robot import SpaceRobot, State

__all__ = ["ComputedTorque"]


def _gains(g: float | np.ndarray, n: int, name: str) -> np.ndarray:
    a = np.array(np.broadcast_to(np.asarray(g, dtype=float), (n,)))
    if not np.all(np.isfinite(a)) or np.any(a < 0.0):
        raise ValueError(f"{name} must be finite and non-negative (scalar or {n} values)")
    return a


class ComputedTorque:
    """Computed-torque law for the free-floating arm.

    ``kp`` (1/s^2) and ``kd`` (1/s) are scalars or n-vectors: the closed loop is
    ``e'' + kd e' + kp e = 0`` per joint, ``e = q_ref - q`` (rad). Holds its own Pinocchio
    ``Data`` and buffers (no other state): one instance per thread.

    ``use_native`` ``None`` (when the extension ``spacearm.native._pinfast`` is built; ``True``:
    a missing build raises; ``False``, the default: Python): :meth:`torque` runs
    the same fast route in one C++ call (Pinocchio's C++ CRBA / RNEA; equal to the Python route to
    rounding); :attr:`uses_native` says which. The other methods are Python.
    """

    def __init__(
        self, robot: SpaceRobot, kp: float | np.ndarray = 100.0, kd: float | np.ndarray = 20.0,
        use_native: bool | None = False,
    ) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.n = n = robot.n
        self.kp = _gains(kp, n, "kp")
        self.kd = _gains(kd, n, "kd")
        self._acc = np.zeros(6 + n)  # [0 (base), a (joints)]
        self._a = self._acc[6:]
        self._e = np.zeros(n)
        self._v = np.zeros(6 + n)
        self._to_pin = to_pin_index(n)
        self._eng = None
        if use_native is not False:
            from spacearm.plant import dynamics_native

            if use_native and not dynamics_native.AVAILABLE:
                raise RuntimeError("the C++ computed torque (spacearm.native._pinfast) is not "
                                   "available")
            if dynamics_native.AVAILABLE:
                eng = dynamics_native._pinfast.Engine(robot.urdf_text)
                if eng.nq == self.model.nq and eng.nv == self.model.nv:
                    self._eng = eng
        self.uses_native = self._eng is not None
        self._out = np.zeros(n)

    # -- conversions ---------------------------------------------------------------------------
    def _pin(self, state: State) -> tuple[np.ndarray, np.ndarray]:
        """Pinocchio (q, v) of ``state`` (v in an internal buffer)."""
        return state_to_pin(state, self._to_pin, self._v), self._v

    # -- the law -------------------------------------------------------------------------------
    def torque_for_acceleration(
        self, q_pin: np.ndarray, v_pin: np.ndarray, a: np.ndarray | None = None
    ) -> np.ndarray:
        """``tau = H* a + c*`` (n, N m) at Pinocchio's ``(q_pin, v_pin)`` for the joint
        acceleration ``a`` (n, rad/s^2; default: the internal buffer set by :meth:`torque`).
        New array."""
        m = self.model
        d = self.data
        if a is not None:
            self._a[:] = a
        M = pin.crba(m, d, q_pin)
        G = M[:6, 6:].T @ d.Ycrb[1].inverse()  # H_bm^T H_b^-1
        r = pin.rnea(m, d, q_pin, v_pin, self._acc)
        return r[6:] - G @ r[:6]

    def torque_pin(
        self,
        q_pin: np.ndarray,
        v_pin: np.ndarray,
        q_ref: np.ndarray,
        dq_ref: np.ndarray,
        ddq_ref: np.ndarray,
    ) -> np.ndarray:
        """The control torque (n, N m) at Pinocchio's ``(q_pin, v_pin)`` (e.g. straight from
        :class:`~spacearm.plant.dynamics.FreeFloatingDynamics`); references in rad, rad/s,
        rad/s^2. New array."""
        a = self._a
        e = self._e
        np.subtract(dq_ref, v_pin[6:], out=a)
        a *= self.kd
        np.subtract(q_ref, q_pin[7:], out=e)
        e *= self.kp
        a += e
        a += ddq_ref
        return self.torque_for_acceleration(q_pin, v_pin)

    def torque(
        self, state: State, q_ref: np.ndarray, dq_ref: np.ndarray, ddq_ref: np.ndarray
    ) -> np.ndarray:
        """The control torque (n, N m) at ``state``; references in rad, rad/s, rad/s^2. New
        array."""
        eng = self._eng
        if eng is not None:
            try:
                eng.computed_torque(state.x, q_ref, dq_ref, ddq_ref, self.kp, self.kd, self._out)
            except (TypeError, ValueError, BufferError):  # not float64-contiguous
                f = [np.ascontiguousarray(a, dtype=np.float64)
                     for a in (state.x, q_ref, dq_ref, ddq_ref)]
                eng.computed_torque(*f, self.kp, self.kd, self._out)
            return self._out.copy()
        q, v = self._pin(state)
        return self.torque_pin(q, v, q_ref, dq_ref, ddq_ref)

    def torque_into(self, state: State, q_ref: np.ndarray, dq_ref: np.ndarray,
                    ddq_ref: np.ndarray, out: np.ndarray) -> bool:
        """:meth:`torque` written into ``out`` (n, C-contiguous float64, N m); True when every
        entry is finite. The C++ route writes in place (what the central task runs)."""
        eng = self._eng
        if eng is not None:
            return bool(eng.computed_torque(state.x, q_ref, dq_ref, ddq_ref, self.kp, self.kd,
                                            out))
        tau = self.torque(state, q_ref, dq_ref, ddq_ref)
        out[:] = tau
        return bool(np.all(np.isfinite(tau)))

    # -- reference route -----------------------------------------------------------------------
    def inertia_bias(self, state: State) -> tuple[np.ndarray, np.ndarray]:
        """``(H*, c*)`` at ``state`` (n x n kg m^2, n N m) formed explicitly: CRBA (upper
        triangle, symmetrised), ``nonLinearEffects``, Cholesky of ``H_b``. New arrays."""
        q, v = self._pin(state)
        m = self.model
        d = self.data
        M = np.triu(pin.crba(m, d, q))
        M = M + np.triu(M, 1).T
        c = pin.nonLinearEffects(m, d, q, v).copy()
        Hb, Hbm, Hm = M[:6, :6], M[:6, 6:], M[6:, 6:]
        from scipy.linalg import cho_factor, cho_solve  # the reference route only

        X = cho_solve(cho_factor(Hb), np.column_stack([Hbm, c[:6]]))
        H_star = Hm - Hbm.T @ X[:, :-1]
        c_star = c[6:] - Hbm.T @ X[:, -1]
        return 0.5 * (H_star + H_star.T), c_star
