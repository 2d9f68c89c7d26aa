"""Warm start and continuation of the global planner (docs/optimal.md, "Warm start and
continuation").

A solve starts from rest at ``q0`` or from a given path (a previous solve's coefficients,
``--warm-start RUN.json``). When the direct solve does not find an acceptable path, the
planner continues:

1. **in the slew angle**: the task scaled to ``alpha = 1/k, 2/k, ..., 1`` of its attitude
   rotation (about the same axis) and of its end-effector displacement, ``k`` one step per
   15 deg of rotation (at least 2), each solved from the previous step's path, whose
   conditioning points and clearance pairs it keeps;
2. **in the duration** (objectives other than ``"time"``): the task solved in ``2 T`` (where
   the rate and torque limits are far), then in ``1.5 T``, ``1.25 T`` and ``T``, each from the
   previous path (the path's geometry does not depend on ``T``: only its rates and torques do).

The answer is the best of the direct solve and the continuations' last steps by the
acceptance measure; each is a solve of its own with the same budget per solve (iterations and
rounds: deterministic).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from spacearm.maths.attitude import matrix_to_quat, quat_to_matrix

from .solve import OptimalProblem, OptimalSolution, _violation, solve_optimal
from .zero_momentum import so3_exp, so3_log

__all__ = ["STEP_DEG", "DURATION_FACTORS", "adapt_coefficients", "solve_continued"]

#: one continuation step per this much of the slew (deg)
STEP_DEG = 15.0
#: the durations of the continuation in T, as multiples of the task's
DURATION_FACTORS = (2.0, 1.5, 1.25, 1.0)

Make = Callable[[float, float], OptimalProblem]


def adapt_coefficients(C: np.ndarray, m: int, n: int) -> np.ndarray:
    """A warm start's coefficients ``C`` ((1 + K') x n) for a basis of ``m = 1 + K`` rows:
    the shape terms beyond ``K`` dropped, missing ones zero (the same joints: ``n``)."""
    C = np.asarray(C, dtype=float)
    if C.ndim != 2 or C.shape[1] != n:
        raise ValueError(f"expected coefficients for {n} joints, got shape {C.shape}")
    out = np.zeros((m, n))
    k = min(m, C.shape[0])
    out[:k] = C[:k]
    return out


def scaled_target(R_target: np.ndarray, alpha: float) -> np.ndarray:
    """The attitude ``alpha`` of the way to ``R_target`` about its own axis (quaternion)."""
    return matrix_to_quat(so3_exp(alpha * so3_log(R_target)))


def _key(pr: OptimalProblem, sol: OptimalSolution) -> tuple[bool, float]:
    viol = _violation(pr, sol.check) if sol.check else math.inf
    return (viol > 1.0, viol if viol > 1.0 else pr.cost(pr.pack(sol.C, sol.duration_s)))


def _carry(src: OptimalProblem, dst: OptimalProblem) -> None:
    """What ``src``'s rounds found near the path (conditioning points, clearance pairs)."""
    dst.cond_s = np.union1d(dst.cond_s, src.cond_s)
    if src.clear is not None and dst.clear is not None:
        dst.clear.active |= src.clear.active
    dst.invalidate()


def solve_continued(make: Make, T: float, C0: np.ndarray | None = None,
                    T0: float | None = None, *,
                    progress: Callable[[str], None] | None = None
                    ) -> tuple[OptimalProblem, OptimalSolution]:
    """Solve the task ``make(1.0, T)`` from ``C0`` (module doc); ``make(alpha, T)`` builds the
    problem of ``alpha`` of the task in duration ``T``. Returns the chosen problem and its
    solution, with the continuation recorded in ``solution.extra["continuation"]``."""
    import time

    pr = make(1.0, T)
    limit = pr.opt.time_limit_s
    deadline = time.perf_counter() + limit if limit > 0 else None
    sol = solve_optimal(pr, C0, T0=T0, progress=progress, deadline=deadline)
    totals = {"iterations": sol.iterations, "rounds": sol.rounds,
              "integrations": sol.integrations, "time": sol.solve_time_s}
    record: dict = {"direct": "met" if sol.success else sol.reason, "used": "direct"}
    best = (_key(pr, sol), pr, sol, "direct")
    if sol.success or not pr.opt.continuation or sol.stopped_by == "time limit":
        sol.extra["continuation"] = record
        return pr, sol

    def count(s: OptimalSolution) -> None:
        for k in ("iterations", "rounds", "integrations"):
            totals[k] += getattr(s, k)
        totals["time"] += s.solve_time_s

    def add(p: OptimalProblem, s: OptimalSolution, label: str) -> None:
        nonlocal best
        count(s)
        key = _key(p, s)
        if key < best[0]:
            best = (key, p, s, label)

    # 1. in the slew angle
    angle = float(np.linalg.norm(so3_log(quat_to_matrix(pr.target_wxyz))))
    k = max(2, int(math.ceil(math.degrees(angle) / STEP_DEG)))
    C, prev, Tc = C0, None, T0
    steps = []
    for i in range(1, k + 1):
        alpha = i / k
        p = make(alpha, T)
        if prev is not None:
            _carry(prev, p)
        stage = (f"slew-angle continuation {i}/{k} ({math.degrees(alpha * angle):.3g} deg): ")
        s = solve_optimal(p, C, T0=Tc, progress=progress, stage=stage, deadline=deadline)
        steps.append({"fraction": alpha, "met": s.success})
        if i < k:
            count(s)
        else:
            add(p, s, "slew angle")
        C, prev, Tc = s.C, p, s.duration_s
    record["slew_angle"] = steps
    # 2. in the duration, where the rate or torque limits bind
    chk = best[2].check
    binds = (chk.get("rate_ratio", 0.0) >= 0.99 * pr.opt.rate_margin
             or chk.get("torque_ratio", 0.0) >= 0.99)
    if not best[2].success and not pr.free_T and binds:
        C, prev = best[2].C, best[1]
        steps = []
        for f in DURATION_FACTORS:
            p = make(1.0, f * T)
            _carry(prev, p)
            stage = f"duration continuation ({f:g} T = {f * T:.4g} s): "
            s = solve_optimal(p, C, progress=progress, stage=stage, deadline=deadline)
            steps.append({"duration_s": f * T, "met": s.success})
            if f != 1.0:
                count(s)
            else:
                add(p, s, "duration")
            C, prev = s.C, p
        record["duration"] = steps
    _, pr_b, sol_b, record["used"] = best
    sol_b.iterations = totals["iterations"]
    sol_b.rounds = totals["rounds"]
    sol_b.integrations = totals["integrations"]
    sol_b.solve_time_s = totals["time"]
    tried = ", ".join(k.replace("_", " ") for k in ("slew_angle", "duration") if k in record)
    if sol_b is not sol:
        sol_b.reason = ("" if sol_b.success else
                        sol_b.reason + f" (direct solve: {record['direct']})")
    elif not sol_b.success:
        sol_b.reason += f" (continuation in the {tried} did not do better)"
    sol_b.extra["continuation"] = record
    return pr_b, sol_b
