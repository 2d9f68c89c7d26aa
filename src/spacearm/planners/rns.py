"""Reaction null-space planner (RNS): eq. 12, robust form eq. 39 (notes E6, E7, E16).

``dq = I_M^# (L0 - I_S w_b) + [J_M (I - I_M^# I_M)]^# (x_dot - xtilde0_dot - (J_S - J_M I_M^#
I_S) w_b)`` with ``xtilde0_dot = x0_dot + J_M I_M^# L0`` (notes E5, E16). The base task is
primary; the end-effector task is solved in the (filtered) reaction null space. It meets
algorithmic singularities where ``J_M P`` loses rank (notes E7).
"""

from __future__ import annotations

from spacearm.maths.inverse import RobustInverse
from spacearm.planners.base import Planner, PlannerParams


class RNS(Planner):
    name = "rns"

    def __init__(self, n: int, params: PlannerParams | None = None, **kw) -> None:
        super().__init__(n, params, **kw)
        self.inv_I = RobustInverse(self.params.spec_I(), 3, n)
        self.inv_JP = RobustInverse(self.params.spec_J(), 3, n)

    def solve(self, ws, w_b, x_dot, L0, x0_dot):
        X_I, e1 = self.inv_I(ws.I_M)
        b = L0 - ws.I_S @ w_b
        dq_base = X_I @ b
        P_hat = self._eye - X_I @ ws.I_M  # not a projector under filtering (notes E16)
        X_JP, e2 = self.inv_JP(ws.J_M @ P_hat)
        x_tilde = x_dot - x0_dot - ws.J_S @ w_b - ws.J_M @ dq_base
        return dq_base + X_JP @ x_tilde, e1 or e2
