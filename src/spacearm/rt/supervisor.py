"""The supervisor of ``spacearm rt``: the parent's side of a run once it is planned.

It owns the shared-memory segments (:class:`Segments`, created and unlinked here), starts the
task processes (:func:`start_tasks`), drains the bus's log rows into the run log and through
the run's summary and watchers (:class:`Drain`), watches the processes and the clock
(:func:`supervise`, :class:`ClockWatch`), stops them all within two periods on a fault, a dead
task, Ctrl-C or SIGTERM (:func:`stop_all`), takes their statistics (:func:`collect_stats`) and
decides the run's verdict from the rows drained through the project's one verdict function
(:func:`verdict`, :mod:`spacearm.runners.outcome`).
"""

from __future__ import annotations

import contextlib
import math
import os
import secrets
import signal
import time
from dataclasses import replace
from multiprocessing import shared_memory
from typing import Any

import numpy as np

from spacearm.config.scenario import Scenario
from spacearm.rt import machine, sched
from spacearm.rt.checks import RtConfig, RunPlan
from spacearm.rt.children import (
    HEARTBEAT,
    PROCESS_MAIN,
    PROCESS_TASKS,
    TASK_PROCESSES,
    ChildConfig,
    process_tasks,
)
from spacearm.runners.tasks import FAULT_DIED, FAULT_STALL, default_params, fault_reason
from spacearm.telemetry import lifeline
from spacearm.telemetry.bus import (
    FAULT,
    FAULT_TASK,
    FINISHED,
    PROC_NAMES,
    STATS_FIELDS,
    STOP,
    Bus,
    BusLayout,
)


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


class Interrupted(Exception):
    """A signal (SIGINT, SIGTERM) stopped the run during its start-up."""


def start_tasks(ctx, child_cfg: ChildConfig, sems: dict, results, procs: dict,
                stop_signal: list[int]) -> None:
    """Start the task processes (:data:`TASK_PROCESSES`) into ``procs``, all at once, and
    wait until all are built and attached (before the first deadline)."""
    for proc in TASK_PROCESSES:
        p = ctx.Process(target=PROCESS_MAIN[proc], args=(child_cfg, sems, results),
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
            raise RuntimeError(f"the {process_tasks(dead[0])} process died during start-up "
                               f"(exit code {procs[dead[0]].exitcode})")
        if stop_signal:
            raise Interrupted(f"stopped by {signal.Signals(stop_signal[0]).name}")
        if time.monotonic() > t_wait:
            raise RuntimeError("the task processes did not start within 120 s")


class RowsLost(RuntimeError):
    """The supervisor fell more than the ring's rows behind: rows of the log are gone."""


class Drain:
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


def supervise(bus: Bus, procs: dict, drain: Drain, period_s: float,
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
            bus.control[FAULT_TASK] = PROC_NAMES.index(PROCESS_TASKS[dead[0]][0])
            also = (f"; its process ran the {process_tasks(dead[0])}"
                    if len(PROCESS_TASKS[dead[0]]) > 1 else "")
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


def stop_all(bus: Bus, sems: dict, procs: dict, rate_hz: float) -> None:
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


def collect_stats(results, procs: dict) -> dict[str, Any]:
    """Each process's statistics: wait for every process that ended normally (it put its
    result before exiting), then take whatever else is there."""
    stats: dict[str, Any] = {}
    expected = {t for k, p in procs.items() if p.exitcode == 0 for t in PROCESS_TASKS[k]}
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


def verdict(plan: RunPlan, bus: Bus, drain: Drain, stats: dict, clock_watch,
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
