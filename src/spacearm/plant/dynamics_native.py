"""The free-floating dynamics step of :mod:`spacearm.plant.dynamics`, done in C++ when possible.

:class:`FastFreeFloatingDynamics` has the public API of
:class:`~spacearm.plant.dynamics.FreeFloatingDynamics` (it is a subclass) and computes the same
CF4 step with the same formulas, stage by stage, through the optional extension
``spacearm.native._pinfast`` (Pinocchio's C++ ABA and ``integrate``, built by
``build_pinfast.py`` at the repository root). One call does the whole step (or ``nsteps`` of
them), so the ~15 Python calls of the Python path cost one. Results agree with the Python path
to rounding (~1e-15 relative per step). Without the extension (not built, or
``SPACEARM_NATIVE=off``), :data:`AVAILABLE` is False and every method runs the Python path.

Difference from the Python class: :attr:`q_pin` is one array updated in place by each step
(re-read it, or copy it to keep a value; it is never rebound by :meth:`advance`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from spacearm.native import loader
from spacearm.plant.dynamics import FreeFloatingDynamics

if TYPE_CHECKING:
    from spacearm.model.robot import SpaceRobot, State

__all__ = ["AVAILABLE", "FastFreeFloatingDynamics", "make_dynamics", "servo_tick"]

_pinfast = loader.pinfast()

#: True when the C++ step (``spacearm.native._pinfast``) is importable.
AVAILABLE: bool = _pinfast is not None

#: ``servo_tick(tau_state, q, dq, q_cmd, q_ref, dq_ref, tau_ff, kp, kd, limit, alpha, t,
#: t_cycle)``: :class:`~spacearm.runners.tasks.JointTask`'s per-tick servo command
#: ``q_cmd = dq_ref (t - t_cycle) + q_ref`` (written) and one :meth:`JointServo.step
#: <spacearm.control.servo.JointServo.step>` (``tau_state`` in place), in C++ with the same
#: operations in the same order as the numpy path and as ``Engine.run_ticks`` (the fused
#: offline loop); None without the extension. All arrays C-contiguous float64.
servo_tick = getattr(_pinfast, "servo_tick", None) if _pinfast is not None else None

_BAD_ARG = (TypeError, ValueError, BufferError)


def _f64(x: object, size: int) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(x, dtype=np.float64).reshape(size))


class FastFreeFloatingDynamics(FreeFloatingDynamics):
    """:class:`~spacearm.plant.dynamics.FreeFloatingDynamics` with the step in C++.

    ``use_native``: ``None`` the C++ step when built, ``True`` the same but a missing build
    raises, ``False`` the Python path. :attr:`uses_native` says which path the instance
    takes. Not thread-safe: one instance per thread.
    """

    def __init__(self, robot: SpaceRobot, dt: float = 1e-3, use_native: bool | None = None
                 ) -> None:
        if use_native and _pinfast is None:
            raise RuntimeError("the C++ dynamics step (spacearm.native._pinfast) is not available")
        native = use_native is not False and _pinfast is not None
        super().__init__(robot, dt, python_path=not native)
        self._eng = None
        if native:
            eng = _pinfast.Engine(robot.urdf_text)
            if eng.nq != self.model.nq or eng.nv != self.nv:
                raise RuntimeError("spacearm.native._pinfast built a model of another size")
            self._eng = eng
        self.uses_native = self._eng is not None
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


    # -- the offline tasks' C++ entry points (see spacearm.runners.tasks / .dynamic) --------
    def publish(self, x: np.ndarray, max_rate2: float, max_rate: float) -> int:
        """The State vector of the plant into ``x`` and the dynamics task's fault code (0 none,
        1 non-finite, 2 joint rate beyond ``max_rate``), in one C++ call."""
        return self._eng.publish(self._q, self._v, x, max_rate2, max_rate)

    def run_ticks(self, *args):
        """``Engine.run_ticks`` on this plant's state (the fused offline ticks between two
        control cycles; arguments after ``q, v`` as documented in native/pinfast.cpp)."""
        return self._eng.run_ticks(self._q, self._v, *args)


def make_dynamics(robot: SpaceRobot, dt: float = 1e-3) -> FreeFloatingDynamics:
    """The fastest available dynamics for ``robot``: C++ when built, else Python."""
    if AVAILABLE:
        return FastFreeFloatingDynamics(robot, dt)
    return FreeFloatingDynamics(robot, dt)
