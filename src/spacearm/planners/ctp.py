"""CTP: task priority with the exact projector and a damped null-space correction
(spacearm's own planner; notes E12 and E17).

Base task first, exactly as TP-RNS (eq. 41), then the end-effector residual that TP-RNS
leaves is corrected inside the *exact* reaction null space ``P = I - V_r V_r^T`` (from the SVD
of ``I_M``, not the filtered ``I - I_M^# I_M``):

``dq_tp = I_M^# b + P J_M^# x_C``  (TP-RNS with the exact projector; ``b = L0 - I_S w_b``),
``dq = dq_tp + (J_M P)^#_dls (x_C - J_M dq_tp)``,

where ``(J_M P)^#_dls`` is damped least squares with variable damping: the damping rises only
as the smallest singular value of ``J_M P`` falls below ``ctp_epsilon * s_max(J_M)``, up to
``ctp_lambda_max * s_max(J_M)`` (both relative to the arm's own scale, the largest singular
value of ``J_M`` at the state: an absolute 0.1 m damped real arms, whose
``J_M P`` has singular values of a few centimetres, all the time; issue 10.4; the
maximum 0.1 keeps the paper examples on zhou2017 clear of the algorithmic singularity, which
0.02 did not). It is computed
as the damped inverse of ``J_M P / s_max(J_M)`` with the relative parameters, divided by
``s_max(J_M)``. Both added terms lie
in the range of ``P``, so the end-effector task never disturbs the base task:
``R1 = -(I - I_M I_M^#) b`` exactly (notes E17). Away from algorithmic singularities the
correction is undamped and ``dq`` is the exact classical task-priority solution (= RNS = EJ for
compatible tasks, notes E12), so it does not keep TP-RNS's secondary-task residual
``J_M I_M^+ b``; near them the damping bounds the correction and CTP falls back towards
TP-RNS, which has no algorithmic singularity.
"""

from __future__ import annotations

from spacearm.maths.inverse import InverseSpec, RobustInverse
from spacearm.planners.base import Planner, PlannerParams, exact_projector


class CTP(Planner):
    name = "ctp"

    def __init__(self, n: int, params: PlannerParams | None = None, **kw) -> None:
        super().__init__(n, params, **kw)
        p = self.params
        self.inv_I = RobustInverse(p.spec_I(), 3, n)
        self.inv_J = RobustInverse(p.spec_J(), 3, n)
        self.inv_JP = RobustInverse(
            InverseSpec("dls_variable", lambda_max=p.ctp_lambda_max, epsilon=p.ctp_epsilon), 3, n
        )

    def solve(self, ws, w_b, x_dot, L0, x0_dot):
        X_I, e1 = self.inv_I(ws.I_M)
        X_J, e2 = self.inv_J(ws.J_M)
        _, P = exact_projector(ws.I_M, self._eye)
        x_C = x_dot - x0_dot - ws.J_S @ w_b
        dq = X_I @ (L0 - ws.I_S @ w_b) + P @ (X_J @ x_C)
        c = max(float(self.inv_J.singular_values[0]), 1e-300)  # s_max(J_M), m
        X_JP, e3 = self.inv_JP((ws.J_M @ P) / c)
        return dq + (X_JP @ (x_C - ws.J_M @ dq)) / c, e1 or e2 or e3
