"""Swapped priority (end-effector first), in the consistent form of notes E11.

Eq. 29 as printed uses the *desired* ``w_b`` in ``x_C``; with the base task secondary the
base actually turns at ``I_S^-1 (L0 - I_M dq)``, so the end-effector task is missed. The
consistent form solves the end-effector task through the generalized Jacobian (eq. 7):
``dq = J_G^# (x_dot - xhat0_dot) + (I - J_G^# J_G) I_M^# (L0 - I_S w_b)``,
``xhat0_dot = x0_dot + J_S I_S^-1 L0`` (notes E5). Its end-effector residual is zero away
from singularities of ``J_G``.
"""

from __future__ import annotations

from spacearm.maths.inverse import RobustInverse
from spacearm.planners.base import Planner, PlannerParams


class TPRNSSwapped(Planner):
    name = "tprns_swapped"

    def __init__(self, n: int, params: PlannerParams | None = None, **kw) -> None:
        super().__init__(n, params, **kw)
        self.inv_G = RobustInverse(self.params.spec_J(), 3, n)
        self.inv_I = RobustInverse(self.params.spec_I(), 3, n)

    def solve(self, ws, w_b, x_dot, L0, x0_dot):
        X_G, e1 = self.inv_G(ws.J_G)
        X_I, e2 = self.inv_I(ws.I_M)
        xhat0 = x0_dot + ws.J_S @ (ws.I_S_inv @ L0)
        dq_ee = X_G @ (x_dot - xhat0)
        dq_base = X_I @ (L0 - ws.I_S @ w_b)
        return dq_ee + dq_base - X_G @ (ws.J_G @ dq_base), e1 or e2
