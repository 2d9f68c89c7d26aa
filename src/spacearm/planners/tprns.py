"""Task-priority reaction null-space planner (TP-RNS): eq. 28, robust form eq. 41; with
``reactionless`` the reactionless form eq. 30 (notes E10, E12, E16, E17).

``dq = I_M^# (L0 - I_S w_b) + (I - I_M^# I_M) J_M^# x_C``, ``x_C = x_dot - x0_dot - J_S w_b``
(eq. 22). This is Chiaverini's singularity-robust task-priority law (notes E12): no
algorithmic singularity, but the secondary (end-effector) task keeps a residual unless
``J_M I_M^+ = 0``; under filtering ``I - I_M^# I_M`` is not a projector, so the secondary
task leaks into the primary (notes E16-E17).

:meth:`TPRNS.solve` is the equation in numpy (the reference path). With ``inverse="svf"`` and
the compiled kernels available, :meth:`TPRNS.step` instead computes the same step, residuals
and diagnostics in one C call (``sa_tprns_svf``, see :mod:`.tprns_native`); the two paths agree
to rounding (tests/parity/test_fast_tprns.py). ``use_native=False`` forces the numpy path.
"""

from __future__ import annotations

from spacearm.maths.inverse import RobustInverse
from spacearm.planners import tprns_native
from spacearm.planners.base import Planner, PlannerParams, PlanResult


class TPRNS(Planner):
    name = "tprns"

    def __init__(self, n: int, params: PlannerParams | None = None, *,
                 use_native: bool | None = None, **kw) -> None:
        super().__init__(n, params, **kw)
        self.inv_I = RobustInverse(self.params.spec_I(), 3, n)
        self.inv_J = RobustInverse(self.params.spec_J(), 3, n)
        fits = self.params.inverse == "svf" and tprns_native.fits(n)
        if use_native is None:
            use_native = tprns_native.AVAILABLE and fits
        elif use_native and not (tprns_native.AVAILABLE and fits):
            raise RuntimeError("the TP-RNS kernel needs the compiled kernels, inverse='svf' "
                               f"and 3 <= n <= {tprns_native.MAX_N}")
        self._native = tprns_native.FastTPRNS(self) if use_native else None

    @property
    def uses_native(self) -> bool:
        """The step runs the compiled kernel (``use_native``)."""
        return self._native is not None

    def solve(self, ws, w_b, x_dot, L0, x0_dot):
        X_I, e1 = self.inv_I(ws.I_M)
        X_J, e2 = self.inv_J(ws.J_M)
        b = L0 - ws.I_S @ w_b
        x_C = x_dot - x0_dot - ws.J_S @ w_b
        dq_base = X_I @ b
        dq_ee = X_J @ x_C
        return dq_base + dq_ee - X_I @ (ws.I_M @ dq_ee), e1 or e2

    def plan(self, ws, state, w_b, x_dot, L0=None, x0_dot=None) -> PlanResult:
        """As :meth:`Planner.plan`; with a native workspace, the momentum quantities and the
        step in one C++ call (same numbers)."""
        fast = self._native
        if fast is not None and L0 is None and x0_dot is None:  # FastTPRNS.plan, inlined
            fused = fast._fused if ws is fast._fused_ws else fast.fused(ws)
            if fused is not None:
                try:
                    return fused.plan(state, w_b, x_dot)
                except (TypeError, ValueError, BufferError):  # not float64 vectors
                    return fast.plan(ws, state, w_b, x_dot)
        return super().plan(ws, state, w_b, x_dot, L0, x0_dot)

    def step(self, ws, w_b, x_dot, L0=None, x0_dot=None) -> PlanResult:
        """As :meth:`Planner.step`; in one C call when the kernel path is on (same numbers)."""
        fast = self._native
        if fast is not None:
            res = fast.step(ws, w_b, x_dot, L0, x0_dot)
            if res is not None:
                return res
        return super().step(ws, w_b, x_dot, L0, x0_dot)
