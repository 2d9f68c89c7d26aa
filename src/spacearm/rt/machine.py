"""What the machine took from a run: counters read before and after, so that the statistics
can tell lateness the machine caused from lateness the program caused (``docs/rt.md``).

* CPU steal time (``/proc/stat``): time the hypervisor ran another guest on our CPUs.
* CFS bandwidth throttling of our cgroup (``cpu.stat``: ``nr_throttled``, throttled time).
* The real-time throttling budget (``/proc/sys/kernel/sched_rt_runtime_us`` of
  ``sched_rt_period_us``): SCHED_FIFO tasks beyond it are stopped for the rest of the period.
* Per process (``getrusage``): involuntary context switches (preempted by a higher-priority
  task or an interrupt thread), voluntary switches, minor and major page faults.
"""

from __future__ import annotations

import os
import resource
from pathlib import Path

_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def _read(path: str | Path) -> str | None:
    try:
        return Path(path).read_text()
    except OSError:
        return None


def steal_s() -> dict[str, float]:
    """Steal time per CPU line of /proc/stat (``cpu`` = all CPUs), seconds since boot."""
    out: dict[str, float] = {}
    text = _read("/proc/stat") or ""
    for line in text.splitlines():
        if not line.startswith("cpu"):
            continue
        f = line.split()
        if len(f) > 8:
            out[f[0]] = int(f[8]) / _TICK
    return out


def _cgroup_cpu_stat() -> dict[str, int]:
    """``nr_periods``, ``nr_throttled`` and throttled time (ns) of this process's cgroup."""
    text = _read("/proc/self/cgroup") or ""
    candidates = []
    for line in text.splitlines():
        parts = line.split(":", 2)
        if len(parts) != 3:
            continue
        _, ctrl, path = parts
        if ctrl == "":  # cgroup v2
            candidates.append(Path("/sys/fs/cgroup") / path.lstrip("/") / "cpu.stat")
        elif "cpu" in ctrl.split(","):
            candidates.append(Path("/sys/fs/cgroup/cpu") / path.lstrip("/") / "cpu.stat")
            candidates.append(Path("/sys/fs/cgroup/cpu,cpuacct") / path.lstrip("/") / "cpu.stat")
    for c in candidates:
        body = _read(c)
        if body is None:
            continue
        kv = {}
        for ln in body.splitlines():
            k, _, v = ln.partition(" ")
            if v.strip().isdigit():
                kv[k] = int(v)
        if "nr_throttled" in kv:
            ns = kv.get("throttled_time", kv.get("throttled_usec", 0) * 1000)
            return {"nr_periods": kv.get("nr_periods", 0), "nr_throttled": kv["nr_throttled"],
                    "throttled_ns": ns}
    return {}


def snapshot() -> dict:
    """The machine-wide counters now."""
    return {"steal": steal_s(), "cgroup": _cgroup_cpu_stat()}


def rt_budget() -> dict[str, int | None]:
    def num(p: str) -> int | None:
        t = _read(p)
        try:
            return int(t) if t is not None else None
        except ValueError:
            return None
    return {"rt_runtime_us": num("/proc/sys/kernel/sched_rt_runtime_us"),
            "rt_period_us": num("/proc/sys/kernel/sched_rt_period_us")}


def report(before: dict, after: dict, rt_cpu: int | None) -> dict:
    """The difference of two :func:`snapshot` s, with the real-time budget."""
    sb, sa = before.get("steal", {}), after.get("steal", {})
    out: dict = {"steal_s": round(sa.get("cpu", 0.0) - sb.get("cpu", 0.0), 3)}
    if rt_cpu is not None and f"cpu{rt_cpu}" in sa:
        key = f"cpu{rt_cpu}"
        out["steal_rt_cpu_s"] = round(sa[key] - sb.get(key, 0.0), 3)
    cb, ca = before.get("cgroup", {}), after.get("cgroup", {})
    if ca:
        out["cgroup_throttled_periods"] = ca["nr_throttled"] - cb.get("nr_throttled", 0)
        out["cgroup_throttled_s"] = round((ca["throttled_ns"] - cb.get("throttled_ns", 0))
                                          / 1e9, 6)
    else:
        out["cgroup_throttled_periods"] = None
        out["cgroup_throttled_s"] = None
    out.update(rt_budget())
    return out


def rusage() -> tuple[int, int, int, int]:
    """This process's (involuntary switches, voluntary switches, minor faults, major faults)."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return (r.ru_nivcsw, r.ru_nvcsw, r.ru_minflt, r.ru_majflt)


def rusage_delta(before: tuple[int, int, int, int]) -> dict[str, int]:
    a = rusage()
    return {"involuntary_switches": a[0] - before[0], "voluntary_switches": a[1] - before[1],
            "minor_faults": a[2] - before[2], "major_faults": a[3] - before[3]}


def foreign_rt_processes(ours: set[int]) -> dict[int, dict]:
    """User-space SCHED_FIFO/SCHED_RR processes that are not ``ours`` (another real-time run on
    a shared machine competes for the same CPU at the same priority, which neither steal time
    nor preemption counts show): ``{pid: {"comm", "policy", "priority", "cpu"}}``."""
    out: dict[int, dict] = {}
    try:
        entries = os.listdir("/proc")
    except OSError:
        return out
    for name in entries:
        if not name.isdigit() or int(name) in ours:
            continue
        text = _read(f"/proc/{name}/stat")
        if not text:
            continue
        try:
            comm = text[text.index("(") + 1 : text.rindex(")")]
            f = text[text.rindex(")") + 2 :].split()
            ppid, flags = int(f[1]), int(f[6])
            rt_prio, policy, cpu = int(f[37]), int(f[38]), int(f[36])
        except (ValueError, IndexError):
            continue
        if policy not in (1, 2) or ppid == 2 or flags & 0x00200000:  # PF_KTHREAD
            continue
        out[int(name)] = {"comm": comm, "policy": "SCHED_FIFO" if policy == 1 else "SCHED_RR",
                          "priority": rt_prio, "cpu": cpu}
    return out
