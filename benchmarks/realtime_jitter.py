"""Benchmark: deadline misses and wake-up lateness of the real-time executive (not a test).

Runs ``spacearm rt`` on example 1 (the clock, the servo-rate process with the dynamics and
joint tasks, the central task's process, over shared memory) at 100 Hz for ``--seconds``
(the simulation simply goes on holding its final references), then, where SCHED_FIFO is
granted, at 1 kHz for ``--seconds-1khz``. Prints per rate: cycles, misses, policy, p50/p99/max
of the clock's lateness and of each task's execution time and response lateness, what
preempted each task (the scheduler's trace, root only) and the machine's share (steal time,
cgroup throttling, other real-time programs).

Baseline in the same run, at each rate: the machine alone - one process at the clock's
priority on the same CPU, waking at the same absolute deadlines with nothing to do (what
cyclictest measures). Its "misses" are the periods whose wake-up came more than one period
late: the lateness no program can avoid on this machine. Printed beside ours, with the ratio.

Targets (2-core machine, otherwise idle): 100 Hz with 0 misses; 1 kHz under SCHED_FIFO with
<= 0.1 % misses over 10 minutes (``--seconds-1khz 600``). The machine may be shared: the load
average and the steal time are printed with the figures. Last line: ``realtime_jitter
rate_hz=1000 miss_pct=X baseline_miss_pct=Y ...``. ``--quick``: 2 s per rate.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import time
from pathlib import Path

import numpy as np

from spacearm.rt import sched
from spacearm.rt.executive import RtConfig, format_stats, run_rt

ROOT = Path(__file__).resolve().parents[1]


def one(rate: float, seconds: float, scenario: str, spin_us: float) -> dict:
    # a benchmark counts the misses: a stall (the machine froze for K periods) is reported,
    # not fatal
    r = run_rt(RtConfig(scenario_path=scenario, rate_hz=rate, duration_s=seconds,
                        spin_us=spin_us, on_stall="continue"))
    print(format_stats(r))
    c = r["tasks"].get("clock", {})
    pct = 100.0 * r["misses"] / max(r["cycles"], 1)
    print(f"realtime_jitter ours rate_hz={rate:g} cycles={r['cycles']} misses={r['misses']} "
          f"miss_pct={pct:.3f} policy={r['policy']} "
          f"lateness_p50_us={c.get('lateness_p50_us', 0):.1f} "
          f"lateness_p99_us={c.get('lateness_p99_us', 0):.1f} "
          f"lateness_max_us={c.get('lateness_max_us', 0):.1f} stalls={r.get('stalls', 0)} "
          f"steal_s={r.get('machine', {}).get('steal_s')} load={os.getloadavg()[0]:.2f}",
          flush=True)
    return r


def _cyclic(period_ns: int, periods: int, cpu, prio: int, out) -> None:
    """The baseline's loop: wake at each absolute deadline, note how late."""
    got = sched.configure(prio, cpu, lock_memory=True)
    late = np.empty(periods, dtype=np.int64)
    t = sched.now_ns() + 20_000_000
    for i in range(periods):
        sched.sleep_until_ns(t)
        late[i] = sched.now_ns() - t
        t += period_ns
    out.put((got["policy"], late.tolist()))


def machine_baseline(rate: float, seconds: float) -> dict:
    """The machine alone at ``rate``: lateness of bare absolute-deadline wake-ups at the
    clock's priority on the real-time CPU (the place the executive would choose)."""
    period = int(round(1e9 / rate))
    periods = int(round(seconds * rate)) + 1
    place = sched.placement()
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=_cyclic, args=(period, periods, place["cpu"],
                                          sched.PRIORITIES["clock"], q))
    p.start()
    policy, late = q.get(timeout=seconds + 60)
    p.join(10)
    late = np.asarray(late[20:], dtype=float)  # the executive's warm-up, too
    misses = int(np.sum(late > period))
    p50, p99 = np.percentile(late, (50, 99)) / 1e3
    pct = 100.0 * misses / max(len(late), 1)
    print(f"realtime_jitter baseline rate_hz={rate:g} periods={len(late)} misses={misses} "
          f"miss_pct={pct:.3f} policy={policy} lateness_p50_us={p50:.1f} "
          f"lateness_p99_us={p99:.1f} lateness_max_us={late.max() / 1e3:.1f} "
          f"cpu={place['cpu']}", flush=True)
    return {"misses": misses, "periods": len(late), "miss_pct": pct, "p99_us": p99,
            "max_us": late.max() / 1e3, "policy": policy}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="run time at 100 Hz (s)")
    ap.add_argument("--seconds-1khz", type=float, default=None,
                    help="run time at 1 kHz (default: same as --seconds)")
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper-example1.toml"))
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--spin-us", type=float, default=400.0,
                    help="the clock spins up to this long (at most a tenth of the period) "
                         "before each deadline (SCHED_FIFO only)")
    ap.add_argument("--quick", action="store_true", help="2 s per rate: check that it runs")
    args = ap.parse_args()
    if args.quick:
        args.seconds = args.seconds_1khz = 2.0
    print(f"load average {os.getloadavg()}, {os.cpu_count()} CPUs; "
          f"{sched.placement()['why']}", flush=True)
    t0 = time.time()
    out: dict = {"100": one(100.0, args.seconds, args.scenario, args.spin_us),
                 "100_baseline": machine_baseline(100.0, args.seconds)}
    lines = []

    def ratio(r: dict, b: dict, rate: float) -> str:
        pct = 100.0 * r["misses"] / max(r["cycles"], 1)
        rel = pct / b["miss_pct"] if b["miss_pct"] else float("nan")
        return (f"realtime_jitter rate_hz={rate:g} miss_pct={pct:.3f} "
                f"baseline_miss_pct={b['miss_pct']:.3f} ratio={rel:.2f} "
                f"p99_us={r['tasks'].get('clock', {}).get('lateness_p99_us', 0):.1f} "
                f"baseline_p99_us={b['p99_us']:.1f} "
                f"steal_s={r.get('machine', {}).get('steal_s')}")

    lines.append(ratio(out["100"], out["100_baseline"], 100.0))
    if out["100"]["policy"] == "SCHED_FIFO":
        secs = args.seconds_1khz or args.seconds
        out["1000"] = one(1000.0, secs, args.scenario, args.spin_us)
        out["1000_baseline"] = machine_baseline(1000.0, secs)
        lines.append(ratio(out["1000"], out["1000_baseline"], 1000.0))
    else:
        lines.append("realtime_jitter rate_hz=1000 skipped: SCHED_FIFO not granted")
    print(f"({time.time() - t0:.0f} s)")
    for line in lines:
        print(line)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
