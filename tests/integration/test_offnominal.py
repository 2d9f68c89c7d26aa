"""Beyond the nominal (issue 22): a plant that is not the model, a start that is not at rest.

* ``[plant]`` acts on the dynamic runs: the sidecar records the plant simulated, the run is
  repeatable (seeded) and differs from the nominal one, another seed gives other noise, and
  ``rt --lockstep`` repeats ``simulate --dynamic`` byte for byte (with the noise and the
  re-planning of ``planner.replan_period_s``);
* ``task.base_rate_deg_s``: Example 1 from a residual tumble meets both targets in ``plan``
  and ``simulate --dynamic``; the log starts with the given rate and its momentum is the
  initial one, conserved (not zero).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from spacearm.telemetry.runlog import read_run_log

ROOT = Path(__file__).resolve().parents[2]
SC = ROOT / "scenarios"
SPACEARM = [sys.executable, "-m", "spacearm"]

#: a short dispersed Example 1 (3 s, a smaller move): the issue's [plant], re-planned each s
SHORT = """
[robot]
builtin = "zhou2017"
q0_deg = [0, -90, 0, 0, 0, 0, 0]

[task]
duration_s = 3.0
ramp_s = 1.0
ee_displacement_mm = [-10.0, 30.0, 20.0]
base_attitude_deg = [1.0, 1.0, 0.0]
attitude_tolerance_deg = 0.05
ee_tolerance_mm = 2.0

[planner]
algorithm = "optimal"
dt_s = 0.01
replan_period_s = {replan}
"""

PLANT = """
[plant]
seed = {seed}
base_inertia_scale = 1.2
arm_inertia_scale = 0.8
com_offset_mm = 0.0
attitude_noise_deg = 0.01
rate_noise_deg_s = 0.0
joint_noise_deg = 0.001
torque_noise_Nm = 0.0
"""


def run(*args, timeout=600) -> subprocess.CompletedProcess:
    return subprocess.run([*SPACEARM, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def short(tmp_path: Path, name: str, seed: int | None = 7, replan: float = 1.0,
          drift: float | None = None, joint_filter: float | None = None) -> Path:
    """``drift``: ``planner.drift_gain_1_s`` (None: the derived default, issue 20);
    ``joint_filter``: ``planner.joint_filter_s`` (None: derived from the plant)."""
    p = tmp_path / f"{name}.toml"
    text = SHORT.format(replan=replan) + ("" if drift is None else
                                          f"drift_gain_1_s = {drift}\n")
    text += "" if joint_filter is None else f"joint_filter_s = {joint_filter}\n"
    text += "" if seed is None else PLANT.format(seed=seed)
    p.write_text(text, encoding="utf-8")
    return p


def sidecar(csv: Path) -> dict:
    return json.loads(csv.with_suffix(".json").read_text())


def test_the_dynamic_run_simulates_the_plant_and_records_it(tmp_path):
    # at 3 /s, the drift gain this branch was measured with before issue 20 derived 22 /s
    # (test_noise_dither_at_the_derived_drift_gain_names_its_cause)
    scen = short(tmp_path, "d", drift=3.0)
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    for out in (a, b):
        r = run("simulate", scen, "--dynamic", "--out", out)
        assert r.returncode in (0, 3), r.stderr  # met or missed, never a failure
    assert a.read_bytes() == b.read_bytes()  # seeded: the same run twice
    meta = sidecar(a)
    plant = meta["plant"]
    assert plant["seed"] == 7 and not plant["nominal_model"] and not plant["noiseless"]
    links = plant["links"]
    base = meta["base_link"]
    m_base = links[base]["model_mass_kg"]
    m_arm = sum(v["model_mass_kg"] for k, v in links.items() if k != base)
    assert math.isclose(plant["total_mass_kg"], 1.2 * m_base + 0.8 * m_arm, rel_tol=1e-12)
    assert math.isclose(plant["model_total_mass_kg"], m_base + m_arm, rel_tol=1e-12)
    assert plant["attitude_noise_deg"] == 0.01 and plant["joint_noise_deg"] == 0.001
    # the re-planning ran and is counted (docs/log-format.md, the replan column)
    s = meta["summary"]
    assert s["replans_applied"] + s["replans_overrun"] + s["replans_rejected"] >= 1
    log = read_run_log(a)
    rp = log.data[:, log.columns.index("replan")]
    assert int(np.sum(rp > 0)) == (s["replans_applied"] + s["replans_overrun"]
                                   + s["replans_rejected"])

    # the nominal run (no [plant], no re-planning) differs, and so does another seed
    nom, other = tmp_path / "nom.csv", tmp_path / "other.csv"
    assert run("simulate", short(tmp_path, "n", seed=None, replan=0.0, drift=3.0), "--dynamic",
               "--out", nom).returncode == 0
    assert sidecar(nom)["plant"]["nominal_model"]
    run("simulate", short(tmp_path, "o", seed=8, drift=3.0), "--dynamic", "--out", other)
    qa = read_run_log(a).data
    assert not np.array_equal(qa, read_run_log(nom).data[: len(qa)])
    assert not np.array_equal(qa, read_run_log(other).data[: len(qa)])


def test_noise_dither_at_the_derived_drift_gain_names_its_cause(tmp_path):
    """With the derived drift gain (22 /s on zhou2017 at 100 Hz, issue 20) and the encoders
    read as they are (``joint_filter_s = 0``), the encoder noise passes through the feedback
    into the command: the torques dither by about 3 N m (1 sigma), which the noise floor of
    the chatter check explains (``runners/noise_floor.py``), so the run meets its targets
    and is ``met``, the dither reported in the summary and the result line. The joint-angle
    estimate (derived by default) keeps most of the noise out: the same run dithers far less."""
    out = tmp_path / "a.csv"
    r = run("simulate", short(tmp_path, "d", joint_filter=0.0), "--dynamic", "--out", out)
    assert r.returncode == 0, r.stdout
    s = sidecar(out)["summary"]
    assert s["target_attitude_error_deg"] < 0.05 and s["target_ee_error_mm"] < 2.0
    assert s["servo_chatter_joints"] == [] and s["servo_noise_dither_Nm"] > 1.0
    assert "sensor-noise torque dither up to" in r.stdout
    f = tmp_path / "f.csv"
    r = run("simulate", short(tmp_path, "f"), "--dynamic", "--out", f)
    assert r.returncode == 0, r.stdout
    assert sidecar(f)["summary"]["servo_noise_dither_Nm"] < 0.25 * s["servo_noise_dither_Nm"]


@pytest.mark.parametrize("servo_noise", [True, False], ids=["joint-noise", "attitude-noise-only"])
def test_rt_lockstep_repeats_the_offline_run_with_the_plant(tmp_path, servo_noise):
    # without joint or torque noise the offline run fuses the ticks between control cycles in
    # one C++ call; with them it steps tick by tick: both must be rt's log
    scen = short(tmp_path, "d")
    if not servo_noise:
        scen.write_text(scen.read_text().replace("joint_noise_deg = 0.001",
                                                 "joint_noise_deg = 0.0"))
    off, rt = tmp_path / "off.csv", tmp_path / "rt.csv"
    a = run("simulate", scen, "--dynamic", "--out", off)
    b = run("rt", scen, "--lockstep", "--out", rt)
    assert a.returncode == b.returncode, (a.stderr, b.stderr)
    assert off.read_bytes() == rt.read_bytes()
    assert sidecar(rt)["plant"] == sidecar(off)["plant"]


def test_the_noise_floor_predicts_the_dither(tmp_path):
    """The chatter check's floor (``NoiseFloor``: the noise through the servo, the estimates,
    the feedback and the computed torque) is the dither the noise actually causes: on the
    issue's plant, with the encoders raw and filtered, the row-to-row change of the torque's
    noise part (the noisy run's torque less that of the same plant with perfect sensors)
    has, per joint, the predicted standard deviation to within a factor 0.6-1.5."""
    from spacearm.config.scenario import load_scenario
    from spacearm.runners.noise_floor import NoiseFloor
    from spacearm.runners.plan import feedback_gains
    from spacearm.runners.tasks import attitude_filter, joint_filter

    for raw in (0.0, None):
        noisy = short(tmp_path, "n", replan=0.0, joint_filter=raw)
        quiet = tmp_path / "q.toml"
        quiet.write_text(noisy.read_text().replace("attitude_noise_deg = 0.01",
                                                   "attitude_noise_deg = 0.0")
                         .replace("joint_noise_deg = 0.001", "joint_noise_deg = 0.0"))
        logs = []
        for scen, out in ((noisy, tmp_path / "n.csv"), (quiet, tmp_path / "q.csv")):
            assert run("simulate", scen, "--dynamic", "--out", out).returncode == 0
            logs.append(read_run_log(out))
        sc = load_scenario(noisy)
        g = feedback_gains(sc)
        floor = NoiseFloor(sc.build_robot(), sc, attitude_tau_s=attitude_filter(sc).tau,
                           joint_tau_s=joint_filter(sc).tau, k_att=g.k_att, k_ee=g.k_ee)
        tau = [lg.block("tau") for lg in logs]
        observed = np.diff(tau[0] - tau[1], axis=0).std(axis=0)
        predicted = np.median(floor(logs[0].data), axis=0)
        big = predicted > 0.02 * predicted.max()  # the joints the noise moves
        assert big.sum() >= 4
        ratio = observed[big] / predicted[big]  # 0.67-1.21 measured
        assert np.all((ratio > 0.6) & (ratio < 1.5)), ratio


def _momentum(csv: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    log = read_run_log(csv)
    c = log.columns

    def cols(prefix):
        return log.data[:, [c.index(f"{prefix}{a}") for a in "xyz"]]

    return cols("mom_L_"), cols("mom_P_"), cols("base_w")


def test_re_planning_a_nominal_run_keeps_it_on_target(tmp_path):
    """A re-plan starts where the loop will be at its application time: the current path's
    motion over the latency from the departures measured at the request, held by the drift
    feedback. On the model itself (a [plant] with perfect sensors and nominal inertias) every
    re-planned path then starts on the old one and the run ends as without re-planning. The
    former prediction (the feedback's rate at the request extrapolated over the latency)
    started each path ~0.003 deg off and ended the run 0.0035 deg / 0.07 mm from its targets."""
    ends = {}
    for replan in (0.0, 1.0):
        p = tmp_path / f"r{replan}.toml"
        p.write_text(SHORT.format(replan=replan).replace("duration_s = 3.0", "duration_s = 6.0")
                     + "\n[plant]\nseed = 3\n", encoding="utf-8")
        out = tmp_path / f"r{replan}.csv"
        r = run("simulate", p, "--dynamic", "--out", out)
        assert r.returncode == 0, r.stdout
        s = sidecar(out)["summary"]
        ends[replan] = (s["target_attitude_error_deg"], s["target_ee_error_mm"])
        if replan:
            assert s["replans_applied"] >= 3
    assert ends[1.0][0] <= max(5 * ends[0.0][0], 5e-4), ends
    assert ends[1.0][1] <= max(5 * ends[0.0][1], 0.02), ends


@pytest.mark.parametrize("example", [1, 2])
def test_the_issue_s_plant_re_planned_every_second_meets_both_targets(tmp_path, example):
    """Issue 22's first criterion: Examples 1 and 2 on its plant (base x 1.2, arm x 0.8,
    star tracker 0.01 deg, encoders 0.001 deg) re-planned every 1 s meet 0.05 deg / 1 mm in
    ``simulate --dynamic``. Example 1 fails without the re-plan's peak-rate rejection (a
    re-plan at 6 s "converged" on a 1.79 rad/s path: 0.52 deg / 5.3 mm at the end) and
    Example 2 failed with the former start prediction (joint 5 beyond its rate limit)."""
    out = tmp_path / "d.csv"
    r = run("simulate", SC / f"offnominal-example{example}-dispersed.toml", "--dynamic",
            "--out", out)
    assert r.returncode == 0, r.stdout
    s = sidecar(out)["summary"]
    assert s["target_attitude_error_deg"] <= 0.05 and s["target_ee_error_mm"] <= 1.0
    assert s["replans_applied"] >= 1


def test_example1_from_a_tumble_meets_both_targets_with_its_momentum(tmp_path):
    scen = SC / "offnominal-example1-tumble.toml"
    rate = np.radians([0.05, -0.03, 0.02])
    for mode in (["plan"], ["simulate", "--dynamic"]):
        out = tmp_path / f"{mode[0]}.csv"
        r = run(*mode, scen, "--out", out)
        assert r.returncode == 0, r.stdout + r.stderr
        meta = sidecar(out)
        assert meta["status"] == "met"
        s = meta["summary"]
        assert s["target_attitude_error_deg"] <= 0.05 and s["target_ee_error_mm"] <= 1.0
        L, P, w = _momentum(out)
        np.testing.assert_allclose(w[0], rate, rtol=0, atol=1e-12)  # the start's tumble
        assert np.linalg.norm(L[0]) > 0.05  # kg m^2/s: not the zero of a start at rest
        # conserved (no external force or torque): to round-off
        assert np.abs(L - L[0]).max() <= 1e-9 * np.linalg.norm(L[0])
        assert np.abs(P - P[0]).max() <= 1e-9 * max(np.linalg.norm(P[0]), 1.0)


def test_a_new_target_through_the_bus_re_plans_to_it(tmp_path):
    """The monitor's parameter write of a new end-effector target (``target_ee_x_mm``) makes
    the global planner re-plan: the run ends at the new target (the dynamic run's own
    tolerance), with one applied re-plan after the change."""
    from spacearm.config.scenario import load_scenario
    from spacearm.model.robot import State
    from spacearm.runners.dynamic import TaskSet
    from spacearm.telemetry.bus import Bus, BusLayout

    scen = load_scenario(short(tmp_path, "n", seed=None, replan=0.0))
    robot = scen.build_robot()
    bus = Bus(BusLayout.for_joints(robot.n, ring_rows=512))
    tasks = TaskSet(robot, scen, bus)
    st0 = scen.initial_state(robot)
    ws = robot.workspace()
    ws.compute(st0)
    p0 = ws.p_ee_world.copy()
    task, fault = tasks.start(st0)
    ticks = tasks.timing.ticks
    change = ticks // 3  # t = 1 s of 3
    for k in range(1, ticks + 1):
        if k == change:
            params = bus.get_params()
            assert params["target_ee_x_mm"] == -10.0
            bus.set_params({"target_ee_x_mm": 0.0})  # 10 mm further in x
        task, fault = tasks.tick(k)
        assert not fault, (task, fault)
        if bus.ring_head[0] > 256:  # keep the ring from filling: nobody drains it here
            bus.ring_head[1] = bus.ring_head[0]
    rp = tasks.central.replanner
    assert [r.code for r in rp.done] == [1]
    assert rp.done[0].t_request >= change * tasks.timing.servo_dt - 1e-9
    ws.compute(State(robot.n, bus.x.copy()))
    reached = ws.p_ee_world - p0
    np.testing.assert_allclose(reached, [0.0, 0.030, 0.020], atol=2e-3)  # the new target
    assert abs(reached[0] - (-0.010)) > 8e-3  # not the old one


def test_a_kinematic_run_says_it_does_not_simulate_the_plant(tmp_path):
    out = tmp_path / "k.csv"
    r = run("plan", short(tmp_path, "d"), "--out", out)
    assert r.returncode in (0, 3), r.stderr
    notes = sidecar(out)["summary"]["notes"]
    assert any("[plant] applies to the dynamic runs" in n for n in notes), notes
    assert "plant" not in sidecar(out)  # nothing recorded as simulated


def test_the_monitor_refuses_a_new_target_the_planner_cannot_re_plan_to():
    from spacearm.rt.bus_source import BusSource
    from spacearm.telemetry.bus import PROC_NAMES, STATS_FIELDS, Bus, BusLayout

    bus = Bus(BusLayout.for_joints(7, ring_rows=16))
    stats = np.zeros((len(PROC_NAMES), STATS_FIELDS))

    def source(algorithm, reactionless):
        return BusSource(bus, stats, {}, 1e-3,
                         targets={"algorithm": algorithm, "reactionless": reactionless})

    why = source("tprns", False).check_params({"target_ee_x_mm": 5.0})
    assert why and "target_ee_x_mm" in why and "global planner" in why and "tprns" in why
    why = source("optimal", True).check_params({"target_roll_deg": 1.0})
    assert why and "reactionless" in why
    assert source("optimal", True).check_params({"target_ee_y_mm": 5.0}) is None
    assert source("optimal", False).check_params({"target_roll_deg": 1.0}) is None
