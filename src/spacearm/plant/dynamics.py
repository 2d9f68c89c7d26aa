"""Forward dynamics of the free-floating robot (paper eq. 1, zero gravity), stepped by a
4th-order Lie-group Runge-Kutta method.

Model. Pinocchio's articulated-body algorithm on the free-flyer model gives the accelerations
``a = aba(q, v, [F_b_local; tau])``. Pinocchio's coordinates: ``q = [p, qx, qy, qz, qw, joints]``
(base pose in the world) and ``v = [R^T v_world, R^T w_world, dq]`` (the base-frame twist of the
base origin, then the joint rates); ``a = dv/dt`` in the same coordinates. The external base
wrench ``F_b_world = [F (N), T (N m)]`` is a world-frame force acting at the base frame origin
plus a world-frame torque; ABA takes it as the base-frame wrench ``[R^T F, R^T T]``, re-rotated
at every Runge-Kutta stage (so a constant world force stays constant in the world). ``tau``
(N m) and ``F_b_world`` are held constant over a step (zero-order hold).

Integrator. The ODE lives on ``SE(3) x R^n`` (configuration, left-trivialised:
``g' = g v``) times ``R^(6+n)`` (velocity). Plain RK4 that averages the four stage velocities
into one ``pin.integrate`` ("frozen frame") is only 2nd order once the base rotates, because
it drops the ``dexp^-1`` commutator terms. We use the commutator-free 4th-order method CF4 of
Celledoni, Marthinsen and Owren (2003), built on the classical RK4 tableau, written for
left-trivialised fields (``integrate(q, u) = q exp(u)``). With ``h = dt``, stage velocities
``V1 = v``, ``V2 = v + h/2 a1``, ``V3 = v + h/2 a2``, ``V4 = v + h a3``::

    Y1 = q,  Y2 = Y1 exp(h/2 V1),  Y3 = Y1 exp(h/2 V2),  Y4 = Y2 exp(h (V3 - V1/2)),
    q+ = q exp(h (V1/4 + V2/6 + V3/6 - V4/12)) exp(h (-V1/12 + V2/6 + V3/6 + V4/4)),
    v+ = v + h/6 (a1 + 2 a2 + 2 a3 + a4),

with ``a_i = aba(Y_i, V_i, ...)``; every stage configuration is on the manifold (unit
quaternion, exact exponential map via ``pin.integrate``). In terms of the ``a_i`` the two final
increments are ``h v/2 + h^2 (a1 + a2 - a3)/12`` then ``h v/2 + h^2 (a1 + a2 + 3 a3)/12``. On the
joints (abelian) it is exactly classical RK4. Cost: 4 ABA (Pinocchio's world convention) + 5
exponentials per step.

The integrator steps Pinocchio's ``(q, v)`` internally (:meth:`FreeFloatingDynamics.advance`);
:meth:`~FreeFloatingDynamics.set_state` / :meth:`~FreeFloatingDynamics.get_state` convert from /
to :class:`spacearm.model.State` (world-frame base twist) only when asked. The whole dynamic
state is ``(q_pin, v_pin, t)``: no hidden globals, one instance per process/thread.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from spacearm.model.pinmap import from_pin_index, state_to_pin, to_pin_index
from spacearm.model.robot import State

if TYPE_CHECKING:
    from spacearm.model.robot import SpaceRobot

__all__ = ["FreeFloatingDynamics"]

#: ABA's world convention (Pinocchio >= 3: the spatial quantities in world axes, fewer
#: transforms than the local one: ~10 % faster, the same accelerations to rounding); the C++
#: twin (pinfast Engine.aba) runs the same
WORLD = pin.Convention.WORLD


_BLAS: tuple = ()


def _blas() -> tuple:
    """BLAS daxpy / dscal (scipy.linalg.blas), imported on first use: scipy.linalg is a third
    of a second of import that the C++ path (and every real-time process) never needs."""
    global _BLAS
    if not _BLAS:
        from scipy.linalg.blas import daxpy, dscal

        _BLAS = (daxpy, dscal)
    return _BLAS


class FreeFloatingDynamics:
    """Free-floating forward dynamics, stepped at ``dt`` (s, default 1 ms) by CF4 (see module).

    The instance owns the dynamic state, Pinocchio's ``q_pin`` (7 + n) and ``v_pin`` (6 + n),
    and the time ``t`` (s). Typical use::

        dyn = FreeFloatingDynamics(robot)
        dyn.set_state(state)
        for k in range(N):
            dyn.advance(tau)              # fast path, Pinocchio coordinates
        dyn.get_state(state)              # back to the project's State (world twist)

    or :meth:`step` on a :class:`State` in place (converts both ways each call).
    Not thread-safe (one Pinocchio ``Data``); use one instance per thread.
    """

    #: the step runs native code: the C++ twin (:mod:`.dynamics_native`) sets this True
    uses_native = False

    def __init__(self, robot: SpaceRobot, dt: float = 1e-3, *, python_path: bool = True
                 ) -> None:
        if not dt > 0.0:
            raise ValueError("dt must be positive (s)")
        if python_path:  # its BLAS now, not in a real-time loop's first step
            _blas()
        model = robot.model
        self.robot = robot
        self.model = model
        self.data = model.createData()
        self.n = n = robot.n
        self.nv = nv = model.nv
        self.dt = float(dt)
        self.t = 0.0
        self._q = pin.neutral(model)
        self._v = np.zeros(nv)  # never rebound: _v6 is a view
        self._v6 = self._v[:6].reshape(2, 3)
        self._tau = np.zeros(nv)  # [F_b local (6), tau (n)]
        self._tau6 = self._tau[:6].reshape(2, 3)
        self._fb_set = False  # the base part of _tau is nonzero
        h = self.dt
        # K = [h/2 a1, h/2 a2, h a3, a4] -> rows: h/6 (a1 + 2 a2 + 2 a3 + a4) (velocity),
        # h^2/12 (a1 + a2 - a3) then h^2/12 (a1 + a2 + 3 a3) (configuration, plus h v / 2)
        self._C = np.array(
            [
                [1.0 / 3.0, 2.0 / 3.0, 1.0 / 3.0, h / 6.0],
                [h / 6.0, h / 6.0, -h / 12.0, 0.0],
                [h / 6.0, h / 6.0, h / 4.0, 0.0],
            ]
        )
        self._K = np.zeros((4, nv))
        self._D = np.zeros((3, nv))
        self._D0, self._D1, self._D2 = self._D[0], self._D[1], self._D[2]
        # State.x pose part [p, w, x, y, z, q] <-> Pinocchio q [p, x, y, z, w, q]
        self._to_pin = to_pin_index(n)
        self._from_pin = from_pin_index(n)

    # -- state ---------------------------------------------------------------------------------
    @property
    def q_pin(self) -> np.ndarray:
        """Pinocchio configuration ``[p (m), qx, qy, qz, qw, q (rad)]``: the current array (each
        step makes a new one, so re-read it after stepping; do not modify)."""
        return self._q

    @property
    def v_pin(self) -> np.ndarray:
        """Pinocchio velocity ``[R^T v_world (m/s), R^T w_world (rad/s), dq (rad/s)]`` (one
        array updated in place; do not modify)."""
        return self._v

    def set_pin(self, q_pin: np.ndarray, v_pin: np.ndarray, t: float | None = None) -> None:
        """Set the state in Pinocchio's coordinates (copied; the quaternion must be unit)."""
        self._q = np.array(q_pin, dtype=float)
        self._v[:] = v_pin
        if t is not None:
            self.t = float(t)

    def set_state(self, state: State, t: float | None = None) -> None:
        """Set the dynamic state from a :class:`State` (quaternion normalised on the way)."""
        self._q = self.pin_q_v(state, self._v)
        if t is not None:
            self.t = float(t)

    def get_state(self, out: State | None = None) -> State:
        """The current state as a :class:`State` (written into ``out`` if given)."""
        if out is None:
            out = State(self.n)
        x = out.x
        n = self.n
        q = self._q
        x[: 7 + n] = q[self._from_pin]
        R = pin.Quaternion(q[3:7]).matrix()
        np.dot(self._v6, R.T, out=x[7 + n : 13 + n].reshape(2, 3))
        x[13 + n :] = self._v[6:]
        return out

    def pin_q_v(self, state: State, v_out: np.ndarray | None = None) -> np.ndarray:
        """Pinocchio ``q`` of ``state`` (new array, unit quaternion); its ``v`` goes to
        ``v_out`` (length 6 + n) when given."""
        return state_to_pin(state, self._to_pin, v_out)

    # -- stepping ------------------------------------------------------------------------------
    def _base_wrench(self, q: np.ndarray, W: np.ndarray) -> None:
        """Base-frame wrench ``[R^T F, R^T T]`` at configuration ``q`` into ``_tau[:6]``."""
        np.dot(W, pin.Quaternion(q[3:7]).matrix(), out=self._tau6)

    def advance(self, tau: np.ndarray, F_b_world: np.ndarray | None = None) -> None:
        """One CF4 step of ``dt`` of the internal state with joint torques ``tau`` (n, N m)
        and an optional base wrench ``F_b_world = [F, T]`` (6; N at the base origin, N m;
        world axes), both held over the step."""
        # Hot path (~20 us for 7 joints, of which ~12 us in 4 ABA + 5 exponentials): BLAS
        # daxpy/dscal update in place (~0.2 us, half a numpy ufunc), and pin.aba returns a
        # new array each call, which becomes the next stage velocity. K holds
        # [h/2 a1, h/2 a2, h a3, a4]; one matrix product gives the three final increments.
        m = self.model
        d = self.data
        aba = pin.aba
        integ = pin.integrate
        axpy, scal = _blas()
        tf = self._tau
        K = self._K
        h = self.dt
        hh = 0.5 * h
        q0 = self._q
        v0 = self._v
        tf[6:] = tau
        if F_b_world is None:
            if self._fb_set:
                tf[:6] = 0.0
                self._fb_set = False
            wrench = None
            W = None
        else:
            W = np.asarray(F_b_world, dtype=float).reshape(2, 3)
            self._fb_set = True
            wrench = self._base_wrench
            wrench(q0, W)
        a = aba(m, d, q0, v0, tf, WORLD)
        hv = v0 * hh
        Y2 = integ(m, q0, hv)
        K[0] = scal(hh, a)
        V = axpy(v0, a)  # V2 = v + h/2 a1
        if wrench is not None:
            wrench(Y2, W)
        a = aba(m, d, Y2, V, tf, WORLD)
        Y3 = integ(m, q0, V * hh)
        K[1] = scal(hh, a)
        V = axpy(v0, a)  # V3 = v + h/2 a2
        if wrench is not None:
            wrench(Y3, W)
        a = aba(m, d, Y3, V, tf, WORLD)
        Y4 = integ(m, Y2, axpy(hv, V * h, a=-1.0))
        K[2] = scal(h, a)
        V = axpy(v0, a)  # V4 = v + h a3
        if wrench is not None:
            wrench(Y4, W)
        K[3] = aba(m, d, Y4, V, tf, WORLD)
        np.dot(self._C, K, out=self._D)
        self._q = integ(m, integ(m, q0, axpy(hv, self._D1)), axpy(hv, self._D2))
        axpy(self._D0, v0)
        self.t += h

    def step(self, state: State, tau: np.ndarray, F_b_world: np.ndarray | None = None) -> None:
        """Advance ``state`` by ``dt`` in place (``tau``: n joint torques, N m; ``F_b_world``:
        optional ``[F (N), T (N m)]``, world axes, force at the base origin). Converts the
        state to Pinocchio's coordinates and back; loops should prefer :meth:`advance`."""
        self.set_state(state)
        self.advance(tau, F_b_world)
        self.get_state(state)

    # -- accelerations -------------------------------------------------------------------------
    def accelerations(
        self, state: State, tau: np.ndarray, F_b_world: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Accelerations at ``state`` (the internal state is untouched): the base origin's
        linear acceleration (m/s^2), the base angular acceleration ``d w_world/dt``
        (rad/s^2), both world axes, and ``ddq`` (n, rad/s^2). New arrays."""
        v = np.zeros(self.nv)
        q = self.pin_q_v(state, v)
        tf = np.zeros(self.nv)
        tf[6:] = tau
        R = pin.Quaternion(q[3:7]).matrix()
        if F_b_world is not None:
            W = np.asarray(F_b_world, dtype=float)
            tf[0:3] = R.T @ W[0:3]
            tf[3:6] = R.T @ W[3:6]
        a = pin.aba(self.model, self.data, q, v, tf, WORLD)
        # v_l = R^T pdot  =>  pddot = R (dv_l/dt + w_l x v_l);  w_l = R^T w  =>  dw/dt = R dw_l/dt
        acc = R @ (a[0:3] + np.cross(v[3:6], v[0:3]))
        alpha = R @ a[3:6]
        return acc, alpha, a[6:].copy()
