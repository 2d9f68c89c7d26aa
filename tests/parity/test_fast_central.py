"""The fast paths of the central controller's cycle equal the reference (numpy) path.

``CentralController.impl``: "arrays" (the readable numpy equations, the reference), "floats"
(the same arithmetic in Python floats: attitude ``*_f`` helpers, ``Trapezoid.s_sdot``,
``LinearPath.position_velocity_f``, ``*.attitude_omega_f``) and "native" (the kernels
``sa_central_refs`` / ``sa_central_post``). Everything that feeds the plant is equal bit for
bit; the end-effector error norm may differ in the last bit (numpy's dot). The log rows'
momentum columns (kernel ``sa_momentum_PL``) equal the numpy products to rounding.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from helpers.native import require

from spacearm.config.scenario import load_scenario
from spacearm.control import central
from spacearm.maths import attitude
from spacearm.maths.attitude import quat_integrate
from spacearm.maths.trajectory import HoldAttitude, LinearPath, SlerpAttitudePath, Trapezoid
from spacearm.native import kernels
from spacearm.runners import tasks
from spacearm.runners.dynamic import simulate_dynamic
from spacearm.runners.plan import build_controller
from spacearm.telemetry import schema

ROOT = Path(__file__).resolve().parents[2]
SCEN = ROOT / "scenarios"
CASES = ["paper-example1.toml", "paper-example2.toml", "paper-example3.toml",
         "closed-loop-example1.toml"]
IMPLS = ["floats"] + (["native"] if central._refs_fn is not None else [])
rng = np.random.default_rng(7)


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def test_float_helpers_equal_array_functions():
    for scale in (1.0, 1e-3, 1e-6, 1e-9, 0.0):
        for _ in range(50):
            a, b = _unit(rng.normal(size=4)), _unit(rng.normal(size=4))
            v = rng.normal(size=3) * scale
            assert attitude.quat_mul_f(*a, *b) == tuple(attitude.quat_mul(a, b).tolist())
            assert attitude.quat_exp_f(*v) == tuple(attitude.quat_exp(v).tolist())
            q = attitude.quat_exp(v)
            assert attitude.quat_log_f(*q) == tuple(attitude.quat_log(q).tolist())
            e, ang = attitude.attitude_error(a, b)
            assert attitude.attitude_error_f(*a, *b) == (*e.tolist(), ang)
            qd = attitude.quat_mul(q, b)  # a small error
            e, ang = attitude.attitude_error(qd, b)
            assert attitude.attitude_error_f(*qd, *b) == (*e.tolist(), ang)


def test_path_float_methods_equal_array_methods():
    prof = Trapezoid(10.0, 2.0)
    lin = LinearPath(rng.normal(size=3), rng.normal(size=3) * 0.1, prof)
    q0 = _unit(rng.normal(size=4))
    sl = SlerpAttitudePath(q0, attitude.quat_mul(attitude.quat_exp([0.1, -0.2, 0.05]), q0), prof)
    hold = HoldAttitude(q0)
    ts = [-1.0, 0.0, 1e-9, 0.5, 2.0, 2.0 + 1e-12, 5.0, 8.0, 8.0 + 1e-12, 9.99, 10.0, 11.0]
    ts += rng.uniform(-0.5, 10.5, 200).tolist()
    for t in ts:
        assert prof.s_sdot(t) == (prof.s(t), prof.sdot(t))
        p, v = lin.position_velocity_f(t)
        assert p == lin.position(t).tolist() and v == lin.velocity(t).tolist()
        for att in (sl, hold):
            q, w = att.attitude_omega_f(t)
            assert list(q) == att.attitude(t).tolist() and list(w) == att.omega(t).tolist()


def _kinematic_run(scen, impl: str, steps: int = 300, rate_limit: float | None = None):
    """The controller on a simple kinematic loop; the per-step outputs."""
    robot = scen.build_robot()
    ctrl = build_controller(scen, robot)
    if rate_limit is not None:
        ctrl.rate_limit = np.full(robot.n, rate_limit)
        ctrl._rate_limit_list = ctrl.rate_limit.tolist()
    ctrl.impl = impl
    state = scen.initial_state(robot)  # at rest, or the scenario's initial twist
    ctrl.reset(state)
    dt = scen.planner.dt_s
    out = []
    for k in range(steps):
        t = k * dt
        dq = ctrl.step(t, state).copy()
        out.append((dq, ctrl.v_b.copy(), ctrl.w_b.copy(), ctrl.head.copy(), ctrl.cmd_v.copy(),
                    ctrl.cmd_w.copy(), ctrl.ee_ref.copy(), ctrl.base_ref_q.copy(), ctrl.rate_scale,
                    ctrl.att_err_rad, ctrl.ee_err_m, ctrl.rate_limit_engaged_cycles))
        state.q[:] += dq * dt
        state.dq[:] = dq
        state.base_pos_world[:] += ctrl.v_b * dt
        state.base_quat_wxyz[:] = quat_integrate(state.base_quat_wxyz, ctrl.w_b, dt)
        state.base_vel_world[:] = ctrl.v_b
        state.base_omega_world[:] = ctrl.w_b
    return out


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("impl", IMPLS)
@pytest.mark.parametrize("rate_limit", [None, 0.005])
def test_controller_fast_paths_equal_reference(case, impl, rate_limit):
    scen = load_scenario(SCEN / case)
    ref = _kinematic_run(scen, "arrays", rate_limit=rate_limit)
    got = _kinematic_run(scen, impl, rate_limit=rate_limit)
    if rate_limit is not None:
        assert ref[-1][-1] > 0  # the limit engaged
    for a, b in zip(ref, got, strict=True):
        for x, y in zip(a[:8], b[:8], strict=True):
            assert np.array_equal(x, y)
        assert a[8] == b[8] and a[9] == b[9] and a[11] == b[11]
        assert math.isclose(a[10], b[10], rel_tol=4e-16, abs_tol=1e-300)


@pytest.mark.parametrize("impl", IMPLS)
@pytest.mark.parametrize("algorithm", ["tprns", "ctp", "rns"])
def test_controller_fast_paths_equal_reference_with_momentum(impl, algorithm):
    """From a residual tumble (issue 22): the momentum reaches the planners and the base twist
    of step 4 (``sa_central_post`` with ``P``, ``L``) in every implementation alike."""
    scen = load_scenario(SCEN / "offnominal-example1-tumble.toml",
                         overrides={"planner.algorithm": algorithm})
    assert not scen.task.at_rest
    ref = _kinematic_run(scen, "arrays")
    got = _kinematic_run(scen, impl)
    at_rest = _kinematic_run(load_scenario(SCEN / "paper-example1.toml",
                                           overrides={"planner.algorithm": algorithm}), impl)
    assert not np.array_equal(ref[-1][2], at_rest[-1][2])  # the momentum matters
    for a, b in zip(ref, got, strict=True):
        for x, y in zip(a[:8], b[:8], strict=True):
            assert np.array_equal(x, y)
        assert a[8] == b[8] and a[9] == b[9] and a[11] == b[11]
        assert math.isclose(a[10], b[10], rel_tol=4e-16, abs_tol=1e-300)


def test_c_path_used_and_falls_back():
    require(central._refs_fn is not None, "the C central cycle (sa_central_refs)")
    scen = load_scenario(SCEN / "paper-example2.toml")
    robot = scen.build_robot()
    ctrl = build_controller(scen, robot)
    state = robot.state()
    ctrl.reset(state)
    ctrl.step(0.5, state)
    assert ctrl._c_refs  # bound
    # a path of another profile object: the kernels do not apply, the Python path runs
    ctrl.ee_path = LinearPath(ctrl.ee_path.p0, ctrl.ee_path.displacement, Trapezoid(10.0, 2.0))
    assert not ctrl._bind_c()
    dq = ctrl.step(0.5, state).copy()
    ctrl.impl = "arrays"
    assert np.array_equal(ctrl.step(0.5, state), dq)


@pytest.mark.parametrize("case", ["paper-example2.toml", "closed-loop-example1.toml"])
def test_dynamic_run_equal_across_impls(case, monkeypatch):
    scen = load_scenario(SCEN / case)
    logs = {}
    for impl in ["arrays", *IMPLS]:
        init = central.CentralController.__init__

        def with_impl(self, *a, _init=init, _impl=impl, **k):
            _init(self, *a, **k)
            self.impl = _impl   # every controller the run builds

        monkeypatch.setattr(central.CentralController, "__init__", with_impl)
        rows = []
        orig = tasks.JointTask.assemble_row

        def grab(self, *a, _orig=orig, _rows=rows, **k):
            r = _orig(self, *a, **k)
            _rows.append(r.copy())
            return r

        monkeypatch.setattr(tasks.JointTask, "assemble_row", grab)
        res = simulate_dynamic(scen, None, use_native=False)  # the Python cycle of each impl
        # TP-RNS ends Example 2 with link 1 and link 3 in contact (issue 20): failed, and
        # run to its end like a missed task
        assert res.status in ("met", "missed") or (
            res.status == "failed" and "'link1' and 'link3' in contact" in res.reason), res.reason
        logs[impl] = np.array(rows)
    cols = schema.columns(scen.build_robot().n)
    i_ee = cols.index("ee_err_mm")
    ref = logs["arrays"]
    for impl in IMPLS:
        d = logs[impl]
        assert d.shape == ref.shape
        keep = [i for i in range(d.shape[1]) if i != i_ee]
        assert np.array_equal(d[:, keep], ref[:, keep])
        np.testing.assert_allclose(d[:, i_ee], ref[:, i_ee], rtol=1e-15, atol=0)


def test_row_momentum_kernel_equals_numpy(monkeypatch):
    require(tasks._sa_momentum_PL is not None, "the row momentum kernel (sa_momentum_PL)")
    scen = load_scenario(SCEN / "paper-example1.toml")
    n = scen.build_robot().n
    cols = schema.columns(n)
    i0 = cols.index("mom_P_x")
    out = {}
    for kern in (True, False):
        if not kern:
            monkeypatch.setattr(tasks, "_sa_momentum_PL", None)
        rows = []
        orig = tasks.JointTask.assemble_row

        def grab(self, *a, _orig=orig, _rows=rows, **k):
            r = _orig(self, *a, **k)
            _rows.append(r.copy())
            return r

        monkeypatch.setattr(tasks.JointTask, "assemble_row", grab)
        assert simulate_dynamic(scen, None, use_native=False).status in ("met", "missed")
        out[kern] = np.array(rows)
    a, b = out[True], out[False]
    keep = [i for i in range(a.shape[1]) if not i0 <= i < i0 + 6]
    assert np.array_equal(a[:, keep], b[:, keep])  # the plant is untouched
    # P, L: the same products summed in another order (both ~ 0: compare to the base
    # momentum term M |v_b|, the scale of what cancels)
    i_v = cols.index("base_vx")
    scale = scen.build_robot().total_mass * np.abs(b[:, i_v : i_v + 3]).max()
    assert scale > 0
    assert np.abs(a[:, i0 : i0 + 6] - b[:, i0 : i0 + 6]).max() <= 1e-12 * scale
    assert kernels.lib is not None
