"""The global planner's problem written with casadi + IPOPT: an independent baseline.

What a user would write for the problem of docs/optimal.md (``algorithm = "optimal"``,
objective ``"smooth"``) without the project's solver: the same decision variables, the same
discrete kinematics, the same constraints, solved by IPOPT with casadi's exact derivatives.
``benchmarks/global_planner.py`` times it beside the project's solve; the tests
(tests/unit/test_casadi_model.py) check its model against the project's and its solution by
the project's own fine check.

* :class:`SymbolicModel`: the robot's kinematics and inertias as casadi SX expressions in the
  joint angles ``q`` (rad), built from the robot's Pinocchio model (``jointPlacements``, the
  joints' motion subspaces, ``inertias``: mass, lever, rotational inertia at the CoM): a tree of
  revolute or prismatic joints on a free-flyer base, the base at the identity pose (base axes =
  world axes; the ``pin`` 4.1 wheel has no ``pinocchio.casadi``). It gives ``I_S`` (3x3, kg
  m^2), ``I_M`` (3xn, kg m^2/rad; paper eq. 4, about the system CoM), the system CoM ``r_g``
  and the end-effector point ``p_ee`` (m), as in :class:`spacearm.model.momentum.Workspace`.
* :class:`CasadiPlanner`: the NLP. Variables: the path coefficients ``C`` (m x n, rad) of
  :class:`spacearm.planners.optimal.basis.PathBasis` (``q(s) = q0 + phi(s) C``, rest and zero
  acceleration at both ends; ``x = C.ravel()``, the project's order). The base attitude at zero
  momentum (``w_b = -I_S^-1 I_M dq``, eq. 6; ``dR/dt = R [w_b]x``, ``R`` world from base,
  world = base frame at t = 0) by the **4th-order Magnus** method with two Gauss points per
  interval on ``intervals`` (40) intervals, the project's scheme; the end-effector at ``T``
  ``p = r_g0 + R(T) d(q(T))``, ``r_g0`` the system CoM (fixed at zero momentum), ``d`` the
  CoM-to-end-effector vector (base axes). Equalities at ``T``: the attitude error's rotation
  vector ``vee(R(T) R_t^T - R_t R(T)^T) / 2`` (rad, ``sin`` of the angle times the axis:
  zero where ``log(R(T) R_t^T)`` is) and the end-effector error over ``L`` (the project's
  length scale). Inequalities (linear): the joint rates within ``rate_margin`` (0.995) of the
  limits and the joint angles within the limits less their kept margin, on the project's
  initial grid (``check_points`` = 9 points). Cost: ``int_0^1 |d^2q/ds^2|^2 ds`` (rad^2) - the
  project's cost **without** its small conditioning term (``singularity_weight`` 1e-3 times the
  mean ``-log det(G G^T)``), which casadi could differentiate only through an SVD-free
  ``log det`` of the symbolic ``G``: left out, the one difference of the two problems.

Variants (:meth:`CasadiPlanner.build`): ``"sx"`` (the NLP expanded into one SX graph:
casadi's SX virtual machine), ``"mx"`` (casadi's MX virtual machine over one function per
Magnus interval), ``"codegen"`` (that MX NLP's functions written as C by casadi, one
derivative direction per call so that the file stays compilable - 6.6 MB; with casadi's
default of 64 it is 29 MB, which gcc had not compiled after 8 minutes and 4.8 GB -, compiled
by gcc -O2 -march=native, loaded by IPOPT); all with the exact Hessian of the Lagrangian by
casadi's AD.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from spacearm.maths.attitude import quat_to_matrix
from spacearm.model.robot import SpaceRobot
from spacearm.planners.optimal import OptimalOptions
from spacearm.planners.optimal.basis import PathBasis

__all__ = ["SymbolicModel", "CasadiPlanner", "CasadiResult", "codegen_available"]

_G = math.sqrt(3.0) / 6.0  # Gauss points at 1/2 -+ sqrt(3)/6 of each interval


def _skew(v):
    return ca.vertcat(ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]),
                      ca.horzcat(-v[1], v[0], 0))


def _rot_axis(axis: np.ndarray, angle):
    """Rotation matrix about the unit ``axis`` by the symbolic ``angle`` (rad)."""
    K = ca.DM(np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]],
                        [-axis[1], axis[0], 0.0]]))
    return ca.DM.eye(3) + ca.sin(angle) * K + (1.0 - ca.cos(angle)) * (K @ K)


def so3_exp(v):
    """Rotation matrix of the symbolic rotation vector ``v`` (rad), smooth at ``v = 0``: the
    exact Rodrigues coefficients are evaluated at a safe point there and replaced by their
    series (an ``if_else`` whose other branch casadi masks, values and derivatives)."""
    th2 = ca.dot(v, v)
    small = th2 < 1e-6
    t2 = ca.if_else(small, 1.0, th2)
    th = ca.sqrt(t2)
    a = ca.if_else(small, 1.0 - th2 / 6.0 + th2 * th2 / 120.0 - th2**3 / 5040.0,
                   ca.sin(th) / th)
    b = ca.if_else(small, 0.5 - th2 / 24.0 + th2 * th2 / 720.0 - th2**3 / 40320.0,
                   (1.0 - ca.cos(th)) / t2)
    K = _skew(v)
    return ca.SX.eye(3) + a * K + b * (K @ K)


class SymbolicModel:
    """The momentum quantities of a free-floating robot as casadi SX expressions of ``q``
    (rad), the base at the identity pose (module doc). Attributes: ``q`` (the symbol, n),
    ``I_S`` (3x3), ``I_M`` (3xn), ``r_com`` (3), ``p_ee`` (3), ``d = p_ee - r_com`` (3), and
    :attr:`functions` ``model(q) -> (I_S, I_M, r_com, p_ee)``."""

    def __init__(self, robot: SpaceRobot) -> None:
        model = robot.model
        self.n = n = robot.n
        q = ca.SX.sym("q", n)
        qn = pin.neutral(model)
        R: dict[int, ca.SX] = {1: ca.SX.eye(3)}  # world from joint frame (base = identity)
        p: dict[int, ca.SX] = {1: ca.SX.zeros(3)}
        axes: dict[int, tuple[str, ca.SX, ca.SX]] = {}  # joint -> (kind, world axis, origin)
        if model.joints[1].shortname() != "JointModelFreeFlyer":
            raise ValueError("the root joint is not a free-flyer")
        for j in range(2, model.njoints):
            jm = model.joints[j]
            if jm.nq != 1 or jm.nv != 1:
                raise ValueError(f"joint {model.names[j]!r} ({jm.shortname()}): only revolute "
                                 "and prismatic joints")
            jd = jm.createData()
            jm.calc(jd, qn)
            S = np.asarray(jd.S, dtype=float).ravel()  # motion subspace (linear; angular)
            lin, ang = S[:3], S[3:]
            M = model.jointPlacements[j]
            par = model.parents[j]
            R0 = R[par] @ ca.DM(M.rotation)
            p0 = p[par] + R[par] @ ca.DM(M.translation)
            qi = q[model.idx_qs[j] - 7]
            if np.linalg.norm(lin) < 1e-15 and abs(np.linalg.norm(ang) - 1.0) < 1e-12:
                R[j], p[j] = R0 @ _rot_axis(ang, qi), p0
                axes[j] = ("R", R0 @ ca.DM(ang), p0)
            elif np.linalg.norm(ang) < 1e-15 and abs(np.linalg.norm(lin) - 1.0) < 1e-12:
                R[j], p[j] = R0, p0 + R0 @ ca.DM(lin) * qi
                axes[j] = ("P", R0 @ ca.DM(lin), p0)
            else:
                raise ValueError(f"joint {model.names[j]!r} ({jm.shortname()}): neither a "
                                 "revolute nor a prismatic axis")
        bodies = range(1, model.njoints)
        mass = {i: float(model.inertias[i].mass) for i in bodies}
        Mtot = sum(mass.values())
        r_i, I_i = {}, {}
        for i in bodies:
            Y = model.inertias[i]
            r_i[i] = p[i] + R[i] @ ca.DM(np.asarray(Y.lever, dtype=float))
            I_i[i] = R[i] @ ca.DM(np.asarray(Y.inertia, dtype=float)) @ R[i].T
        r_g = sum((mass[i] * r_i[i] for i in bodies), ca.SX.zeros(3)) / Mtot
        rho = {i: r_i[i] - r_g for i in bodies}
        I_S = ca.SX.zeros(3, 3)
        for i in bodies:
            K = _skew(rho[i])
            I_S += I_i[i] - mass[i] * (K @ K)
        cols = []
        for j in range(2, model.njoints):
            kind, z, o = axes[j]
            col = ca.SX.zeros(3)
            for i in bodies:
                if j not in model.supports[i]:
                    continue
                if kind == "R":  # J_R = z, J_T = z x (r_i - o)
                    col += I_i[i] @ z + mass[i] * ca.cross(rho[i], ca.cross(z, r_i[i] - o))
                else:  # J_R = 0, J_T = z
                    col += mass[i] * ca.cross(rho[i], z)
            cols.append(col)
        I_M = ca.horzcat(*cols)
        pj = robot.ee_parent_joint
        p_ee = p[pj] + R[pj] @ ca.DM(np.asarray(robot.ee_point_in_joint, dtype=float))
        self.q, self.I_S, self.I_M, self.r_com, self.p_ee = q, I_S, I_M, r_g, p_ee
        self.d = p_ee - r_g
        self.functions = ca.Function("model", [q], [I_S, I_M, r_g, p_ee],
                                     ["q"], ["I_S", "I_M", "r_com", "p_ee"])
        dq = ca.SX.sym("dq", n)
        #: base angular velocity at zero momentum (base axes, rad/s), paper eq. 6 with L0 = 0
        self.w_zero = ca.Function("w_zero", [q, dq], [-ca.solve(I_S, I_M @ dq)])
        #: the CoM-to-end-effector vector (base axes, m)
        self.d_fun = ca.Function("d", [q], [self.d])

    def evaluate(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """The quantities at the numeric ``q`` (rad)."""
        out = self.functions(q=np.asarray(q, dtype=float))
        return {k: np.array(v, dtype=float).squeeze() if k in ("r_com", "p_ee")
                else np.array(v, dtype=float) for k, v in out.items()}


@dataclass
class CasadiResult:
    """One IPOPT solve: ``C`` (m, n, rad), ``solve_s`` (wall time of the solve call alone),
    ``iterations``, IPOPT's ``status`` and ``success``, the cost (rad^2), ``hessian_s`` the
    time of the Hessian evaluations within the solve (IPOPT's statistics)."""

    C: np.ndarray
    solve_s: float
    iterations: int
    status: str
    success: bool
    cost: float
    hessian_s: float = 0.0


def codegen_available() -> bool:
    """A C compiler for the ``"codegen"`` variant."""
    return shutil.which("gcc") is not None or shutil.which("cc") is not None


class CasadiPlanner:
    """The NLP of the module doc for one task (``rate_limit`` per joint, rad/s; the other
    resolution from :class:`OptimalOptions`: ``shape_terms``, ``intervals``, ``check_points``,
    ``rate_margin``, ``joint_limit_margin_rad``). :meth:`build` makes the solver (timed apart:
    ``build_s``, ``compile_s``), :meth:`solve` solves from ``C0`` (default rest, ``C = 0``)."""

    def __init__(self, robot: SpaceRobot, q0, ee_displacement_m, attitude_target_wxyz,
                 duration_s: float, rate_limit, options: OptimalOptions | None = None
                 ) -> None:
        opt = options or OptimalOptions()
        t0 = time.perf_counter()
        self.robot, self.opt = robot, opt
        self.n = n = robot.n
        self.q0 = q0 = np.asarray(q0, dtype=float)
        self.T = T = float(duration_s)
        self.basis = basis = PathBasis(opt.shape_terms)
        self.m = m = basis.m
        self.model = sm = SymbolicModel(robot)
        self.N = int(opt.intervals)
        evaluated = sm.evaluate(q0)
        self.r_g0 = evaluated["r_com"]  # world = base frame at t = 0
        self.p0 = evaluated["p_ee"]
        self.p_target = self.p0 + np.asarray(ee_displacement_m, dtype=float)
        self.R_target = quat_to_matrix(np.asarray(attitude_target_wxyz, dtype=float))
        self.L = max(float(np.linalg.norm(self.p0 - self.r_g0)), 0.1)
        self.x = x = ca.MX.sym("x", m * n)
        C = ca.reshape(x, n, m).T  # C[k, j] = x[k n + j] (row-major, the project's order)
        H = basis.smoothness_hessian()
        self.cost = sum(ca.bilin(ca.DM(H), C[:, j], C[:, j]) for j in range(n))
        # linear inequalities on the project's initial grid
        grid = np.linspace(0.0, 1.0, opt.check_points)
        inner = grid[(grid > 0.0) & (grid < 1.0)]
        g: list = []
        lbg, ubg = [np.zeros(6)], [np.zeros(6)]
        vlim = np.asarray(rate_limit, dtype=float) * np.ones(n)
        vlim = np.where(vlim < 1e9, vlim, np.inf)
        if np.any(np.isfinite(vlim)):
            dq = ca.DM(basis.values(inner, 1) / T) @ C  # (points, n)
            g.append(ca.vec(dq.T))
            lim = np.tile(vlim * opt.rate_margin, len(inner))
            lbg.append(-lim)
            ubg.append(lim)
        lo = np.asarray(robot.lower_limits, dtype=float)
        up = np.asarray(robot.upper_limits, dtype=float)
        lo = np.where(np.abs(lo) < 1e9, lo, -np.inf)
        up = np.where(np.abs(up) < 1e9, up, np.inf)
        mg = opt.joint_limit_margin_rad
        lo_kept = np.minimum(lo + mg, np.maximum(q0, lo))
        up_kept = np.maximum(up - mg, np.minimum(q0, up))
        qg = ca.DM(basis.values(grid, 0)) @ C + ca.DM(np.tile(q0, (len(grid), 1)))
        g.append(ca.vec(qg.T))
        lbg.append(np.tile(lo_kept, len(grid)))
        ubg.append(np.tile(up_kept, len(grid)))
        self.g_linear = ca.vertcat(*g)
        self.lbg = np.concatenate(lbg)
        self.ubg = np.concatenate(ubg)
        R, p_T, e_att, e_ee = self._kinematics(64)
        self._final = ca.Function("final", [x], [R, p_T, e_att, e_ee])
        self.formulate_s = time.perf_counter() - t0
        self.solver = None
        self.build_s = self.compile_s = 0.0
        self._tmp: Path | None = None

    def _kinematics(self, max_num_dir: int):
        """The final attitude ``R(T)``, end-effector ``p(T)`` and the constrained errors as MX
        expressions of the variables: one Magnus interval is a casadi function of its start
        attitude, the coefficients and the basis rows at its Gauss points, the same for every
        interval (casadi differentiates it once; ``max_num_dir``: the derivative directions
        its derivative functions take at once, casadi's option)."""
        sm, basis, m, n, N, T = self.model, self.basis, self.m, self.n, self.N, self.T
        Cs = ca.SX.sym("C", m, n)
        Rs = ca.SX.sym("R", 3, 3)
        rows = [ca.SX.sym(f"b{i}", 1, m) for i in range(4)]  # B0, B1 at the two Gauss points
        h = T / N
        c_mag = math.sqrt(3.0) / 12.0 * h * h
        q0 = ca.DM(self.q0)
        w1 = sm.w_zero(q0 + (rows[0] @ Cs).T, (rows[1] @ Cs).T)
        w2 = sm.w_zero(q0 + (rows[2] @ Cs).T, (rows[3] @ Cs).T)
        step = ca.Function("magnus_step", [Rs, Cs, *rows],
                           [Rs @ so3_exp(0.5 * h * (w1 + w2) + c_mag * ca.cross(w1, w2))],
                           {"max_num_dir": max_num_dir})
        C = ca.reshape(self.x, n, m).T
        s1 = (np.arange(N) + 0.5 - _G) / N
        s2 = (np.arange(N) + 0.5 + _G) / N
        B0a, B0b = basis.values(s1, 0), basis.values(s2, 0)
        B1a, B1b = basis.values(s1, 1) / T, basis.values(s2, 1) / T
        R = ca.MX.eye(3)
        for k in range(N):
            R = step(R, C, B0a[k], B1a[k], B0b[k], B1b[k])
        qT = q0 + (ca.DM(basis.values([1.0], 0)) @ C).T
        E = R @ ca.DM(self.R_target.T)
        e_att = 0.5 * ca.vertcat(E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1])
        p_T = ca.DM(self.r_g0) + R @ sm.d_fun(qT)
        return R, p_T, e_att, p_T - ca.DM(self.p_target)

    def nlp(self, max_num_dir: int = 64) -> dict:
        """The NLP (casadi's ``{"x", "f", "g"}``; bounds :attr:`lbg`, :attr:`ubg`)."""
        _, _, e_att, e_ee = self._kinematics(max_num_dir)
        return {"x": self.x, "f": self.cost,
                "g": ca.vertcat(e_att, e_ee / self.L, self.g_linear)}

    def build(self, variant: str = "mx", *, print_level: int = 0) -> None:
        """Make the IPOPT solver: ``"sx"`` (the NLP expanded into one SX graph), ``"mx"``
        (casadi's MX virtual machine over the interval function) or ``"codegen"`` (the MX
        NLP's functions as C by casadi, compiled here; ``compile_s`` the compiler's time)."""
        opts = {"ipopt.print_level": print_level, "print_time": False,
                "ipopt.sb": "yes", "ipopt.hessian_approximation": "exact"}
        t0 = time.perf_counter()
        if variant in ("sx", "mx"):
            self.solver = ca.nlpsol("casadi_planner", "ipopt", self.nlp(),
                                    {**opts, "expand": variant == "sx"})
            self.build_s = time.perf_counter() - t0
            return
        if variant != "codegen":
            raise ValueError(f"unknown variant {variant!r}")
        # one derivative direction per call of the interval function: the generated C stays
        # small enough to compile (6.6 MB; 64 at once: 29 MB, beyond 8 min of gcc)
        gen = ca.nlpsol("casadi_planner", "ipopt", self.nlp(1), opts)
        self._tmp = Path(tempfile.mkdtemp(prefix="spacearm-casadi-"))
        src = "casadi_planner_nlp.c"
        here = os.getcwd()
        os.chdir(self._tmp)  # casadi writes the file into the working directory
        try:
            gen.generate_dependencies(src, {"with_header": False})
        finally:
            os.chdir(here)
        self.build_s = time.perf_counter() - t0
        so = self._tmp / "casadi_planner_nlp.so"
        cc = shutil.which("gcc") or shutil.which("cc") or "cc"
        t1 = time.perf_counter()
        # built and loaded on this machine: -march=native is safe (-O1: 45 s to compile, the
        # solve ~20 % slower)
        subprocess.run([cc, "-O2", "-march=native", "-fPIC", "-shared", str(self._tmp / src),
                        "-o", str(so)],
                       check=True, capture_output=True)
        self.compile_s = time.perf_counter() - t1
        t2 = time.perf_counter()
        self.solver = ca.nlpsol("casadi_planner_c", "ipopt", str(so), opts)
        self.build_s += time.perf_counter() - t2

    def close(self) -> None:
        """Remove the code-generated files."""
        self.solver = None
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def solve(self, C0: np.ndarray | None = None) -> CasadiResult:
        """IPOPT from ``C0`` (default rest: ``C = 0``); ``solve_s`` the solve call's wall
        time."""
        if self.solver is None:
            self.build()
        x0 = np.zeros(self.m * self.n) if C0 is None else np.asarray(C0, float).ravel()
        t0 = time.perf_counter()
        res = self.solver(x0=x0, lbg=self.lbg, ubg=self.ubg)
        elapsed = time.perf_counter() - t0
        st = self.solver.stats()
        return CasadiResult(C=np.array(res["x"], dtype=float).reshape(self.m, self.n),
                            solve_s=elapsed, iterations=int(st.get("iter_count", -1)),
                            status=str(st.get("return_status", "")),
                            success=bool(st.get("success", False)),
                            cost=float(res["f"]),
                            hessian_s=float(st.get("t_wall_nlp_hess_l", 0.0)))

    def final(self, C: np.ndarray) -> dict[str, np.ndarray]:
        """The discrete kinematics the NLP constrains, at a path ``C``: the base attitude
        ``R`` (world from base) and the end-effector ``p`` (world, m) at ``T``, and the
        constrained errors ``e_att`` (rad) and ``e_ee`` (m)."""
        out = self._final(np.asarray(C, dtype=float).ravel())
        R, p, ea, ee = (np.array(v, dtype=float) for v in out)
        return {"R": R, "p": p.ravel(), "e_att": ea.ravel(), "e_ee": ee.ravel()}

