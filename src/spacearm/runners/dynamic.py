"""Offline dynamic simulation: the three tasks of :mod:`spacearm.runners.tasks` run in order on an
in-process bus, one servo tick at a time (dynamics -> central controller -> joint controller).
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

import numpy as np

from spacearm.config.scenario import Scenario
from spacearm.errors import InputError
from spacearm.model.robot import SpaceRobot
from spacearm.runners import tasks_native
from spacearm.runners.noise_floor import NoiseFloor
from spacearm.runners.outcome import RunFacts
from spacearm.runners.plan import (
    RunResult,
    feedback_gains,
    finish_run,
    open_run_log,
    optimal_record,
    refuse_several_end_effectors,
    timed,
)
from spacearm.runners.tasks import (
    FAULT_RATE,
    TASK_NAMES,
    CentralTask,
    DynamicsTask,
    JointTask,
    Timing,
    attitude_filter,
    default_params,
    fault_detail,
    joint_filter,
    plant_of,
)
from spacearm.runners.watch import LimitWatch, ServoWatch, clearance_watch
from spacearm.telemetry.bus import Bus, BusLayout
from spacearm.telemetry.outputs import OutputError
from spacearm.telemetry.runlog import MemoryRunLog
from spacearm.telemetry.summary import RunSummary

__all__ = ["TaskSet", "check_log_every_step", "servo_watch", "simulate_dynamic",
           "verdict_facts"]

class TaskSet:
    """The three tasks on one bus, stepped in the paper's order.

    :meth:`tick` runs one servo tick through the three tasks (the reference); three faster
    paths give the same log bit for bit (tests/parity/test_fast_loop.py):

    * :meth:`run_native` (offline, the C++ twins of all three tasks bound): the ticks in one
      C++ call (``Loop.run``, :mod:`spacearm.runners.tasks_native`) until the log rows to
      drain, a fault or the end, Python only at the run's edges (and for a planner without a
      C++ twin, called back per cycle);
    * :meth:`run_to_cycle` (C++ dynamics): the ticks up to the next control cycle with the
      central command held in one C++ call (``Engine.run_ticks``: per tick the dynamics, then
      the very servo arithmetic of :meth:`JointTask.step
      <spacearm.runners.tasks.JointTask.step>`), that cycle's tick through the tasks;
    * the tasks' own C++ steps (``native``), which :meth:`tick` runs when bound.
    """

    def __init__(self, robot: SpaceRobot, scenario: Scenario, bus: Bus,
                 log_every_step: bool = False, use_native: bool | None = None) -> None:
        self.bus = bus
        self.timing = Timing(scenario)
        plant = plant_of(robot, scenario)
        self.dynamics = DynamicsTask(robot, scenario, plant)
        self.central = CentralTask(robot, scenario)
        self.joint = JointTask(robot, scenario, log_every_step, plant=plant)
        if use_native is not None:  # False: every task on its Python reference
            self.central.use_native = self.joint.use_native = bool(use_native)
        # one process: the rows of planning ticks reuse the plan's workspace (same state, same
        # model: not when the plant differs from the model or is measured with noise)
        self.joint.shared = self.central if scenario.plant.nominal else None
        self._args: tuple | None = None
        self._loop: tasks_native.NativeLoop | None = None
        bus.set_params(default_params(scenario))

    @property
    def can_fuse(self) -> bool:
        """:meth:`run_to_cycle` applies: C++ dynamics, log rows only on cycle ticks, nothing
        drawn between them (no joint or torque noise)."""
        return (self.dynamics.dyn.uses_native and not self.joint.log_every_step
                and not self.dynamics.sensors.servo_noise)

    @property
    def native_loop(self) -> bool:
        """:meth:`run_native` applies (after :meth:`start`)."""
        return self._loop is not None

    def start(self, state0) -> int:
        self._args = None
        self.dynamics.start(self.bus, state0)
        self.central.start(self.bus)
        self.joint.start(self.bus)
        first = self.tick(0, first=True)
        self._loop = tasks_native.bind_loop(self)
        return first

    def sync(self) -> None:
        """The tasks' Python attributes up to date after native ticks."""
        self.central.sync()

    def run_native(self, k: int, last: int, rows: int) -> tuple[int, str, int]:
        """From the completed tick ``k``, the ticks up to ``last`` in one C++ call until
        ``rows`` log rows were pushed or a fault; returns (the last tick run, task name, fault
        code). A tick the twins leave to Python (:data:`~.tasks_native.BAIL`) runs here
        through the tasks, and the loop goes on natively at the next call."""
        kk, task, code = self._loop.run(k, last, rows)
        if code != tasks_native.BAIL:
            return kk, (TASK_NAMES[task] if code else ""), code
        # the C++ loop publishes the true state only; its sensors are perfect (bind_loop), so
        # the measured state the Python steps read is that state
        self.bus.x_meas[:] = self.bus.x
        if task == 1:  # the central task's turn: it and the joint task in Python
            name, f = self.tick(kk, first=True)
        else:
            f = self.joint.step(self.bus, kk)
            name = "joint" if f else ""
        c, j = self.central._native, self.joint._native
        if c is None or j is None:
            self._loop = None
        elif (c.core, j.core) != self._loop.cores:  # rebound after new tunables
            self._loop = tasks_native.bind_loop(self)
        return kk, name, f

    def tick(self, k: int, first: bool = False) -> tuple[str, int]:
        """Tick ``k``: returns (task name, fault code) of the first fault, or ("", 0).
        ``first``: the dynamics has already run (or, at tick 0, does not step)."""
        bus = self.bus
        if not first:
            f = self.dynamics.step(bus)
            if f:
                return "dynamics", f
        f = self.central.step(bus, k)
        if f:
            return "central", f
        f = self.joint.step(bus, k)
        if f:
            return "joint", f
        return "", 0

    def run_to_cycle(self, k: int, last: int) -> tuple[int, str, int]:
        """From the completed tick ``k``, the ticks up to the next control-cycle tick (or
        ``last``) in one C++ call, that tick's central and joint steps in Python. Returns
        (the last tick run, task name, fault code). The C++ loop stops early on a tick whose
        state faults (the check of :meth:`DynamicsTask._publish`) or whose servo torque might
        (then not kept); the per-tick path's checks decide that tick."""
        bus, d, j = self.bus, self.dynamics, self.joint
        tm = self.timing
        c = tm.cycle_ticks
        end = min((k // c + 1) * c, last)
        sv = j.servo
        if bus.params_seq[0] != j.params_seq:  # tunables changed: the per-tick path applies them
            self._args = None
            task, f = self.tick(k + 1)
            return k + 1, task, f
        dyn = d.dyn
        if self._args is None:  # the arrays are updated in place: bind them once
            self._args = (sv.tau, j.q_cmd, bus.q_ref, bus.dq_ref, bus.tau_ff,
                          sv.kp, sv.kd, sv.torque_limit, sv.alpha, dyn.dt, tm.substeps,
                          tm.servo_dt)
            self._run_ticks = dyn.run_ticks
        ndyn, nservo = self._run_ticks(*self._args, float(bus.t_cycle[0]), k + 1, end - k,
                                       end % c != 0, d.max_rate2, d.max_rate, d.F_b)
        t, dt = dyn.t, dyn.dt
        for _ in range(ndyn * tm.substeps):  # the same rounding of t as single steps
            t += dt
        dyn.t = t
        kk = k + ndyn
        bus.tau[:] = sv.tau
        bus.joint_tick[0] = k + nservo
        d.tick = kk
        f = d._publish(bus)
        if f:
            return kk, "dynamics", f
        if nservo < ndyn:  # the cycle tick, or a tick stopped on suspicion
            task, f = self.tick(kk, first=True)
            return kk, task, f
        return kk, "", 0


def servo_watch(robot: SpaceRobot, scenario: Scenario) -> ServoWatch:
    """The servo watcher of a dynamic run (offline or real time) of ``scenario``; with noisy
    sensors, the dither their noise explains is not chatter (:mod:`.noise_floor`)."""
    lim = np.array(scenario.servo.torque_limit_Nm, dtype=float)
    lim[lim <= 0.0] = np.inf
    pl = scenario.plant
    noise = None
    if pl.joint_noise_rad > 0.0 or pl.attitude_noise_rad > 0.0 or pl.rate_noise_rad_s > 0.0:
        g = feedback_gains(scenario)
        noise = NoiseFloor(robot, scenario, attitude_tau_s=attitude_filter(scenario).tau,
                           joint_tau_s=joint_filter(scenario).tau, k_att=g.k_att, k_ee=g.k_ee)
    return ServoWatch(robot, lim, noise)


def noise_path(scenario: Scenario) -> str:
    """What ``[plant]`` adds to the measurements and torques and the feedback that passes it
    to the command, as a clause of a reason (``""`` for perfect sensors and actuators)."""
    pl, p = scenario.plant, scenario.planner
    parts = [f"{what} {v:g} {unit}" for what, v, unit in (
        ("joints", pl.joint_noise_deg, "deg"), ("attitude", pl.attitude_noise_deg, "deg"),
        ("base rate", pl.rate_noise_deg_s, "deg/s"), ("torques", pl.torque_noise_Nm, "N m"))
        if v]
    if not parts:
        return ""
    fb = []
    if p.k_ee or p.k_att:
        fb.append(f"the task feedback (planner.k_ee = {p.k_ee:g} /s, k_att = {p.k_att:g} /s)")
    if p.algorithm == "optimal":
        fb.append(f"the drift feedback (planner.drift_gain_1_s = {p.drift_gain_1_s:.3g} /s)")
    fb.append("the servo")
    return (f"the plant's measurement noise ({', '.join(parts)}; 1 sigma), passed by "
            f"{', '.join(fb[:-1]) + ' and ' if len(fb) > 1 else ''}{fb[-1]},")


def verdict_facts(facts: RunFacts, watch: ServoWatch, robot: SpaceRobot, scenario: Scenario,
                  summary: dict[str, Any]) -> None:
    """The dynamic runs' servo checks into ``facts``: an unstable servo loop (from the gains
    and the arm's inertia) or a chattering one (from the rows), with the honest cause."""
    from spacearm.control.gains import servo_instability

    sv = scenario.servo
    why = servo_instability(robot, np.array(sv.kp), np.array(sv.kd), 1.0 / sv.rate_hz,
                            sv.lag_s)
    if why:
        facts.servo.append("servo chatter: " + why + (
            " (the servo gains derived for this arm; lower servo.bandwidth_rad_s)"
            if sv.gains == "robot" else
            " (remove servo.kp/kd for the robot's own, docs/scenario.md)"))
        return
    chatter = watch.chatter_reason(algorithm=scenario.planner.algorithm,
                                   singularity=summary.get("singularity", "none"),
                                   gains=sv.gains, noise=noise_path(scenario))
    if chatter:
        facts.servo.append(chatter)


def check_log_every_step(timing: Timing, log_every_step: bool, where: str) -> None:
    if log_every_step and timing.substeps != 1:
        raise InputError(
            f"{where}: --log-every-step needs simulation.dynamics_dt_s equal to the servo "
            f"period ({timing.servo_dt:g} s)"
        )


def simulate_dynamic(scenario: Scenario, out_csv: str | Path | None, *,
                     log_every_step: bool = False, robot: SpaceRobot | None = None,
                     algorithm: str | None = None, fused: bool = True,
                     memory: bool = False, use_native: bool | None = None) -> RunResult:
    """Run the closed loop (planner + computed torque + servo + forward dynamics) offline;
    the log goes to ``out_csv`` (None: no log, or with ``memory`` kept in memory:
    :attr:`RunResult.log <spacearm.runners.plan.RunResult.log>`).

    ``fused`` (default): the ticks in C++ - all of them between two drains of the log with the
    C++ twins of the three tasks (:meth:`TaskSet.run_native`), else those between two control
    cycles with the C++ dynamics and rows on control cycles only
    (:meth:`TaskSet.run_to_cycle`). ``use_native=False`` keeps every task on its Python reference
    (None: the twins where built). The log is the per-tick Python path's (``fused=False,
    use_native=False``) bit for bit."""
    from dataclasses import replace

    if algorithm is not None:
        scenario = replace(scenario, planner=replace(scenario.planner, algorithm=algorithm))
    refuse_several_end_effectors(scenario, "simulate --dynamic")
    robot = robot or scenario.build_robot()
    scenario = timed(scenario, robot)
    timing = Timing(scenario)
    check_log_every_step(timing, log_every_step, str(scenario.path))
    n = robot.n
    # drained by halves: the summary every 256 rows
    bus = Bus(BusLayout.for_joints(n, ring_rows=512))
    tasks = TaskSet(robot, scenario, bus, log_every_step, use_native=use_native)
    writer = None
    record = optimal_record(tasks.central.ctrl)
    if out_csv is not None or memory:
        meta = {"simulation": "dynamic", "dt_s": scenario.planner.dt_s,
                "servo_dt_s": timing.servo_dt, "dynamics_dt_s": timing.dyn_dt,
                "log_every_step": log_every_step}
        if record is not None:
            meta["optimal"] = record
        meta["plant"] = tasks.dynamics.plant.record()
        writer = open_run_log(out_csv, robot, scenario, dynamic=True, meta=meta)
    summ = RunSummary(n, "dynamic")
    watch = servo_watch(robot, scenario)
    limits = LimitWatch(robot, dynamic=True, on_joint_limit=scenario.robot.on_joint_limit,
                        clearance=clearance_watch(scenario, robot, dynamic=True))
    head = 0
    facts = RunFacts(t_task_s=scenario.task.total_s, stop="stopped by an error")

    ring_head = bus.ring_head
    batch = bus.layout.ring_rows // 2  # rows per drain (the summary and the log see them all)

    def drain(final: bool = True) -> None:
        nonlocal head
        pending = ring_head[0] - head
        if pending == 0 or (not final and pending < batch):
            return
        rows, head, lost = bus.rows_since(head)
        if lost:  # drained every half ring in this one loop: cannot happen, never ignored
            raise RuntimeError(f"{lost} log rows lost from the bus's ring")
        summ.update(rows)
        watch.update(rows)
        limits.update(rows)
        if writer is not None and len(rows):
            writer.write_rows(rows)

    k = 0
    try:
        task, fault = tasks.start(scenario.initial_state(robot))
        fuse = fused and tasks.can_fuse
        while not fault and k < timing.ticks:
            drain(False)
            if fused and tasks.native_loop:  # until the next batch of rows is due
                due = max(1, batch - int(ring_head[0] - head))
                k, task, fault = tasks.run_native(k, timing.ticks, due)
            elif fuse:
                k, task, fault = tasks.run_to_cycle(k, timing.ticks)
            else:
                k += 1
                task, fault = tasks.tick(k)
        drain()
        facts.stop = ""
        if fault:
            facts.stop = (f"t={k * timing.servo_dt:.3f} s: {task} task: "
                          f"{fault_detail(fault, bus, robot, scenario)}")
            if fault == FAULT_RATE:  # the faulting state is not a logged row: its rate counts
                dq = np.asarray(bus.x)[13 + n : 13 + 2 * n]
                summ.peak_rate = max(summ.peak_rate, float(np.max(np.abs(dq))))
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (cli.Terminated)
        facts.stop, facts.interrupted = "", str(exc) or "interrupted by the user"
        raise
    except OutputError as exc:  # the log could not be written: the run fails with it
        facts.stop = str(exc)
        raise
    finally:
        tasks.sync()  # the tasks' Python attributes after native ticks
        if writer is not None and writer.error is None:  # every row into the summary
            with contextlib.suppress(OutputError):
                drain()
        s = summ.to_dict()
        s.update(watch.to_dict())
        from spacearm.model.robot import State

        verdict_facts(facts, watch, robot, scenario, s)
        final = State(n, bus.x.copy())
        out = finish_run(scenario, robot, s, facts, final, robot.workspace(), limits, record,
                         t_end=float(bus.dyn_t[0]), has_rows=summ.rows > 0)
        status, reason = out.status, out.reason
        s["joint_limit_cycles"] = int(tasks.central.ctrl.limit_held_cycles)
        if writer is not None:
            writer.close(status=status, reason=reason, summary=s)
    return RunResult(status, reason, s, None if out_csv is None else Path(out_csv), summ.rows,
                     writer if isinstance(writer, MemoryRunLog) else None, out)
