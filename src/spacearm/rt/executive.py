"""The real-time executive: ``spacearm rt`` (docs/rt.md), a clock process and the task
processes of the paper's three tasks over one shared-memory bus (paper sec. 4.1, Figs. 3 and
6). This module is the orchestration that ties the others together:

- :mod:`.checks`: the settings (:class:`RtConfig`) and the plan, checked before anything starts;
- :mod:`.children`: the child processes, their entry points and :class:`~.children.ChildConfig`;
- :mod:`.supervisor`: the segments, the rows drained, the watch, the stop and the verdict;
- :mod:`.report`: the timing and preemption statistics, the sidecar's ``summary.rt``, the lines.

Because the hand-offs between the tasks fix their order, the data do not depend on timing: a
clocked run and a ``--lockstep`` run (no clock, tasks chained as fast as they go) write the
same log as ``spacearm simulate --dynamic``. Processes are forks of a pre-imported fork server
(:mod:`.launcher`) that die with the supervisor from their first instruction
(:mod:`spacearm.telemetry.lifeline`), at rate-monotonic SCHED_FIFO priorities on a CPU chosen
from the machine (:mod:`.sched`); each attaches to the bus by name. On a fault, a dead task,
Ctrl-C or SIGTERM the supervisor stops the others within two periods, keeps the log so far and
unlinks the shared memory.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

from spacearm.errors import InputError
from spacearm.rt import launcher, machine, preemption, sched
from spacearm.rt.bus_source import start_monitor_process
from spacearm.rt.checks import RtConfig, RunPlan, check_outputs, check_watchdog, plan_run
from spacearm.rt.children import (
    LOOP_T0,
    PROCESS_TASKS,
    TASK_PROCESSES,
    ChildConfig,
    clock_main,
    process_tasks,
)
from spacearm.rt.report import (
    attribute_preemption,
    format_stats,
    machine_section,
    sidecar_rt,
    statistics,
)
from spacearm.rt.supervisor import (
    ClockWatch,
    Drain,
    Interrupted,
    RowsLost,
    Segments,
    collect_stats,
    start_tasks,
    stop_all,
    supervise,
    verdict,
)
from spacearm.runners.plan import open_run_log, refuse_several_end_effectors
from spacearm.runners.tasks import RowCompleter, default_params, plant_of
from spacearm.telemetry import lifeline
from spacearm.telemetry.bus import PROC_NAMES
from spacearm.telemetry.outputs import OutputError, write_text

#: the public names (``RtConfig`` and ``format_stats`` are also the benchmarks')
__all__ = ["RtConfig", "child_config", "format_stats", "main_entry", "run_rt"]


def child_config(cfg: RtConfig, plan: RunPlan, seg: Segments, monitor: dict | None,
                 place: dict | None = None) -> ChildConfig:
    """The settings every child process gets (:class:`~.children.ChildConfig`)."""
    place = place or sched.placement()
    return ChildConfig(
        layout=plan.layout, bus_name=seg.bus_name, stats_name=seg.stats_name,
        scenario_path=str(plan.scen.path), overrides=cfg.extra.get("overrides"),
        n_ticks=plan.n_ticks, ticks_per_period=plan.per_period, periods=plan.periods,
        period_ns=int(round(1e9 / cfg.rate_hz)), lockstep=cfg.lockstep,
        warmup=0 if cfg.lockstep else cfg.warmup, realtime=cfg.realtime,
        # at most a tenth of the period: a longer spin would preempt the tasks' own work
        spin_ns=int(min(cfg.spin_us * 1000, 0.1e9 / cfg.rate_hz)),
        pace=bool(cfg.lockstep and monitor is not None), servo_dt=plan.timing.servo_dt,
        prio=dict(sched.PRIORITIES), nice=dict(sched.NICE),
        cpu=place["cpu"], cpu_why=place["why"],
        parent_pid=os.getpid(), stall_misses=int(cfg.stall_misses),
        on_stall=cfg.on_stall, defer_log=bool(cfg.defer_log),
        warm_start=None if plan.warm is None else (plan.warm[0].tolist(), plan.warm[1]),
    )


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
    plan = plan_run(cfg, out_csv)
    refuse_several_end_effectors(plan.scen, "rt")
    cfg = check_watchdog(cfg, plan.scen)
    stats_path = check_outputs(plan, stats_path, monitor)
    scen, timing, robot = plan.scen, plan.timing, plan.robot
    place = sched.placement()
    seg = Segments(plan.layout, back_pressure=cfg.lockstep)  # lock-step: no row ever lost
    bus = seg.bus
    writer = mon = clock_watch = qos_fd = stopper = None
    drain: Drain | None = None
    status, reason = "completed", ""
    procs: dict[str, Any] = {}
    stop_signal: list[int] = []
    input_error: InputError | None = None

    def on_signal(signum, frame):  # noqa: ARG001
        stop_signal.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        sems = {k: ctx.Semaphore(0) for k in ("dyn", "cen", "cen_done", "done", "ready")}
        results = ctx.Queue()
        child_cfg = child_config(cfg, plan, seg, monitor, place)
        bus.set_params(default_params(scen))
        # no deep idle states while the run lasts (waking from them costs hundreds of us)
        qos_fd = sched.hold_cpu_latency(0) if cfg.realtime and not cfg.lockstep else None
        drain = Drain(bus, None, progress,
                      RowCompleter(robot, scen) if cfg.defer_log else None,
                      robot=robot, scen=scen)
        clock_watch = None if cfg.lockstep else ClockWatch(1.0 / cfg.rate_hz,
                                                           int(cfg.stall_misses),
                                                           cfg.on_stall == "stop", seg.stats)
        opt_record = None
        if scen.planner.algorithm == "optimal":  # solved here for the record (and in the
            from spacearm.runners.plan import (  # central task, deterministically, again)
                SolveSettings,
                build_controller,
                optimal_record,
                solve_settings,
            )

            with solve_settings(SolveSettings(warm_start=plan.warm)):
                opt_record = optimal_record(build_controller(scen, robot))
        machine0 = machine.snapshot()
        foreign: dict[int, dict] = {}
        affinity = _keep_off(place)  # the supervisor off the real-time CPU while it runs
        tracer = preemption.Tracer()  # who preempted the run's processes (root: tracefs)
        stopper = _Stopper(tracer, seg, procs, sems, cfg.rate_hz, affinity)
        if not cfg.lockstep:
            tracer.start()
        try:
            where = (f"CPU {place['cpu']}" if place["cpu"] is not None else "the only CPU")
            say(f"starting the task processes "
                f"({', '.join(process_tasks(k) for k in TASK_PROCESSES)})"
                + (", the clock" if not cfg.lockstep else "")
                + (" and the monitor" if monitor else "") + f" on {where}")
            if monitor is not None:  # a port or a recording it cannot open stops us first
                mon = start_monitor_process(ctx, child_cfg, scen, monitor)
            start_tasks(ctx, child_cfg, sems, results, procs, stop_signal)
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
                p = ctx.Process(target=clock_main, args=(child_cfg, sems, results),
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
            _write_pidfile(procs, mon, seg, sems)
            status, reason = supervise(bus, procs, drain, 1.0 / cfg.rate_hz, stop_signal, mon,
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
        # the run is over: the children stopped (their statistics, the last rows), then the
        # verdict from the rows drained, then the outputs
        preempted_by = stopper.stop()
        with contextlib.suppress(OutputError, RowsLost):
            drain(report=False)
        if drain.lost and input_error is None:  # never a success with rows missing
            keep = [reason] if reason and "log rows lost" not in reason else []
            status, reason = "failed", "; ".join([*keep, drain.message()])
        stats = collect_stats(results, procs)
        summary, outcome = verdict(plan, bus, drain, stats, clock_watch, status, reason,
                                   opt_record, cfg)
        mreport = machine_section(machine0, child_cfg, foreign)
        attribute_preemption(stats, procs, preempted_by, tracer, mreport)
        result = statistics(cfg, plan, bus, child_cfg, stats, drain.rows, outcome.status,
                            outcome.reason, qos_fd is not None, mreport)
        result["summary"] = summary
        _write_outputs(result, writer, mon, monitor, stats_path, stop_signal,
                       nothing_ran=input_error is not None)
    except BaseException as exc:  # a bug, or Ctrl-C after the run: failed, the log so far
        _keep_log_so_far(writer, exc)
        raise
    finally:  # cleanup only: the children, the monitor, the shared memory, the clock
        t_stop = time.monotonic()
        if stopper is not None:
            stopper.stop()
            t_stop = stopper.t_stop
        if mon is not None:
            mon.stop()
        del bus
        if drain is not None:
            drain.bus = None  # type: ignore[assignment]
        seg.bus = None  # type: ignore[assignment]
        seg.stats = None  # type: ignore[assignment]
        if clock_watch is not None:
            clock_watch.beat = None  # type: ignore[assignment]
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


class _Stopper:
    """Stops a run's children once (the normal path before its verdict, the cleanup after
    anything): the scheduler's trace (the preemptions inside each process's loop), the
    processes (within two periods), the supervisor's CPU affinity."""

    def __init__(self, tracer, seg: Segments, procs: dict, sems: dict, rate_hz: float,
                 affinity) -> None:
        self.tracer, self.seg, self.procs, self.sems = tracer, seg, procs, sems
        self.rate_hz, self.affinity = rate_hz, affinity
        self.t_stop: float = time.monotonic()
        self.done = False

    def stop(self):
        """Stop (once); returns the trace's preemptions by process (None: not traced)."""
        if self.done:
            return None
        self.done = True
        self.t_stop = time.monotonic()
        t_end_ns = float(time.monotonic_ns())
        windows = {}
        for k, p in self.procs.items():
            t0_ns = float(self.seg.stats[PROC_NAMES.index(PROCESS_TASKS[k][0])][LOOP_T0])
            if t0_ns > 0:
                windows[p.pid] = (t0_ns, t_end_ns)
        preempted_by = self.tracer.stop(windows)
        stop_all(self.seg.bus, self.sems, self.procs, self.rate_hz)
        _restore_affinity(self.affinity)
        return preempted_by


def _write_pidfile(procs: dict, mon, seg: Segments, sems: dict) -> None:
    """``SPACEARM_RT_PIDS``, an operations/testing hook: where the processes are, once
    running."""
    pidfile = os.environ.get("SPACEARM_RT_PIDS")
    if not pidfile:
        return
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


def _write_outputs(result: dict[str, Any], writer, mon, monitor: dict | None,
                   stats_path: Path | None, stop_signal: list[int], *,
                   nothing_ran: bool) -> None:
    """The run's outputs after its verdict (in ``result``): the run log closed with it, the
    monitor told it (and finished), the statistics file. An output that could not be written
    makes the run failed, with the file and why (``result`` updated). ``nothing_ran``: the
    start-up was refused (an input error): no rows, so nothing is published."""
    status, reason, summary = result["status"], result["reason"], result["summary"]
    out_errors: list[str] = []
    if writer is not None:
        if nothing_ran:
            with contextlib.suppress(OutputError):
                writer.close(status="failed", reason=reason)
        else:
            try:
                writer.close(status=status, reason=reason,
                             summary={**summary, "rt": sidecar_rt(result)})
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
    if out_errors and not nothing_ran:  # an output not written: the run failed
        result["status"] = "interrupted" if status == "interrupted" else "failed"
        result["reason"] = "; ".join(
            ([reason] if reason and reason not in out_errors else []) + out_errors)
    if stats_path is not None and not nothing_ran:
        try:
            write_text(stats_path, json.dumps(result, indent=1), "the statistics")
        except OutputError as exc:
            result["status"] = "failed"
            result["reason"] = (f"{result['reason']}; " if result["reason"] else "") + str(exc)


def _keep_log_so_far(writer, exc: BaseException) -> None:
    """An exception out of the run or its verdict (a bug; Ctrl-C once the signals are ours
    no more): the run log, if still open, closes with the rows so far as ``interrupted``
    (Ctrl-C, SIGTERM) or ``failed`` with the error - never the verdict of a finished run."""
    if writer is None or writer.closed:
        return
    if isinstance(exc, KeyboardInterrupt):
        status, why = "interrupted", str(exc) or "interrupted by the user"
    else:
        status, why = "failed", f"stopped by an error: {type(exc).__name__}: {exc}"
    with contextlib.suppress(Exception):
        writer.close(status=status, reason=why)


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
