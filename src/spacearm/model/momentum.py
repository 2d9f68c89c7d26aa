"""Momentum quantities of a free-floating robot at a state (paper eqs. 4-7, notes E1-E5).

All quantities use world (inertial) axes; angular momentum is about the system CoM ``r_g``.
For the end-effector position task (m = 3):

* eq. 4:  ``L = I_S w_b + I_M dq`` with ``I_S = sum_i (I_i - m_i [rho_i x]^2)`` (kg m^2, the
  composite inertia about the system CoM, notes E2) and ``I_M = sum_i (I_i J_Ri + m_i [rho_i x]
  J_Ti)`` (kg m^2, per rad/s of the joints), ``rho_i = r_i - r_g``;
* eq. 5:  ``x_dot = J_S w_b + J_M dq + x0_dot`` with ``J_S = -[(p_e - r_g) x]`` (m) and
  ``J_M = J_Te - J_Tw / M`` (m, notes E3), ``x0_dot = P / M`` the system-CoM velocity;
* eq. 7:  the generalized Jacobian ``J_G = J_M - J_S I_S^-1 I_M`` (notes E4).

They come from Pinocchio's centroidal momentum map ``Ag`` (rows: linear; angular about the
CoM, world axes; columns for Pinocchio's velocity ``(R^T v_b, R^T w_b, dq)``):
``I_S = Ag[3:6, 3:6] R^T``, ``I_M = Ag[3:6, 6:]``, ``J_Tw = Ag[0:3, 6:]``, and from the world
Jacobian of the end-effector point. :func:`compute_numpy` is the computation in numpy, the
reference. The fast paths, to rounding equal to it and bit for bit equal to each other
(tests/parity/test_fast_momentum.py): with the C++ extension, one call of
``spacearm.native._pinfast.Momentum`` (Pinocchio's C++ ``computeCentroidalMap``, then the C
kernel ``sa_momentum``: no Python per call); with the C kernels only, Pinocchio through its
Python bindings and ``sa_momentum`` through ctypes.
"""

from __future__ import annotations

import ctypes
import warnings
from typing import TYPE_CHECKING, Literal

import numpy as np
import pinocchio as pin

from spacearm.native import kernels, loader

if TYPE_CHECKING:
    from spacearm.model.robot import SpaceRobot, State

_ZERO3 = np.zeros(3)
_pinfast = loader.pinfast()
#: the one-pass C++ twin of :meth:`Workspace.compute` (None without the extension)
_Momentum = getattr(_pinfast, "Momentum", None) if _pinfast is not None else None
_OUTPUTS = ("I_S", "I_S_inv", "I_M", "J_S", "J_M", "J_G", "p_ee_world", "r_com_world", "J_Tw",
            "A_vw")


class Workspace:
    """Per-thread scratch for one robot: a Pinocchio ``Data`` and the momentum quantities.

    After :meth:`compute` the attributes hold the quantities at that state (row-major arrays,
    reused by the next call: copy them to keep them):

    ``I_S`` (3x3, kg m^2), ``I_S_inv`` (3x3), ``I_M`` (3xn, kg m^2/rad), ``J_S`` (3x3, m),
    ``J_M`` (3xn, m/rad), ``J_G`` (3xn, m/rad), ``p_ee_world`` (3, m), ``r_com_world`` (3, m),
    ``J_Tw`` (3xn, kg m/rad: ``sum m_i J_Ti``), ``A_vw`` (3x3, kg m: linear momentum per unit
    base angular velocity with the base origin at rest).

    ``use_native`` (the switch every native path takes, docs/architecture.md): ``None`` the
    fastest built, ``True`` the same but missing kernels raise, ``False`` the numpy reference
    (:func:`compute_numpy`), ``"kernels"`` the C kernels without the C++ extension.
    :attr:`impl` says how :meth:`compute` runs: ``"pinfast"`` (one C++ call), ``"kernels"``
    (Pinocchio's Python bindings and a C kernel) or ``"numpy"``; :attr:`uses_native` whether
    it is compiled code. ``use_kernels`` is the deprecated spelling (``False``: numpy).
    """

    def __init__(self, robot: SpaceRobot, use_native: bool | Literal["kernels"] | None = None,
                 *, use_kernels: bool | None = None) -> None:
        if use_kernels is not None:
            warnings.warn("Workspace(use_kernels=...) is deprecated: use use_native= (False: "
                          "the numpy reference, \"kernels\": the C kernels only)",
                          DeprecationWarning, stacklevel=2)
            if use_kernels is False:
                use_native = False
            elif use_native is None:
                use_native = True
        if use_native not in (None, True, False, "kernels"):
            raise ValueError(f"use_native={use_native!r}: expected None, True, False or "
                             "'kernels'")
        self.robot = robot
        n = robot.n
        self.n = n
        self.model = robot.model
        self.data = robot.model.createData()
        self.q_pin = pin.neutral(robot.model)
        self.I_S = np.zeros((3, 3))
        self.I_S_inv = np.zeros((3, 3))
        self.I_M = np.zeros((3, n))
        self.J_S = np.zeros((3, 3))
        self.J_M = np.zeros((3, n))
        self.J_G = np.zeros((3, n))
        self.p_ee_world = np.zeros(3)
        self.r_com_world = np.zeros(3)
        self.J_Tw = np.zeros((3, n))
        self.A_vw = np.zeros((3, 3))
        self._v = np.zeros(3)
        self._w = np.zeros(3)
        self._x = np.zeros(13 + 2 * n)
        self._dq = np.zeros(n)
        self._P = np.zeros(3)
        self._L = np.zeros(3)
        self._mask = np.array(robot.ee_mask)
        self._off = np.array(robot.ee_point_in_joint)
        self._kernels = kernels.lib is not None if use_native is None else use_native is not False
        if self._kernels and kernels.lib is None:
            raise RuntimeError("the compiled kernels (spacearm.native._kernels) are not available")
        # Pinocchio's buffers have stable addresses: take their pointers once.
        d = self.data
        pin.computeJointJacobians(self.model, d, self.q_pin)
        pin.computeCentroidalMap(self.model, d, self.q_pin)
        self._Ag = d.Ag
        self._J = d.J
        self._Rb = d.oMi[1].rotation
        self._Rf = d.oMi[robot.ee_parent_joint].rotation
        self._tf = d.oMi[robot.ee_parent_joint].translation
        self._com = d.com[0]
        for a in (self._Ag, self._J, self._Rb, self._Rf, self._tf, self._com):
            assert a.flags["F_CONTIGUOUS"] and not a.flags["OWNDATA"]
        P = kernels.ptr
        self._fill_args = (ctypes.c_int(n), P(self._x), P(self.q_pin))
        self._mom_args = (
            ctypes.c_int(n), P(self._Ag), P(self._J), P(self._Rb), P(self._Rf), P(self._tf),
            P(self._off), P(self._com), P(self._mask), ctypes.c_double(robot.total_mass),
            P(self.I_S), P(self.I_S_inv), P(self.I_M), P(self.J_S), P(self.J_M), P(self.J_G),
            P(self.p_ee_world), P(self.r_com_world), P(self.J_Tw), P(self.A_vw),
        )
        self._bv_args = (
            ctypes.c_int(n), P(self.I_S_inv), P(self.I_M), P(self.J_Tw), P(self.A_vw),
            ctypes.c_double(robot.total_mass), P(self._P), P(self._L), P(self._dq), P(self._v),
            P(self._w),
        )
        self._M = robot.total_mass
        # base_velocity_zero: the same kernel with P = L = 0 from buffers nothing writes
        self._Z3 = np.zeros(3)
        self._bv0_args = (*self._bv_args[:6], P(self._Z3), P(self._Z3), *self._bv_args[8:])
        cxx = _Momentum is not None and use_native in (None, True)
        #: the C++ twin of compute, ``spacearm.native._pinfast.Momentum`` (None: the kernel or
        #: numpy path)
        self.pinfast = None
        if cxx:
            out = {name: getattr(self, name) for name in _OUTPUTS}
            out["x"] = self._x
            self.pinfast = _Momentum(robot.urdf_text, _inertias(robot.model),
                                    robot.ee_parent_joint, self._off,
                                    np.ascontiguousarray(self._mask, dtype=float),
                                    robot.total_mass, out)
        self.impl = "pinfast" if cxx else ("kernels" if self._kernels else "numpy")

    @property
    def uses_native(self) -> bool:
        """:meth:`compute` and the base twist run compiled code (``impl`` not ``"numpy"``)."""
        return self._kernels or self.pinfast is not None

    # -- the quantities ----------------------------------------------------------------------
    def compute(self, state: State) -> Workspace:
        """Fill the momentum quantities at ``state`` (only its pose part is used)."""
        nat = self.pinfast
        if nat is not None:
            nat.compute(state.x)
        elif self._kernels:
            np.copyto(self._x, state.x)
            lib = kernels.lib
            lib.sa_fill_qpin(*self._fill_args)
            # computeCentroidalMap runs the forward kinematics and writes every column of the
            # joint Jacobian J (oMi.act(S)) itself: no computeJointJacobians before it
            pin.computeCentroidalMap(self.model, self.data, self.q_pin)
            lib.sa_momentum(*self._mom_args)
        else:
            compute_numpy(self, state)
        return self

    def base_velocity(
        self,
        dq: np.ndarray,
        P_world: np.ndarray | None = None,
        L_world: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Base twist (v of the base origin, w; world, m/s and rad/s) implied by momentum.

        ``P_world`` is the total linear momentum (kg m/s), ``L_world`` the total angular
        momentum about the system CoM (kg m^2/s); both default to zero (eq. 6 with L0 = 0).
        Uses the quantities of the last :meth:`compute`. Returns new arrays.
        """
        if self._kernels:
            np.copyto(self._dq, dq)
            if P_world is None:
                self._P.fill(0.0)
            else:
                np.copyto(self._P, P_world)
            if L_world is None:
                self._L.fill(0.0)
            else:
                np.copyto(self._L, L_world)
            kernels.lib.sa_base_velocity(*self._bv_args)
            return self._v.copy(), self._w.copy()
        P = _ZERO3 if P_world is None else np.asarray(P_world, dtype=float)
        L = _ZERO3 if L_world is None else np.asarray(L_world, dtype=float)
        w = self.I_S_inv @ (L - self.I_M @ dq)
        v = (P - self.A_vw @ w - self.J_Tw @ dq) / self._M
        return v, w

    def base_velocity_zero(self, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`base_velocity` for zero momentum (``P = L = 0``, eq. 6 with L0 = 0), the hot
        path of the controller: the same numbers, but with the kernels the returned arrays are
        this workspace's buffers (overwritten by the next call: copy them to keep them)."""
        if self._kernels:
            np.copyto(self._dq, dq)
            kernels.lib.sa_base_velocity(*self._bv0_args)
            return self._v, self._w
        return self.base_velocity(dq)

    def momentum(self, state: State) -> tuple[np.ndarray, np.ndarray]:
        """Total linear momentum (kg m/s) and angular momentum about the system CoM
        (kg m^2/s), world axes, at ``state`` (pose and velocities). Calls :meth:`compute`."""
        self.compute(state)
        P, L = np.zeros(3), np.zeros(3)
        self.momentum_into(state.base_vel_world, state.base_omega_world, state.dq, P, L,
                           np.zeros(3))
        return P, L

    def momentum_into(self, v_b: np.ndarray, w_b: np.ndarray, dq: np.ndarray, P: np.ndarray,
                      L: np.ndarray, tmp: np.ndarray) -> None:
        """The total momentum at the pose of the last :meth:`compute` and the velocities
        ``v_b`` (m/s), ``w_b`` (rad/s, world) and ``dq`` (rad/s): ``P = M v_b + A_vw w_b +
        J_Tw dq`` (kg m/s) and ``L = I_S w_b + I_M dq`` (kg m^2/s, about the system CoM), world
        axes, written into ``P`` and ``L``; ``tmp`` (3) is scratch. The one numpy formula of
        the total momentum; its C twin is ``sa_momentum_PL`` (native/registry.py)."""
        np.multiply(self._M, v_b, out=P)
        P += np.matmul(self.A_vw, w_b, out=tmp)
        P += np.matmul(self.J_Tw, dq, out=tmp)
        np.matmul(self.I_S, w_b, out=L)
        L += np.matmul(self.I_M, dq, out=tmp)

    def ee_velocity(self, state: State) -> np.ndarray:
        """End-effector point velocity (world, m/s) at ``state``; eq. 5 plus the base's
        translation: ``v_ee = v_com + J_S w_b + J_M dq`` with ``v_com = P / M``."""
        P, _ = self.momentum(state)
        return P / self._M + self.J_S @ state.base_omega_world + self.J_M @ state.dq

    def zero_momentum_state(self, state: State) -> State:
        """Set ``state``'s base twist to the one zero momentum implies for its ``dq``."""
        self.compute(state)
        v, w = self.base_velocity(state.dq)
        state.base_vel_world[:] = v
        state.base_omega_world[:] = w
        return state


def _inertias(model: pin.Model) -> np.ndarray:
    """The model's body inertias as rows ``[mass, lever (3), inertia at the CoM (3x3)]``
    (exact copies), for the C++ model: it parses the same URDF, but the Python model's
    end-effector frame was added with ``addFrame``, which sums the frame's zero inertia into
    its joint's (a sum that rounds)."""
    rows = [[Y.mass, *Y.lever, *np.asarray(Y.inertia).ravel()] for Y in model.inertias]
    return np.ascontiguousarray(rows, dtype=np.float64)


def compute_numpy(ws: Workspace, state: State) -> None:
    """Reference implementation of :meth:`Workspace.compute` in numpy (notes E1-E4)."""
    robot = ws.robot
    model, data = ws.model, ws.data
    n = ws.n
    q = robot.pin_q(state)
    pin.computeJointJacobians(model, data, q)
    Ag = pin.computeCentroidalMap(model, data, q)
    R = data.oMi[1].rotation
    pin.updateFramePlacements(model, data)
    p_e = data.oMf[robot.ee_frame_id].translation.copy()
    J_ee = pin.getFrameJacobian(model, data, robot.ee_frame_id, pin.LOCAL_WORLD_ALIGNED)
    r_g = data.com[0].copy()
    M = robot.total_mass
    I_S = Ag[3:6, 3:6] @ R.T
    I_S = 0.5 * (I_S + I_S.T)
    I_M = Ag[3:6, 6:]
    J_Tw = Ag[0:3, 6:]
    J_Te = J_ee[0:3, 6:]
    J_M = J_Te - J_Tw / M
    d = p_e - r_g
    J_S = -np.array([[0.0, -d[2], d[1]], [d[2], 0.0, -d[0]], [-d[1], d[0], 0.0]])
    I_S_inv = np.linalg.inv(I_S)
    J_G = J_M - J_S @ I_S_inv @ I_M
    ws.I_S[:] = I_S
    ws.I_S_inv[:] = I_S_inv
    ws.I_M[:] = I_M
    ws.J_S[:] = J_S
    ws.J_M[:] = J_M
    ws.J_G[:] = J_G
    ws.p_ee_world[:] = p_e
    ws.r_com_world[:] = r_g
    ws.J_Tw[:] = J_Tw
    ws.A_vw[:] = Ag[0:3, 3:6] @ R.T
    assert ws.J_M.shape == (3, n)
