"""The fast offline loops equal the per-tick Python loop bit for bit: logs, summaries, blow-up
tick and reason. Three paths of ``simulate_dynamic``:

* ``native`` (the default): the C++ twins of the three tasks and the C++ loop over the ticks
  (``Loop.run``, runners/tasks_native.py), a planner without a C++ twin called back;
* ``fused``: ``use_native=False``, the ticks between two control cycles in one C++ call
  (``Engine.run_ticks``), each cycle's tick through the Python tasks;
* ``tick``: ``use_native=False, fused=False``, every tick through the Python tasks (the reference).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers.robotgen import random_robot_urdf

from spacearm.config.scenario import load_scenario
from spacearm.plant import dynamics_native
from spacearm.runners import dynamic, tasks_native
from spacearm.runners.dynamic import simulate_dynamic
from spacearm.telemetry.runlog import read_run_log

ROOT = Path(__file__).resolve().parents[2]
EX1 = ROOT / "scenarios" / "paper-example1.toml"

NATIVE_REQUIRED = (dynamics_native.AVAILABLE and tasks_native.AVAILABLE,
                   "spacearm.native._pinfast (Engine, Central, Joint, Loop)")


PATHS = {"native": {}, "fused": {"use_native": False},
         "tick": {"use_native": False, "fused": False}}


def _both(scen, tmp_path: Path, **kw):
    """The three paths' (result, log); out[True] is the native one, out[False] the reference."""
    out = {}
    used = []
    orig = dynamic.TaskSet.start

    def start(self, state0):
        r = orig(self, state0)
        used.append(self.native_loop)
        return r

    dynamic.TaskSet.start = start
    try:
        for name, opts in PATHS.items():
            p = tmp_path / f"{name}.csv"
            r = simulate_dynamic(scen, p, **opts, **kw)
            out[name] = (r, read_run_log(p))
    finally:
        dynamic.TaskSet.start = orig
    out["native_loop_used"] = used[0]
    assert used[1:] == [False, False]
    out[True], out[False] = out["native"], out["tick"]
    return out


def _assert_same(out) -> None:
    rb, lb = out["tick"]
    for name in ("native", "fused"):
        ra, la = out[name]
        assert (ra.status, ra.reason, ra.rows) == (rb.status, rb.reason, rb.rows), name
        assert ra.summary == rb.summary, name
        assert la.columns == lb.columns
        assert la.data.shape == lb.data.shape, name
        assert np.array_equal(la.data, lb.data), name  # bit for bit
    if tasks_native.AVAILABLE:
        assert out["native_loop_used"], "the C++ loop did not bind"


def _short_ex1(tmp_path: Path, duration: float, extra: str = "") -> Path:
    text = EX1.read_text().replace("duration_s = 10.0", f"duration_s = {duration}")
    text = text.replace("ramp_s = 2.0", f"ramp_s = {duration / 4}")
    p = tmp_path / "ex1.toml"
    p.write_text(text + extra)
    return p


def _random_scenario(tmp_path: Path, seed: int, extra: str = "") -> Path:
    urdf = tmp_path / f"random{seed}.urdf"
    urdf.write_text(random_robot_urdf(seed, 5))
    p = tmp_path / f"random{seed}.toml"
    p.write_text(f"""
[robot]
urdf = "{urdf}"

[task]
duration_s = 0.6
ramp_s = 0.15
ee_displacement_mm = [10.0, -5.0, 8.0]
base_attitude_deg = [0.5, -0.5, 0.2]

[planner]
algorithm = "tprns"
dt_s = 0.01

[simulation]
base_force_N = [0.5, -0.2, 0.1]
base_torque_Nm = [0.0, 0.05, 0.0]
{extra}
""")
    return p


def test_example1_fused_equals_per_tick(tmp_path):
    out = _both(load_scenario(EX1), tmp_path)
    _assert_same(out)
    assert out[True][0].status in ("met", "missed") and out[True][0].rows == 1001


def test_example1_log_every_step_fused_equals_per_tick(tmp_path):
    out = _both(load_scenario(_short_ex1(tmp_path, 1.0)), tmp_path, log_every_step=True)
    _assert_same(out)
    assert out[True][0].rows == 1001


@pytest.mark.parametrize("seed", [3, 11])
@pytest.mark.parametrize("every", [False, True])
def test_random_robot_fused_equals_per_tick(tmp_path, seed, every):
    out = _both(load_scenario(_random_scenario(tmp_path, seed)), tmp_path, log_every_step=every)
    _assert_same(out)
    assert out[True][0].rows == (601 if every else 61)


def test_uneven_end_and_substeps(tmp_path):
    """A run that ends between control cycles, with 2 dynamics sub-steps per servo tick."""
    p = _short_ex1(tmp_path, 0.255, "\n[simulation]\ndynamics_dt_s = 0.0005\n")
    out = _both(load_scenario(p), tmp_path)
    _assert_same(out)
    # Example 1 squeezed into 0.255 s: the servo overshoots the rate limit the planner rides
    # from the first cycles by 13 %: the same verdict on both paths
    assert out[True][0].status == "failed"
    assert "beyond its URDF velocity limit" in out[True][0].reason


@pytest.mark.parametrize("bound", [0.05, 0.2])
def test_blow_up_stops_at_the_same_tick(tmp_path, bound):
    p = _short_ex1(tmp_path, 4.0, f"\n[simulation]\nmax_joint_rate_rad_s = {bound}\n")
    out = _both(load_scenario(p), tmp_path)
    _assert_same(out)
    r = out[True][0]
    assert r.status == "failed" and "dynamics task: joint " in r.reason
    assert "beyond the bound" in r.reason
    assert 1 < r.rows < 401


def test_random_robot_blow_up_same_tick(tmp_path):
    p = _random_scenario(tmp_path, 5, "max_joint_rate_rad_s = 0.01\n")
    for every in (False, True):
        out = _both(load_scenario(p), tmp_path, log_every_step=every)
        _assert_same(out)
        assert out[True][0].status == "failed"


def _variant(tmp_path: Path, base: str, name: str, replace: dict[str, str], extra: str = ""
             ) -> Path:
    text = (ROOT / "scenarios" / base).read_text()
    for a, b in replace.items():
        assert a in text, a
        text = text.replace(a, b)
    p = tmp_path / name
    p.write_text(text + extra)
    return p


SHORT = {"duration_s = 10.0": "duration_s = 1.5", "ramp_s = 2.0": "ramp_s = 0.4"}


@pytest.mark.parametrize("algorithm", ["tprns", "ctp", "rns", "ej", "tprns_swapped"])
def test_every_planner_native_equals_reference(tmp_path, algorithm):
    """TP-RNS runs in C++; the other planners are called back from the C++ cycle."""
    p = _variant(tmp_path, "paper-example2.toml", "ex2.toml", SHORT)
    scen = load_scenario(p, overrides={"planner.algorithm": algorithm})
    _assert_same(_both(scen, tmp_path))


@pytest.mark.parametrize("algorithm", ["tprns", "rns"])
def test_collision_push_native_equals_reference(tmp_path, algorithm):
    """Step 2c (issue 20, ``planner.collision_avoidance``) inside the C++ cycle: the planner
    (TP-RNS's C++ twin too) is then called back with the push. A margin of 0.3 m puts pairs
    within twice it from the start, so the push acts (the log differs from a run without)."""
    p = _variant(tmp_path, "paper-example2.toml", "ex2.toml", SHORT)
    ov = {"planner.algorithm": algorithm, "planner.collision_margin_mm": 300.0}
    out = _both(load_scenario(p, overrides={**ov, "planner.collision_avoidance": 2.0}), tmp_path)
    _assert_same(out)
    off = simulate_dynamic(load_scenario(p, overrides=ov), tmp_path / "off.csv", use_native=False)
    assert not np.array_equal(read_run_log(tmp_path / "off.csv").data, out[False][1].data)
    assert off.rows == out[False][0].rows


def test_closed_loop_rate_limit_and_wrench(tmp_path):
    """Feedback gains, a joint-rate limit that engages, a base wrench, 2 sub-steps."""
    p = _variant(tmp_path, "closed-loop-example1.toml", "cl.toml", SHORT,
                 "\n[simulation]\nbase_force_N = [0.5, -0.2, 0.1]\n"
                 "base_torque_Nm = [0.0, 0.05, 0.0]\ndynamics_dt_s = 0.0005\n")
    scen = load_scenario(p, overrides={"robot.joint_rate_limit_rad_s": 0.05})
    out = _both(scen, tmp_path)
    _assert_same(out)
    assert out[True][0].summary["rate_limit_engaged_rows"] > 0


@pytest.mark.parametrize("base", ["panda-on-satellite.toml",
                                  "panda-on-satellite-reactionless.toml"])
def test_panda_hold_limits_and_avoidance(tmp_path, base):
    """A real arm: joints held at their limits (step 5), the null-space pull from them (its
    SVD is LAPACK's: the planner is called back), reactionless."""
    text = (ROOT / "scenarios" / base).read_text().replace(
        'urdf = "panda-on-satellite.urdf"',
        f'urdf = "{ROOT / "scenarios" / "panda-on-satellite.urdf"}"')
    text = text.replace('on_joint_limit = "stop"', 'on_joint_limit = "hold"')
    for a, b in SHORT.items():
        text = text.replace(a, b)
    p = tmp_path / "panda.toml"
    p.write_text(text)
    for extra in ({}, {"planner.limit_avoidance": 2.0}):
        scen = load_scenario(p, overrides={"robot.q0_deg": [0, -45, 0, -175, 0, 90, 45],
                                           **extra})
        out = _both(scen, tmp_path)
        _assert_same(out)
        assert out[True][0].summary["joint_limit_cycles"] > 0


#: a plant whose mass properties are not the model's, measured perfectly (issue 22): the C++
#: twins run it (the dynamics and the log's momentum the plant's, the controllers' the model's)
PLANT = """
[plant]
seed = 3
base_inertia_scale = 1.1
arm_inertia_scale = 0.9
com_offset_mm = 2.0
"""


def test_perturbed_plant_native_equals_reference(tmp_path):
    scen = load_scenario(_short_ex1(tmp_path, 1.5, PLANT))
    assert not scen.plant.nominal_model and scen.plant.noiseless
    out = _both(scen, tmp_path)
    _assert_same(out)
    assert out[True][0].rows == 151


@pytest.mark.parametrize("extra", [
    "\n[plant]\nseed = 4\njoint_noise_deg = 0.001\ntorque_noise_Nm = 0.01\n",
    "\n[plant]\nseed = 5\nattitude_noise_deg = 0.01\n",
    "",  # with a residual tumble below
], ids=["servo-noise", "attitude-noise", "tumble"])
def test_what_the_twins_do_not_cover_runs_on_the_python_steps(tmp_path, extra):
    """Noisy sensors or actuators, an attitude estimate, a nonzero momentum: the twins do not
    bind (they read the true state and assume zero momentum), every path gives the Python
    steps' log."""
    p = _short_ex1(tmp_path, 1.5, extra)
    ov = {} if extra else {"task.base_rate_deg_s": [0.05, -0.03, 0.02]}
    out = _both(load_scenario(p, overrides=ov), tmp_path)
    assert out["native_loop_used"] is False
    rb, lb = out["tick"]
    for name in ("native", "fused"):
        ra, la = out[name]
        assert (ra.status, ra.reason, ra.summary) == (rb.status, rb.reason, rb.summary), name
        assert np.array_equal(la.data, lb.data), name


@pytest.mark.parametrize("plant", ["", PLANT], ids=["model", "plant"])
def test_bails_and_new_tunables_match_reference(tmp_path, plant):
    """The ticks the C++ twins leave to Python (nothing of them kept): new tunables from the
    monitor (the central task rebuilds its planner, the joint task its gains, both twins are
    rebound), a servo torque that might not be finite (the joint task's check decides), a
    zero attitude quaternion (the reference's own outcome). Per tick through the tasks and
    through the C++ loop, against the Python tasks; also with a plant that is not the model
    (the Python steps of a bailed tick read the measured state the C++ loop leaves)."""
    from spacearm.runners.dynamic import TaskSet
    from spacearm.telemetry.bus import Bus, BusLayout

    scen = load_scenario(_short_ex1(tmp_path, 1.0, plant))
    robot = scen.build_robot()

    def run(native: bool, loop: bool):
        bus = Bus(BusLayout.for_joints(robot.n, ring_rows=4096))
        ts = TaskSet(robot, scen, bus, use_native=native)
        ts.joint.servo.torque_limit[:] = np.inf  # in place: the twin reads the same array
        ts.start(robot.state())
        assert ts.native_loop == native
        events = []
        k = 0
        while k < 1000:
            if k == 300:  # the monitor's new tunables, applied at the next cycle boundary
                p = bus.get_params()
                p.update(k_ee=1.5, sigma0=1e-6, servo_kp_scale=0.8)
                bus.set_params(p)
            if k == 730:  # a feed-forward torque whose servo output overflows tau @ tau
                bus.tau_ff[:] = 1e200
            if native and loop:
                k, task, f = ts.run_native(k, 1000, 1)  # returns on each planning tick
            else:
                k += 1
                task, f = ts.tick(k)
            if f:
                events.append((k, task, f))
                break
        ts.sync()
        return bus.rows_since(0)[0], events, ts.central.cycle, ts.central.params

    ref_rows, ref_events, ref_cycle, ref_params = run(False, False)
    assert ref_events == [(731, "joint", 1)]
    assert ref_params["k_ee"] == 1.5
    for loop in (False, True):
        rows, events, cycle, params = run(True, loop)
        assert events == ref_events and cycle == ref_cycle and params == ref_params
        assert rows.shape == ref_rows.shape and np.array_equal(rows, ref_rows)


def test_zero_quaternion_same_outcome_as_reference():
    """A state whose attitude quaternion is zero: the C++ reference kernel cannot take it, the
    central task's twin leaves the tick to Python, which ends as the reference does."""
    from spacearm.runners.dynamic import TaskSet
    from spacearm.telemetry.bus import Bus, BusLayout

    scen = load_scenario(EX1)
    robot = scen.build_robot()
    outcomes = []
    for native in (True, False):
        bus = Bus(BusLayout.for_joints(robot.n))
        ts = TaskSet(robot, scen, bus, use_native=native)
        ts.start(robot.state())
        for k in range(1, 10):
            ts.tick(k)
        ts.dynamics.step(bus)
        bus.x[3:7] = 0.0
        try:
            outcomes.append(("code", ts.central.step(bus, 10)))
        except Exception as exc:  # noqa: BLE001 - the reference's own outcome, whatever it is
            outcomes.append(("raised", type(exc).__name__))
    assert outcomes[0] == outcomes[1]
