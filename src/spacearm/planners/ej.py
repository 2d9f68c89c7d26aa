"""Extended Jacobian planner (EJ): eqs. 17-18, robust form eq. 40 (notes E8, E9, E10);
with ``reactionless`` the zero-reaction maneuver of eq. 20.

``dq = [-lambda_b I_S^-1 I_M ; lambda_x J_G]^# (lambda_b (w_b - I_S^-1 L0) ;
lambda_x (x_dot - xhat0_dot))`` with ``xhat0_dot = x0_dot + J_S I_S^-1 L0`` (notes E5, E9).
Eq. 20 stacks ``-I_M`` instead of ``-I_S^-1 I_M`` (the momentum equation itself) with
``w_b = 0``. Both tasks are weighted equally in one inverse: under filtering or rank loss the
error spreads over both (notes E8).
"""

from __future__ import annotations

import numpy as np

from spacearm.maths.inverse import RobustInverse
from spacearm.planners.base import Planner, PlannerParams


class EJ(Planner):
    name = "ej"

    def __init__(self, n: int, params: PlannerParams | None = None, **kw) -> None:
        super().__init__(n, params, **kw)
        self.inv_E = RobustInverse(self.params.spec_I(), 6, n)
        self._A = np.zeros((6, n))
        self._rhs = np.zeros(6)

    def solve(self, ws, w_b, x_dot, L0, x0_dot):
        lb, lx = self.params.lambda_b, self.params.lambda_x
        A, rhs = self._A, self._rhs
        if self.reactionless:  # eq. 20: -I_M dq = I_S w_b - L0 with w_b = 0
            A[:3] = -lb * ws.I_M
            rhs[:3] = -lb * L0
        else:  # eq. 18: -I_S^-1 I_M dq = w_b - I_S^-1 L0
            A[:3] = -lb * (ws.I_S_inv @ ws.I_M)
            rhs[:3] = lb * (w_b - ws.I_S_inv @ L0)
        A[3:] = lx * ws.J_G
        rhs[3:] = lx * (x_dot - x0_dot - ws.J_S @ (ws.I_S_inv @ L0))
        X, engaged = self.inv_E(A)
        return X @ rhs, engaged
