"""Benchmark: deadline misses and wake-up lateness of the real-time executive (not a test).

Runs ``spacearm rt`` on example 1 (clock + three task processes over shared memory) at
100 Hz for ``--seconds`` (the simulation simply goes on holding its final references), then,
where SCHED_FIFO is granted, at 1 kHz. Prints per rate: cycles, misses, policy, and p50/p99/max
of the clock's lateness and of each task's execution time and response lateness. The machine
is shared: run it on an otherwise quiet machine for the figures that matter.

Targets (2-core machine): 100 Hz for 10 minutes with 0 misses and p99 lateness <= 200 us;
1 kHz under SCHED_FIFO with <= 0.1 % misses.

At 1 kHz it also runs the baseline in the same process, alternating (baseline, new) x
``--pairs``: the baseline puts the log-only work (end-effector position, momentum columns) back
into the joint task (``RtConfig(defer_log=False)``, as before issue 14); the new runs leave it
to the supervisor. It prints the ratios new / baseline of the misses and of the joint task's
execution time, and each run's machine line (steal time, cgroup throttling, involuntary
context switches), so that lateness the machine caused can be told from the program's.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from spacearm.rt.executive import RtConfig, format_stats, run_rt

ROOT = Path(__file__).resolve().parents[1]


def one(rate: float, seconds: float, scenario: str, spin_us: float = 400.0,
        defer_log: bool = True) -> dict:
    # a benchmark counts the misses: a stall (the machine froze for K periods) is reported,
    # not fatal
    r = run_rt(RtConfig(scenario_path=scenario, rate_hz=rate, duration_s=seconds,
                        spin_us=spin_us, defer_log=defer_log, on_stall="continue"))
    print(format_stats(r))
    c = r["tasks"].get("clock", {})
    pct = 100.0 * r["misses"] / max(r["cycles"], 1)
    tag = "" if defer_log else " baseline(log work in the joint task)"
    print(f"realtime_jitter{tag} rate_hz={rate:g} cycles={r['cycles']} misses={r['misses']} "
          f"miss_pct={pct:.3f} policy={r['policy']} "
          f"lateness_p50_us={c.get('lateness_p50_us', 0):.1f} "
          f"lateness_p99_us={c.get('lateness_p99_us', 0):.1f} "
          f"lateness_max_us={c.get('lateness_max_us', 0):.1f} stalls={r.get('stalls', 0)} "
          f"steal_s={r.get('machine', {}).get('steal_s')}")
    return r


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=60.0, help="run time per rate (s)")
    ap.add_argument("--seconds-1khz", type=float, default=None,
                    help="run time at 1 kHz (default: same as --seconds)")
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper-example1.toml"))
    ap.add_argument("--json", help="write both results here")
    ap.add_argument("--pairs", type=int, default=2,
                    help="(baseline, new) pairs of 1 kHz runs (default 2)")
    ap.add_argument("--spin-us", type=float, default=400.0,
                    help="the clock spins up to this long (at most a tenth of the period) "
                         "before each deadline (SCHED_FIFO only)")
    args = ap.parse_args()
    out: dict = {"100": one(100.0, args.seconds, args.scenario, args.spin_us)}
    if out["100"]["policy"] == "SCHED_FIFO":
        secs = args.seconds_1khz or args.seconds
        base, new = [], []
        for _ in range(args.pairs):
            base.append(one(1000.0, secs, args.scenario, args.spin_us, defer_log=False))
            new.append(one(1000.0, secs, args.scenario, args.spin_us))
        out["1000"] = new[-1]
        out["1000_pairs"] = {"baseline": base, "new": new}

        def tot(rs, key):
            return sum(r[key] for r in rs)

        def joint(rs, key):
            return sum(r["tasks"]["joint"].get(key, 0.0) for r in rs) / len(rs)

        mb, mn = tot(base, "misses"), tot(new, "misses")
        cb, cn = tot(base, "cycles"), tot(new, "cycles")
        print(f"realtime_jitter 1kHz pairs={args.pairs} misses baseline={mb}/{cb} "
              f"({100 * mb / max(cb, 1):.3f} %) new={mn}/{cn} ({100 * mn / max(cn, 1):.3f} %)"
              f" ratio={(mn / cn) / (mb / cb) if mb else float('nan'):.2f}")
        for key in ("mean_us", "p50_us", "p99_us"):
            jb, jn = joint(base, key), joint(new, key)
            print(f"realtime_jitter 1kHz joint exec {key}: baseline={jb:.1f} new={jn:.1f} "
                  f"ratio={jn / jb if jb else float('nan'):.2f}")
    else:
        print("realtime_jitter rate_hz=1000 skipped: SCHED_FIFO not granted")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
