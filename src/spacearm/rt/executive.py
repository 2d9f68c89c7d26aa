"""The real-time executive: a clock process and the three task processes over one
shared-memory bus (paper sec. 4.1, Figs. 3 and 6), started and supervised by ``spacearm rt``.

Timing model. The servo tick (``1 / servo.rate_hz``) is the unit of work: on every tick the
tasks run in the paper's order, dynamics -> central controller -> joint controller, each
handing over to the next with a semaphore; the central controller plans on every
``planner.dt_s``-th tick and the dynamics task steps at its own sub-rate inside its tick. The
clock runs at ``--rate`` (default 100 Hz) and releases ``servo.rate_hz / rate`` ticks per
period; the period's work must finish before the next deadline, else it is an overrun
(counted, not fatal; the clock waits for the late period and resumes at the next deadline).
Because the hand-offs fix the order, the data do not depend on timing: a clocked run and a
``--lockstep`` run (no clock, tasks chained as fast as they go) write the same log as
``spacearm simulate --dynamic``.

Processes are started with the ``spawn`` method (fresh interpreters); each attaches to the bus
by name. The supervisor drains the bus's ring buffer of log rows into the run log, watches the
processes, and on a fault, a dead task, Ctrl-C or SIGTERM stops the others within two
periods, keeps the log so far and unlinks the shared memory.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import secrets
import signal
import sys
import time
from dataclasses import dataclass, field
from multiprocessing import shared_memory
from pathlib import Path
from typing import Any

import numpy as np

from spacearm.config.scenario import Scenario, load_scenario
from spacearm.errors import InputError
from spacearm.monitor.bus_source import start_monitor_process
from spacearm.rt import sched
from spacearm.runners.plan import open_run_log
from spacearm.runners.tasks import FAULT_TEXT, TASK_NAMES, Timing, default_params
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


@dataclass
class RtConfig:
    scenario_path: str
    rate_hz: float = 100.0
    duration_s: float | None = None
    lockstep: bool = False
    warmup: int = 20
    spin_us: float = 400.0  # the clock spins up to this long before each deadline (FIFO only)
    realtime: bool = True  # request SCHED_FIFO / mlockall / affinity
    extra: dict = field(default_factory=dict)


class Segments:
    """The shared-memory segments of one run (bus + per-process timing), unlinked on close."""

    def __init__(self, layout: BusLayout) -> None:
        tag = f"spacearm-{os.getpid()}-{secrets.token_hex(4)}"
        self.bus_name = tag + "-bus"
        self.stats_name = tag + "-stats"
        self.bus_shm = shared_memory.SharedMemory(self.bus_name, create=True,
                                                  size=layout.nbytes)
        n_stats = len(PROC_NAMES) * STATS_FIELDS
        self.stats_shm = shared_memory.SharedMemory(self.stats_name, create=True,
                                                    size=n_stats * 8)
        self.bus = Bus(layout, self.bus_shm.buf, create=True)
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
            except FileNotFoundError:
                pass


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


def _child_setup(cfg: dict) -> tuple[Any, Any, Any, Any]:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the supervisor coordinates shutdown
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    layout = BusLayout(**cfg["layout"])
    bus_shm = _attach(cfg["bus_name"])
    stats_shm = _attach(cfg["stats_name"])
    bus = Bus(layout, bus_shm.buf, create=False)
    stats = np.ndarray((len(PROC_NAMES), STATS_FIELDS), dtype=np.float64,
                       buffer=stats_shm.buf)
    return bus, stats, bus_shm, stats_shm


def _task_main(cfg: dict, kind: str, sems: dict, results) -> None:
    """Entry point of a task process: build the task, then run ticks as released."""
    index = PROC_NAMES.index(kind)
    bus, stats, bus_shm, stats_shm = _child_setup(cfg)
    policy = {"policy": "SCHED_OTHER", "warnings": []}
    try:
        from spacearm.runners.tasks import CentralTask, DynamicsTask, JointTask

        scen = load_scenario(cfg["scenario_path"], overrides=cfg.get("overrides"))
        robot = scen.build_robot()
        task = {"dynamics": DynamicsTask, "central": CentralTask, "joint": JointTask}[kind](
            robot, scen
        )
        if cfg["realtime"]:
            policy = sched.configure(cfg["prio"][kind], cfg["cpu"], lock_memory=True)
        _quiet_gc()
        n_ticks = cfg["n_ticks"]
        per_period = cfg["ticks_per_period"]
        lockstep = cfg["lockstep"]
        warm_ticks = cfg["warmup"] * per_period
        wait = sems[{"dynamics": "dyn", "central": "cen", "joint": "joint"}[kind]]
        post = {"dynamics": sems["cen"], "central": sems["joint"]}.get(kind)
        exec_ns = np.zeros(max(n_ticks, 1), dtype=np.int64)
        late_ns = np.zeros(max(cfg["periods"], 1), dtype=np.int64)
        ctl = bus.control
        st = stats[index]
        sems["ready"].release()
        pace = bool(cfg.get("pace"))
        servo_dt_ns = cfg.get("servo_dt", 0.001) * 1e9
        pace_t0 = 0
        count = 0
        for k in range(n_ticks):
            while not wait.acquire(timeout=0.05):
                if ctl[STOP]:
                    return
            if ctl[STOP]:
                return
            t0 = time.monotonic_ns()
            if kind == "dynamics":
                if k == 0:
                    state0 = robot.state()
                    task.start(bus, state0)
                    fault = 0
                else:
                    fault = task.step(bus)
            elif kind == "central":
                if k == 0:
                    task.start(bus)
                fault = task.step(bus, k)
            else:
                if k == 0:
                    task.start(bus)
                fault = task.step(bus, k)
            t1 = time.monotonic_ns()
            exec_ns[k] = t1 - t0
            if not lockstep and k % per_period == 0:
                # response to the period's release: start of work - the period's deadline
                # (the clock publishes each period's deadline before releasing it)
                late_ns[k // per_period] = t0 - int(ctl[READY])
            st[0] = k + 1
            st[1] = (t1 - t0) / 1e3
            if k >= warm_ticks and st[1] > st[2]:
                st[2] = st[1]
            if k % 500 == 499:  # running percentiles of the last 500 ticks, for the monitor
                window = exec_ns[k - 499 : k + 1]
                st[4], st[5] = np.percentile(window, (50, 99)) / 1e3
            count = k + 1
            if fault:
                ctl[FAULT] = fault
                ctl[FAULT_TASK] = index
                ctl[STOP] = 1
                return
            if kind == "joint":
                if pace:
                    if k == 0:
                        pace_t0 = time.monotonic_ns()
                    sched.sleep_until_ns(pace_t0 + int(round(k * servo_dt_ns)))
                ctl[TICKS] = k + 1
                last = k == n_ticks - 1
                if last:
                    ctl[FINISHED] = 1
                    sems["done"].release()
                elif lockstep or (k + 1) % per_period:
                    sems["dyn"].release()
                else:
                    sems["done"].release()
            else:
                post.release()
        count = n_ticks
    finally:
        _drop_priority()
        sl = slice(min(cfg["warmup"] * cfg["ticks_per_period"], max(count - 1, 0)), count)
        pl = slice(min(cfg["warmup"], max(count // cfg["ticks_per_period"] - 1, 0)),
                   max(count // cfg["ticks_per_period"], 1))
        try:
            ex = exec_ns[sl] / 1e3
            la = late_ns[pl] / 1e3 if not cfg["lockstep"] else np.zeros(0)
            out = _percentiles(ex)
            lat = _percentiles(la)
            out.update({f"lateness_{k}": v for k, v in lat.items()})
            out["ticks"] = int(count)
            if ex.size:
                out["max_at_tick"] = int(sl.start + int(np.argmax(ex)))
            out["policy"] = policy["policy"]
            out["warnings"] = policy.get("warnings", [])
            results.put((kind, out))
        except Exception:
            pass
        del bus, stats
        detach(bus_shm, stats_shm)


def _clock_main(cfg: dict, sems: dict, results) -> None:
    """The clock task: release one period of ticks at every absolute deadline."""
    index = PROC_NAMES.index("clock")
    bus, stats, bus_shm, stats_shm = _child_setup(cfg)
    policy = {"policy": "SCHED_OTHER", "warnings": []}
    lateness = []
    misses = 0
    periods = cfg["periods"]
    p = 0
    try:
        if cfg["realtime"]:
            policy = sched.configure(cfg["prio"]["clock"], cfg["cpu"], lock_memory=True)
        _quiet_gc()
        ctl = bus.control
        st = stats[index]
        period = cfg["period_ns"]
        warm = cfg["warmup"]
        # spin the last stretch only under SCHED_FIFO (elsewhere it would just burn a core)
        spin = cfg["spin_ns"] if policy["policy"] == "SCHED_FIFO" else 0
        late = np.zeros(periods, dtype=np.int64)
        t0 = sched.now_ns() + 20_000_000  # first deadline 20 ms from now
        ctl[READY] = float(t0)
        deadline = t0
        while p < periods:
            sched.wait_until_ns(deadline, spin)
            woke = sched.now_ns()
            if ctl[STOP]:
                break
            late[p] = woke - deadline
            if p > 0:
                # the previous period must be done by now, else it overran its deadline
                if not sems["done"].acquire(block=False):
                    if p >= warm:
                        misses += 1
                        ctl[MISSES] = misses
                        st[3] = misses
                    while not sems["done"].acquire(timeout=0.05):
                        if ctl[STOP]:
                            break
                    if ctl[STOP]:
                        break
                    # resume on the grid: skip the deadlines that passed
                    now = sched.now_ns()
                    skipped = max(0, (now - deadline) // period)
                    deadline += skipped * period
            ctl[READY] = float(deadline)  # this period's deadline (ns), for the tasks' lateness
            sems["dyn"].release()
            ctl[PERIODS] = p + 1
            st[0] = p + 1
            st[1] = late[p] / 1e3
            if p >= warm and st[1] > st[2]:
                st[2] = st[1]
            p += 1
            deadline += period
        lateness = late[min(warm, max(p - 1, 0)) : p] / 1e3
        # let the last period finish before this (highest-priority) process tears down
        while not ctl[STOP] and not sems["done"].acquire(timeout=0.05):
            pass
    finally:
        _drop_priority()
        out = {f"lateness_{k}": v for k, v in _percentiles(np.asarray(lateness)).items()}
        out.update({"periods": int(min(p, periods)), "misses": misses,
                    "policy": policy["policy"], "warnings": policy.get("warnings", [])})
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

    @property
    def servo_hz(self) -> float:
        return 1.0 / self.timing.servo_dt


def _plan(cfg: RtConfig, out_csv: str | Path | None) -> _Plan:
    """Load and check the scenario and the settings (InputError for bad ones)."""
    scen: Scenario = load_scenario(cfg.scenario_path, overrides=cfg.extra.get("overrides"))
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
    duration = scen.task.total_s if cfg.duration_s is None else cfg.duration_s
    if not (math.isfinite(duration) and duration > 0):
        raise InputError(f"--duration: must be a positive number of seconds, got {duration}")
    n_ticks = int(round(duration / timing.servo_dt)) + 1
    robot = scen.build_robot()
    if out_csv is not None:
        out_csv = Path(out_csv)
        if out_csv.suffix != ".csv":
            raise InputError(f"{out_csv}: --out must name a .csv file")
        out_csv.parent.mkdir(parents=True, exist_ok=True)
    return _Plan(scen, timing, robot, BusLayout.for_joints(robot.n, ring_rows=8192),
                 per_period, duration, n_ticks, -(-n_ticks // per_period), out_csv)


def _child_config(cfg: RtConfig, plan: _Plan, seg: Segments, monitor: dict | None) -> dict:
    """The settings every child process gets (picklable)."""
    ncpu = os.cpu_count() or 1
    return {
        "layout": plan.layout.__dict__, "bus_name": seg.bus_name, "stats_name": seg.stats_name,
        "scenario_path": str(plan.scen.path), "overrides": cfg.extra.get("overrides"),
        "n_ticks": plan.n_ticks, "ticks_per_period": plan.per_period, "periods": plan.periods,
        "period_ns": int(round(1e9 / cfg.rate_hz)), "lockstep": cfg.lockstep,
        "warmup": 0 if cfg.lockstep else cfg.warmup, "realtime": cfg.realtime,
        # at most a tenth of the period: a longer spin would preempt the tasks' own work
        "spin_ns": int(min(cfg.spin_us * 1000, 0.1e9 / cfg.rate_hz)),
        "pace": bool(cfg.lockstep and monitor is not None), "servo_dt": plan.timing.servo_dt,
        "prio": {"clock": 80, "dynamics": 70, "central": 70, "joint": 70},
        "cpu": (ncpu - 1) if ncpu > 1 else None,
    }


def _start_tasks(ctx, child_cfg: dict, sems: dict, results, procs: dict,
                 stop_signal: list[int]) -> None:
    """Start the three task processes into ``procs`` and wait until all are built and
    attached (before the first deadline)."""
    for kind in TASK_NAMES:
        p = ctx.Process(target=_task_main, args=(child_cfg, kind, sems, results),
                        name=f"spacearm-{kind}", daemon=True)
        p.start()
        procs[kind] = p
    ready = 0
    t_wait = time.monotonic() + 120.0
    while ready < 3:
        if sems["ready"].acquire(timeout=0.1):
            ready += 1
        dead = [k for k, p in procs.items() if not p.is_alive()]
        if dead:
            raise RuntimeError(f"the {dead[0]} task process died during start-up "
                               f"(exit code {procs[dead[0]].exitcode})")
        if stop_signal:
            raise Interrupted(f"stopped by {signal.Signals(stop_signal[0]).name}")
        if time.monotonic() > t_wait:
            raise RuntimeError("the task processes did not start within 120 s")


class _Drain:
    """The parent's reader of the bus's log rows: into the log writer (if any), counted."""

    def __init__(self, bus: Bus, writer, progress) -> None:
        self.bus, self.writer, self.progress = bus, writer, progress
        self.head = 0
        self.rows = 0

    def __call__(self, report: bool = True) -> None:
        rows, self.head, _ = self.bus.rows_since(self.head)
        if len(rows):
            if self.writer is not None:
                self.writer.write_rows(rows)
            self.rows += len(rows)
            if report and self.progress is not None:
                self.progress(rows[-1][0])


def _supervise(bus: Bus, procs: dict, drain: _Drain, period_s: float,
               stop_signal: list[int]) -> tuple[str, str]:
    """Drain the rows until the run finishes, faults, is stopped or loses a process;
    returns (status, reason)."""
    while True:
        time.sleep(min(0.02, period_s))
        drain()
        if bus.control[FINISHED]:
            return "completed", ""
        if bus.control[STOP] and bus.control[FAULT]:
            task = TASK_NAMES[int(bus.control[FAULT_TASK]) - 1]
            return "failed", (f"t={bus.dyn_t[0]:.3f} s: {task} task: "
                              f"{FAULT_TEXT.get(int(bus.control[FAULT]), 'fault')}")
        if stop_signal:
            return "interrupted", f"stopped by {signal.Signals(stop_signal[0]).name}"
        dead = [k for k, p in procs.items() if not p.is_alive() and p.exitcode != 0]
        dead += [k for k, p in procs.items()
                 if k != "clock" and not p.is_alive() and p.exitcode == 0
                 and not bus.control[FINISHED]]
        if dead:
            code = procs[dead[0]].exitcode
            return "failed", (f"t={bus.dyn_t[0]:.3f} s: the {dead[0]} task process died "
                              f"(exit code {code})")


def _stop_all(bus: Bus, sems: dict, procs: dict, rate_hz: float) -> None:
    """Raise the stop flag, wake every process, join them (terminate the late ones)."""
    bus.control[STOP] = 1
    for s in sems.values():  # wake everybody so they see the stop flag
        for _ in range(4):
            s.release()
    t_end = time.monotonic() + max(2.0 / rate_hz, 0.2)
    for p in procs.values():
        p.join(max(0.0, t_end - time.monotonic()))
    for p in procs.values():
        if p.is_alive():
            p.terminate()
            p.join(1.0)


def _collect_stats(results) -> dict[str, Any]:
    stats: dict[str, Any] = {}
    while True:
        try:
            kind, out = results.get(timeout=0.2)
        except Exception:
            break
        stats[kind] = out
    return stats


def _result(cfg: RtConfig, plan: _Plan, bus: Bus, child_cfg: dict, stats: dict, rows: int,
            status: str, reason: str, qos_held: bool) -> dict[str, Any]:
    """The run's statistics (the ``--stats`` file; the sidecar's ``summary.rt`` less
    ``tasks``)."""
    misses = int(bus.control[MISSES])
    cycles = int(bus.control[PERIODS]) if not cfg.lockstep else \
        -(-int(bus.control[TICKS]) // plan.per_period)
    policies = {k: v.get("policy", "?") for k, v in stats.items()}
    warnings = sorted({w for v in stats.values() for w in v.get("warnings", [])})
    policy = "SCHED_FIFO" if policies and all(v == "SCHED_FIFO" for v in policies.values()) \
        else ("mixed" if "SCHED_FIFO" in policies.values() else "SCHED_OTHER")
    return {
        "rate_hz": cfg.rate_hz, "cycles": cycles, "misses": misses, "policy": policy,
        "lockstep": cfg.lockstep, "servo_rate_hz": plan.servo_hz,
        "ticks_per_period": plan.per_period,
        "ticks": int(bus.control[TICKS]), "warmup_cycles": child_cfg["warmup"],
        "duration_s": plan.duration, "rows": rows, "status": status, "reason": reason,
        "policies": policies, "warnings": warnings, "cpu_dma_latency_us": (
            0 if qos_held else None),
        "tasks": {k: stats.get(k, {}) for k in PROC_NAMES if k in stats},
    }


def run_rt(
    cfg: RtConfig,
    out_csv: str | Path | None = None,
    stats_path: str | Path | None = None,
    *,
    monitor: dict | None = None,
    progress=None,
) -> dict[str, Any]:
    """Run the real-time simulation; returns the statistics (also written to ``stats_path``).

    Raises :class:`spacearm.errors.InputError` for bad settings. The returned dict has
    ``status`` ("completed", "failed", "interrupted") and ``reason``.
    """
    plan = _plan(cfg, out_csv)
    scen, timing, robot = plan.scen, plan.timing, plan.robot
    seg = Segments(plan.layout)
    ctx = mp.get_context("spawn")
    sems = {k: ctx.Semaphore(0) for k in ("dyn", "cen", "joint", "done", "ready")}
    results = ctx.Queue()
    child_cfg = _child_config(cfg, plan, seg, monitor)
    seg.bus.set_params(default_params(scen))
    bus = seg.bus
    writer = None
    status, reason = "completed", ""
    procs: dict[str, Any] = {}
    stop_signal: list[int] = []

    def on_signal(signum, frame):  # noqa: ARG001
        stop_signal.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    # no deep idle states while the run lasts (waking from them costs hundreds of us here)
    qos_fd = sched.hold_cpu_latency(0) if cfg.realtime and not cfg.lockstep else None
    drain = _Drain(bus, None, progress)
    mon = None
    record = None
    if scen.planner.algorithm == "optimal":  # solved here for the record (and in the central
        from spacearm.runners.plan import (  # task, deterministically, again)
            build_controller,
            optimal_record,
        )

        record = optimal_record(build_controller(scen, robot))
    try:
        if plan.out_csv is not None:
            meta = {"simulation": "rt-lockstep" if cfg.lockstep else "rt",
                    "rate_hz": cfg.rate_hz, "dt_s": scen.planner.dt_s,
                    "servo_dt_s": timing.servo_dt, "dynamics_dt_s": timing.dyn_dt}
            if record is not None:
                meta["optimal"] = record
            writer = drain.writer = open_run_log(plan.out_csv, robot, scen, dynamic=True,
                                                 meta=meta)
        _start_tasks(ctx, child_cfg, sems, results, procs, stop_signal)
        if monitor is not None:
            mon = start_monitor_process(ctx, child_cfg, scen, monitor)
        if cfg.lockstep:
            sems["dyn"].release()
        else:
            p = ctx.Process(target=_clock_main, args=(child_cfg, sems, results),
                            name="spacearm-clock", daemon=True)
            p.start()
            procs["clock"] = p
        pidfile = os.environ.get("SPACEARM_RT_PIDS")
        if pidfile:  # an operations/testing hook: where the processes are, once running
            Path(pidfile).write_text(json.dumps({k: p.pid for k, p in procs.items()}))
        status, reason = _supervise(bus, procs, drain, 1.0 / cfg.rate_hz, stop_signal)
    except Interrupted as exc:
        status, reason = "interrupted", str(exc)
    except RuntimeError as exc:
        status, reason = "failed", str(exc)
    finally:
        _stop_all(bus, sems, procs, cfg.rate_hz)
        drain(report=False)
        stats = _collect_stats(results)
        targets = {}
        if record is not None:
            from spacearm.model.robot import State
            from spacearm.runners.plan import target_errors

            targets = target_errors(robot, scen, State(robot.n, bus.x.copy()),
                                    robot.workspace())
            targets["solve_time_s"] = record["solve_time_s"]
            if status == "completed" and not record["success"]:
                status, reason = "failed", f"optimal planner: {record['reason']}"
        result = _result(cfg, plan, bus, child_cfg, stats, drain.rows, status, reason,
                         qos_fd is not None)
        if writer is not None:
            writer.close(status=status, reason=reason, summary={"rt": {
                k: v for k, v in result.items() if k != "tasks"}, **targets})
        if stats_path is not None:
            Path(stats_path).write_text(json.dumps(result, indent=1))
        if mon is not None:
            _finish_monitor(mon, monitor, result, stop_signal)
        del bus
        drain.bus = None  # type: ignore[assignment]
        seg.bus = None  # type: ignore[assignment]
        seg.stats = None  # type: ignore[assignment]
        seg.close()
        for s, h in old.items():
            signal.signal(s, h)
        if qos_fd is not None:
            os.close(qos_fd)
    return result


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
    lines = [f"rt: {r['status']}" + (f" ({r['reason']})" if r["reason"] else "")
             + f"; {r['cycles']} cycles at {r['rate_hz']:g} Hz"
             + (" (lockstep)" if r["lockstep"] else "")
             + f", misses {r['misses']}, policy {r['policy']}, rows {r['rows']}"]
    for w in r.get("warnings", []):
        lines.append(f"rt: warning: {w}")
    for k, v in r["tasks"].items():
        if not v:
            continue
        if k == "clock":
            lines.append(f"  {k:<9} lateness p50 {v.get('lateness_p50_us', 0):8.1f} us  "
                         f"p99 {v.get('lateness_p99_us', 0):8.1f}  max "
                         f"{v.get('lateness_max_us', 0):8.1f}")
        else:
            lines.append(f"  {k:<9} exec p50 {v.get('p50_us', 0):8.1f} us  p99 "
                         f"{v.get('p99_us', 0):8.1f}  max {v.get('max_us', 0):8.1f}   "
                         f"lateness p99 {v.get('lateness_p99_us', 0):8.1f}")
    return "\n".join(lines)


def main_entry(args) -> int:  # used by the CLI
    cfg = RtConfig(scenario_path=args.scenario, rate_hz=args.rate, duration_s=args.duration,
                   lockstep=args.lockstep)
    if getattr(args, "algorithm", None):
        cfg.extra["overrides"] = {"planner.algorithm": args.algorithm}
    monitor = None
    if getattr(args, "monitor", False) or getattr(args, "record", None):
        monitor = {"port": getattr(args, "port", 0) or 0, "record": getattr(args, "record", None),
                   "serve": bool(getattr(args, "monitor", False))}
    r = run_rt(cfg, args.out, args.stats, monitor=monitor)
    if not (monitor and monitor["serve"]) or r["status"] != "completed":
        print(format_stats(r))
    if r["status"] == "completed":
        return 0
    print(f"spacearm: rt {r['status']}: {r['reason']}", file=sys.stderr)
    return 1 if r["status"] == "failed" else 130
