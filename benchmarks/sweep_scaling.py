"""Sweep throughput: the serial loop in this process versus Dask LocalClusters, same runs.

Runs (default 24): the shipped robot, 10 s kinematic tasks (Example 1's attitude target, the
end-effector moved 0-230 mm along x), planners ctp and tprns alternating (both complete
every run; RNS stops at joint 7's limit in Example 1 since issue 10, a shorter run). Printed:

- runs/s of the serial loop (``run_inline``: each run in this process, no Dask, no runner
  process), of a LocalCluster with
  1 and with 2 worker processes (one thread each; cluster start-up and the workers' first
  import are excluded and printed apart), measured in interleaved rounds (best of each kept,
  as the machine is shared), and of ``run_sweep`` itself on 2 workers once (Parquet rows
  written as runs finish, start-up included);
- the ratios 2 workers / serial (target >= 1.7 on 2 cores) and 1 worker / serial;
- Dask's overhead per run: (1-worker wall time - sum of the runs' own times) / runs, as a
  fraction of the mean run time (target <= 5 % of a 10 s kinematic run). Since issue 19 a
  worker runs each run in a runner process of its own (killed at the run's timeout), so this
  includes handing the run to it and its row back.

The machine may be shared: the load average is printed with the numbers.

    .venv/bin/python benchmarks/sweep_scaling.py [--runs N] [--quick]

Last line: ``sweep_scaling runs=N serial_runs_per_s=X two_workers_runs_per_s=Y ratio=Z``.
"""

from __future__ import annotations

import argparse
import logging
import os
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def sweep_file(d: Path, runs: int) -> Path:
    n = max(1, runs // 2)
    f = d / "bench.toml"
    f.write_text(f"""
[sweep]
name = "bench"
base = "{ROOT / 'scenarios' / 'paper-example1.toml'}"
[axes.ee]
direction = "x"
distance_mm = {{start = 0, stop = {10 * (n - 1)}, num = {n}}}
[axes]
planner = ["ctp", "tprns"]
""")
    return f


class Cluster:
    """A LocalCluster of ``workers`` processes, warmed up (every worker imported spacearm and
    ran one task)."""

    def __init__(self, payload, workers: int) -> None:
        from distributed import Client, LocalCluster

        from spacearm.experiments.sweep.worker import run_payload

        self.run_payload = run_payload
        t0 = time.perf_counter()
        self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                    dashboard_address="127.0.0.1:0",
                                    silence_logs=logging.ERROR, host="127.0.0.1")
        self.client = Client(self.cluster)
        warm = [self.client.submit(run_payload, payload, pure=False, workers=[w])
                for w in self.client.scheduler_info()["workers"]]
        self.client.gather(warm)
        self.startup = time.perf_counter() - t0
        self.batches = 0

    def batch(self, payloads):
        """Wall time of one batch (all submitted at once) and the results."""
        self.batches += 1
        t0 = time.perf_counter()
        futs = [self.client.submit(self.run_payload, p, key=f"bench-{self.batches}-{i}",
                                   pure=False) for i, p in enumerate(payloads)]
        res = self.client.gather(futs)
        return time.perf_counter() - t0, res

    def close(self) -> None:
        self.client.close()
        self.cluster.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=24)
    ap.add_argument("--rounds", type=int, default=3,
                    help="rounds of serial / 1 worker / 2 workers, interleaved; best kept")
    ap.add_argument("--quick", action="store_true", help="4 runs, 1 round: check that it runs")
    a = ap.parse_args()
    if a.quick:
        a.runs, a.rounds = 4, 1
    logging.getLogger("distributed").setLevel(logging.ERROR)
    from spacearm.experiments.sweep.engine import BROKEN, run_sweep
    from spacearm.experiments.sweep.spec import load_sweep
    from spacearm.experiments.sweep.worker import run_inline

    with tempfile.TemporaryDirectory() as td:
        plan = load_sweep(sweep_file(Path(td), a.runs))
        payloads = [plan.payload(r) for r in plan.runs]
        n = len(payloads)
        load0 = os.getloadavg()[0]
        run_inline(payloads[0])  # warm-up (imports, caches)
        c1, c2 = Cluster(payloads[0], 1), Cluster(payloads[0], 2)
        best = {"serial": float("inf"), "1": float("inf"), "2": float("inf")}
        overhead = float("inf")
        inside_best = float("inf")
        try:
            for _ in range(a.rounds):
                t0 = time.perf_counter()
                serial = [run_inline(p) for p in payloads]
                best["serial"] = min(best["serial"], time.perf_counter() - t0)
                # a physics outcome (completed, or failed: a joint limit), never broken
                assert not [r for r in serial if r["status"] in BROKEN], serial
                w1, r1 = c1.batch(payloads)
                best["1"] = min(best["1"], w1)
                inside = sum(r["wall_time_s"] for r in r1)
                if (w1 - inside) / n < overhead:
                    overhead, inside_best = (w1 - inside) / n, inside / n
                w2, r2 = c2.batch(payloads)
                best["2"] = min(best["2"], w2)
                for ra, rb in zip(serial, r2, strict=True):  # same runs, same numbers
                    assert ra["target_ee_error_mm"] == rb["target_ee_error_mm"]
        finally:
            c1.close()
            c2.close()
        t0 = time.perf_counter()
        with open(os.devnull, "w") as quiet:
            outcome = run_sweep(plan, Path(td) / "out", workers=2, stream=quiet)
        t_sweep = time.perf_counter() - t0
        assert outcome.ran == n
        load1 = os.getloadavg()[0]
        print(f"{n} runs (10 s kinematic tasks, ctp/tprns), best of {a.rounds} interleaved "
              f"rounds; {os.cpu_count()} cores, load average {load0:.1f} -> {load1:.1f} "
              f"(machine shared with other work)")
        ts = best["serial"]
        print(f"serial loop (this process)   {n / ts:6.2f} runs/s  ({ts:.1f} s)")
        print(f"LocalCluster, 1 worker       {n / best['1']:6.2f} runs/s  ({best['1']:.1f} s; "
              f"start-up {c1.startup:.1f} s not counted)")
        print(f"LocalCluster, 2 workers      {n / best['2']:6.2f} runs/s  ({best['2']:.1f} s; "
              f"start-up {c2.startup:.1f} s not counted)")
        print(f"run_sweep, 2 workers, once   {n / t_sweep:6.2f} runs/s  ({t_sweep:.1f} s, "
              f"start-up and Parquet rows included)")
        print(f"ratio 2 workers / serial     {ts / best['2']:6.2f} x  (target >= 1.7)")
        print(f"ratio 1 worker / serial      {ts / best['1']:6.2f} x")
        print(f"Dask overhead per run        {overhead * 1e3:6.1f} ms = "
              f"{100 * overhead / inside_best:.1f} % of a mean run of {inside_best:.3f} s "
              f"(target <= 5 %)")
        print(f"sweep_scaling runs={n} serial_runs_per_s={n / ts:.2f} "
              f"two_workers_runs_per_s={n / best['2']:.2f} ratio={ts / best['2']:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
