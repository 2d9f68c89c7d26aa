"""Momentum-conserving kinematics of a joint path, with exact first-order sensitivities.

With zero total momentum the system CoM stays where it started and the base angular velocity
follows from the joint rates alone (paper eq. 6, L0 = 0). In the *base* frame (base link at
the identity pose, so Pinocchio's local and world axes coincide; docs/model.md; with several
end-effectors, ``robot.ee_links``, ``d`` and its Jacobian stack one 3-row block per
end-effector, in their order, and nothing else changes):

* ``I_S(q) w_b + I_M(q) dq = 0`` (eq. 4, base-frame axes) gives the base angular velocity
  ``w_b = -I_S^-1 I_M dq`` (rad/s, base frame), and the attitude obeys ``dR/dt = R [w_b]x``
  (``R``: world from base);
* the end-effector point is ``p_ee = r_g0 + R d(q)``, ``d(q) = p_ee^b(q) - r_g^b(q)`` (m), the
  end-effector seen from the system CoM in base axes; ``v_ee = R J_G^b dq`` with
  ``J_G^b = J_d + [d]x I_S^-1 I_M`` (the generalized Jacobian, eq. 7, in base axes).

The attitude is integrated with the 4th-order Magnus method at two Gauss points per interval.
A perturbation ``dq -> dq + delta`` of the path moves the attitude by the world rotation vector
``delta_phi(t) = int_0^t R(tau) delta_w_b(tau) dtau`` (first order), where the implicit
derivative of ``L = 0`` gives ``delta_w_b = -I_S^-1 (dL/dq delta_q + I_M delta_dq)`` with
``dL/dq`` the angular rows of Pinocchio's centroidal momentum derivative
(``computeCentroidalDynamicsDerivatives``, exact, analytical). The same quadrature turns it into
the Jacobians of the attitude at every interval end with respect to the path coefficients.

**Nonzero momentum** (docs/paper-notes.md, "Nonzero momentum"). With a total angular momentum
``L`` (world, about the system CoM, conserved) the base-frame momentum is ``R^T L``, so
``w_b = I_S^-1 (R^T L - I_M dq)``: the attitude's rate now depends on the attitude. The
integration is then the two-stage Gauss-Legendre collocation on SO(3) (Munthe-Kaas form:
``R(t_k + c_i h) = R_k exp(u_i)``, ``u_i = h sum_j a_ij Jr^-1(u_j) w_b(t_j, R_k exp(u_j))``,
solved by fixed-point iteration; order 4 like the Magnus method it replaces), and a
perturbation obeys ``delta_phi' = I_Sw^-1 [L]x delta_phi + R delta_w_b|_R`` (``I_Sw = R I_S
R^T``): the same collocation, linear, gives the Jacobians. ``L = 0`` takes the Magnus path
above. The system CoM moves at ``v_g = P / M`` (linear momentum, conserved), which shifts the
end-effector point and nothing else.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from spacearm.model.robot import SpaceRobot
from spacearm.native import loader

from .basis import start_values

__all__ = ["ZeroMomentumPath", "PathEval", "native_twin", "so3_exp", "so3_log",
           "so3_left_jacobian_inv", "skew"]

_pinfast = loader.pinfast()
_ZeroMomentum = getattr(_pinfast, "ZeroMomentum", None) if _pinfast is not None else None
#: one C++ twin per robot (its model and a workspace of its own; :func:`native_twin`)
_TWINS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def native_twin(robot: SpaceRobot, workspace=None):
    """The C++ twin of the zero-momentum integration and of the task matrices
    (``spacearm.native._pinfast.ZeroMomentum``) over ``workspace``'s C++ momentum pass (one
    of its own per robot when None), or None when the compiled module is not in use."""
    if _ZeroMomentum is None:
        return None
    if workspace is None:
        twin = _TWINS.get(robot)
        if twin is None:
            ws = robot.workspace()
            twin = None if ws.pinfast is None else _ZeroMomentum(ws.pinfast)
            _TWINS[robot] = twin
        return twin
    return None if workspace.pinfast is None else _ZeroMomentum(workspace.pinfast)

_G = math.sqrt(3.0) / 6.0  # Gauss-Legendre points at 1/2 -+ sqrt(3)/6 of each interval
#: the two-stage Gauss-Legendre tableau (Butcher's a_ij; weights 1/2, 1/2)
_GL_A = np.array([[0.25, 0.25 - _G], [0.25 + _G, 0.25]])
#: the fixed-point iteration of the collocation stops when an update is below this (rad), or
#: after _GL_ITER iterations (deterministic either way)
_GL_TOL = 1e-15
_GL_ITER = 50


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def so3_exp(v: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector ``v`` (rad)."""
    th2 = float(v @ v)
    K = skew(v)
    if th2 < 1e-16:
        return np.eye(3) + K + 0.5 * K @ K
    th = math.sqrt(th2)
    return np.eye(3) + (math.sin(th) / th) * K + ((1.0 - math.cos(th)) / th2) * K @ K


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of a rotation matrix (angle in [0, pi))."""
    c = max(-1.0, min(1.0, 0.5 * (float(np.trace(R)) - 1.0)))
    th = math.acos(c)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-6:
        return 0.5 * w
    return (th / (2.0 * math.sin(th))) * w


def so3_right_jacobian_inv(v: np.ndarray) -> np.ndarray:
    """``Jr^-1(v) = Jl^-1(-v)``: ``log(exp(v) exp(dphi)) = v + Jr^-1(v) dphi`` to first
    order; the rate of ``u`` in ``R = R_k exp(u)`` is ``Jr^-1(u) w`` for ``dR/dt = R [w]x``."""
    return so3_left_jacobian_inv(-np.asarray(v, dtype=float))


def so3_left_jacobian_inv(v: np.ndarray) -> np.ndarray:
    """``Jl^-1(v)``: ``log(exp(dphi) exp(v)) = v + Jl^-1(v) dphi`` to first order."""
    th2 = float(v @ v)
    K = skew(v)
    if th2 < 1e-12:
        return np.eye(3) - 0.5 * K + K @ K / 12.0
    th = math.sqrt(th2)
    c = 1.0 / th2 - (1.0 + math.cos(th)) / (2.0 * th * math.sin(th))
    return np.eye(3) - 0.5 * K + c * K @ K


@dataclass
class PathEval:
    """A path integrated on ``N`` intervals: attitudes ``R`` (N+1, 3, 3, world from base) at
    the interval ends, the attitude Jacobians ``dphi`` (N+1, 3, m*n: world rotation vector per
    coefficient, rad/rad), and at the final time ``d`` (3 k, m), ``J_d`` (3 k, n, m/rad), one
    3-row block per end-effector (``k = len(robot.ee_frame_ids)``, in their order)."""

    R: np.ndarray
    dphi: np.ndarray
    d_T: np.ndarray
    J_d_T: np.ndarray
    integrations: int = 1
    #: with ``rates``: the base angular velocity at the Gauss points (2N, 3; base frame,
    #: rad/s) and its Jacobian per coefficient (2N, 3, m*n)
    W: np.ndarray | None = None
    dW: np.ndarray | None = None


class ZeroMomentumPath:
    """Integrates the attitude of joint paths ``q(t) = q0 + phi(t/T) C`` of a robot."""

    def __init__(self, robot: SpaceRobot, basis, q0: np.ndarray, duration_s: float,
                 intervals: int, *, start_motion: np.ndarray | None = None,
                 R0: np.ndarray | None = None, L_world: np.ndarray | None = None,
                 use_native: bool | None = None) -> None:
        """``start_motion``: the fixed start terms ``[T dq0; T^2 ddq0]`` (2 x n, rad; None: the
        path starts at rest, :func:`.basis.start_values`); ``R0``: the attitude at the start
        (world from base; identity); ``L_world``: the total angular momentum (kg m^2/s, world,
        about the CoM; None or zero: the zero-momentum Magnus path); ``use_native``: the
        Magnus path through its C++ twin (None: when built, ``SPACEARM_NATIVE``; False: the
        Python reference :meth:`evaluate_reference`; True: required)."""
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.n = robot.n
        self.basis = basis
        self.q0 = np.asarray(q0, dtype=float).copy()
        self.T = float(duration_s)
        self.N = int(intervals)
        N = self.N
        h = 1.0 / N
        s_g = np.empty(2 * N)
        s_g[0::2] = (np.arange(N) + 0.5 - _G) * h
        s_g[1::2] = (np.arange(N) + 0.5 + _G) * h
        self.s_gauss = s_g
        self.s_nodes = np.linspace(0.0, 1.0, N + 1)
        self.B0g = basis.values(s_g, 0)  # (2N, m)
        self.B1g = basis.values(s_g, 1) / self.T  # d/dt
        self.D = None if start_motion is None else np.asarray(start_motion, dtype=float)
        if self.D is not None and not np.any(self.D):
            self.D = None
        if self.D is not None:  # the start motion's joint angles and rates at the Gauss points
            self.F0g = start_values(s_g, 0) @ self.D
            self.F1g = start_values(s_g, 1) @ self.D / self.T
        self.R0 = np.eye(3) if R0 is None else np.asarray(R0, dtype=float)
        L = None if L_world is None else np.asarray(L_world, dtype=float)
        self.L = None if L is None or not np.any(L) else L
        self._qpin = pin.neutral(self.model)
        self._v = np.zeros(self.model.nv)
        self._a = np.zeros(self.model.nv)
        self.integrations = 0
        self.fid = robot.ee_frame_id
        #: every end-effector's frame (the first is ``fid``): ``d`` stacks one block per frame
        self.fids = tuple(robot.ee_frame_ids)
        #: the C++ twin (None: the Python reference)
        self.pinfast = None if use_native is False else native_twin(robot)
        self.uses_native = self.pinfast is not None
        if use_native and self.pinfast is None:
            raise RuntimeError("the C++ zero-momentum path (spacearm.native._pinfast) is not "
                               "available")
        if self.pinfast is not None:  # its inputs, C-contiguous float64
            self.B0g = np.ascontiguousarray(self.B0g, dtype=float)
            self.B1g = np.ascontiguousarray(self.B1g, dtype=float)
            self.R0 = np.ascontiguousarray(self.R0, dtype=float)

    # -- pointwise quantities --------------------------------------------------------------
    def _set_q(self, q: np.ndarray) -> np.ndarray:
        qp = self._qpin
        qp[7:] = q
        return qp

    def angular(self, q: np.ndarray, dq: np.ndarray, derivs: bool = True):
        """Base angular velocity ``w_b`` (base frame, rad/s) for ``(q, dq)``; with ``derivs``
        also ``S_q = d w_b / d q`` and ``S_dq = d w_b / d dq = -I_S^-1 I_M`` (3 x n)."""
        m, d = self.model, self.data
        qp = self._set_q(q)
        Ag = pin.computeCentroidalMap(m, d, qp)
        I_S = Ag[3:6, 3:6]
        I_M = Ag[3:6, 6:]
        S_dq = -np.linalg.solve(I_S, I_M)
        w = S_dq @ dq
        if not derivs:
            return w
        v = self._v
        v[3:6] = w
        v[6:] = dq
        dh_dq = pin.computeCentroidalDynamicsDerivatives(m, d, qp, v, self._a)[0]
        S_q = -np.linalg.solve(I_S, dh_dq[3:6, 6:])
        return w, S_q, S_dq

    def ee_offset(self, q: np.ndarray, jac: bool = True):
        """``d(q)`` (3 k, m: each end-effector from the system CoM, base axes; k = 1 for one
        end-effector) and its Jacobian (3 k, n)."""
        m, d = self.model, self.data
        qp = self._set_q(q)
        if not jac:
            pin.framesForwardKinematics(m, d, qp)
            com = pin.centerOfMass(m, d, qp, False)
            if len(self.fids) == 1:
                return d.oMf[self.fid].translation - com
            return np.concatenate([d.oMf[f].translation - com for f in self.fids])
        Jc = pin.jacobianCenterOfMass(m, d, qp, False)
        pin.computeJointJacobians(m, d, qp)
        pin.updateFramePlacements(m, d)
        if len(self.fids) == 1:
            J = pin.getFrameJacobian(m, d, self.fid, pin.LOCAL_WORLD_ALIGNED)
            dd = d.oMf[self.fid].translation - d.com[0]
            return dd.copy(), (J[0:3, 6:] - Jc[:, 6:]).copy()
        dds, Js = [], []
        for f in self.fids:
            J = pin.getFrameJacobian(m, d, f, pin.LOCAL_WORLD_ALIGNED)
            dds.append(d.oMf[f].translation - d.com[0])
            Js.append(J[0:3, 6:] - Jc[:, 6:])
        return np.concatenate(dds), np.vstack(Js)

    def generalized(self, q: np.ndarray):
        """The (3 + 3 k) x n task matrix ``[S_dq; J_G^b]`` (base axes): base angular velocity
        and each end-effector's velocity per joint rate at zero momentum."""
        m, d = self.model, self.data
        qp = self._set_q(q)
        Ag = pin.computeCentroidalMap(m, d, qp)
        S_dq = -np.linalg.solve(Ag[3:6, 3:6], Ag[3:6, 6:])
        dd, Jd = self.ee_offset(q)
        if len(self.fids) == 1:
            return np.vstack([S_dq, Jd - skew(dd) @ S_dq])
        return np.vstack([S_dq] + [Jd[3 * i:3 * i + 3] - skew(dd[3 * i:3 * i + 3]) @ S_dq
                                   for i in range(len(self.fids))])

    # -- the path --------------------------------------------------------------------------
    def joint_path(self, C: np.ndarray, s: np.ndarray, order: int = 0) -> np.ndarray:
        """Joint angles (order 0, rad), rates (1, rad/s), accelerations (2) at ``s``."""
        B = self.basis.values(s, order) / self.T**order
        out = B @ C
        if order == 0:
            out = out + self.q0
        if self.D is not None:
            out = out + start_values(s, order) @ self.D / self.T**order
        return out

    def final_q(self, C: np.ndarray) -> np.ndarray:
        """The joint angles at ``s = 1`` (rad)."""
        q = self.q0 + self.basis.values([1.0])[0] @ C
        if self.D is not None:
            q = q + start_values([1.0])[0] @ self.D
        return q

    def evaluate(self, C: np.ndarray, derivs: bool = True, rates: bool = False) -> PathEval:
        """Integrate the attitude along the path ``C`` (m, n); with ``derivs`` the Jacobians;
        with ``rates`` (and ``derivs``) also the base angular velocity at the Gauss points and
        its Jacobian (:class:`PathEval`). The zero-momentum path runs in C++ when the twin is
        in use (:meth:`evaluate_reference`: the Python reference)."""
        return self._evaluate(C, derivs, rates, self.pinfast)

    def evaluate_reference(self, C: np.ndarray, derivs: bool = True,
                           rates: bool = False) -> PathEval:
        """:meth:`evaluate` in Python (the reference of the C++ twin)."""
        return self._evaluate(C, derivs, rates, None)

    def _gauss_joints(self, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The joint angles (rad) and rates (rad/s) of the path ``C`` at the Gauss points."""
        qg = self.B0g @ C + self.q0
        dqg = self.B1g @ C
        if self.D is not None:
            qg = qg + self.F0g
            dqg = dqg + self.F1g
        return qg, dqg

    def _evaluate(self, C: np.ndarray, derivs: bool, rates: bool, native) -> PathEval:
        self.integrations += 1
        qg, dqg = self._gauss_joints(C)
        if self.L is not None:
            return self._evaluate_momentum(C, qg, dqg, derivs, rates)
        if native is not None:
            return self._evaluate_native(native, C, qg, dqg, derivs, rates)
        N, n = self.N, self.n
        mC = C.shape[0]
        m, d, a = self.model, self.data, self._a
        qp, v = self._qpin, self._v
        IS = np.empty((2 * N, 3, 3))
        RHS = np.empty((2 * N, 3, 2 * n if derivs else n))
        for g in range(2 * N):
            qp[7:] = qg[g]
            Ag = pin.computeCentroidalMap(m, d, qp)
            IS[g] = Ag[3:6, 3:6]
            RHS[g, :, :n] = Ag[3:6, 6:]
        S_dq = -np.linalg.solve(IS, RHS[:, :, :n])  # (2N, 3, n)
        W = np.einsum("gaj,gj->ga", S_dq, dqg)
        if derivs:
            for g in range(2 * N):
                qp[7:] = qg[g]
                v[3:6] = W[g]
                v[6:] = dqg[g]
                RHS[g, :, n:] = pin.computeCentroidalDynamicsDerivatives(m, d, qp, v, a)[0][
                    3:6, 6:]
            Sq = -np.linalg.solve(IS, RHS[:, :, n:])
            Sdq = S_dq
        h = self.T / N
        R = np.empty((N + 1, 3, 3))
        R[0] = self.R0
        Rg = np.empty((2 * N, 3, 3))
        c_mag = math.sqrt(3.0) / 12.0 * h * h
        for k in range(N):
            w1, w2 = W[2 * k], W[2 * k + 1]
            x1, y1, z1 = w1
            x2, y2, z2 = w2
            th = 0.5 * h * (w1 + w2) + c_mag * np.array(
                [y1 * z2 - z1 * y2, z1 * x2 - x1 * z2, x1 * y2 - y1 * x2])
            R[k + 1] = R[k] @ so3_exp(th)
            if derivs:
                Rg[2 * k] = R[k] @ so3_exp((0.5 - _G) * th)
                Rg[2 * k + 1] = R[k] @ so3_exp((0.5 + _G) * th)
        d_T, J_d_T = self.ee_offset(self.final_q(C))
        if not derivs:
            return PathEval(R, np.zeros((0,)), d_T, J_d_T)
        # delta_phi contribution of each Gauss point: (h/2) R_g (S_q B0 + S_dq B1) per coeff
        M = np.einsum("gab,gbj->gaj", Rg, Sq) * (0.5 * h)
        Pm = np.einsum("gab,gbj->gaj", Rg, Sdq) * (0.5 * h)
        contrib = (np.einsum("gk,gaj->gakj", self.B0g, M)
                   + np.einsum("gk,gaj->gakj", self.B1g, Pm))  # (2N, 3, m, n)
        per_int = contrib.reshape(N, 2, 3, mC * n).sum(axis=1)
        dphi = np.zeros((N + 1, 3, mC * n))
        np.cumsum(per_int, axis=0, out=dphi[1:])
        if not rates:
            return PathEval(R, dphi, d_T, J_d_T)
        dW = (np.einsum("gk,gaj->gakj", self.B0g, Sq)
              + np.einsum("gk,gaj->gakj", self.B1g, Sdq)).reshape(2 * N, 3, mC * n)
        return PathEval(R, dphi, d_T, J_d_T, W=W, dW=dW)

    def _evaluate_native(self, native, C: np.ndarray, qg: np.ndarray, dqg: np.ndarray,
                         derivs: bool, rates: bool) -> PathEval:
        """The zero-momentum Magnus path of :meth:`evaluate` by the C++ twin ``native`` (the
        same quadrature; the momentum's joint derivative by two recursive passes instead of
        Pinocchio's centroidal derivatives: equal to rounding, tests/parity)."""
        N, n = self.N, self.n
        mC = C.shape[0]
        R = np.empty((N + 1, 3, 3))
        W = np.empty((2 * N, 3))
        dphi = np.empty((N + 1, 3, mC * n)) if derivs else None
        dW = np.empty((2 * N, 3, mC * n)) if derivs and rates else None
        native.integrate(N, mC, self.T / N, np.ascontiguousarray(qg), np.ascontiguousarray(dqg),
                         self.B0g, self.B1g, self.R0, R, W, dphi, dW)
        d_T, J_d_T = self.ee_offset(self.final_q(C))
        if not derivs:
            return PathEval(R, np.zeros((0,)), d_T, J_d_T)
        if not rates:
            return PathEval(R, dphi, d_T, J_d_T)
        return PathEval(R, dphi, d_T, J_d_T, W=W, dW=dW)

    # -- nonzero angular momentum ------------------------------------------------------------
    def _evaluate_momentum(self, C: np.ndarray, qg: np.ndarray, dqg: np.ndarray,
                           derivs: bool, rates: bool = False) -> PathEval:
        """:meth:`evaluate` with the angular momentum ``L`` (module doc: Gauss-Legendre
        collocation on SO(3) for the attitude, the same collocation for the Jacobians; with
        ``rates`` the base rate ``w_b`` at the Gauss points and its Jacobian, which the
        attitude enters: ``d w_b = I_S^-1 R^T [L]x delta_phi`` besides the joints' part)."""
        N, n = self.N, self.n
        mC = C.shape[0]
        m, d, a = self.model, self.data, self._a
        qp, v = self._qpin, self._v
        L = self.L
        IS = np.empty((2 * N, 3, 3))
        IM = np.empty((2 * N, 3, n))
        for g in range(2 * N):
            qp[7:] = qg[g]
            Ag = pin.computeCentroidalMap(m, d, qp)
            IS[g] = Ag[3:6, 3:6]
            IM[g] = Ag[3:6, 6:]
        ISinv = np.linalg.inv(IS)
        S_dq = -np.einsum("gab,gbj->gaj", ISinv, IM)
        W0 = np.einsum("gaj,gj->ga", S_dq, dqg)  # the joints' part of w_b (base frame)
        h = self.T / N
        A = _GL_A * h
        R = np.empty((N + 1, 3, 3))
        R[0] = self.R0
        Rg = np.empty((2 * N, 3, 3))
        Wg = np.empty((2 * N, 3))  # w_b at the Gauss points (base frame, rad/s)
        u = np.zeros((2, 3))
        for k in range(N):
            g1, g2 = 2 * k, 2 * k + 1
            Rk = R[k]
            u[0] = A[0].sum() * (W0[g1] + ISinv[g1] @ (Rk.T @ L))  # a first guess
            u[1] = A[1].sum() * (W0[g2] + ISinv[g2] @ (Rk.T @ L))
            for _ in range(_GL_ITER):
                R1, R2 = Rk @ so3_exp(u[0]), Rk @ so3_exp(u[1])
                w1 = W0[g1] + ISinv[g1] @ (R1.T @ L)
                w2 = W0[g2] + ISinv[g2] @ (R2.T @ L)
                f1 = so3_right_jacobian_inv(u[0]) @ w1
                f2 = so3_right_jacobian_inv(u[1]) @ w2
                new = np.array([A[0, 0] * f1 + A[0, 1] * f2, A[1, 0] * f1 + A[1, 1] * f2])
                step = float(np.max(np.abs(new - u)))
                u = new
                if step <= _GL_TOL:
                    break
            R1, R2 = Rk @ so3_exp(u[0]), Rk @ so3_exp(u[1])
            w1 = W0[g1] + ISinv[g1] @ (R1.T @ L)
            w2 = W0[g2] + ISinv[g2] @ (R2.T @ L)
            f1 = so3_right_jacobian_inv(u[0]) @ w1
            f2 = so3_right_jacobian_inv(u[1]) @ w2
            R[k + 1] = Rk @ so3_exp(0.5 * h * (f1 + f2))
            Rg[g1], Rg[g2] = R1, R2
            Wg[g1], Wg[g2] = w1, w2
        d_T, J_d_T = self.ee_offset(self.final_q(C))
        if not derivs:
            return PathEval(R, np.zeros((0,)), d_T, J_d_T)
        dh = np.empty((2 * N, 3, n))
        for g in range(2 * N):
            qp[7:] = qg[g]
            v[3:6] = Wg[g]
            v[6:] = dqg[g]
            dh[g] = pin.computeCentroidalDynamicsDerivatives(m, d, qp, v, a)[0][3:6, 6:]
        Sq = -np.einsum("gab,gbj->gaj", ISinv, dh)
        # the forcing per coefficient at each Gauss point: R_g (S_q B0 + S_dq B1) (3, m n)
        M = np.einsum("gab,gbj->gaj", Rg, Sq)
        Pm = np.einsum("gab,gbj->gaj", Rg, S_dq)
        F = (np.einsum("gk,gaj->gakj", self.B0g, M)
             + np.einsum("gk,gaj->gakj", self.B1g, Pm)).reshape(2 * N, 3, mC * n)
        # the world matrix of delta_phi' = A delta_phi + F: (R I_S^-1 R^T) [L]x
        Amat = np.einsum("gab,gbc,gdc->gad", Rg, ISinv, Rg) @ skew(L)
        dphi = np.zeros((N + 1, 3, mC * n))
        dphi_g = np.empty((2 * N, 3, mC * n)) if rates else None  # at the Gauss points
        I6 = np.eye(6)
        for k in range(N):
            g1, g2 = 2 * k, 2 * k + 1
            A1, A2 = Amat[g1], Amat[g2]
            Mk = I6 - np.block([[A[0, 0] * A1, A[0, 1] * A2], [A[1, 0] * A1, A[1, 1] * A2]])
            y = dphi[k]
            rhs = np.vstack([y + A[0, 0] * F[g1] + A[0, 1] * F[g2],
                             y + A[1, 0] * F[g1] + A[1, 1] * F[g2]])
            Y = np.linalg.solve(Mk, rhs)
            dphi[k + 1] = y + 0.5 * h * (A1 @ Y[:3] + F[g1] + A2 @ Y[3:] + F[g2])
            if dphi_g is not None:
                dphi_g[g1], dphi_g[g2] = Y[:3], Y[3:]
        if not rates:
            return PathEval(R, dphi, d_T, J_d_T)
        dW = (np.einsum("gk,gaj->gakj", self.B0g, Sq)
              + np.einsum("gk,gaj->gakj", self.B1g, S_dq)).reshape(2 * N, 3, mC * n)
        # the attitude's part: I_S^-1 R^T [L]x delta_phi at each Gauss point
        Aw = np.einsum("gab,gcb->gac", ISinv, Rg) @ skew(L)
        dW += np.einsum("gab,gbj->gaj", Aw, dphi_g)
        return PathEval(R, dphi, d_T, J_d_T, W=Wg, dW=dW)

    def body_rate(self, q: np.ndarray, dq: np.ndarray, R: np.ndarray) -> np.ndarray:
        """The base's angular velocity (base frame, rad/s) at joint angles ``q``, rates
        ``dq`` and attitude ``R``: ``I_S^-1 (R^T L - I_M dq)``."""
        m, d = self.model, self.data
        Ag = pin.computeCentroidalMap(m, d, self._set_q(q))
        b = -Ag[3:6, 6:] @ dq
        if self.L is not None:
            b = b + R.T @ self.L
        return np.linalg.solve(Ag[3:6, 3:6], b)
