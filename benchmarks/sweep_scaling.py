"""Sweep throughput: the serial loop in this process versus Dask LocalClusters, same runs.

Runs (default 24): the shipped robot, 10 s kinematic tasks (Example 1's attitude target, the
end-effector moved 0-230 mm along x), planners ctp and rns alternating. Printed:

- runs/s of the serial loop (``run_payload`` in this process, no Dask), of a LocalCluster with
  1 and with 2 worker processes (one thread each; cluster start-up and the workers' first
  import are excluded and printed apart), and of ``run_sweep`` itself on 2 workers (Parquet
  rows written as runs finish, start-up included);
- the ratios 2 workers / serial (target >= 1.7 on 2 cores) and 1 worker / serial;
- Dask's overhead per run: (1-worker wall time - sum of the runs' own times) / runs, as a
  fraction of the mean run time (target <= 5 % of a 10 s kinematic run).

The machine may be shared: the load average is printed with the numbers.

    .venv/bin/python benchmarks/sweep_scaling.py [--runs N]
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
planner = ["ctp", "rns"]
""")
    return f


def timed_cluster(payloads, workers: int):
    from distributed import Client, LocalCluster

    from spacearm.experiments.sweep.worker import run_payload

    t0 = time.perf_counter()
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR,
                           host="127.0.0.1")
    client = Client(cluster)
    # warm-up: every worker imports spacearm and runs one task (not timed)
    warm = [client.submit(run_payload, payloads[0], pure=False, workers=[w])
            for w in client.scheduler_info()["workers"]]
    client.gather(warm)
    startup = time.perf_counter() - t0
    t1 = time.perf_counter()
    futs = [client.submit(run_payload, p, key=f"bench-{workers}-{i}", pure=False)
            for i, p in enumerate(payloads)]
    res = client.gather(futs)
    wall = time.perf_counter() - t1
    client.close()
    cluster.close()
    return wall, startup, res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=24)
    a = ap.parse_args()
    from spacearm.experiments.sweep.engine import run_sweep
    from spacearm.experiments.sweep.spec import load_sweep
    from spacearm.experiments.sweep.worker import run_payload

    with tempfile.TemporaryDirectory() as td:
        plan = load_sweep(sweep_file(Path(td), a.runs))
        payloads = [plan.payload(r) for r in plan.runs]
        n = len(payloads)
        print(f"{n} runs (10 s kinematic tasks, ctp/rns); cores {os.cpu_count()}, "
              f"load average {os.getloadavg()[0]:.2f} (machine shared with other work)")
        run_payload(payloads[0])  # warm-up (imports, caches)
        t0 = time.perf_counter()
        serial = [run_payload(p) for p in payloads]
        t_serial = time.perf_counter() - t0
        assert all(r["status"] == "completed" for r in serial)
        own = sum(r["wall_time_s"] for r in serial) / n
        print(f"serial loop (this process)   {n / t_serial:6.2f} runs/s  ({t_serial:.1f} s, "
              f"mean run {own:.3f} s)")
        w1, s1, r1 = timed_cluster(payloads, 1)
        print(f"LocalCluster, 1 worker       {n / w1:6.2f} runs/s  ({w1:.1f} s; start-up "
              f"{s1:.1f} s not counted)")
        w2, s2, r2 = timed_cluster(payloads, 2)
        print(f"LocalCluster, 2 workers      {n / w2:6.2f} runs/s  ({w2:.1f} s; start-up "
              f"{s2:.1f} s not counted)")
        for ra, rb in zip(serial, r2, strict=True):  # same runs, same numbers
            assert ra["final_ee_err_mm"] == rb["final_ee_err_mm"]
        t0 = time.perf_counter()
        outcome = run_sweep(plan, Path(td) / "out", workers=2, stream=open(os.devnull, "w"))
        t_sweep = time.perf_counter() - t0
        assert outcome.ran == n
        print(f"run_sweep, 2 workers         {n / t_sweep:6.2f} runs/s  ({t_sweep:.1f} s, "
              f"start-up and Parquet rows included)")
        inside = sum(r["wall_time_s"] for r in r1)
        overhead = (w1 - inside) / n
        print(f"ratio 2 workers / serial     {t_serial / w2:6.2f} x  (target >= 1.7)")
        print(f"ratio 1 worker / serial      {t_serial / w1:6.2f} x")
        print(f"Dask overhead per run        {overhead * 1e3:6.1f} ms = "
              f"{100 * overhead / (inside / n):.1f} % of a mean run of {inside / n:.3f} s "
              f"(target <= 5 %)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
