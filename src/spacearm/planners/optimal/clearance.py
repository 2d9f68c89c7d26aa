"""Clearance constraints of a planned path (docs/optimal.md, "Clearance").

At each integration node ``t_k`` of the path the robot's pose is known: the joint angles
``q(t_k)``, the base attitude ``R(t_k)`` from the momentum-conserving integration and the base
position from the system CoM, ``r_b = r_g(t_k) - R c(q)`` (``c`` the CoM in base axes; ``r_g``
fixed at zero momentum, moving at ``P / M`` with a linear momentum, which no path changes).
There, every active pair of the :class:`~spacearm.model.collision.CollisionModel` must keep
:data:`PLAN_FACTOR` times its margin (times ``1 + buffer`` at the nodes, so that the fine
check between them holds it):

    g = min((d - m (1 + buffer)) / m_ref, CAP) >= 0

``d`` the signed distance (coal), ``m_ref`` the model's margin. Its gradient in the path
coefficients is the distance's change per joint angle and per rotation of the whole system
about its CoM (:meth:`~spacearm.model.collision.CollisionWorkspace.rows`, from the witness
points, the normal and Pinocchio's frame Jacobians) composed with the path's basis and the
attitude's sensitivities ``dphi(t_k)`` of :mod:`.zero_momentum`: an obstacle fixed in the world
moves relative to the base as the base turns. Far from its margin (the bounding capsules
farther than ``CAP`` margins) a pair costs no distance computation and no derivative.

Pairs against obstacles are active from the start; the robot's own pairs become active when
the fine check finds them within ``(1 + ACTIVATE)`` margins (they usually stay far: a path
that keeps them so pays nothing for them).
"""

from __future__ import annotations

import numpy as np

from .pointwise import ACTIVATE, CAP

__all__ = ["PLAN_FACTOR", "PathClearance"]

#: the plan keeps this times each pair's margin, the runs check the margin itself: the rest is
#: the execution's budget (its tracking error), as the solve's tolerances are tighter than the
#: task's acceptance (a 45 deg slew planned to the margin itself came 1e-5 mm closer in
#: ``simulate --dynamic`` and was not ``met``)
PLAN_FACTOR = 1.1


class PathClearance:
    """The clearance of the paths of one :class:`~.solve.OptimalProblem` (module doc)."""

    def __init__(self, problem, collision) -> None:
        self.pr = problem
        self.cm = collision
        self.ws = collision.workspace()
        #: the plan's margins: the model's (the runs' check) times PLAN_FACTOR
        self.margins = np.asarray(collision.margins, dtype=float) * PLAN_FACTOR
        self.m_ref = float(collision.margin_m) if collision.margin_m > 0 else 1e-3
        obstacles = {o.name for o in collision.obstacles}
        start = np.array([p.start_m for p in collision.pairs])
        #: how near its margin a pair comes before it is imposed (m): ACTIVATE margins, or,
        #: for a pair that starts inside the margin (its margin half its start distance),
        #: half its margin
        self.activation = np.where(start < collision.margin_m, 0.5, ACTIVATE) * self.margins
        self.active = np.array([p.name_a in obstacles or p.name_b in obstacles
                                for p in collision.pairs], dtype=bool)
        if len(start):
            self.active |= start - self.margins < self.activation
        self.buffer = float(problem.opt.clearance_buffer)
        self.cap = CAP
        self.labels = [p.label for p in collision.pairs]
        #: normalised times checked beyond the integration nodes (where a pair broke its
        #: margin between them)
        self.extra_s = np.zeros(0)

    def _set(self, q: np.ndarray, R: np.ndarray, s: float, T: float | None = None) -> None:
        """The robot at joint angles ``q`` with base attitude ``R`` and the CoM where it is at
        ``s`` (``r_g0`` at zero momentum)."""
        self.ws.set_zero_momentum(q, R, self.pr.r_g(s, T))

    def _bounds(self, qs: np.ndarray, R: np.ndarray, which: np.ndarray | None, s: np.ndarray,
                T: float | None = None) -> np.ndarray:
        """The pairs' capsule lower bounds at the path points ``s`` (points x pairs)."""
        A, B = [], []
        for k in range(len(qs)):
            self._set(qs[k], R[k], s[k], T)
            a, b = self.ws.capsules()
            A.append(a)
            B.append(b)
        return self.ws.bounds(np.array(A), np.array(B), which)

    def _points(self, ev) -> tuple[np.ndarray, list, list]:
        """The constraint points (nodes 1..N and the extra ones) with the base attitude and
        its sensitivity there: at a node the integration's, between nodes interpolated
        (geodesically for the attitude, linearly for the sensitivity: first order, and
        exact for the robot's own pairs and base obstacles, which do not depend on it)."""
        from .zero_momentum import so3_exp, so3_log

        zm = self.pr.zm
        N = zm.N
        s = np.concatenate([zm.s_nodes[1:], self.extra_s])
        R, dphi = list(ev.R[1:]), list(ev.dphi[1:])
        for v in self.extra_s:
            k = min(int(v * N), N - 1)
            u = v * N - k
            R.append(ev.R[k] @ so3_exp(u * so3_log(ev.R[k].T @ ev.R[k + 1])))
            dphi.append((1.0 - u) * ev.dphi[k] + u * ev.dphi[k + 1])
        return s, R, dphi

    def constraints(self, C: np.ndarray, ev) -> tuple[np.ndarray, np.ndarray]:
        """``g`` (points x active pairs) and its Jacobian in ``C`` (module doc)."""
        pr = self.pr
        act = np.flatnonzero(self.active)
        s, Rn, dphi = self._points(ev)
        qs = pr.zm.joint_path(C, s)
        na = len(act)
        g = np.full(na * len(s), self.cap)
        G = np.zeros((len(g), pr.nx))
        m_node = self.margins[act] * (1.0 + self.buffer)
        cutoff = m_node + self.cap * self.m_ref
        lb = self._bounds(qs, Rn, act, s)
        close = lb < cutoff
        B = None
        ws = self.ws
        for k in np.flatnonzero(close.any(axis=1)):
            self._set(qs[k], Rn[k], s[k])
            idx = np.flatnonzero(close[k])
            d = ws.exact(act[idx])[0]
            val = np.minimum((d - m_node[idx]) / self.m_ref, self.cap)
            g[k * na + idx] = val
            need = idx[val < self.cap]
            if not len(need):
                continue
            if B is None:
                B = pr.basis.values(s)
            rq, rphi = ws.rows(act[need])
            for i, row in enumerate(need):
                G[k * na + row] = (np.kron(B[k], rq[i]) + rphi[i] @ dphi[k]) / self.m_ref
        return g, G

    def check(self, C: np.ndarray, s: np.ndarray, R: np.ndarray, T: float) -> dict:
        """On the fine grid ``s`` with attitudes ``R``: per pair its least ``d - margin``
        (``near``), and the worst pair (by ``1 + (margin - d) / margin``) with its distance,
        time and margin; ``clear_d``, ``clear_pair``, ``clear_t``: the closest pair (the
        smallest distance, m; among the pairs within their activation distance and any
        nearer than the closest found)."""
        pr = self.pr
        qs = pr.zm.joint_path(C, s)
        P = len(self.margins)
        near = np.full(P, np.inf)
        near_t = np.zeros(P)
        near_s = np.zeros(P)
        near_d = np.full(P, np.inf)
        out: dict = {"clear_near": near, "clear_near_s": near_s}
        if not P:
            return out
        lb = self._bounds(qs, R, None, s, T)
        cutoff = self.margins + self.activation
        # the closest pair overall: at least the smallest bound's pair, exactly
        best = np.inf
        ws = self.ws
        order = np.argsort(np.min(lb - cutoff, axis=1))  # the nearest points first
        for k in order:
            idx = np.flatnonzero((lb[k] < cutoff) | (lb[k] < best))
            if not len(idx):
                continue
            self._set(qs[k], R[k], s[k], T)
            d = ws.exact(idx, witness=False)[0]
            best = min(best, float(np.min(d)))
            diff = d - self.margins[idx]
            better = diff < near[idx]
            near[idx[better]] = diff[better]
            near_t[idx[better]] = pr.t0 + s[k] * T  # on the run's clock
            near_s[idx[better]] = s[k]
            near_d[idx[better]] = d[better]
        with np.errstate(over="ignore", invalid="ignore"):
            viol = np.where(np.isfinite(near_d),
                            1.0 + (self.margins - near_d) / self.margins, 0.0)
        w = int(np.argmax(viol))
        out["clear_viol"] = float(max(viol[w], 0.0))
        out["clear_pair_label"] = self.labels[w]
        out["clear_pair_d"] = float(near_d[w])
        out["clear_pair_t"] = float(near_t[w])
        out["clear_pair_margin"] = float(self.margins[w])
        c = int(np.argmin(near_d))
        if np.isfinite(near_d[c]):
            out["clear_d"] = float(near_d[c])
            out["clear_pair"] = self.labels[c]
            out["clear_t"] = float(near_t[c])
        return out

    def refine(self, chk: dict) -> tuple[bool, bool, bool]:
        """After a round: activate the pairs the check found within their activation
        distance; widen the nodes' buffer when an active pair broke its margin between them.
        Returns (pairs added, one of them in contact, buffer widened)."""
        near = chk.get("clear_near")
        if near is None:
            return False, False, False
        close = near < self.activation
        new = close & ~self.active
        self.active |= close
        contact = bool(np.any(new & (near + self.margins <= 0.0)))
        broke = (near < 0.0) & self.active & ~new
        if broke.any():  # impose it there too, and keep more at the nodes
            at = chk["clear_near_s"][broke]
            known = np.concatenate([self.pr.zm.s_nodes, self.extra_s])
            add = [v for v in at if np.min(np.abs(known - v)) > 1e-9]
            self.extra_s = np.union1d(self.extra_s, add)
            self.buffer = 2.0 * self.buffer + 0.01
        return bool(new.any()), contact, bool(broke.any())
