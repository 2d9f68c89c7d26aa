"""What every planner shares: the task command, the step result, residuals and flags.

A planner maps the two tasks' velocities to joint rates at a state whose momentum quantities
are already in a :class:`~spacearm.model.momentum.Workspace` (``ws.compute(state)`` first):

* base task (l = 3): the base angular velocity ``w_b`` (world, rad/s), with the total angular
  momentum ``L0`` about the system CoM (world, kg m^2/s; 0 for a robot starting at rest);
* end-effector task (m = 3): the end-effector point velocity ``x_dot`` (world, m/s), with the
  system-CoM velocity ``x0_dot = P / M`` (world, m/s; 0 here, notes E3).

Residuals (eqs. 42-43 as corrected in notes E17-E18), for the rates actually returned:
``R1 = I_S w_b - L0 + I_M dq`` (kg m^2/s: the angular momentum equation (4) missed by the
base task) and ``R2 = x_dot - J_S w_b - J_M dq - x0_dot`` (m/s: eq. 5 missed by the
end-effector task if the base did follow ``w_b``). The true end-effector velocity error is
``R2 + J_S I_S^-1 R1`` (notes E18).

Singularity flags (notes E7): *dynamic* when ``I_M`` or ``J_M`` loses rank, *algorithmic* when
``J_M P`` loses rank while both have full rank, ``P = I - I_M^+ I_M``. "Loses rank" means a
smallest singular value below ``rank_tol`` times the largest (a relative test: the blocks
carry different units).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from spacearm.inputs import default, text_default
from spacearm.maths.inverse import InverseSpec
from spacearm.telemetry.summary import SINGULARITY_NAMES

SINGULARITY_NONE = 0
SINGULARITY_DYNAMIC = 1
SINGULARITY_ALGORITHMIC = 2
#: the global planner's: the zero-momentum task matrix G below the plan's conditioning bound
SINGULARITY_TASK = 3


@dataclass
class PlannerParams:
    """Parameters shared by the planners (SI). Defaults are the paper's (sec. 4.2), declared
    with every input in :mod:`spacearm.inputs`.

    ``inverse`` is the robust inverse for ``I_M`` (sigma0_I) and, with ``sigma0_J``, for the
    end-effector blocks; ``lambda_b``/``lambda_x`` weight EJ's rows (eq. 18); ``rank_tol`` is
    the relative threshold of the singularity flags; ``ctp_lambda_max``/``ctp_epsilon`` set the
    variable damping of our planner's projected inverse, relative to the largest singular
    value of ``J_M`` (dimensionless; :mod:`spacearm.planners.ctp`).
    """

    inverse: str = text_default("planner.inverse")
    sigma0: float = default("planner.sigma0")
    sigma0_J: float | None = None  # None: same as sigma0
    nu: float = default("planner.nu")
    damping: float = default("planner.damping")
    lambda_max: float = default("planner.lambda_max")
    epsilon: float = default("planner.epsilon")
    lambda_b: float = default("planner.lambda_b")
    lambda_x: float = default("planner.lambda_x")
    rank_tol: float = default("planner.rank_tol")
    ctp_lambda_max: float = default("planner.ctp_lambda_max")
    ctp_epsilon: float = default("planner.ctp_epsilon")

    def spec_I(self) -> InverseSpec:
        return InverseSpec(self.inverse, sigma0=self.sigma0, nu=self.nu, damping=self.damping,
                           lambda_max=self.lambda_max, epsilon=self.epsilon)

    def spec_J(self) -> InverseSpec:
        s0 = self.sigma0 if self.sigma0_J is None else self.sigma0_J
        return InverseSpec(self.inverse, sigma0=s0, nu=self.nu, damping=self.damping,
                           lambda_max=self.lambda_max, epsilon=self.epsilon)


@dataclass
class PlanResult:
    """One planning step. Arrays are owned by the planner and overwritten by its next step."""

    dq: np.ndarray  # (n,) rad/s
    R1: np.ndarray  # (3,) kg m^2/s
    R2: np.ndarray  # (3,) m/s
    sv_I_M: np.ndarray  # (3,) singular values of I_M, kg m^2
    sv_J_M: np.ndarray  # (3,) singular values of J_M, m
    sv_J_M_P: np.ndarray  # (3,) singular values of J_M P (exact projector), m
    singularity: int = SINGULARITY_NONE
    inverse_engaged: bool = False  # some robust inverse filtered or damped noticeably
    extra: dict = field(default_factory=dict)

    @property
    def singularity_name(self) -> str:
        return SINGULARITY_NAMES[self.singularity]


def exact_projector(I_M: np.ndarray, eye: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The singular values of ``I_M`` and the exact projector onto its null space,
    ``P = I - V_r V_r^T`` from its SVD (rank ``r``: singular values above 1e-12 of the
    largest), as opposed to the filtered ``I - I_M^# I_M`` (notes E16-E17). ``eye`` is the
    n x n identity. The one Python computation of P; its C twin is in ``sa_tprns_svf``."""
    _, s, Vt = np.linalg.svd(I_M, full_matrices=False)
    r = int(np.sum(s > 1e-12 * max(s[0], 1e-300)))
    return s, eye - Vt[:r].T @ Vt[:r]


def classify(sv_I: np.ndarray, sv_J: np.ndarray, sv_JP: np.ndarray, rank_tol: float) -> int:
    """notes E7: dynamic if I_M or J_M loses rank, else algorithmic if J_M P does."""
    if sv_I[-1] <= rank_tol * sv_I[0] or sv_J[-1] <= rank_tol * sv_J[0]:
        return SINGULARITY_DYNAMIC
    if sv_JP[-1] <= rank_tol * max(sv_J[0], 1e-300):
        return SINGULARITY_ALGORITHMIC
    return SINGULARITY_NONE


class Planner:
    """Base of the planners: subclasses implement :meth:`solve` (the paper's equation).

    ``step(ws, w_b, x_dot)`` solves for the joint rates at the state in ``ws`` and adds the
    residuals (notes E17-E18) and the singularity diagnostics (notes E7). ``reactionless``
    planners ignore ``w_b`` and use ``w_b = 0`` (eqs. 20, 30).
    """

    name = "base"

    def __init__(self, n: int, params: PlannerParams | None = None, *,
                 reactionless: bool = False) -> None:
        self.n = n
        self.params = params or PlannerParams()
        self.reactionless = reactionless
        self._zero3 = np.zeros(3)
        self.result = PlanResult(
            dq=np.zeros(n), R1=np.zeros(3), R2=np.zeros(3), sv_I_M=np.zeros(3),
            sv_J_M=np.zeros(3), sv_J_M_P=np.zeros(3),
        )
        self._eye = np.eye(n)

    def solve(self, ws, w_b: np.ndarray, x_dot: np.ndarray, L0: np.ndarray,
              x0_dot: np.ndarray) -> tuple[np.ndarray, bool]:
        """Return (joint rates, whether a robust inverse engaged)."""
        raise NotImplementedError

    def step(self, ws, w_b: np.ndarray, x_dot: np.ndarray, L0: np.ndarray | None = None,
             x0_dot: np.ndarray | None = None) -> PlanResult:
        """One planning step at the state whose quantities are in ``ws`` (world frame, SI)."""
        L0 = self._zero3 if L0 is None else L0
        x0_dot = self._zero3 if x0_dot is None else x0_dot
        if self.reactionless:
            w_b = self._zero3
        dq, engaged = self.solve(ws, w_b, x_dot, L0, x0_dot)
        res = self.result
        res.dq[:] = dq
        res.inverse_engaged = bool(engaged)
        self.diagnose(ws, w_b, x_dot, L0, x0_dot, res)
        return res

    def plan(self, ws, state, w_b: np.ndarray, x_dot: np.ndarray, L0: np.ndarray | None = None,
             x0_dot: np.ndarray | None = None) -> PlanResult:
        """The planning cycle at ``state``: ``ws.compute(state)``, then :meth:`step` (a planner
        may fuse the two, :meth:`TPRNS.plan <spacearm.planners.tprns.TPRNS.plan>`)."""
        ws.compute(state)
        return self.step(ws, w_b, x_dot, L0, x0_dot)

    def diagnose(self, ws, w_b, x_dot, L0, x0_dot, res: PlanResult) -> None:
        """Residuals R1, R2 (notes E17-E18) and singular values / flags (notes E7)."""
        dq = res.dq
        res.R1[:] = ws.I_S @ w_b - L0 + ws.I_M @ dq
        res.R2[:] = x_dot - ws.J_S @ w_b - ws.J_M @ dq - x0_dot
        sI, P = exact_projector(ws.I_M, self._eye)
        sJ = np.linalg.svd(ws.J_M, compute_uv=False)
        sJP = np.linalg.svd(ws.J_M @ P, compute_uv=False)
        res.sv_I_M[:] = sI
        res.sv_J_M[:] = sJ
        res.sv_J_M_P[:] = sJP
        res.singularity = classify(sI, sJ, sJP, self.params.rank_tol)
