"""The free-floating dynamics step of :mod:`spacearm.sim.dynamics`, done in C++ when possible.

:class:`FastFreeFloatingDynamics` has the public API of
:class:`~spacearm.sim.dynamics.FreeFloatingDynamics` (it is a subclass) and computes the same
CF4 step with the same formulas, stage by stage, through the optional extension
``spacearm._pinfast`` (Pinocchio's C++ ABA and ``integrate``, built by ``build_pinfast.py`` at
the repository root). One call does the whole step (or ``nsteps`` of them), so the ~15 Python
calls of the Python path cost one. Results agree with the Python path to rounding (~1e-15
relative per step). Without the extension (not built, or ``SPACEARM_NO_FAST=1``),
:data:`AVAILABLE` is False and every method runs the Python path.

Differences from the Python class: :attr:`q_pin` is one array updated in place by each step
(re-read it, or copy it to keep a value; it is never rebound by :meth:`advance`), and the
extra :meth:`advance_n` and :meth:`servo_advance` (servo period plus dynamics in one call).
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import numpy as np

from .dynamics import FreeFloatingDynamics

if TYPE_CHECKING:
    from ..model import SpaceRobot, State
    from .servo import JointServo

__all__ = ["AVAILABLE", "FastFreeFloatingDynamics", "make_dynamics", "servo_tick"]

_pinfast = None
if os.environ.get("SPACEARM_NO_FAST", "") not in ("1", "true", "yes"):
    try:
        from .. import _pinfast  # type: ignore[attr-defined,no-redef]
    except ImportError:  # not built, or its libraries are gone
        _pinfast = None
if _pinfast is not None:
    import pinocchio as _pin

    # the C++ ABI of Model / Data must be the one it was compiled against
    if getattr(_pinfast, "PINOCCHIO_VERSION", None) != _pin.__version__:
        _pinfast = None

#: True when the C++ step (``spacearm._pinfast``) is importable.
AVAILABLE: bool = _pinfast is not None

#: ``servo_tick(tau_state, q, dq, q_cmd, q_ref, dq_ref, tau_ff, kp, kd, limit, alpha, t,
#: t_cycle)``: :class:`~spacearm.sim.tasks.JointTask`'s per-tick servo command
#: ``q_cmd = dq_ref (t - t_cycle) + q_ref`` (written) and one :meth:`JointServo.step
#: <spacearm.sim.servo.JointServo.step>` (``tau_state`` in place), in C++ with the same
#: operations in the same order as the numpy path and as ``Engine.run_ticks`` (the fused
#: offline loop); None without the extension. All arrays C-contiguous float64.
servo_tick = getattr(_pinfast, "servo_tick", None) if _pinfast is not None else None

_BAD_ARG = (TypeError, ValueError, BufferError)


def _f64(x: object, size: int) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(x, dtype=np.float64).reshape(size))


class FastFreeFloatingDynamics(FreeFloatingDynamics):
    """:class:`~spacearm.sim.dynamics.FreeFloatingDynamics` with the step in C++.

    ``use_fast=False`` (or :data:`AVAILABLE` False) forces the Python path. :attr:`fast` says
    which path the instance takes. Not thread-safe: one instance per thread.
    """

    def __init__(self, robot: SpaceRobot, dt: float = 1e-3, use_fast: bool = True) -> None:
        super().__init__(robot, dt)
        self._eng = None
        if use_fast and _pinfast is not None:
            eng = _pinfast.Engine(robot.urdf_text)
            if eng.nq != self.model.nq or eng.nv != self.nv:
                raise RuntimeError("spacearm._pinfast built a model of another size")
            self._eng = eng
        self.fast = self._eng is not None
        self._q = np.ascontiguousarray(self._q, dtype=np.float64)

    # -- state: keep _q a private C-contiguous float64 array ------------------------------------
    def set_pin(self, q_pin: np.ndarray, v_pin: np.ndarray, t: float | None = None) -> None:
        """Set the state in Pinocchio's coordinates (copied; the quaternion must be unit)."""
        super().set_pin(q_pin, v_pin, t)
        self._q = np.ascontiguousarray(self._q, dtype=np.float64)

    def set_state(self, state: State, t: float | None = None) -> None:
        """Set the dynamic state from a :class:`State` (quaternion normalised on the way)."""
        super().set_state(state, t)
        self._q = np.ascontiguousarray(self._q, dtype=np.float64)

    # -- stepping --------------------------------------------------------------------------------
    def advance(self, tau: np.ndarray, F_b_world: np.ndarray | None = None) -> None:
        """One CF4 step of ``dt`` (see :meth:`FreeFloatingDynamics.advance`)."""
        eng = self._eng
        if eng is None:
            FreeFloatingDynamics.advance(self, tau, F_b_world)
            return
        try:
            eng.advance(self._q, self._v, tau, self.dt, 1, F_b_world)
        except _BAD_ARG:  # not float64-contiguous: convert (nothing was written)
            fb = None if F_b_world is None else _f64(F_b_world, 6)
            eng.advance(self._q, self._v, _f64(tau, self.n), self.dt, 1, fb)
        self.t += self.dt

    def advance_n(self, tau: np.ndarray, nsteps: int, F_b_world: np.ndarray | None = None) -> None:
        """``nsteps`` steps of ``dt`` holding ``tau`` and ``F_b_world`` (one C++ call)."""
        nsteps = int(nsteps)
        if nsteps < 0:
            raise ValueError("nsteps must be >= 0")
        eng = self._eng
        if eng is None:
            for _ in range(nsteps):
                FreeFloatingDynamics.advance(self, tau, F_b_world)
            return
        fb = None if F_b_world is None else _f64(F_b_world, 6)
        eng.advance(self._q, self._v, _f64(tau, self.n), self.dt, nsteps, fb)
        for _ in range(nsteps):  # the same rounding of t as nsteps single steps
            self.t += self.dt

    def servo_advance(
        self,
        servo: JointServo,
        q_cmd: np.ndarray,
        dq_cmd: np.ndarray,
        tau_ff: np.ndarray | None = None,
        F_b_world: np.ndarray | None = None,
        substeps: int = 1,
    ) -> np.ndarray:
        """One servo period then ``substeps`` dynamics steps holding its torque: exactly
        ``tau = servo.step(q_pin[7:], v_pin[6:], q_cmd, dq_cmd, tau_ff)`` followed by
        ``substeps`` times ``advance(tau, F_b_world)``, in one C++ call. Returns ``servo.tau``
        (updated in place). ``servo.dt`` is not checked against ``substeps * dt``."""
        eng = self._eng
        if eng is None:
            q = self._q
            tau = servo.step(q[7:], self._v[6:], q_cmd, dq_cmd, tau_ff)
            for _ in range(substeps):
                FreeFloatingDynamics.advance(self, tau, F_b_world)
            return tau
        args = [
            self._q,
            self._v,
            servo.tau,
            q_cmd,
            dq_cmd,
            tau_ff,
            servo.kp,
            servo.kd,
            servo.torque_limit,
            servo.alpha,
            self.dt,
            1,
            substeps,
            F_b_world,
        ]
        try:
            eng.servo_advance(*args)
        except _BAD_ARG:  # convert what is not float64-contiguous (nothing was written)
            n = self.n
            for i in (3, 4, 6, 7, 8):
                args[i] = _f64(np.broadcast_to(np.asarray(args[i], dtype=float), (n,)), n)
            if tau_ff is not None:
                args[5] = _f64(tau_ff, n)
            if F_b_world is not None:
                args[13] = _f64(F_b_world, 6)
            args[9] = float(servo.alpha)
            args[12] = int(substeps)
            eng.servo_advance(*args)
        for _ in range(substeps):
            self.t += self.dt
        return servo.tau


def make_dynamics(robot: SpaceRobot, dt: float = 1e-3) -> FreeFloatingDynamics:
    """The fastest available dynamics for ``robot``: C++ when built, else Python."""
    if AVAILABLE:
        return FastFreeFloatingDynamics(robot, dt)
    return FreeFloatingDynamics(robot, dt)
