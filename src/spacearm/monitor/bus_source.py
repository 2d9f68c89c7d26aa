"""The real run as a :class:`~spacearm.monitor.source.MonitorSource`: a non-blocking reader of
the real-time bus (shared memory), in the monitor's own non-real-time process.

It reads the log rows from the bus's ring buffer with its own read position (the real-time
tasks never wait for it; a reader that falls behind loses the oldest rows and counts them),
the tasks' timing from the statistics segment, and writes accepted parameter changes to the
bus's parameter block, which the central controller and the joint controller apply at their
next cycle boundary.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from typing import Any

import numpy as np

from spacearm.telemetry import schema
from spacearm.telemetry.bus import (
    FAULT,
    FINISHED,
    MISSES,
    PARAM_NAMES,
    PARAM_SPECS,
    PERIODS,
    PROC_NAMES,
    STATS_FIELDS,
    STOP,
    Bus,
    BusLayout,
    detach,
)


class BusSource:
    """Monitor source over an attached bus and statistics array."""

    def __init__(self, bus: Bus, stats: np.ndarray, scenario: dict[str, Any],
                 servo_dt: float) -> None:
        self.bus = bus
        self.stats = stats
        self._scenario = scenario
        self.columns = schema.columns(bus.layout.n)
        self._head = 0
        self.lost_rows = 0
        self._servo_dt = servo_dt
        self._lock = threading.Lock()
        self.finished_reason = ""

    def read_new(self) -> np.ndarray:
        with self._lock:
            rows, self._head, lost = self.bus.rows_since(self._head)
        self.lost_rows += lost
        return rows

    def params(self) -> dict[str, dict]:
        vals = self.bus.get_params()
        return {
            name: {"value": vals[name], "min": lo, "max": hi, "type": typ, "description": desc}
            for name, (lo, hi, typ, desc) in PARAM_SPECS.items()
        }

    def apply_params(self, changes: dict[str, float]) -> None:
        """Write validated changes; the tasks apply them at their next cycle boundary."""
        unknown = set(changes) - set(PARAM_NAMES)
        if unknown:  # the server validates first; this is a second guard
            raise ValueError(f"unknown parameters {sorted(unknown)}")
        vals = self.bus.get_params()
        vals.update({k: float(v) for k, v in changes.items()})
        self.bus.set_params(vals)

    def status(self) -> dict:
        ctl = self.bus.control
        if ctl[FAULT] or (ctl[STOP] and not ctl[FINISHED]):
            state = "failed"
        elif ctl[FINISHED]:
            state = "finished"
        else:
            state = "running"
        timing = {}
        for i, name in enumerate(PROC_NAMES):
            st = self.stats[i]
            timing[name] = {"count": int(st[0]), "last_us": float(st[1]),
                            "max_us": float(st[2]), "misses": int(st[3])}
            if name != "clock" and st[4] > 0:  # last 500 ticks
                timing[name].update(p50_us=float(st[4]), p99_us=float(st[5]))
        return {
            "state": state,
            "t": float(self.bus.dyn_t[0]),
            "reason": self.finished_reason,
            "timing": timing,
            "cycles": int(ctl[PERIODS]),
            "misses": int(ctl[MISSES]),
            "lost_rows": int(self.lost_rows),
        }

    def scenario(self) -> dict:
        return self._scenario


def _monitor_main(cfg: dict, scenario: dict, opts: dict, robot_meta: dict) -> None:
    """Entry point of the monitor process (SCHED_OTHER, not pinned to the real-time CPU)."""
    from multiprocessing import shared_memory

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the supervisor stops us with SIGTERM
    try:
        cpus = os.sched_getaffinity(0)
        if cfg.get("cpu") is not None and len(cpus) > 1:
            os.sched_setaffinity(0, cpus - {cfg["cpu"]})
    except OSError:
        pass
    layout = BusLayout(**cfg["layout"])
    bus_shm = shared_memory.SharedMemory(cfg["bus_name"])
    stats_shm = shared_memory.SharedMemory(cfg["stats_name"])
    bus = Bus(layout, bus_shm.buf, create=False)
    stats = np.ndarray((len(PROC_NAMES), STATS_FIELDS), dtype=np.float64,
                       buffer=stats_shm.buf)
    source = BusSource(bus, stats, scenario, cfg["servo_dt"])
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    try:
        if opts.get("serve"):
            from spacearm.monitor.server import run_monitor

            def ready(url: str) -> None:
                sys.stdout.flush()

            run_monitor(source, port=int(opts.get("port") or 0), record=opts.get("record"),
                        on_ready=ready, stop_event=stop, robot_meta=robot_meta,
                        handle_signals=False)
        else:  # record only
            from spacearm.telemetry.mcap import McapRecorder

            rec = McapRecorder(opts["record"], source.columns, scenario, robot_meta,
                               params=source.params())
            try:
                while not stop.is_set():
                    rows = source.read_new()
                    if len(rows):
                        rec.add_rows(rows)
                    if source.status()["state"] != "running" and not len(rows):
                        rec.add_status(source.status())
                        break
                    time.sleep(0.05)
            finally:
                rec.close()
    finally:
        del source, bus, stats
        detach(bus_shm, stats_shm)


class MonitorProcess:
    def __init__(self, proc) -> None:
        self.proc = proc

    def stop(self, timeout: float = 10.0) -> None:
        if self.proc.is_alive():
            self.proc.terminate()  # SIGTERM: the monitor closes its recording and exits
            self.proc.join(timeout)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(2.0)

    def wait(self, timeout: float | None = None) -> None:
        self.proc.join(timeout)


def start_monitor_process(ctx, child_cfg: dict, scen, opts: dict) -> MonitorProcess:
    robot = scen.build_robot()
    robot_meta = {"name": robot.name, "joints": list(robot.joint_names),
                  "base_link": robot.base_link, "ee_link": robot.ee_link, "n": robot.n}
    cfg = dict(child_cfg)
    cfg["servo_dt"] = 1.0 / scen.servo.rate_hz
    p = ctx.Process(target=_monitor_main, args=(cfg, scen.to_dict(), opts, robot_meta),
                    name="spacearm-monitor", daemon=True)
    p.start()
    return MonitorProcess(p)
