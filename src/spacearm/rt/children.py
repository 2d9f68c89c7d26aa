"""The child processes of ``spacearm rt``: the clock and the task processes of the paper's
three tasks (paper sec. 4.1, Figs. 3 and 6), their entry points and what configures them.

It owns :class:`ChildConfig` (every setting a child gets, frozen and picklable: the processes
are forks of the fork server, :mod:`.launcher`, and get it pickled), the processes and the
tasks each runs (:data:`TASK_PROCESSES`), the slots of the statistics segment the children
write (:data:`PHASE`, :data:`LOOP_T0`, :data:`HEARTBEAT`) and the entry points
(:func:`servo_main`, :func:`central_main`, :func:`clock_main`).

Timing model. The servo tick (``1 / servo.rate_hz``) is the unit of work: on every tick the
tasks run in the paper's order, dynamics -> central controller -> joint controller. The two
servo-rate tasks share one process (:func:`servo_main`), which on every ``planner.dt_s``-th
tick hands the tick to the central controller's process (:func:`central_main`) and waits for
it; the dynamics task steps at its own sub-rate inside its tick. The clock (:func:`clock_main`)
runs at ``--rate`` and releases ``servo.rate_hz / rate`` ticks per period; the period's work
must finish before the next deadline, else it is an overrun (counted, not fatal; the clock
waits for the late period and resumes at the next deadline); it is also the tasks' watchdog.
"""

from __future__ import annotations

import os
import signal
import time
from dataclasses import dataclass
from multiprocessing import shared_memory
from typing import Any

import numpy as np

from spacearm.config.scenario import load_scenario
from spacearm.rt import machine, sched
from spacearm.rt.histogram import DurationHistogram
from spacearm.runners.tasks import FAULT_STALL, plant_of
from spacearm.telemetry import lifeline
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

#: the clock's heartbeat (ns, monotonic): the last slot of its row of the statistics segment,
#: written whenever it wakes (from its deadline, or from its wait for a late period)
HEARTBEAT = STATS_FIELDS - 1


@dataclass(frozen=True)
class ChildConfig:
    """What every child process (the clock, the task processes, the monitor) is told: built
    once by the supervisor before anything starts, frozen, and pickled to each child."""

    #: the bus's layout (joints, row width, ring rows); each child attaches its own view
    layout: BusLayout
    #: the shared-memory segments' names: the bus, and the processes' statistics
    bus_name: str
    stats_name: str
    #: the scenario file each child loads, and the command line's overrides of it
    #: (``--algorithm``: ``{"planner.algorithm": name}``), or None
    scenario_path: str
    overrides: dict[str, Any] | None
    #: servo ticks of the run (its duration / the servo period, plus the first)
    n_ticks: int
    #: servo ticks the clock releases per period (the servo rate / the clock rate)
    ticks_per_period: int
    #: the clock's periods of the run (ceil(n_ticks / ticks_per_period))
    periods: int
    #: the clock's period (ns)
    period_ns: int
    #: no clock: the tasks chained as fast as they go
    lockstep: bool
    #: periods at the start left out of the timing statistics (0 in lock-step)
    warmup: int
    #: request SCHED_FIFO, mlockall and the CPU affinity
    realtime: bool
    #: how long the clock spins before each deadline (ns; SCHED_FIFO only)
    spin_ns: int
    #: a lock-step run paced at the servo rate (so that a monitor can follow it)
    pace: bool
    #: the servo period (s)
    servo_dt: float
    #: each process's SCHED_FIFO priority and nice value, by process ("clock", "servo",
    #: "central"; :data:`spacearm.rt.sched.PRIORITIES`, :data:`spacearm.rt.sched.NICE`)
    prio: dict[str, int]
    nice: dict[str, int]
    #: the real-time CPU (None: not pinned) and why it was chosen
    cpu: int | None
    cpu_why: str
    #: the supervisor's pid: every child dies with it (:mod:`spacearm.telemetry.lifeline`)
    parent_pid: int
    #: the watchdog: this many deadlines missed in a row is a stall (periods); on a stall
    #: "stop" fails the run, "continue" counts it
    stall_misses: int
    on_stall: str
    #: the joint task leaves the log-only columns to the supervisor (and to the monitor)
    defer_log: bool
    #: ``--warm-start``: the global planner's start (coefficients, duration s) or None
    warm_start: tuple[list[float], float] | None


def _attach(name: str) -> shared_memory.SharedMemory:
    """Attach to a segment the supervisor created. Spawned children share the supervisor's
    resource tracker, so the (idempotent) registration here is undone by the supervisor's
    unlink; if the supervisor itself is killed, the tracker unlinks the segment."""
    return shared_memory.SharedMemory(name)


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


def _child_setup(cfg: ChildConfig, name: str) -> tuple[Any, Any, Any, Any]:
    lifeline.hold(cfg.parent_pid)  # SIGKILL with the supervisor, whatever it does
    sched.set_name(f"sa-{name}")
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the supervisor coordinates shutdown
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    layout = cfg.layout
    bus_shm = _attach(cfg.bus_name)
    stats_shm = _attach(cfg.stats_name)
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


def servo_main(cfg: ChildConfig, sems: dict, results) -> None:
    """The task process at the servo rate: per tick the dynamics task, then - on a planning
    tick - the central task (another process, released and waited for), then the joint task.

    Memory does not grow with the run's length: the timing goes into fixed-size histograms
    and a 512-tick window (for the monitor's running percentiles), the log rows into the
    bus's ring, which the supervisor drains."""
    bus, stats, bus_shm, stats_shm = _child_setup(cfg, "servo")
    policy = {"policy": "SCHED_OTHER", "warnings": []}
    n_ticks, per_period, lockstep = cfg.n_ticks, cfg.ticks_per_period, cfg.lockstep
    warm_ticks = cfg.warmup * per_period
    times = [_TaskTimes(k, stats, warm_ticks, lockstep) for k in TASK_PROCESSES["servo"]]
    ru0 = machine.rusage()
    try:
        from spacearm.runners.tasks import DynamicsTask, JointTask

        scen = load_scenario(cfg.scenario_path, overrides=cfg.overrides)
        robot = scen.build_robot()
        plant = plant_of(robot, scen)  # [plant]: the robot simulated (built once for both)
        dyn = DynamicsTask(robot, scen, plant)
        joint = JointTask(robot, scen, defer_log=cfg.defer_log, plant=plant)
        cycle = dyn.timing.cycle_ticks
        if cfg.realtime:
            policy = sched.configure(cfg.prio["servo"], cfg.cpu, lock_memory=True,
                                     nice=cfg.nice["servo"])
        _quiet_gc()
        ctl = bus.control
        phase = stats[PROC_NAMES.index("dynamics")]
        t_dyn, t_joint = times
        i_dyn = PROC_NAMES.index("dynamics")
        release, to_central, from_central = sems["dyn"], sems["cen"], sems["cen_done"]
        pace = bool(cfg.pace)
        servo_dt_ns = cfg.servo_dt * 1e9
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


def central_main(cfg: ChildConfig, sems: dict, results) -> None:
    """The central controller's process: on each planning tick, released by the servo
    process, one CentralTask step on the bus (it records its own fault), then hands back."""
    bus, stats, bus_shm, stats_shm = _child_setup(cfg, "central")
    policy = {"policy": "SCHED_OTHER", "warnings": []}
    n_ticks, per_period, lockstep = cfg.n_ticks, cfg.ticks_per_period, cfg.lockstep
    tt = _TaskTimes("central", stats, cfg.warmup * per_period, lockstep)
    ru0 = machine.rusage()
    try:
        from spacearm.runners.plan import SolveSettings, solve_settings
        from spacearm.runners.tasks import CentralTask

        scen = load_scenario(cfg.scenario_path, overrides=cfg.overrides)
        warm = cfg.warm_start  # the parent's, so both solve the same path
        warm = None if warm is None else (np.array(warm[0], dtype=float), warm[1])
        with solve_settings(SolveSettings(warm_start=warm)):
            task = CentralTask(scen.build_robot(), scen)
        cycle = task.timing.cycle_ticks
        if cfg.realtime:
            policy = sched.configure(cfg.prio["central"], cfg.cpu, lock_memory=True,
                                     nice=cfg.nice["central"])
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


PROCESS_MAIN = {"servo": servo_main, "central": central_main}
#: the tasks (statistics rows) of each process
PROCESS_TASKS = {"clock": ("clock",), **TASK_PROCESSES}


def process_tasks(proc: str) -> str:
    """'dynamics and joint tasks' for the servo process, 'central task', 'clock'."""
    kinds = PROCESS_TASKS[proc]
    if proc == "clock":
        return "clock"
    return " and ".join(kinds) + (" tasks" if len(kinds) > 1 else " task")


def stalled_task(stats: np.ndarray) -> int:
    """Which task holds the period up, from what the servo process says it is doing: the
    dynamics or the joint task, or waiting for the central task; idle (the release not picked
    up) counts as the dynamics task, the first of the chain."""
    phase = stats[PROC_NAMES.index("dynamics")][PHASE]
    name = {PHASE_WAIT_CENTRAL: "central", PHASE_JOINT: "joint"}.get(int(phase), "dynamics")
    return PROC_NAMES.index(name)


def clock_main(cfg: ChildConfig, sems: dict, results) -> None:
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
    periods = cfg.periods
    p = 0
    parent = cfg.parent_pid
    k_stall = int(cfg.stall_misses)
    stop_on_stall = cfg.on_stall == "stop"
    ru0 = machine.rusage()
    try:
        if cfg.realtime:
            policy = sched.configure(cfg.prio["clock"], cfg.cpu, lock_memory=True,
                                     nice=cfg.nice["clock"])
        _quiet_gc()
        ctl = bus.control
        st = stats[index]
        period = cfg.period_ns
        warm = cfg.warmup
        # spin the last stretch only under SCHED_FIFO (elsewhere it would just burn a core)
        spin = cfg.spin_ns if policy["policy"] == "SCHED_FIFO" else 0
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
                    late_task = PROC_NAMES[stalled_task(stats)]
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
                            task = stalled_task(stats)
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

