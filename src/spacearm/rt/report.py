"""The report of ``spacearm rt``: the run's timing and preemption statistics (the
``--stats`` file, :func:`statistics`), the sidecar's ``summary.rt`` (the same less
:data:`STATS_ONLY`, :func:`sidecar_rt`), the machine's part of them (:func:`machine_section`,
:func:`attribute_preemption`) and the lines the command prints (:func:`format_stats`).
"""

from __future__ import annotations

import math
from typing import Any

from spacearm.rt import machine
from spacearm.rt.checks import RtConfig, RunPlan
from spacearm.rt.children import PROCESS_TASKS, ChildConfig
from spacearm.telemetry.bus import MISSES, PERIODS, PROC_NAMES, TICKS, Bus

#: what the --stats file has and the run log's sidecar (``summary.rt``) does not: the timing
#: details of each task and of the overruns
STATS_ONLY = ("tasks", "miss_events")


def statistics(cfg: RtConfig, plan: RunPlan, bus: Bus, child_cfg: ChildConfig, stats: dict,
               rows: int, status: str, reason: str, qos_held: bool,
               machine_report: dict) -> dict[str, Any]:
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
        "ticks": int(bus.control[TICKS]), "warmup_cycles": child_cfg.warmup,
        "duration_s": plan.duration, "rows": rows, "status": status, "reason": reason,
        "stall_misses": int(cfg.stall_misses), "on_stall": cfg.on_stall,
        "stalls": int(clock.get("stalls", 0)), "stall_events": clock.get("stall_events", []),
        "miss_events": clock.get("miss_events", []),
        "policies": policies, "warnings": warnings, "cpu_dma_latency_us": (
            0 if qos_held else None),
        "machine": machine_report,
        "tasks": {k: stats.get(k, {}) for k in PROC_NAMES if k in stats},
    }


def sidecar_rt(result: dict[str, Any]) -> dict[str, Any]:
    """The run log's sidecar ``summary.rt``: the statistics less :data:`STATS_ONLY`."""
    return {k: v for k, v in result.items() if k not in STATS_ONLY}


def machine_section(machine0: dict, child_cfg: ChildConfig, foreign: dict[int, dict]) -> dict:
    """The statistics' ``machine``: what the machine did while the run lasted (from the
    snapshot ``machine0`` taken before it), the real-time CPU and why, and the other
    real-time processes seen (``foreign``: pid -> what; the first 10 listed)."""
    return {**machine.report(machine0, machine.snapshot(), child_cfg.cpu),
            "rt_cpu": child_cfg.cpu, "rt_cpu_why": child_cfg.cpu_why,
            "foreign_rt_processes": len(foreign),
            "foreign_rt": [{"pid": k, **v} for k, v in list(foreign.items())[:10]]}


def attribute_preemption(stats: dict, procs: dict, preempted_by, tracer, mreport: dict) -> None:
    """Each task's ``preempted_by`` (who the CPU went to when its process was switched away
    while runnable, from the scheduler's trace) beside its ``involuntary_switches``."""
    mreport["preemption_trace"] = ("sched_switch (tracefs)" if preempted_by is not None
                                   else tracer.note or "not traced")
    if preempted_by is not None:
        mreport["preemption_trace_lost"] = tracer.lost
    for proc, p in procs.items():
        by = None if preempted_by is None else dict(
            sorted(preempted_by.get(p.pid, {}).items(), key=lambda kv: -kv[1]))
        for kind in PROCESS_TASKS.get(proc, ()):
            if kind in stats:
                stats[kind]["preempted_by"] = by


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
