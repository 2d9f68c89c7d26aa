"""The real-time executive: a clock process and the task processes of the paper's three tasks
over one shared-memory bus (paper sec. 4.1, Figs. 3 and 6), started and supervised by
``spacearm rt`` (docs/rt.md).

Timing model. The servo tick (``1 / servo.rate_hz``) is the unit of work: on every tick the
tasks run in the paper's order, dynamics -> central controller -> joint controller. The two
servo-rate tasks share one process (:func:`_servo_main`), which on every ``planner.dt_s``-th
tick hands the tick to the central controller's process (:func:`_central_main`) and waits for
it; the dynamics task steps at its own sub-rate inside its tick. The clock runs at ``--rate``
(default 100 Hz) and releases ``servo.rate_hz / rate`` ticks per period; the period's work
must finish before the next deadline, else it is an overrun (counted, not fatal; the clock
waits for the late period and resumes at the next deadline). Because the hand-offs fix the
order, the data do not depend on timing: a clocked run and a ``--lockstep`` run (no clock,
tasks chained as fast as they go) write the same log as ``spacearm simulate --dynamic``.

Processes are forks of a pre-imported fork server (:mod:`.launcher`) that die with the
supervisor from their first instruction (:mod:`spacearm.telemetry.lifeline`), at
rate-monotonic SCHED_FIFO priorities on a CPU chosen from the machine (:mod:`.sched`); each
attaches to the bus by name. The supervisor drains the bus's ring buffer of log rows into the
run log, watches the processes, and on a fault, a dead task, Ctrl-C or SIGTERM stops the
others within two periods, keeps the log so far and unlinks the shared memory.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import secrets
import signal
import sys
import time
from dataclasses import dataclass, field, replace
from multiprocessing import shared_memory
from pathlib import Path
from typing import Any

import numpy as np

from spacearm.config.scenario import Scenario, load_scenario
from spacearm.errors import InputError
from spacearm.rt import launcher, machine, preemption, sched
from spacearm.rt.bus_source import start_monitor_process
from spacearm.rt.histogram import DurationHistogram
from spacearm.runners.plan import open_run_log
from spacearm.runners.tasks import (
    FAULT_DIED,
    FAULT_STALL,
    RowCompleter,
    Timing,
    default_params,
    fault_reason,
    plant_of,
)
from spacearm.telemetry import lifeline
from spacearm.telemetry.budget import check_log_size, check_memory
from spacearm.telemetry.bus import (
    FAULT,
    FAULT_TASK,
    FINISHED,
    MISSES,
    PERIODS,
    PROC_NAMES,
    READY,
    STATS_FIELDS,
    STOP,
    TICKS,
    Bus,
    BusLayout,
    detach,
)
from spacearm.telemetry.outputs import OutputError, check_input, check_output, write_text

#: the clock's heartbeat (ns, monotonic): the last slot of its row of the statistics segment,
#: written whenever it wakes (from its deadline, or from its wait for a late period)
HEARTBEAT = STATS_FIELDS - 1


@dataclass
class RtConfig:
    scenario_path: str
    rate_hz: float = 100.0
    duration_s: float | None = None
    lockstep: bool = False
    warmup: int = 20
    spin_us: float = 400.0  # the clock spins up to this long before each deadline (FIFO only)
    realtime: bool = True  # request SCHED_FIFO / mlockall / affinity
    #: the watchdog: this many deadlines missed in a row is a stall (None: the scenario's
    #: simulation.stall_misses); on_stall "stop": the run fails, "continue": counted
    stall_misses: int | None = None
    on_stall: str | None = None
    #: the joint task leaves the log-only columns (ee position, momentum) to the supervisor;
    #: False puts that work back into the control chain (the benchmark's baseline)
    defer_log: bool = True
    #: rows of the bus's log ring (82 s of a 100 Hz control cycle; ``SPACEARM_RT_RING_ROWS``,
    #: a testing hook, sets it from the command line)
    ring_rows: int = 8192
    extra: dict = field(default_factory=dict)


class Segments:
    """The shared-memory segments of one run (bus + per-process timing), unlinked on close."""

    def __init__(self, layout: BusLayout, back_pressure: bool = False) -> None:
        tag = f"spacearm-{os.getpid()}-{secrets.token_hex(4)}"
        self.bus_name = tag + "-bus"
        self.stats_name = tag + "-stats"
        self.bus_shm = shared_memory.SharedMemory(self.bus_name, create=True,
                                                  size=layout.nbytes)
        n_stats = len(PROC_NAMES) * STATS_FIELDS
        self.stats_shm = shared_memory.SharedMemory(self.stats_name, create=True,
                                                    size=n_stats * 8)
        self.bus = Bus(layout, self.bus_shm.buf, create=True, back_pressure=back_pressure)
        self.stats = np.ndarray((len(PROC_NAMES), STATS_FIELDS), dtype=np.float64,
                                buffer=self.stats_shm.buf)
        self.stats[:] = 0.0

    def close(self) -> None:
        for shm in (self.bus_shm, self.stats_shm):
            try:
                shm.close()
            except BufferError:  # views still alive: drop them first
                pass
            try:
                shm.unlink()
            except FileNotFoundError:  # unlinked already (by a child's resource tracker)
                from multiprocessing import resource_tracker

                with contextlib.suppress(Exception):  # so the tracker forgets it too
                    resource_tracker.unregister(shm._name, "shared_memory")


def _attach(name: str) -> shared_memory.SharedMemory:
    """Attach to a segment the supervisor created. Spawned children share the supervisor's
    resource tracker, so the (idempotent) registration here is undone by the supervisor's
    unlink; if the supervisor itself is killed, the tracker unlinks the segment."""
    return shared_memory.SharedMemory(name)


def _percentiles(a: np.ndarray) -> dict[str, float]:
    if a.size == 0:
        return {"p50_us": 0.0, "p99_us": 0.0, "max_us": 0.0, "mean_us": 0.0}
    p50, p99 = np.percentile(a, [50, 99])
    return {"p50_us": float(p50), "p99_us": float(p99), "max_us": float(a.max()),
            "mean_us": float(a.mean())}


# --------------------------------------------------------------------------- child processes
def _drop_priority() -> None:
    """Back to SCHED_OTHER before tearing down, so that no real-time task is preempted."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass


def _quiet_gc() -> None:
    """No cyclic-GC pauses inside the loop: the loops create no reference cycles, so collect
    once, move everything built so far out of the collector's sight, and switch it off."""
    import gc

    gc.collect()
    gc.freeze()
    gc.disable()


def _child_setup(cfg: dict, name: str) -> tuple[Any, Any, Any, Any]:
    lifeline.hold(cfg["parent_pid"])  # SIGKILL with the supervisor, whatever it does
    sched.set_name(f"sa-{name}")
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the supervisor coordinates shutdown
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    layout = BusLayout(**cfg["layout"])
    bus_shm = _attach(cfg["bus_name"])
    stats_shm = _attach(cfg["stats_name"])
    bus = Bus(layout, bus_shm.buf, create=False)
    stats = np.ndarray((len(PROC_NAMES), STATS_FIELDS), dtype=np.float64,
                       buffer=stats_shm.buf)
    return bus, stats, bus_shm, stats_shm


#: which task processes there are and the tasks each runs, in the order of a tick: the two
#: tasks at the servo rate share one process, so that nothing of a lower rate can come
#: between them; the central controller (the planner's rate) has its own, released by the
#: first on its planning ticks only (docs/rt.md, "Processes")
TASK_PROCESSES = {"servo": ("dynamics", "joint"), "central": ("central",)}
#: the slot of a process's statistics row where it says what it is doing (the watchdog's
#: "which task holds the period up"): idle, a task running, or waiting for the central task
PHASE = 6
PHASE_IDLE, PHASE_DYNAMICS, PHASE_WAIT_CENTRAL, PHASE_JOINT, PHASE_CENTRAL = 0, 1, 2, 3, 4
#: the slot where a process notes when its loop began (CLOCK_MONOTONIC ns): the window of
#: the scheduler's trace that is the loop's (rt/preemption.py)
LOOP_T0 = 7


class _TaskTimes:
    """One task's timing in a task process: fixed-size histograms of its execution time and
    response lateness, the monitor's running percentiles, and its statistics row."""

    def __init__(self, kind: str, stats: np.ndarray, warm_ticks: int, lockstep: bool) -> None:
        self.kind = kind
        self.index = PROC_NAMES.index(kind)
        self.st = stats[self.index]
        self.exec_h = DurationHistogram()
        self.late_h = DurationHistogram()
        self.window = np.zeros(512, dtype=np.int64)  # the last ticks' execution times (ns)
        self.warm = warm_ticks
        self.lockstep = lockstep
        self.count = 0
        self.due = False  # the monitor's running percentiles are due (see publish_window)
        np.percentile(self.window, (50, 99))  # its first call allocates: before the loop

    def add(self, k: int, t0: int, t1: int, last: bool, release_ns: float | None) -> None:
        """Tick ``k`` ran from ``t0`` to ``t1`` (ns); ``release_ns``: the period's deadline
        when this is the task's first tick in the period (clocked runs)."""
        ex = t1 - t0
        i = self.count
        self.window[i & 511] = ex
        if k >= self.warm or last and self.exec_h.n == 0:
            self.exec_h.add(ex, k)
            if release_ns is not None and not self.lockstep:
                self.late_h.add(t0 - int(release_ns), k)
        st = self.st
        self.count = i + 1
        st[0] = self.count
        st[1] = ex / 1e3
        if k >= self.warm and st[1] > st[2]:
            st[2] = st[1]
        if i % 500 == 499:  # running percentiles of the last 500 ticks, for the monitor
            self.due = True

    def publish_window(self) -> None:
        """The monitor's running percentiles of the last 500 ticks, when due: called once the
        period's work is handed in (they are not the control chain's work)."""
        if self.due:
            self.due = False
            i = self.count - 1
            last500 = self.window[(np.arange(i - 499, i + 1)) & 511]
            self.st[4], self.st[5] = np.percentile(last500, (50, 99)) / 1e3

    def summary(self, policy: dict, machine_delta: dict, process: str) -> dict:
        out = self.exec_h.summary_us()
        out.update((self.late_h if not self.lockstep else DurationHistogram())
                   .summary_us("lateness_"))
        out["ticks"] = int(self.count)
        if self.exec_h.n:
            out["max_at_tick"] = int(self.exec_h.max_at)
        out["policy"] = policy["policy"]
        out["priority"] = policy.get("priority", 0)
        out["cpu"] = policy.get("cpu")
        out["warnings"] = policy.get("warnings", [])
        out["process"] = process
        out["machine"] = machine_delta
        return out


def _wait(sem, ctl) -> bool:
    """Acquire ``sem``, waking every 50 ms to see the stop flag; False when stopped."""
    while not sem.acquire(timeout=0.05):
        if ctl[STOP]:
            return False
    return not ctl[STOP]


def _process_end(results, times: list[_TaskTimes], policy: dict, ru0, process: str) -> None:
    _drop_priority()
    try:
        delta = machine.rusage_delta(ru0)
        for tt in times:
            results.put((tt.kind, tt.summary(policy, delta, process)))
    except Exception:
        pass


def _servo_main(cfg: dict, sems: dict, results) -> None:
    """The task process at the servo rate: per tick the dynamics task, then - on a planning
    tick - the central task (another process, released and waited for), then the joint task.

    Memory does not grow with the run's length: the timing goes into fixed-size histograms
    and a 512-tick window (for the monitor's running percentiles), the log rows into the
    bus's ring, which the supervisor drains."""
    bus, stats, bus_shm, stats_shm = _child_setup(cfg, "servo")
    policy = {"policy": "SCHED_OTHER", "warnings": []}
    n_ticks, per_period, lockstep = cfg["n_ticks"], cfg["ticks_per_period"], cfg["lockstep"]
    warm_ticks = cfg["warmup"] * per_period
    times = [_TaskTimes(k, stats, warm_ticks, lockstep) for k in TASK_PROCESSES["servo"]]
    ru0 = machine.rusage()
    try:
        from spacearm.runners.tasks import DynamicsTask, JointTask

        scen = load_scenario(cfg["scenario_path"], overrides=cfg.get("overrides"))
        robot = scen.build_robot()
        plant = plant_of(robot, scen)  # [plant]: the robot simulated (built once for both)
        dyn = DynamicsTask(robot, scen, plant)
        joint = JointTask(robot, scen, defer_log=cfg.get("defer_log", True), plant=plant)
        cycle = dyn.timing.cycle_ticks
        if cfg["realtime"]:
            policy = sched.configure(cfg["prio"]["servo"], cfg["cpu"], lock_memory=True,
                                     nice=cfg["nice"]["servo"])
        _quiet_gc()
        ctl = bus.control
        phase = stats[PROC_NAMES.index("dynamics")]
        t_dyn, t_joint = times
        i_dyn = PROC_NAMES.index("dynamics")
        release, to_central, from_central = sems["dyn"], sems["cen"], sems["cen_done"]
        pace = bool(cfg.get("pace"))
        servo_dt_ns = cfg.get("servo_dt", 0.001) * 1e9
        pace_t0 = 0
        now = time.monotonic_ns
        sems["ready"].release()
        ru0 = machine.rusage()
        for tt in times:
            tt.st[LOOP_T0] = float(now())
        for k in range(n_ticks):
            phase[PHASE] = PHASE_IDLE
            if (k == 0 or not lockstep and k % per_period == 0) and not _wait(release, ctl):
                return
            if ctl[STOP]:
                return
            first_in_period = k % per_period == 0
            rel = ctl[READY] if first_in_period else None
            last = k == n_ticks - 1
            phase[PHASE] = PHASE_DYNAMICS
            t0 = now()
            if k == 0:
                dyn.start(bus, scen.initial_state(robot))
                fault = 0
            else:
                fault = dyn.step(bus)
            t1 = now()
            t_dyn.add(k, t0, t1, last, rel)
            if fault:
                ctl[FAULT], ctl[FAULT_TASK], ctl[STOP] = fault, i_dyn, 1
                return
            if k % cycle == 0:  # the central task's turn (it faults the run itself)
                phase[PHASE] = PHASE_WAIT_CENTRAL
                to_central.release()
                if not _wait(from_central, ctl):
                    return
            phase[PHASE] = PHASE_JOINT
            t2 = now()
            if k == 0:
                joint.start(bus)
            fault = joint.step(bus, k)
            t3 = now()
            t_joint.add(k, t2, t3, last, rel)
            if fault:
                ctl[FAULT], ctl[FAULT_TASK], ctl[STOP] = fault, PROC_NAMES.index("joint"), 1
                return
            if pace:
                if k == 0:
                    pace_t0 = now()
                sched.sleep_until_ns(pace_t0 + int(round(k * servo_dt_ns)))
            ctl[TICKS] = k + 1
            if last:
                ctl[FINISHED] = 1
                sems["done"].release()
            elif not lockstep and (k + 1) % per_period == 0:
                sems["done"].release()
                phase[PHASE] = PHASE_IDLE
                t_dyn.publish_window()  # between periods, off the chain
                t_joint.publish_window()
            elif lockstep:
                t_dyn.publish_window()
                t_joint.publish_window()
        phase[PHASE] = PHASE_IDLE
    finally:
        _process_end(results, times, policy, ru0, "servo")
        del bus, stats
        detach(bus_shm, stats_shm)


def _central_main(cfg: dict, sems: dict, results) -> None:
    """The central controller's process: on each planning tick, released by the servo
    process, one CentralTask step on the bus (it records its own fault), then hands back."""
    bus, stats, bus_shm, stats_shm = _child_setup(cfg, "central")
    policy = {"policy": "SCHED_OTHER", "warnings": []}
    n_ticks, per_period, lockstep = cfg["n_ticks"], cfg["ticks_per_period"], cfg["lockstep"]
    tt = _TaskTimes("central", stats, cfg["warmup"] * per_period, lockstep)
    ru0 = machine.rusage()
    try:
        from spacearm.runners.plan import SolveSettings, solve_settings
        from spacearm.runners.tasks import CentralTask

        scen = load_scenario(cfg["scenario_path"], overrides=cfg.get("overrides"))
        warm = cfg.get("warm_start")  # the parent's, so both solve the same path
        warm = None if warm is None else (np.array(warm[0], dtype=float), warm[1])
        with solve_settings(SolveSettings(warm_start=warm)):
            task = CentralTask(scen.build_robot(), scen)
        cycle = task.timing.cycle_ticks
        if cfg["realtime"]:
            policy = sched.configure(cfg["prio"]["central"], cfg["cpu"], lock_memory=True,
                                     nice=cfg["nice"]["central"])
        _quiet_gc()
        ctl = bus.control
        st = tt.st
        wait, done = sems["cen"], sems["cen_done"]
        now = time.monotonic_ns
        sems["ready"].release()
        ru0 = machine.rusage()
        st[LOOP_T0] = float(now())
        for k in range(0, n_ticks, cycle):
            st[PHASE] = PHASE_IDLE
            if not _wait(wait, ctl):
                return
            st[PHASE] = PHASE_CENTRAL
            rel = ctl[READY] if k % per_period == 0 else None
            t0 = now()
            if k == 0:
                task.start(bus)
            fault = task.step(bus, k)
            t1 = now()
            tt.add(k, t0, t1, k + cycle >= n_ticks, rel)
            if fault:
                ctl[FAULT], ctl[FAULT_TASK], ctl[STOP] = fault, tt.index, 1
            st[PHASE] = PHASE_IDLE
            done.release()
            if fault:
                return
            tt.publish_window()
        while not (ctl[FINISHED] or ctl[STOP]):  # a process ends with the run, not before
            time.sleep(0.005)
    finally:
        _process_end(results, [tt], policy, ru0, "central")
        del bus, stats
        detach(bus_shm, stats_shm)


_PROCESS_MAIN = {"servo": _servo_main, "central": _central_main}
#: the tasks (statistics rows) of each process
_PROCESS_TASKS = {"clock": ("clock",), **TASK_PROCESSES}


def _process_tasks(proc: str) -> str:
    """'dynamics and joint tasks' for the servo process, 'central task', 'clock'."""
    kinds = _PROCESS_TASKS[proc]
    if proc == "clock":
        return "clock"
    return " and ".join(kinds) + (" tasks" if len(kinds) > 1 else " task")


def _stalled_task(stats: np.ndarray) -> int:
    """Which task holds the period up, from what the servo process says it is doing: the
    dynamics or the joint task, or waiting for the central task; idle (the release not picked
    up) counts as the dynamics task, the first of the chain."""
    phase = stats[PROC_NAMES.index("dynamics")][PHASE]
    name = {PHASE_WAIT_CENTRAL: "central", PHASE_JOINT: "joint"}.get(int(phase), "dynamics")
    return PROC_NAMES.index(name)


def _clock_main(cfg: dict, sems: dict, results) -> None:
    """The clock task: release one period of ticks at every absolute deadline; the watchdog.

    A period not done by its deadline is a miss. While the clock waits for a late period it
    counts the deadlines that pass; ``stall_misses`` of them in a row is a stall: with
    ``on_stall = "stop"`` the run fails (fault ``FAULT_STALL`` naming the late task), with
    ``"continue"`` it is counted and the clock resumes on the grid when the period ends. The
    clock also stops the run within a period if the supervisor has gone."""
    index = PROC_NAMES.index("clock")
    bus, stats, bus_shm, stats_shm = _child_setup(cfg, "clock")
    policy = {"policy": "SCHED_OTHER", "warnings": []}
    late_h = DurationHistogram()
    misses = 0
    stalls = 0
    stall_events: list[dict] = []
    miss_events: list[dict] = []  # the first 20 overruns: when, by how much, whose
    periods = cfg["periods"]
    p = 0
    parent = cfg["parent_pid"]
    k_stall = int(cfg.get("stall_misses", 10))
    stop_on_stall = cfg.get("on_stall", "stop") == "stop"
    ru0 = machine.rusage()
    try:
        if cfg["realtime"]:
            policy = sched.configure(cfg["prio"]["clock"], cfg["cpu"], lock_memory=True,
                                     nice=cfg["nice"]["clock"])
        _quiet_gc()
        ctl = bus.control
        st = stats[index]
        period = cfg["period_ns"]
        warm = cfg["warmup"]
        # spin the last stretch only under SCHED_FIFO (elsewhere it would just burn a core)
        spin = cfg["spin_ns"] if policy["policy"] == "SCHED_FIFO" else 0
        wait_s = min(0.05, max(period / 1e9, 0.001))
        t0 = sched.now_ns() + 20_000_000  # first deadline 20 ms from now
        ctl[READY] = float(t0)
        deadline = t0
        ru0 = machine.rusage()
        st[LOOP_T0] = float(sched.now_ns())
        while p < periods:
            sched.wait_until_ns(deadline, spin)
            woke = sched.now_ns()
            st[HEARTBEAT] = float(woke)
            if ctl[STOP] or not lifeline.supervisor_alive(parent):
                ctl[STOP] = 1
                break
            lat = woke - deadline
            if p >= warm or p == periods - 1 and late_h.n == 0:
                late_h.add(lat, p)
            if lat >= k_stall * period:  # the clock itself was held up (stopped, starved)
                stalls += 1
                if len(stall_events) < 100:
                    stall_events.append({"task": "clock", "t_s": float(bus.dyn_t[0]),
                                         "period": p, "late_s": lat / 1e9})
                if stop_on_stall:
                    ctl[FAULT] = FAULT_STALL
                    ctl[FAULT_TASK] = index
                    ctl[STOP] = 1
                    break
            if p > 0:
                # the previous period must be done by now, else it overran its deadline
                if not sems["done"].acquire(block=False):
                    late_task = PROC_NAMES[_stalled_task(stats)]
                    if p >= warm:
                        misses += 1
                        ctl[MISSES] = misses
                        st[3] = misses
                    stalled = False
                    while not sems["done"].acquire(timeout=wait_s):
                        st[HEARTBEAT] = float(sched.now_ns())
                        if ctl[STOP] or not lifeline.supervisor_alive(parent):
                            break
                        missed = 1 + (sched.now_ns() - deadline) // period
                        if missed >= k_stall and not stalled:
                            stalled = True
                            stalls += 1
                            task = _stalled_task(stats)
                            if len(stall_events) < 100:  # fixed memory: the first 100
                                stall_events.append({"task": PROC_NAMES[task],
                                                     "t_s": float(bus.dyn_t[0]),
                                                     "period": p})
                            if stop_on_stall:
                                ctl[FAULT] = FAULT_STALL
                                ctl[FAULT_TASK] = task
                                ctl[STOP] = 1
                                break
                    if ctl[STOP] or not lifeline.supervisor_alive(parent):
                        ctl[STOP] = 1
                        break
                    # resume on the grid: skip the deadlines that passed
                    now = sched.now_ns()
                    if p >= warm and len(miss_events) < 20:
                        miss_events.append({"period": p, "t_s": float(bus.dyn_t[0]),
                                            "task": late_task,
                                            "overrun_us": round((now - deadline) / 1e3, 1)})
                    skipped = max(0, (now - deadline) // period)
                    deadline += skipped * period
            ctl[READY] = float(deadline)  # this period's deadline (ns), for the tasks' lateness
            sems["dyn"].release()
            ctl[PERIODS] = p + 1
            st[0] = p + 1
            st[1] = lat / 1e3
            if p >= warm and st[1] > st[2]:
                st[2] = st[1]
            p += 1
            deadline += period
        # let the last period finish before this (highest-priority) process tears down
        while not ctl[STOP] and not sems["done"].acquire(timeout=0.05):
            st[HEARTBEAT] = float(sched.now_ns())
            if not lifeline.supervisor_alive(parent):
                break
    finally:
        _drop_priority()
        out = late_h.summary_us("lateness_")
        out.update({"periods": int(min(p, periods)), "misses": misses, "stalls": stalls,
                    "stall_events": stall_events, "miss_events": miss_events,
                    "policy": policy["policy"], "priority": policy.get("priority", 0),
                    "cpu": policy.get("cpu"), "warnings": policy.get("warnings", []),
                    "process": "clock", "machine": machine.rusage_delta(ru0)})
        results.put(("clock", out))
        del bus, stats
        detach(bus_shm, stats_shm)


# --------------------------------------------------------------------------- the supervisor
class Interrupted(Exception):
    pass


@dataclass
class _Plan:
    """What a run will do, validated before anything is started."""

    scen: Scenario
    timing: Timing
    robot: Any
    layout: BusLayout
    per_period: int
    duration: float
    n_ticks: int
    periods: int
    out_csv: Path | None
    #: ``--warm-start``: the global planner's start (coefficients, duration s) or None
    warm: tuple | None = None

    @property
    def servo_hz(self) -> float:
        return 1.0 / self.timing.servo_dt


def _plan(cfg: RtConfig, out_csv: str | Path | None) -> _Plan:
    """Load and check the scenario and the settings (InputError for bad ones)."""
    scen: Scenario = load_scenario(cfg.scenario_path, overrides=cfg.extra.get("overrides"))
    check_input(scen.path, "the scenario")  # no output of the run may be one of them
    check_input(scen.robot.urdf, "the robot's URDF")
    timing = Timing(scen)
    servo_hz = 1.0 / timing.servo_dt
    if not (math.isfinite(cfg.rate_hz) and cfg.rate_hz > 0):
        raise InputError(f"--rate: must be a positive number of Hz, got {cfg.rate_hz}")
    per_period = servo_hz / cfg.rate_hz
    if abs(per_period - round(per_period)) > 1e-9 or round(per_period) < 1:
        raise InputError(
            f"--rate {cfg.rate_hz:g}: the servo rate servo.rate_hz = {servo_hz:g} Hz must be a "
            "whole multiple of the clock rate"
        )
    per_period = int(round(per_period))
    if cfg.duration_s is not None and not (math.isfinite(cfg.duration_s)
                                           and cfg.duration_s > 0):
        raise InputError(f"--duration: must be a positive number of seconds, got "
                         f"{cfg.duration_s}")
    from spacearm.config.ranges import check_value

    if cfg.duration_s is not None:
        check_value("--duration", cfg.duration_s, "task.duration_s")
    robot = scen.build_robot()
    from spacearm.runners.plan import SolveSettings, read_warm_start, solve_settings, timed

    warm = None
    if cfg.extra.get("warm_start"):
        if scen.planner.algorithm != "optimal":
            raise InputError(f"--warm-start: only for the global planner (algorithm "
                             f"'optimal'), not {scen.planner.algorithm!r}")
        warm = read_warm_start(cfg.extra["warm_start"], robot)
    with solve_settings(SolveSettings(warm_start=warm)):
        # objective "time": solved here, and in the central task alike
        scen = timed(scen, robot)
    duration = scen.task.total_s if cfg.duration_s is None else cfg.duration_s
    n_ticks = int(round(duration / timing.servo_dt)) + 1
    if out_csv is not None:
        out_csv = check_output(out_csv, "--out", suffix=".csv")
    if not (isinstance(cfg.ring_rows, int) and 16 <= cfg.ring_rows <= 2**24):
        raise InputError(f"ring_rows {cfg.ring_rows!r}: expected a whole number 16..2**24")
    return _Plan(scen, timing, robot, BusLayout.for_joints(robot.n, ring_rows=cfg.ring_rows),
                 per_period, duration, n_ticks, -(-n_ticks // per_period), out_csv, warm)


def _check_watchdog(cfg: RtConfig, scen: Scenario) -> RtConfig:
    """The watchdog's settings: the command line's, else the scenario's."""
    from spacearm.config.ranges import check_value

    if cfg.stall_misses is None:
        cfg = replace(cfg, stall_misses=scen.simulation.stall_misses)
    if cfg.on_stall is None:
        cfg = replace(cfg, on_stall=scen.simulation.on_stall)
    check_value("--stall-misses", cfg.stall_misses, "simulation.stall_misses")
    if int(cfg.stall_misses) != cfg.stall_misses:
        raise InputError(f"--stall-misses: expected a whole number, got {cfg.stall_misses}")
    if cfg.on_stall not in ("stop", "continue"):
        raise InputError(f"--on-stall: expected stop or continue, got {cfg.on_stall!r}")
    return cfg


def _check_outputs(plan: _Plan, stats_path, monitor: dict | None) -> Path | None:
    """Every output, its size and the memory, and the monitor's port: before anything starts."""
    stats_path = check_output(stats_path, "--stats")
    record = monitor.get("record") if monitor else None
    if record is not None:
        check_output(record, "--record", suffix=".mcap")
    check_log_size(plan.scen, plan.out_csv, "rt", duration_s=plan.duration, record=record)
    check_memory(4 + (monitor is not None), plan.layout.nbytes)
    if monitor is not None and monitor.get("serve"):
        _check_port(int(monitor.get("port") or 0))
    return stats_path


def _check_port(port: int) -> None:
    """A monitor port that is taken is bad input, found before anything starts."""
    if not port:
        return
    import socket

    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(("127.0.0.1", int(port)))
    except OSError as exc:
        raise InputError(f"--port {port}: cannot serve the monitor on 127.0.0.1:{port} "
                         f"({exc.strerror or exc})") from None
    finally:
        sock.close()


def _child_config(cfg: RtConfig, plan: _Plan, seg: Segments, monitor: dict | None,
                  place: dict | None = None) -> dict:
    """The settings every child process gets (picklable)."""
    place = place or sched.placement()
    return {
        "layout": plan.layout.__dict__, "bus_name": seg.bus_name, "stats_name": seg.stats_name,
        "scenario_path": str(plan.scen.path), "overrides": cfg.extra.get("overrides"),
        "n_ticks": plan.n_ticks, "ticks_per_period": plan.per_period, "periods": plan.periods,
        "period_ns": int(round(1e9 / cfg.rate_hz)), "lockstep": cfg.lockstep,
        "warmup": 0 if cfg.lockstep else cfg.warmup, "realtime": cfg.realtime,
        # at most a tenth of the period: a longer spin would preempt the tasks' own work
        "spin_ns": int(min(cfg.spin_us * 1000, 0.1e9 / cfg.rate_hz)),
        "pace": bool(cfg.lockstep and monitor is not None), "servo_dt": plan.timing.servo_dt,
        "prio": dict(sched.PRIORITIES), "nice": dict(sched.NICE),
        "cpu": place["cpu"], "cpu_why": place["why"],
        "parent_pid": os.getpid(), "stall_misses": int(cfg.stall_misses),
        "on_stall": cfg.on_stall, "defer_log": bool(cfg.defer_log),
        "warm_start": None if plan.warm is None else (plan.warm[0].tolist(), plan.warm[1]),
    }


def _start_tasks(ctx, child_cfg: dict, sems: dict, results, procs: dict,
                 stop_signal: list[int]) -> None:
    """Start the task processes (:data:`TASK_PROCESSES`) into ``procs``, all at once, and
    wait until all are built and attached (before the first deadline)."""
    for proc in TASK_PROCESSES:
        p = ctx.Process(target=_PROCESS_MAIN[proc], args=(child_cfg, sems, results),
                        name=f"spacearm-{proc}", daemon=True)
        p.start()
        procs[proc] = p
    ready = 0
    t_wait = time.monotonic() + 120.0
    while ready < len(TASK_PROCESSES):
        if sems["ready"].acquire(timeout=0.05):
            ready += 1
        dead = [k for k, p in procs.items() if not p.is_alive()]
        if dead:
            raise RuntimeError(f"the {_process_tasks(dead[0])} process died during start-up "
                               f"(exit code {procs[dead[0]].exitcode})")
        if stop_signal:
            raise Interrupted(f"stopped by {signal.Signals(stop_signal[0]).name}")
        if time.monotonic() > t_wait:
            raise RuntimeError("the task processes did not start within 120 s")


class RowsLost(RuntimeError):
    """The supervisor fell more than the ring's rows behind: rows of the log are gone."""


class _Drain:
    """The parent's reader of the bus's log rows: into the log writer (if any), counted, and
    through the run's summary and watchers (the verdict's, as in ``simulate --dynamic``).

    It tells the bus how far it has read (the lock-step run's back-pressure waits for it).
    Rows overwritten before it read them are never ignored: the first loss raises
    :class:`RowsLost` with the count (the run fails, the log keeps the rows before the gap)
    and nothing after the gap is written."""

    def __init__(self, bus: Bus, writer, progress, completer=None, *, robot=None,
                 scen: Scenario | None = None) -> None:
        self.bus, self.writer, self.progress = bus, writer, progress
        #: fills the log-only columns the joint task leaves to the logger (RowCompleter)
        self.completer = completer
        self.head = 0
        self.rows = 0
        self.summary = self.limits = self.servo = None
        if robot is not None and scen is not None:
            from spacearm.runners.dynamic import servo_watch
            from spacearm.runners.watch import LimitWatch, clearance_watch
            from spacearm.telemetry.summary import RunSummary

            self.summary = RunSummary(robot.n, "dynamic")
            self.limits = LimitWatch(robot, dynamic=True,
                                     on_joint_limit=scen.robot.on_joint_limit,
                                     clearance=clearance_watch(scen, robot, dynamic=True))
            self.servo = servo_watch(robot, scen)
        #: rows overwritten before they were read (counted to the end of the run)
        self.lost = 0

    def __call__(self, report: bool = True) -> None:
        rows, self.head, lost = self.bus.rows_since(self.head)
        self.bus.taken(self.head)
        if lost or self.lost:  # the rows after a gap are not written either
            first = not self.lost
            self.lost += lost + len(rows)
            if first:
                raise RowsLost(self.message())
            return
        if len(rows):
            if self.completer is not None:
                self.completer.fill(rows)
            if self.summary is not None:
                self.summary.update(rows)
                self.limits.update(rows)
                self.servo.update(rows)
            if self.writer is not None and self.writer.error is None:
                self.writer.write_rows(rows)
            self.rows += len(rows)
            if report and self.progress is not None:
                self.progress(rows[-1][0])

    def message(self) -> str:
        R = self.bus.layout.ring_rows
        return (f"{self.lost} log rows lost (the supervisor fell more than {R} rows behind "
                f"the run); the log keeps the {self.rows} rows before the gap")


def _supervise(bus: Bus, procs: dict, drain: _Drain, period_s: float,
               stop_signal: list[int], mon, stall_misses: int, foreign: dict,
               robot: Any = None, scen: Scenario | None = None,
               clock_watch: ClockWatch | None = None) -> tuple[str, str]:
    """Drain the rows until the run finishes, faults, stalls, is stopped, loses a process or
    its recording; returns (status, reason). Notes the other real-time processes seen."""
    ours = {os.getpid(), *(p.pid for p in procs.values())}
    if mon is not None:
        ours.add(mon.proc.pid)
    next_scan = 0.0
    while True:
        time.sleep(min(0.02, period_s))
        if time.monotonic() >= next_scan:  # other real-time runs competing for the CPU
            next_scan = time.monotonic() + 2.0
            foreign.update(machine.foreign_rt_processes(ours))
            lifeline.restore_resource_tracker()  # killed? a new one, told our resources
        drain()
        if bus.control[FINISHED]:
            return "completed", ""
        stalled = clock_watch.check(bus, procs) if clock_watch is not None else ""
        if stalled:  # the clock itself holds the run up (stopped, or starved of the CPU)
            return "failed", stalled
        if bus.control[STOP] and bus.control[FAULT]:
            return "failed", fault_reason(bus, stall_misses, robot, scen)
        if stop_signal:
            return "interrupted", f"stopped by {signal.Signals(stop_signal[0]).name}"
        if mon is not None:
            err = mon.poll_error()
            if err is not None:
                return "failed", err
        dead = [k for k, p in procs.items() if not p.is_alive() and p.exitcode != 0]
        dead += [k for k, p in procs.items()
                 if k != "clock" and not p.is_alive() and p.exitcode == 0
                 and not bus.control[FINISHED]]
        if dead:
            code = procs[dead[0]].exitcode
            bus.control[FAULT] = FAULT_DIED
            bus.control[FAULT_TASK] = PROC_NAMES.index(_PROCESS_TASKS[dead[0]][0])
            also = (f"; its process ran the {_process_tasks(dead[0])}"
                    if len(_PROCESS_TASKS[dead[0]]) > 1 else "")
            return "failed", fault_reason(bus) + f" (exit code {code}{also})"


class ClockWatch:
    """The supervisor's watchdog over the clock (which watches the tasks): a clock whose
    heartbeat is older than ``2 (stall_misses + 1)`` periods (and 0.1 s) is stalled - stopped,
    or starved of the CPU, so its own watchdog cannot see it (a clock waiting for a late
    period keeps beating: that stall is the late task's). With ``on_stall = "stop"`` the run
    fails (fault ``FAULT_STALL``, task "clock"); with ``"continue"`` each such episode is
    counted (:attr:`events`) and the run goes on. Lock-step runs have no clock."""

    def __init__(self, period_s: float, stall_misses: int, stop: bool,
                 stats: np.ndarray) -> None:
        self.limit_ns = (2 * (stall_misses + 1) * period_s + 0.1) * 1e9
        self.stall_misses = stall_misses
        self.stop = stop
        self.beat = stats[PROC_NAMES.index("clock")]
        self.events: list[dict] = []
        self._in_episode = False

    def check(self, bus: Bus, procs: dict) -> str:
        """The failure's reason when the run must stop for a stalled clock, else ``""``."""
        beat = float(self.beat[HEARTBEAT])
        if procs.get("clock") is None or bus.control[STOP] or not beat:
            return ""
        late_ns = sched.now_ns() - beat
        if late_ns < self.limit_ns:
            self._in_episode = False
            return ""
        if self._in_episode:
            return ""
        self._in_episode = True
        what = (f"t={bus.dyn_t[0]:.3f} s: clock task: stalled (not awake for {late_ns / 1e9:.3g} "
                f"s; {self.stall_misses} consecutive deadlines missed)")
        if len(self.events) < 100:
            self.events.append({"task": "clock", "t_s": float(bus.dyn_t[0]),
                                "late_s": late_ns / 1e9, "seen_by": "supervisor"})
        if not self.stop:
            return ""
        bus.control[FAULT] = FAULT_STALL
        bus.control[FAULT_TASK] = PROC_NAMES.index("clock")
        bus.control[STOP] = 1
        return what


def _stop_all(bus: Bus, sems: dict, procs: dict, rate_hz: float) -> None:
    """Raise the stop flag, wake every process, join them (terminate the late ones)."""
    bus.control[STOP] = 1
    for s in sems.values():  # wake everybody so they see the stop flag
        for _ in range(4):
            s.release()
    # a cooperative stop: each process finishes its period and hands in its statistics; give a
    # loaded machine time for that before terminating (a terminated task reports nothing)
    t_end = time.monotonic() + max(2.0 / rate_hz, 2.0)
    for p in procs.values():
        p.join(max(0.0, t_end - time.monotonic()))
    for p in procs.values():
        if p.is_alive():
            p.terminate()
            p.join(1.0)
        if p.is_alive():  # stopped (SIGSTOP) or stuck: SIGKILL works on those too
            p.kill()
            p.join(2.0)


def _collect_stats(results, procs: dict) -> dict[str, Any]:
    """Each process's statistics: wait for every process that ended normally (it put its
    result before exiting), then take whatever else is there."""
    stats: dict[str, Any] = {}
    expected = {t for k, p in procs.items() if p.exitcode == 0 for t in _PROCESS_TASKS[k]}
    t_end = time.monotonic() + 5.0
    while True:
        waiting = expected - stats.keys()
        timeout = max(0.0, t_end - time.monotonic()) if waiting else 0.05
        try:
            kind, out = results.get(timeout=timeout)
        except Exception:
            break
        stats[kind] = out
    return stats


#: what the --stats file has and the run log's sidecar (``summary.rt``) does not: the timing
#: details of each task and of the overruns
_STATS_ONLY = ("tasks", "miss_events")


def _result(cfg: RtConfig, plan: _Plan, bus: Bus, child_cfg: dict, stats: dict, rows: int,
            status: str, reason: str, qos_held: bool, machine_report: dict) -> dict[str, Any]:
    """The run's statistics (the ``--stats`` file; the sidecar's ``summary.rt`` less
    ``tasks``)."""
    misses = int(bus.control[MISSES])
    cycles = int(bus.control[PERIODS]) if not cfg.lockstep else \
        -(-int(bus.control[TICKS]) // plan.per_period)
    policies = {k: v.get("policy", "?") for k, v in stats.items()}
    warnings = sorted({w for v in stats.values() for w in v.get("warnings", [])})
    policy = "SCHED_FIFO" if policies and all(v == "SCHED_FIFO" for v in policies.values()) \
        else ("mixed" if "SCHED_FIFO" in policies.values() else "SCHED_OTHER")
    clock = stats.get("clock", {})
    return {
        "rate_hz": cfg.rate_hz, "cycles": cycles, "misses": misses, "policy": policy,
        "lockstep": cfg.lockstep, "servo_rate_hz": plan.servo_hz,
        "ticks_per_period": plan.per_period,
        "ticks": int(bus.control[TICKS]), "warmup_cycles": child_cfg["warmup"],
        "duration_s": plan.duration, "rows": rows, "status": status, "reason": reason,
        "stall_misses": int(cfg.stall_misses), "on_stall": cfg.on_stall,
        "stalls": int(clock.get("stalls", 0)), "stall_events": clock.get("stall_events", []),
        "miss_events": clock.get("miss_events", []),
        "policies": policies, "warnings": warnings, "cpu_dma_latency_us": (
            0 if qos_held else None),
        "machine": machine_report,
        "tasks": {k: stats.get(k, {}) for k in PROC_NAMES if k in stats},
    }


def _verdict(plan: _Plan, bus: Bus, drain: _Drain, stats: dict, clock_watch,
             status: str, reason: str, opt_record: dict | None, cfg: RtConfig):
    """The run's summary and verdict (:mod:`spacearm.runners.outcome`), from the rows the
    supervisor drained and the processes' statistics: the checks of ``simulate --dynamic`` in
    the same order, plus the real-time ones (stalls of any task or of the clock)."""
    from spacearm.model.robot import State
    from spacearm.runners.dynamic import verdict_facts
    from spacearm.runners.outcome import RunFacts
    from spacearm.runners.plan import finish_run

    scen, robot = plan.scen, plan.robot
    facts = RunFacts(t_task_s=scen.task.total_s)
    if status == "interrupted":
        facts.interrupted = reason
    elif status != "completed":
        facts.stop = reason
    s = drain.summary.to_dict()
    s.update(drain.servo.to_dict())
    clock = stats.get("clock", {})
    events = list(clock.get("stall_events", [])) + list(clock_watch.events if clock_watch
                                                        else [])
    stalls = int(clock.get("stalls", 0)) + len(clock_watch.events if clock_watch else [])
    if stalls and not facts.stop:
        ev = ", ".join(f"{e['task']} at t={e['t_s']:.3f} s" for e in events[:3])
        facts.stalls.append(f"{stalls} stall(s) of {int(cfg.stall_misses)} consecutive missed "
                              f"deadlines (on_stall = {cfg.on_stall}): {ev}")
    verdict_facts(facts, drain.servo, robot, scen, s)
    final = State(robot.n, bus.x.copy())
    judged = _with_final_targets(scen, bus, facts, s)
    out = finish_run(judged, robot, s, facts, final, robot.workspace(), drain.limits, opt_record,
                     t_end=float(bus.dyn_t[0]), has_rows=drain.rows > 0)
    return s, out


def _with_final_targets(scen: Scenario, bus: Bus, facts, summary: dict) -> Scenario:
    """The scenario the run is judged by: with the targets last set through the monitor (the
    global planner re-planned to them), noted in the result, else the scenario itself."""
    from spacearm.runners.tasks import targets_of

    disp, rpy = targets_of(bus.get_params())
    task = scen.task
    if scen.planner.algorithm != "optimal" or (disp, rpy) == targets_of(default_params(scen)):
        return scen
    new_task = replace(task, ee_displacement_m=disp,
                       base_attitude_rad=None if task.reactionless else rpy)
    summary["targets_set_through_monitor"] = {
        "ee_displacement_mm": [1000.0 * v for v in disp],
        "base_attitude_deg": [math.degrees(v) for v in rpy]}
    facts.notes.append("judged against the targets last set through the monitor "
                       f"(end-effector displacement {[round(1000.0 * v, 3) for v in disp]} mm, "
                       f"base attitude {[round(math.degrees(v), 4) for v in rpy]} deg)")
    return replace(scen, task=new_task)


def run_rt(
    cfg: RtConfig,
    out_csv: str | Path | None = None,
    stats_path: str | Path | None = None,
    *,
    monitor: dict | None = None,
    progress=None,
    say=None,
) -> dict[str, Any]:
    """Run the real-time simulation; returns the statistics (also written to ``stats_path``).

    ``say``: called with a line of start-up and shut-down progress (the command prints
    them); ``progress``: called with the simulated time of the rows drained.

    Raises :class:`spacearm.errors.InputError` for bad settings, found before anything
    starts: the rates, the duration, the watchdog, the output paths, the size of the log
    against the free disk, the memory, the monitor's port (and a monitor that cannot start).
    The returned dict has the run's outcome, ``status`` ("met", "missed", "failed",
    "interrupted"; :mod:`spacearm.runners.outcome`) and ``reason``, and its ``summary``; an
    output that could not be written completely (the log, the statistics, the recording)
    makes the run ``failed`` with the file and why.
    """
    t_start = time.monotonic()
    say = say or (lambda msg: None)
    ctx = launcher.context()  # the fork server imports while we check the scenario
    plan = _plan(cfg, out_csv)
    cfg = _check_watchdog(cfg, plan.scen)
    stats_path = _check_outputs(plan, stats_path, monitor)
    scen, timing, robot = plan.scen, plan.timing, plan.robot
    place = sched.placement()
    seg = Segments(plan.layout, back_pressure=cfg.lockstep)  # lock-step: no row ever lost
    sems = {k: ctx.Semaphore(0) for k in ("dyn", "cen", "cen_done", "done", "ready")}
    results = ctx.Queue()
    child_cfg = _child_config(cfg, plan, seg, monitor, place)
    seg.bus.set_params(default_params(scen))
    bus = seg.bus
    writer = None
    status, reason = "completed", ""
    procs: dict[str, Any] = {}
    stop_signal: list[int] = []
    input_error: InputError | None = None

    def on_signal(signum, frame):  # noqa: ARG001
        stop_signal.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    # no deep idle states while the run lasts (waking from them costs hundreds of us here)
    qos_fd = sched.hold_cpu_latency(0) if cfg.realtime and not cfg.lockstep else None
    drain = _Drain(bus, None, progress, RowCompleter(robot, scen) if cfg.defer_log else None,
                   robot=robot, scen=scen)
    clock_watch = None if cfg.lockstep else ClockWatch(1.0 / cfg.rate_hz,
                                                       int(cfg.stall_misses),
                                                       cfg.on_stall == "stop", seg.stats)
    mon = None
    opt_record = None
    if scen.planner.algorithm == "optimal":  # solved here for the record (and in the central
        from spacearm.runners.plan import (  # task, deterministically, again)
            SolveSettings,
            build_controller,
            optimal_record,
            solve_settings,
        )

        with solve_settings(SolveSettings(warm_start=plan.warm)):
            opt_record = optimal_record(build_controller(scen, robot))
    machine0 = machine.snapshot()
    foreign: dict[int, dict] = {}
    affinity = _keep_off(place)  # the supervisor off the real-time CPU while the run lasts
    tracer = preemption.Tracer()  # who preempted the run's processes (root: tracefs)
    preempted_by = None
    if not cfg.lockstep:
        tracer.start()
    try:
        where = (f"CPU {place['cpu']}" if place["cpu"] is not None else "the only CPU")
        say(f"starting the task processes ({', '.join(_process_tasks(k) for k in TASK_PROCESSES)})"
            + (", the clock" if not cfg.lockstep else "") + (" and the monitor" if monitor
                                                           else "") + f" on {where}")
        if monitor is not None:  # a port or a recording it cannot open stops us before the run
            mon = start_monitor_process(ctx, child_cfg, scen, monitor)
        _start_tasks(ctx, child_cfg, sems, results, procs, stop_signal)
        if mon is not None:
            msg = mon.wait_ready(60.0, lambda: bool(stop_signal))
            if msg is not None:
                raise InputError(msg)
        if plan.out_csv is not None:
            meta = {"simulation": "rt-lockstep" if cfg.lockstep else "rt",
                    "rate_hz": cfg.rate_hz, "dt_s": scen.planner.dt_s,
                    "servo_dt_s": timing.servo_dt, "dynamics_dt_s": timing.dyn_dt}
            if opt_record is not None:
                meta["optimal"] = opt_record
            meta["plant"] = plant_of(robot, scen).record()
            writer = drain.writer = open_run_log(plan.out_csv, robot, scen, dynamic=True,
                                                 meta=meta)
        if cfg.lockstep:
            sems["dyn"].release()
        else:
            p = ctx.Process(target=_clock_main, args=(child_cfg, sems, results),
                            name="spacearm-clock", daemon=True)
            p.start()
            procs["clock"] = p
        names = {p.pid: ("servo" if k == "servo" else k) for k, p in procs.items()}
        if mon is not None:
            names[mon.proc.pid] = "monitor"
        tracer.watch(names)
        say(f"running after {time.monotonic() - t_start:.2f} s of start-up: "
            f"{plan.duration:g} s simulated"
            + (" in lock-step" if cfg.lockstep else f", clock at {cfg.rate_hz:g} Hz"))
        pidfile = os.environ.get("SPACEARM_RT_PIDS")
        if pidfile:  # an operations/testing hook: where the processes are, once running
            pids = {k: p.pid for k, p in procs.items()}
            for proc, kinds in TASK_PROCESSES.items():  # each task's process
                for kind in kinds:
                    pids[kind] = procs[proc].pid
            if mon is not None:
                pids["monitor"] = mon.proc.pid
            Path(pidfile).write_text(json.dumps({
                **pids, "supervisor": os.getpid(), "forkserver": launcher.server_pid(),
                "segments": [seg.bus_name, seg.stats_name],
                "semaphores": [getattr(s._semlock, "name", None) for s in sems.values()]}))
        status, reason = _supervise(bus, procs, drain, 1.0 / cfg.rate_hz, stop_signal, mon,
                                    int(cfg.stall_misses), foreign, robot=robot,
                                    scen=scen, clock_watch=clock_watch)
    except Interrupted as exc:
        status, reason = "interrupted", str(exc)
    except RuntimeError as exc:
        status, reason = "failed", str(exc)
    except InputError as exc:
        status, reason = "failed", str(exc)
        input_error = exc
    except OutputError as exc:  # the run log could not be written: stop now
        status, reason = "failed", str(exc)
    finally:
        t_stop = time.monotonic()
        t_end_ns = float(time.monotonic_ns())
        windows = {}
        for k, p in procs.items():
            t0_ns = float(seg.stats[PROC_NAMES.index(_PROCESS_TASKS[k][0])][LOOP_T0])
            if t0_ns > 0:
                windows[p.pid] = (t0_ns, t_end_ns)
        preempted_by = tracer.stop(windows)
        _stop_all(bus, sems, procs, cfg.rate_hz)
        _restore_affinity(affinity)
        with contextlib.suppress(OutputError, RowsLost):
            drain(report=False)
        if drain.lost and input_error is None:  # never a success with rows missing
            keep = [reason] if reason and "log rows lost" not in reason else []
            status, reason = "failed", "; ".join([*keep, drain.message()])
        stats = _collect_stats(results, procs)
        summary, outcome = _verdict(plan, bus, drain, stats, clock_watch, status, reason,
                                    opt_record, cfg)
        status, reason = outcome.status, outcome.reason
        mreport = {**machine.report(machine0, machine.snapshot(), child_cfg["cpu"]),
                   "rt_cpu": child_cfg["cpu"], "rt_cpu_why": child_cfg["cpu_why"],
                   "foreign_rt_processes": len(foreign),
                   "foreign_rt": [{"pid": k, **v} for k, v in list(foreign.items())[:10]]}
        _attribute(stats, procs, preempted_by, tracer, mreport)
        result = _result(cfg, plan, bus, child_cfg, stats, drain.rows, status, reason,
                         qos_fd is not None, mreport)
        result["summary"] = summary
        out_errors: list[str] = []
        if writer is not None:
            if input_error is not None:  # nothing ran: no rows, so nothing is published
                with contextlib.suppress(OutputError):
                    writer.close(status="failed", reason=reason)
            else:
                try:
                    writer.close(status=status, reason=reason, summary={**summary, "rt": {
                        k: v for k, v in result.items() if k not in _STATS_ONLY}})
                except OutputError as exc:
                    out_errors.append(str(exc))
        if mon is not None:
            mon.send_outcome({"status": status, "reason": reason,
                              **{k: summary[k] for k in ("target_attitude_error_deg",
                                                         "target_ee_error_mm", "acceptance")
                                 if k in summary}})
            _finish_monitor(mon, monitor, result, stop_signal)
            err = mon.poll_error()
            if err is not None and err not in (reason, *out_errors):
                out_errors.append(err)
        if out_errors and input_error is None:  # an output not written: the run failed
            result["status"] = status = "interrupted" if status == "interrupted" else "failed"
            result["reason"] = reason = "; ".join(
                ([reason] if reason and reason not in out_errors else []) + out_errors)
        if stats_path is not None and input_error is None:
            try:
                write_text(stats_path, json.dumps(result, indent=1), "the statistics")
            except OutputError as exc:
                result["status"] = "failed"
                result["reason"] = (f"{result['reason']}; " if result["reason"] else "") + str(exc)
        del bus
        drain.bus = None  # type: ignore[assignment]
        seg.bus = None  # type: ignore[assignment]
        seg.stats = None  # type: ignore[assignment]
        lifeline.restore_resource_tracker()  # unlinking unregisters: with a tracker that knows
        seg.close()
        for s, h in old.items():
            signal.signal(s, h)
        if qos_fd is not None:
            os.close(qos_fd)
        say(f"stopped in {time.monotonic() - t_stop:.2f} s")
    if input_error is not None:
        raise input_error
    return result


def _attribute(stats: dict, procs: dict, preempted_by, tracer, mreport: dict) -> None:
    """Each task's ``preempted_by`` (who the CPU went to when its process was switched away
    while runnable, from the scheduler's trace) beside its ``involuntary_switches``."""
    mreport["preemption_trace"] = ("sched_switch (tracefs)" if preempted_by is not None
                                   else tracer.note or "not traced")
    if preempted_by is not None:
        mreport["preemption_trace_lost"] = tracer.lost
    for proc, p in procs.items():
        by = None if preempted_by is None else dict(
            sorted(preempted_by.get(p.pid, {}).items(), key=lambda kv: -kv[1]))
        for kind in _PROCESS_TASKS.get(proc, ()):
            if kind in stats:
                stats[kind]["preempted_by"] = by


def _keep_off(place: dict):
    """Move this process (the supervisor) off the real-time CPU; returns what to restore."""
    if place.get("cpu") is None or not place.get("others"):
        return None
    try:
        before = os.sched_getaffinity(0)
        os.sched_setaffinity(0, place["others"])
        return before
    except OSError:
        return None


def _restore_affinity(before) -> None:
    if before is not None:
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, before)


def _finish_monitor(mon, opts: dict, result: dict, stop_signal: list) -> None:
    """After the run: a serving monitor stays up (final state shown) until Ctrl-C/SIGTERM; a
    recorder-only monitor finishes its file."""
    if opts.get("serve") and not stop_signal and mon.proc.is_alive():
        print(format_stats(result), flush=True)
        print("rt: run over; the monitor keeps serving the final state - Ctrl-C to quit",
              flush=True)
        while not stop_signal and mon.proc.is_alive():
            time.sleep(0.1)
    elif not opts.get("serve"):
        mon.wait(10.0)
    mon.stop()


def format_stats(r: dict[str, Any]) -> str:
    s = r.get("summary") or {}
    targets = ""
    if "target_attitude_error_deg" in s:
        acc = s.get("acceptance", {})
        targets = (f"; from the targets: attitude {s['target_attitude_error_deg']:.4f} deg "
                   f"(tolerance {acc.get('attitude_tolerance_deg', math.nan):g}), end-effector "
                   f"{s['target_ee_error_mm']:.3f} mm (tolerance "
                   f"{acc.get('ee_tolerance_mm', math.nan):g})")
    lines = [f"rt: {r['status']}" + (f": {r['reason']}" if r["reason"] else "") + targets
             + f"; {r['cycles']} cycles at {r['rate_hz']:g} Hz"
             + (" (lockstep)" if r["lockstep"] else "")
             + f", misses {r['misses']}, policy {r['policy']}, rows {r['rows']}"]
    for w in r.get("warnings", []):
        lines.append(f"rt: warning: {w}")
    if r.get("stalls"):
        ev = ", ".join(f"{e['task']} at t={e['t_s']:.3f} s" for e in r["stall_events"][:5])
        lines.append(f"rt: {r['stalls']} stall(s) of {r['stall_misses']} consecutive missed "
                     f"deadlines ({r['on_stall']}): {ev}")
    for k, v in r["tasks"].items():
        if not v:
            continue
        m = v.get("machine", {})
        ivcsw = f"   preempted {m.get('involuntary_switches', 0)}x" if m else ""
        by = v.get("preempted_by")
        if by:
            ivcsw += " (" + ", ".join(f"{n} by {w}" for w, n in list(by.items())[:3]) + ")"
        if k == "clock":
            lines.append(f"  {k:<9} lateness p50 {v.get('lateness_p50_us', 0):8.1f} us  "
                         f"p99 {v.get('lateness_p99_us', 0):8.1f}  max "
                         f"{v.get('lateness_max_us', 0):8.1f}{ivcsw}")
        else:
            lines.append(f"  {k:<9} exec p50 {v.get('p50_us', 0):8.1f} us  p99 "
                         f"{v.get('p99_us', 0):8.1f}  max {v.get('max_us', 0):8.1f}   "
                         f"lateness p99 {v.get('lateness_p99_us', 0):8.1f}{ivcsw}")
    mc = r.get("machine")
    if mc:
        thr = mc.get("cgroup_throttled_periods")
        rt_b = (f"{mc['rt_runtime_us']}/{mc['rt_period_us']} us"
                if mc.get("rt_runtime_us") is not None else "?")
        lines.append(
            f"  machine   steal {mc.get('steal_s', 0):.3f} s"
            + (f" (rt cpu {mc['steal_rt_cpu_s']:.3f} s)" if "steal_rt_cpu_s" in mc else "")
            + (f", cgroup throttled {thr} periods ({mc['cgroup_throttled_s']:.3f} s)"
               if thr is not None else ", cgroup throttling n/a")
            + f", rt budget {rt_b}"
            + (f", other real-time processes {mc['foreign_rt_processes']} ("
               + ", ".join(f"{e['comm']} {e['policy']} {e['priority']} cpu{e['cpu']}"
                           for e in mc.get("foreign_rt", [])[:3]) + ")"
               if mc.get("foreign_rt_processes") else ""))
    return "\n".join(lines)


def main_entry(args) -> int:  # used by the CLI
    cfg = RtConfig(scenario_path=args.scenario, rate_hz=args.rate, duration_s=args.duration,
                   lockstep=args.lockstep,
                   stall_misses=getattr(args, "stall_misses", None),
                   on_stall=getattr(args, "on_stall", None))
    if getattr(args, "algorithm", None):
        cfg.extra["overrides"] = {"planner.algorithm": args.algorithm}
    if getattr(args, "warm_start", None):
        cfg.extra["warm_start"] = args.warm_start
    ring = os.environ.get("SPACEARM_RT_RING_ROWS")  # a testing hook: a small ring
    if ring:
        try:
            cfg.ring_rows = int(ring)
        except ValueError:
            raise InputError(f"SPACEARM_RT_RING_ROWS={ring!r}: expected a whole number") from None
    monitor = None
    if getattr(args, "monitor", False) or getattr(args, "record", None):
        monitor = {"port": getattr(args, "port", 0) or 0, "record": getattr(args, "record", None),
                   "serve": bool(getattr(args, "monitor", False)),
                   "allow_embed": bool(getattr(args, "allow_embed", False))}
    from spacearm.runners.outcome import exit_status

    try:
        r = run_rt(cfg, args.out, args.stats, monitor=monitor,
                   say=lambda msg: print(f"rt: {msg}", flush=True))
    finally:
        launcher.stop()  # nothing of the run outlives the command
    if not (monitor and monitor["serve"]) or r["status"] not in ("met", "missed"):
        print(format_stats(r))
    if r["status"] == "met":
        return 0
    print(f"spacearm: rt {r['status']}: {r['reason']}", file=sys.stderr)
    return exit_status(r["status"], r["reason"])
