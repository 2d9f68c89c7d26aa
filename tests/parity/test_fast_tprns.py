"""TP-RNS in one C call (``sa_tprns_svf``, planners/_fast_tprns.py) against the numpy path.

The reference is ``Planner.step`` of the same planner with the kernel path off
(``TPRNS.solve`` + ``Planner.diagnose``). Tolerance 1e-10, relative to the scale of each
quantity, i.e. to the size of the terms summed in it (what rounding can be relative to): for dq
``|X_I| |b| + |X_J| |x_C| + |X_I| |I_M| |X_J| |x_C|`` (componentwise; they cancel, e.g., for
n = 3 and w_b = 0, or with a large filtered gain near a singularity); for the
residuals ``|I_S w_b| + |L0| + |I_M| |dq|`` etc. (R1 of the SVF step is ~1e-9 of those terms,
so its own trailing digits are rounding noise in either path); ``s_max`` of I_M / J_M for the
singular values (absolute accuracy of any SVD; J_M P's are scaled by J_M's, plus the
conditioning of the exact projector near a singular I_M, ``eps s_1 / s_r``: see assert_close).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from helpers.robotgen import random_robot_urdf

from spacearm.maths.inverse import svf
from spacearm.model.momentum import Workspace
from spacearm.model.robot import SpaceRobot
from spacearm.native import svd as native_svd
from spacearm.planners import make_planner
from spacearm.planners import tprns as tprns_mod
from spacearm.planners.base import Planner, PlannerParams
from spacearm.planners.tprns import TPRNS
from spacearm.planners.tprns_native import AVAILABLE

NATIVE_REQUIRED = (AVAILABLE, "spacearm.native._kernels (sa_tprns_svf)")

TOL = 1e-10
FIELDS = ("dq", "R1", "R2", "sv_I_M", "sv_J_M", "sv_J_M_P")


def snapshot(res) -> dict:
    out = {f: getattr(res, f).copy() for f in FIELDS}
    out["singularity"] = res.singularity
    out["engaged"] = res.inverse_engaged
    return out


def reference(planner: TPRNS, ws, w_b, x_dot, L0=None, x0_dot=None) -> dict:
    """The numpy path of the same planner (solve + diagnose)."""
    return snapshot(Planner.step(planner, ws, w_b, x_dot, L0, x0_dot))


def dq_scale(ws, w_b, x_dot, L0, x0, params: PlannerParams) -> float:
    """Componentwise size of the three terms of eq. 41, ``|X_I| |b| + |X_J| |x_C| + ...``
    (what the rounding of the products is relative to)."""
    s0J = params.sigma0 if params.sigma0_J is None else params.sigma0_J
    X_I, _ = svf(np.asarray(ws.I_M, dtype=float), params.sigma0, params.nu)
    X_J, _ = svf(np.asarray(ws.J_M, dtype=float), s0J, params.nu)
    b = L0 - np.asarray(ws.I_S, dtype=float) @ w_b
    x_C = x_dot - x0 - np.asarray(ws.J_S, dtype=float) @ w_b
    aI, aJ, aM = np.abs(X_I), np.abs(X_J), np.abs(np.asarray(ws.I_M, dtype=float))
    t2 = aJ @ np.abs(x_C)
    return float((aI @ np.abs(b) + t2 + aI @ (aM @ t2)).max())


def assert_close(got: dict, ref: dict, ws, w_b, x_dot, L0=None, x0_dot=None, tol=TOL,
                 params: PlannerParams | None = None) -> None:
    nrm = np.linalg.norm
    params = params or PlannerParams()
    L0 = np.zeros(3) if L0 is None else np.asarray(L0)
    x0 = np.zeros(3) if x0_dot is None else np.asarray(x0_dot)
    w_b, x_dot = np.asarray(w_b), np.asarray(x_dot)
    dq = ref["dq"]
    dqs = max(np.abs(dq).max(), dq_scale(ws, w_b, x_dot, L0, x0, params))
    n = len(dq)
    scale = {
        "dq": dqs,
        "R1": nrm(ws.I_S, 2) * nrm(w_b) + nrm(L0) + nrm(ws.I_M, 2) * dqs * n,
        "R2": nrm(x_dot) + nrm(ws.J_S, 2) * nrm(w_b) + nrm(ws.J_M, 2) * dqs * n + nrm(x0),
        "sv_I_M": ref["sv_I_M"][0],
        "sv_J_M": ref["sv_J_M"][0],
        "sv_J_M_P": ref["sv_J_M"][0],
    }
    allow = {f: tol * max(scale[f], 1e-300) for f in FIELDS}
    # The exact projector uses the right singular vectors of I_M's r retained singular values;
    # for a wide I_M the last one is separated from the null space only by s_r, so it is
    # determined to ~eps s_1 / s_r by any backward-stable SVD (numpy's or the Jacobi kernel's).
    sI = ref["sv_I_M"]
    s_r = sI[sI > 1e-12 * max(sI[0], 1e-300)][-1]
    allow["sv_J_M_P"] += 100 * np.finfo(float).eps * scale["sv_J_M_P"] * sI[0] / s_r
    for f in FIELDS:
        err = np.abs(got[f] - ref[f]).max()
        assert err <= allow[f], (f, err, scale[f], got[f], ref[f])
    assert got["singularity"] == ref["singularity"]
    assert got["engaged"] == ref["engaged"]


def random_pose_state(robot: SpaceRobot, rng: np.random.Generator):
    s = robot.state(q=rng.uniform(-np.pi, np.pi, robot.n))
    s.base_pos_world[:] = rng.normal(size=3)
    qq = rng.normal(size=4)
    s.base_quat_wxyz[:] = qq / np.linalg.norm(qq)
    return s


def commands(rng: np.random.Generator):
    return 0.05 * rng.normal(size=3), 0.05 * rng.normal(size=3)


@pytest.fixture(scope="module")
def zhou():
    return SpaceRobot.builtin("zhou2017")


def check_robot(robot, seed: int, count: int, params=None, reactionless=False, momentum=False):
    rng = np.random.default_rng(seed)
    ws = robot.workspace()
    planner = TPRNS(robot.n, params, reactionless=reactionless)
    assert planner.uses_native
    seen = set()
    for _ in range(count):
        ws.compute(random_pose_state(robot, rng))
        w_b, x_dot = commands(rng)
        L0, x0 = (rng.normal(size=3), 0.01 * rng.normal(size=3)) if momentum else (None, None)
        got = snapshot(planner.step(ws, w_b, x_dot, L0, x0))
        ref = reference(planner, ws, np.zeros(3) if reactionless else w_b, x_dot, L0, x0)
        assert_close(got, ref, ws, np.zeros(3) if reactionless else w_b, x_dot, L0, x0,
                     params=planner.params)
        seen.add((got["singularity"], got["engaged"]))
    return seen


def test_zhou2017_random_states(zhou):
    check_robot(zhou, 1, 300)


def test_zhou2017_with_momentum_and_x0(zhou):
    check_robot(zhou, 2, 100, momentum=True)


def test_zhou2017_reactionless(zhou):
    check_robot(zhou, 3, 100, reactionless=True)
    check_robot(zhou, 4, 50, reactionless=True, momentum=True)


def test_engaged_filter(zhou):
    # a large sigma0 makes the filter engage at most states (and sigma0_J differ from sigma0_I)
    seen = check_robot(zhou, 5, 100, params=PlannerParams(sigma0=2.0, sigma0_J=0.01, nu=3.0))
    assert any(engaged for _, engaged in seen)


def test_rank_tol_flags(zhou):
    # a large rank_tol flags dynamic singularities at some states
    seen = check_robot(zhou, 6, 100, params=PlannerParams(rank_tol=0.1))
    assert {s for s, _ in seen} >= {0, 1}


@pytest.mark.parametrize("seed, n", [(s, n) for s, n in zip(range(10), (3, 4, 5, 6, 7, 8, 9,
                                                                      10, 12, 7), strict=True)])
def test_random_robots(seed, n):
    robot = SpaceRobot(random_robot_urdf(seed, n), ee_link="ee_link")
    check_robot(robot, 100 + seed, 40)
    check_robot(robot, 200 + seed, 20, reactionless=True, momentum=True)


# -------------------------------------------------------------------- hand-built workspaces


def with_singular_values(rng, s, n):
    U = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    V = np.linalg.qr(rng.standard_normal((n, 3)))[0]
    return (U * s) @ V.T


def fake_ws(rng, n, sI, sJ=None, J_M=None):
    I_S = rng.standard_normal((3, 3))
    I_S = I_S @ I_S.T + 3 * np.eye(3)
    J_S = rng.standard_normal((3, 3))
    J_S = J_S - J_S.T
    if J_M is None:
        J_M = with_singular_values(rng, sJ, n)
    return SimpleNamespace(I_S=I_S, I_M=with_singular_values(rng, sI, n), J_S=J_S, J_M=J_M)


@pytest.mark.parametrize("ratio", [1e-2, 1e-4, 1e-6, 1e-8, 1e-10, 1e-14, 1e-18])
@pytest.mark.parametrize("n", [3, 5, 7, 12])
def test_near_singular_I_M(ratio, n):
    rng = np.random.default_rng(int(-np.log10(ratio)) * 100 + n)
    planner = TPRNS(n)
    for _ in range(10):
        ws = fake_ws(rng, n, [30.0, 10.0 * rng.uniform(0.2, 1.0), 30.0 * ratio], sJ=[1.5, 1.0, 0.6])
        for w_b in (np.zeros(3), 0.05 * rng.normal(size=3)):
            x_dot = 0.05 * rng.normal(size=3)
            got = snapshot(planner.step(ws, w_b, x_dot))
            ref = reference(planner, ws, w_b, x_dot)
            assert_close(got, ref, ws, w_b, x_dot)
            if ratio <= 1e-4:
                assert got["singularity"] == 1  # dynamic (rank_tol 1e-3)
            if ratio <= 1e-6:  # s_3 = 3e-5: the SVF gain departs from 1/s
                assert got["engaged"]


def test_near_singular_J_M_and_algorithmic():
    rng = np.random.default_rng(7)
    n = 7
    planner = TPRNS(n)
    for _ in range(20):
        # J_M near rank 2: dynamic singularity
        ws = fake_ws(rng, n, [30.0, 10.0, 3.0], sJ=[1.0, 0.5, 1e-9])
        w_b, x_dot = commands(rng)
        got = snapshot(planner.step(ws, w_b, x_dot))
        assert_close(got, reference(planner, ws, w_b, x_dot), ws, w_b, x_dot)
        assert got["singularity"] == 1
        # J_M full rank but J_M P of rank 2: one row of J_M in the row space of I_M
        ws = fake_ws(rng, n, [30.0, 10.0, 3.0], sJ=[1.0, 0.5, 0.3])
        ws.J_M[2] = rng.normal(size=3) @ ws.I_M
        got = snapshot(planner.step(ws, w_b, x_dot))
        assert_close(got, reference(planner, ws, w_b, x_dot), ws, w_b, x_dot)
        assert got["singularity"] == 2


def test_rebinding_and_copies(zhou):
    rng = np.random.default_rng(11)
    planner = TPRNS(zhou.n)
    ws1, ws2 = zhou.workspace(), zhou.workspace()
    ws1.compute(random_pose_state(zhou, rng))
    ws2.compute(random_pose_state(zhou, rng))
    # a workspace-like object with Fortran-order / strided / list arrays is copied in
    odd = SimpleNamespace(I_S=np.asfortranarray(ws1.I_S), I_M=np.asfortranarray(ws1.I_M),
                          J_S=ws1.J_S.tolist(), J_M=np.hstack([ws1.J_M, ws1.J_M])[:, : zhou.n])
    for ws in (ws1, ws2, ws1, odd, ws2, odd):
        for L0 in (None, rng.normal(size=3), None):
            w_b, x_dot = commands(rng)
            got = snapshot(planner.step(ws, list(w_b), tuple(x_dot), L0))
            ref = reference(planner, ws1 if ws is odd else ws, w_b, x_dot, L0)
            assert_close(got, ref, ws1 if ws is odd else ws, w_b, x_dot, L0)
    # arrays replaced on the same object: re-bound
    ws3 = SimpleNamespace(I_S=ws1.I_S.copy(), I_M=ws1.I_M.copy(), J_S=ws1.J_S.copy(),
                          J_M=ws1.J_M.copy())
    w_b, x_dot = commands(rng)
    planner.step(ws3, w_b, x_dot)
    ws3.I_M = ws2.I_M.copy()
    ws3.J_M = ws2.J_M.copy()
    got = snapshot(planner.step(ws3, w_b, x_dot))
    assert_close(got, reference(planner, ws3, w_b, x_dot), ws3, w_b, x_dot)
    # reactionless and rank_tol switched after construction are honoured
    planner.reactionless = True
    got = snapshot(planner.step(ws3, w_b, x_dot))
    assert_close(got, reference(planner, ws3, np.zeros(3), x_dot), ws3, np.zeros(3), x_dot)
    planner.reactionless = False
    planner.params.rank_tol = 0.9
    got = snapshot(planner.step(ws3, w_b, x_dot))
    assert got["singularity"] == 1
    assert_close(got, reference(planner, ws3, w_b, x_dot), ws3, w_b, x_dot)


def test_wrong_shapes_take_numpy_path(zhou):
    planner = TPRNS(zhou.n)
    ws = SimpleNamespace(I_S=np.eye(3), I_M=np.ones((3, 6)), J_S=np.eye(3), J_M=np.ones((3, 6)))
    with pytest.raises(ValueError):
        planner.step(ws, np.zeros(3), np.zeros(3))


def test_non_finite_raises(zhou):
    rng = np.random.default_rng(12)
    planner = TPRNS(zhou.n)
    ws = zhou.workspace().compute(random_pose_state(zhou, rng))
    bad = SimpleNamespace(I_S=ws.I_S, I_M=ws.I_M.copy(), J_S=ws.J_S, J_M=ws.J_M)
    bad.I_M[1, 2] = np.nan
    for step in (planner.step, lambda *a: Planner.step(planner, *a)):
        with pytest.raises(np.linalg.LinAlgError):
            step(bad, np.zeros(3), np.zeros(3))


def test_selection(zhou):
    assert make_planner("tprns", zhou.n).uses_native
    assert not TPRNS(zhou.n, use_native=False).uses_native
    assert not TPRNS(zhou.n, PlannerParams(inverse="dls")).uses_native
    assert not TPRNS(2).uses_native
    with pytest.raises(RuntimeError):
        TPRNS(zhou.n, PlannerParams(inverse="pinv"), use_native=True)


# -------------------------------------------------------------------- kernels disabled


def test_forced_numpy_path_identical(zhou):
    """use_native=False is exactly Planner.step (TPRNS.solve + diagnose)."""
    rng = np.random.default_rng(13)
    ws = zhou.workspace()
    a = TPRNS(zhou.n, use_native=False)
    b = TPRNS(zhou.n, use_native=False)
    for _ in range(20):
        ws.compute(random_pose_state(zhou, rng))
        w_b, x_dot = commands(rng)
        got = snapshot(a.step(ws, w_b, x_dot))
        ref = reference(b, ws, w_b, x_dot)
        for f in FIELDS:
            np.testing.assert_array_equal(got[f], ref[f])
        assert (got["singularity"], got["engaged"]) == (ref["singularity"], ref["engaged"])


def test_all_numpy_matches_fast(zhou, monkeypatch):
    """No kernels at all (numpy SVDs, numpy momentum) against the fast path, same states."""
    rng = np.random.default_rng(14)
    states = [random_pose_state(zhou, rng) for _ in range(50)]
    cmds = [commands(rng) for _ in states]
    fast_ws, fast = zhou.workspace(), TPRNS(zhou.n)
    fast_out = [snapshot(fast.step(fast_ws.compute(s), *c)) for s, c in zip(states, cmds,
                                                                            strict=True)]
    monkeypatch.setattr(native_svd, "AVAILABLE", False)
    monkeypatch.setattr(tprns_mod.tprns_native, "AVAILABLE", False)
    slow_ws, slow = Workspace(zhou, use_native=False), TPRNS(zhou.n)
    assert not slow.uses_native and not slow.inv_I.uses_native
    for s, c, got in zip(states, cmds, fast_out, strict=True):
        ref = snapshot(slow.step(slow_ws.compute(s), *c))
        assert_close(got, ref, slow_ws, *c)


_CHILD = r"""
import json, sys
import numpy as np
from spacearm.model.robot import SpaceRobot
from spacearm.planners.tprns import TPRNS
from spacearm.model.momentum import Workspace
from spacearm.native import svd as native_svd
data = json.loads(sys.stdin.read())
robot = SpaceRobot.builtin("zhou2017")
ws, p = robot.workspace(), TPRNS(robot.n)
out = {"uses_native": p.uses_native, "svd": native_svd.AVAILABLE, "ws_native": ws.uses_native,
       "rows": []}
for x, w_b, x_dot in data:
    s = robot.state()
    s.x[:] = x
    r = p.step(ws.compute(s), np.array(w_b), np.array(x_dot))
    out["rows"].append({f: getattr(r, f).tolist() for f in FIELDS_}
                       | {"singularity": r.singularity, "engaged": r.inverse_engaged})
print(json.dumps(out))
""".replace("FIELDS_", repr(FIELDS))


def test_kernels_disabled_by_environment(zhou):
    """SPACEARM_NATIVE=off: the numpy path, same results."""
    rng = np.random.default_rng(15)
    states = [random_pose_state(zhou, rng) for _ in range(30)]
    cmds = [commands(rng) for _ in states]
    env = dict(os.environ, SPACEARM_NATIVE="off")
    payload = json.dumps([[s.x.tolist(), w.tolist(), v.tolist()] for s, (w, v) in
                          zip(states, cmds, strict=True)])
    proc = subprocess.run([sys.executable, "-c", _CHILD], input=payload, env=env,
                          capture_output=True, text=True, check=True, timeout=300)
    child = json.loads(proc.stdout)
    assert child["uses_native"] is False and child["svd"] is False
    assert child["ws_native"] is False
    ws, planner = zhou.workspace(), TPRNS(zhou.n)
    for s, c, row in zip(states, cmds, child["rows"], strict=True):
        got = snapshot(planner.step(ws.compute(s), *c))
        ref = {f: np.array(row[f]) for f in FIELDS}
        ref["singularity"], ref["engaged"] = row["singularity"], row["engaged"]
        assert_close(got, ref, ws, *c)


# ------------------------------------------- the C++ binding (native workspace) vs ctypes


def _bitwise(a: dict, b: dict) -> None:
    for f in FIELDS:
        assert np.array_equal(a[f], b[f]), f
    assert (a["singularity"], a["engaged"]) == (b["singularity"], b["engaged"])


@pytest.mark.parametrize("seed, n", [(0, 7), (1, 3), (2, 5), (3, 9), (4, 12)])
@pytest.mark.parametrize("reactionless", [False, True])
def test_fused_plan_equals_ctypes_step_bit_for_bit(seed, n, reactionless):
    """TPRNS.plan (momentum quantities and the step in one C++ call) and TPRNS.step on a
    native workspace (the kernel from C++) against ws.compute + the ctypes kernel call: the
    same kernel on the same inputs, so the same bits."""
    robot = SpaceRobot(random_robot_urdf(seed, n), ee_link="ee_link") if seed else \
        SpaceRobot.builtin("zhou2017")
    rng = np.random.default_rng(seed)
    ws_nat, ws_ker = Workspace(robot), Workspace(robot, use_native="kernels")
    assert ws_nat.pinfast is not None and ws_ker.pinfast is None
    p_nat = TPRNS(robot.n, reactionless=reactionless)
    p_ker = TPRNS(robot.n, reactionless=reactionless)
    assert p_nat._native.fused(ws_nat) is not None and p_ker._native.fused(ws_ker) is None
    for i in range(60):
        s = random_pose_state(robot, rng)
        w_b, x_dot = commands(rng)
        ws_ker.compute(s)
        ref = snapshot(p_ker.step(ws_ker, w_b, x_dot))
        got = snapshot(p_nat.plan(ws_nat, s, w_b, x_dot))
        _bitwise(got, ref)
        for name in ("I_S", "I_M", "J_S", "J_M", "J_G", "p_ee_world"):
            assert np.array_equal(getattr(ws_nat, name), getattr(ws_ker, name)), name
        L0, x0 = (rng.normal(size=3), 0.01 * rng.normal(size=3)) if i % 2 else (None, None)
        _bitwise(snapshot(p_nat.step(ws_nat, w_b, x_dot, L0, x0)),
                 snapshot(p_ker.step(ws_ker, w_b, x_dot, L0, x0)))


def test_fused_plan_reads_rank_tol_and_takes_lists(zhou):
    """rank_tol is read at every step (as Planner.diagnose does); vectors that are not float64
    arrays are converted."""
    ws = Workspace(zhou)
    planner = TPRNS(zhou.n)
    rng = np.random.default_rng(11)
    s = random_pose_state(zhou, rng)
    planner.params.rank_tol = 1e-3
    a = snapshot(planner.plan(ws, s, [0.01, 0.0, 0.0], [0.0, 0.01, 0.0]))
    planner.params.rank_tol = 0.99
    b = snapshot(planner.plan(ws, s, np.array([0.01, 0.0, 0.0]), np.array([0.0, 0.01, 0.0])))
    assert np.array_equal(a["dq"], b["dq"]) and a["singularity"] == 0 and b["singularity"] == 1


def test_fused_plan_non_finite_state_raises(zhou):
    ws = Workspace(zhou)
    planner = TPRNS(zhou.n)
    s = zhou.state()
    s.q[2] = np.nan
    with pytest.raises(np.linalg.LinAlgError):
        planner.plan(ws, s, np.zeros(3), np.zeros(3))


def test_plan_of_other_planners_is_compute_then_step(zhou):
    """Planner.plan, the reference of the fused call: ws.compute, then step."""
    rng = np.random.default_rng(5)
    for name in ("rns", "ej", "ctp", "tprns_swapped"):
        p1, p2 = make_planner(name, zhou.n), make_planner(name, zhou.n)
        ws1, ws2 = Workspace(zhou), Workspace(zhou)
        for _ in range(5):
            s = random_pose_state(zhou, rng)
            w_b, x_dot = commands(rng)
            ws2.compute(s)
            _bitwise(snapshot(p1.plan(ws1, s, w_b, x_dot)), snapshot(p2.step(ws2, w_b, x_dot)))
