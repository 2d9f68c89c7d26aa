"""Benchmark: one whole planning cycle (momentum quantities + TP-RNS/SVF step with residuals,
singular values and singularity flag) at the states of paper example 1.

States: example 1 (scenarios/paper-example1.toml) planned kinematically, the state and the
command (w_b, x_dot) of every log row recorded (1001 rows); the timed loops cycle through them
to >= 10,000 cycles.

* ours: ``planner.plan(ws, state, w_b, x_dot)``: with the C++ extension the momentum
  quantities (Pinocchio's C++ ``computeCentroidalMap`` + ``sa_momentum``) and the TP-RNS/SVF
  step (``sa_tprns_svf``) in one call (``_pinfast.Tprns.plan``), no Python per cycle; without
  it ``ws.compute(state); planner.step(...)`` (the kernels through ctypes);
* baseline, same run and states: a straightforward numpy implementation of the same equation:
  ``Workspace(robot, use_native=False).compute(state)``, then eq. 41 with one
  ``np.linalg.svd`` per SVF inverse, the residuals, and ``np.linalg.svd`` of ``J_M P`` (the
  SVDs of I_M and J_M reused for the diagnostics).

Medians of per-cycle ``time.perf_counter_ns``. Both must give the same dq (checked).
Last line: ``planner_step median_us=X baseline_median_us=Y speedup=Z``. ``--quick``: a few
cycles, only to show that it runs (no figure to quote).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from spacearm.config.scenario import load_scenario
from spacearm.maths.inverse import ENGAGE_TOL
from spacearm.model.momentum import Workspace
from spacearm.planners.base import classify
from spacearm.planners.tprns import TPRNS
from spacearm.runners.kinematic import run_kinematic
from spacearm.runners.plan import build_controller

ROOT = Path(__file__).resolve().parents[1]


def example1_states():
    """(robot, params, [(state, w_b, x_dot)]) along paper example 1."""
    scenario = load_scenario(ROOT / "scenarios" / "paper-example1.toml")
    robot = scenario.build_robot()
    ctrl = build_controller(scenario, robot)
    rows = []

    def on_row(t, st, c):
        rows.append((st.copy(), c.cmd_w.copy(), c.cmd_v.copy()))

    status, reason = run_kinematic(ctrl, robot.state(), scenario.planner.dt_s,
                                   scenario.task.total_s, on_row)
    assert status == "completed", reason
    return robot, scenario.planner.params(), rows


def svf_np(A, s0, nu):
    """SVF inverse (eq. 34, notes E13) from a fresh numpy SVD; also returns the SVD."""
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    q = s * s + nu * s + 2.0
    X = (Vt.T / (s + 2.0 * s0 / q)) @ U.T
    return X, s, Vt, bool(np.any(2.0 * s0 > ENGAGE_TOL * s * q))


def numpy_cycle(ws, state, w_b, x_dot, p, eye):
    """The baseline: numpy momentum + TP-RNS (eq. 41) with SVF + residuals + diagnostics."""
    ws.compute(state)
    I_S, I_M, J_S, J_M = ws.I_S, ws.I_M, ws.J_S, ws.J_M
    s0J = p.sigma0 if p.sigma0_J is None else p.sigma0_J
    X_I, sI, VtI, e1 = svf_np(I_M, p.sigma0, p.nu)
    X_J, sJ, _, e2 = svf_np(J_M, s0J, p.nu)
    L0 = x0 = np.zeros(3)
    b = L0 - I_S @ w_b
    x_C = x_dot - x0 - J_S @ w_b
    dq_ee = X_J @ x_C
    dq = X_I @ b + dq_ee - X_I @ (I_M @ dq_ee)
    R1 = I_S @ w_b - L0 + I_M @ dq
    R2 = x_dot - J_S @ w_b - J_M @ dq - x0
    r = int(np.sum(sI > 1e-12 * max(sI[0], 1e-300)))
    P = eye - VtI[:r].T @ VtI[:r]
    sJP = np.linalg.svd(J_M @ P, compute_uv=False)
    return dq, R1, R2, sI, sJ, sJP, classify(sI, sJ, sJP, p.rank_tol), e1 or e2


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cycles", type=int, default=11_011)
    ap.add_argument("--quick", action="store_true", help="a few cycles: check that it runs")
    args = ap.parse_args()
    if args.quick:
        args.cycles = 1001
    robot, params, rows = example1_states()
    print(f"example 1: {len(rows)} states, robot n={robot.n}, params {params}")
    ws = robot.workspace()
    planner = TPRNS(robot.n, params)
    assert planner.uses_native, "the TP-RNS kernel is not available"
    ws_np = Workspace(robot, use_native=False)
    eye = np.eye(robot.n)

    # same numbers (dq to 1e-10 of its size; R1, R2 to the size of their terms)
    worst = 0.0
    flags_equal = True
    fused = ws.pinfast is not None and planner._native.fused(ws) is not None
    print(f"ours: {'one C++ call (momentum + TP-RNS)' if fused else 'ws.compute + planner.step'}")
    for st, w_b, x_dot in rows:
        res = planner.plan(ws, st, w_b, x_dot)
        ref = numpy_cycle(ws_np, st, w_b, x_dot, params, eye)
        np.testing.assert_allclose(res.dq, ref[0], rtol=0, atol=1e-10 * np.abs(ref[0]).max())
        np.testing.assert_allclose(res.R2, ref[2], rtol=0, atol=1e-12)
        for got, want in zip((res.sv_I_M, res.sv_J_M, res.sv_J_M_P), ref[3:6], strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12 * want[0])
        flags_equal &= (res.singularity, res.inverse_engaged) == (ref[6], ref[7])
        scale = max(float(np.abs(ref[0]).max()), 1e-300)
        worst = max(worst, float(np.abs(res.dq - ref[0]).max()) / scale)
    print(f"check: dq max relative difference {worst:.2e}; flags equal: {flags_equal}")
    assert flags_equal

    clock = time.perf_counter_ns
    n_rows = len(rows)
    passes = -(-args.cycles // n_rows)
    ours = np.empty(passes * n_rows)
    base = np.empty(passes * n_rows)
    for _ in range(2):  # warm-up
        for st, w_b, x_dot in rows[:200]:
            planner.plan(ws, st, w_b, x_dot)
            numpy_cycle(ws_np, st, w_b, x_dot, params, eye)
    step, compute, plan, ref_cycle = planner.step, ws.compute, planner.plan, numpy_cycle
    k = 0
    for _ in range(passes):  # alternate passes so both see the same machine load
        i0 = k
        for st, w_b, x_dot in rows:
            t0 = clock()
            plan(ws, st, w_b, x_dot)
            ours[k] = clock() - t0
            k += 1
        k = i0
        for st, w_b, x_dot in rows:
            t0 = clock()
            ref_cycle(ws_np, st, w_b, x_dot, params, eye)
            base[k] = clock() - t0
            k += 1
    parts = np.empty((n_rows, 2))
    for i, (st, w_b, x_dot) in enumerate(rows):  # breakdown of ours (one pass)
        t0 = clock()
        compute(st)
        t1 = clock()
        step(ws, w_b, x_dot)
        parts[i] = (t1 - t0, clock() - t1)
    med = np.median(parts, axis=0) / 1e3
    print(f"ours in two calls, median us: ws.compute {med[0]:.2f}, planner.step {med[1]:.2f}")
    ours_us = float(np.median(ours)) / 1e3
    base_us = float(np.median(base)) / 1e3
    print(f"timed cycles: {len(ours)} each ({passes} passes over {n_rows} states)")
    print(f"ours     p10/median/p90 us: {np.percentile(ours, 10) / 1e3:.2f} / {ours_us:.2f}"
          f" / {np.percentile(ours, 90) / 1e3:.2f}")
    print(f"baseline p10/median/p90 us: {np.percentile(base, 10) / 1e3:.2f} / {base_us:.2f}"
          f" / {np.percentile(base, 90) / 1e3:.2f}")
    print(f"planner_step median_us={ours_us:.2f} baseline_median_us={base_us:.2f} "
          f"speedup={base_us / ours_us:.1f}")


if __name__ == "__main__":
    main()
