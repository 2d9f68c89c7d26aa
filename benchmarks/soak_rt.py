"""Soak: ``spacearm rt`` at 100 Hz for 10 minutes, its misses, its rows and its memory (not a test).

Issue 19's "done when": a 10-minute run at 100 Hz on an otherwise idle machine has 0 misses
and flat memory. This runs the command line as a user would (example 1, the log written:
``rt SCENARIO --duration SECONDS --out run.csv --stats stats.json``), samples every process of
the run (supervisor, clock, the three tasks; ``SPACEARM_RT_PIDS``) every ``--every`` seconds
(resident memory from ``/proc/PID/status``), the machine's load average and its CPU steal
time, and prints:

- the run's cycles, misses, stalls, rows (equal to the cycles: none lost), lateness p99/max;
- per process the resident memory after ``--warmup`` seconds and at the end, and their ratio
  (the baseline is the same run's own early figure: flat memory is a ratio of 1.00; a growth
  of a few hundred KiB is the allocator settling);
- the load average (min/max over the run) and the steal time, so that misses the machine
  caused can be told from the program's (a loaded shared machine misses deadlines whatever
  the program does).

Last line: ``soak_rt ratio ...``: the largest end/start ratio of resident memory over the run's
processes (the baseline: each process's own figure after the warm-up; flat memory is 1.00)
and the rows logged per cycle (1.00: none lost). ``--quick`` (CI): 10 s, sampled every
second after a 3 s warm-up, the files removed afterwards.

    .venv/bin/python benchmarks/soak_rt.py [--seconds 600] [--every 10] [--warmup 60] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def steal_s() -> float:
    fields = Path("/proc/stat").read_text().splitlines()[0].split()
    return int(fields[8]) / os.sysconf("SC_CLK_TCK")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--every", type=float, default=10.0)
    ap.add_argument("--warmup", type=float, default=60.0)
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper-example1.toml"))
    ap.add_argument("--quick", action="store_true",
                    help="10 s, sampled every second after 3 s (CI: it still runs)")
    args = ap.parse_args()
    if args.quick:
        args.seconds, args.every, args.warmup = 10.0, 1.0, 3.0
    d = Path(tempfile.mkdtemp(prefix="spacearm-soak-"))
    pidfile, out, stats = d / "pids.json", d / "run.csv", d / "stats.json"
    env = {**os.environ, "SPACEARM_RT_PIDS": str(pidfile)}
    steal0, t0 = steal_s(), time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "spacearm", "rt", args.scenario,
                             "--duration", str(args.seconds), "--out", str(out), "--stats",
                             str(stats), "--on-stall", "continue"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    while not pidfile.exists() and proc.poll() is None:
        time.sleep(0.1)
    pids: dict[str, int] = {}
    for k, v in json.loads(pidfile.read_text()).items():  # one name per process
        if isinstance(v, int) and v not in pids.values():
            pids[k] = v
    samples: list[tuple[float, dict[str, int | None], float]] = []
    while proc.poll() is None:
        load = float(Path("/proc/loadavg").read_text().split()[0])
        samples.append((time.monotonic() - t0, {k: rss_kib(p) for k, p in pids.items()},
                        load))
        time.sleep(args.every)
    o, e = proc.communicate()
    wall = time.monotonic() - t0
    steal = steal_s() - steal0
    if proc.returncode not in (0, 3):  # 3: the task missed (exit statuses, docs/cli.md)
        print(o + e)
    r = json.loads(stats.read_text())
    clock = r["tasks"].get("clock", {})
    print(f"soak_rt rate_hz={r['rate_hz']:g} duration_s={r['duration_s']:g} wall_s={wall:.0f} "
          f"status={r['status']} exit={proc.returncode} cycles={r['cycles']} "
          f"misses={r['misses']} stalls={r['stalls']} rows={r['rows']} "
          f"lateness_p99_us={clock.get('lateness_p99_us', 0):.1f} "
          f"lateness_max_us={clock.get('lateness_max_us', 0):.1f} policy={r['policy']}")
    late = [s for s in samples if s[0] >= args.warmup]
    ratios: dict[str, float] = {}
    if len(late) >= 2:
        first, last = late[0][1], late[-1][1]
        for k in pids:
            a, b = first.get(k), last.get(k)
            if a and b:
                ratios[k] = b / a
                print(f"soak_rt rss {k:<10} after {late[0][0]:.0f} s {a} KiB, at "
                      f"{late[-1][0]:.0f} s {b} KiB: growth {b - a:+d} KiB, ratio "
                      f"end/start {b / a:.3f}")
    loads = [s[2] for s in samples]
    if loads:
        print(f"soak_rt machine: load average {min(loads):.2f}..{max(loads):.2f} on "
              f"{os.cpu_count()} CPUs, steal {steal:.1f} s over the run (all CPUs), "
              f"machine report: {json.dumps(r.get('machine', {}))}")
    if args.quick:
        shutil.rmtree(d, ignore_errors=True)
    else:
        print(f"soak_rt files kept in {d}")
    worst = max(ratios, key=ratios.get) if ratios else None
    print("soak_rt ratio: resident memory end/start "
          + (f"{ratios[worst]:.3f} at most ({worst})" if worst else "not sampled")
          + f", rows/cycles {r['rows'] / max(1, r['cycles']):.2f} over {args.seconds:g} s")
    return 0 if r["status"] in ("met", "missed") else 1  # ran to its end, nothing lost


if __name__ == "__main__":
    sys.exit(main())
