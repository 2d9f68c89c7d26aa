"""The real run as a :class:`~spacearm.monitor.source.MonitorSource`: a non-blocking reader of
the real-time bus (shared memory), in the monitor's own non-real-time process.

It reads the log rows from the bus's ring buffer with its own read position (the real-time
tasks never wait for it; a reader that falls behind loses the oldest rows and counts them),
the tasks' timing from the statistics segment, and writes accepted parameter changes to the
bus's parameter block, which the central controller and the joint controller apply at their
next cycle boundary.

It is the real-time executive's adapter to the monitor (it reads the bus the tasks write and
starts the monitor's process for the supervisor), so it sits in ``rt/``, above the monitor it
feeds: the monitor itself knows only the :class:`~spacearm.monitor.source.MonitorSource`
protocol.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import signal
import sys
import threading
import time
from typing import Any

import numpy as np

from spacearm.monitor.source import OVER_STATES
from spacearm.rt.children import ChildConfig
from spacearm.runners.tasks import fault_reason
from spacearm.telemetry import schema
from spacearm.telemetry.bus import (
    FAULT,
    FINISHED,
    MISSES,
    PARAM_MIN_EXCLUSIVE,
    PARAM_NAMES,
    PARAM_SPECS,
    PERIODS,
    PROC_NAMES,
    STATS_FIELDS,
    STOP,
    TARGET_PARAMS,
    Bus,
    detach,
)

#: how long the monitor waits for the supervisor's verdict once the tasks are done (s)
VERDICT_WAIT_S = 30.0


class BusSource:
    """Monitor source over an attached bus and statistics array.

    ``completer`` (a :class:`~spacearm.runners.tasks.RowCompleter`) fills the log-only columns the
    joint task leaves to the logger; ``servo`` = ``{"kp", "kd", "inertia", "dt", "lag_s"}``
    lets :meth:`check_params` refuse servo gains beyond the discrete stability limit."""

    def __init__(self, bus: Bus, stats: np.ndarray, scenario: dict[str, Any],
                 servo_dt: float, *, completer=None, servo: dict | None = None,
                 stall_misses: int | None = None, expect_verdict: bool = False,
                 on_lost=None, targets: dict | None = None) -> None:
        self.bus = bus
        self.stats = stats
        self._scenario = scenario
        self.columns = schema.columns(bus.layout.n)
        self._head = 0
        self.lost_rows = 0
        self._servo_dt = servo_dt
        self._lock = threading.Lock()
        self.finished_reason = ""
        self._completer = completer
        self._servo = servo
        #: ``{"algorithm", "reactionless"}``: whether a new target can be set (the global
        #: planner re-plans to it; docs/monitor.md, "A new target"); None: not checked
        self._targets = targets
        self._stall_misses = stall_misses
        #: the run's verdict, from the supervisor once the run is over (None: not yet); a
        #: source without a supervisor (``expect_verdict`` False) ends "finished"/"failed"
        self.outcome: dict | None = None
        self.expect_verdict = expect_verdict
        self._over_since: float | None = None
        #: told the count when rows were overwritten before this source read them (the
        #: recording is then incomplete: the run fails)
        self.on_lost = on_lost

    def set_outcome(self, outcome: dict) -> None:
        """The supervisor's verdict (:mod:`spacearm.runners.outcome`): status, reason, the
        final errors from the targets and the tolerances."""
        self.outcome = dict(outcome)

    def read_new(self) -> np.ndarray:
        with self._lock:
            rows, self._head, lost = self.bus.rows_since(self._head)
        if lost:
            first = not self.lost_rows
            self.lost_rows += lost
            if first and self.on_lost is not None:
                self.on_lost(lost)
        if self._completer is not None and len(rows):
            self._completer.fill(rows)
        return rows

    def check_params(self, changes: dict[str, float]) -> str | None:
        """Why ``changes`` (already in range one by one) must not be applied, or None: a new
        target for a planner that cannot re-plan to it (only the global planner does; a
        reactionless task holds its attitude), servo gains whose discrete closed loop diverges
        on some joint (``control/servo_stability.py``)."""
        tg = self._targets
        asked = [k for k in TARGET_PARAMS if k in changes]
        if tg is not None and asked:
            if tg["algorithm"] != "optimal":
                return (f"{', '.join(asked)}: a new target is planned for by the global planner "
                        f"only (planner.algorithm = \"optimal\"); this run's is "
                        f"{tg['algorithm']!r}")
            att = [k for k in asked if k.endswith("_deg")]
            if att and tg["reactionless"]:
                return (f"{', '.join(att)}: the task is reactionless (task.reactionless = true: "
                        "the base attitude is held); only the end-effector target can change")
        sv = self._servo
        if sv is None or not ({"servo_kp_scale", "servo_kd_scale"} & set(changes)):
            return None
        from spacearm.control.servo_stability import unstable_joints

        vals = self.bus.get_params()
        vals.update(changes)
        ks, ds = vals["servo_kp_scale"], vals["servo_kd_scale"]
        kp = [ks * v for v in sv["kp"]]
        kd = [ds * v for v in sv["kd"]]
        bad = unstable_joints(kp, kd, sv["inertia"], sv["dt"], sv["lag_s"])
        if not bad:
            return None
        names = sv.get("joints") or [f"joint {i + 1}" for i in range(len(kp))]
        worst = max(bad, key=lambda b: b[1])
        which = ", ".join(names[i] for i, _ in bad)
        return (f"servo_kp_scale {ks:g} with servo_kd_scale {ds:g} is beyond the servo's "
                f"discrete stability limit on {len(bad)} joint(s) ({which};"
                f" worst {names[worst[0]]}: spectral radius {worst[1]:.4f} > 1 at "
                f"{1 / sv['dt']:g} Hz, inertia {sv['inertia'][worst[0]]:.3g} kg m^2)")

    def params(self) -> dict[str, dict]:
        vals = self.bus.get_params()
        return {
            name: {"value": vals[name], "min": lo, "max": hi, "type": typ, "description": desc,
                   "min_exclusive": name in PARAM_MIN_EXCLUSIVE}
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
        """``state``: "running"; "finishing" once the tasks are done and until the supervisor's
        verdict arrives; then the verdict ("met", "missed", "failed", "interrupted"), or
        "failed" if none came within :data:`VERDICT_WAIT_S`. Without a supervisor
        (``expect_verdict`` False): "failed" on a fault or a stop, "finished" at the end."""
        ctl = self.bus.control
        over = bool(ctl[FAULT] or ctl[STOP] or ctl[FINISHED])
        state = "running"
        if over and not self.expect_verdict and self.outcome is None:
            state = "failed" if ctl[FAULT] or not ctl[FINISHED] else "finished"
        elif over:
            now = time.monotonic()
            if self._over_since is None:
                self._over_since = now
            if self.outcome is not None:
                state = self.outcome["status"]
            elif now - self._over_since < VERDICT_WAIT_S:
                state = "finishing"
            else:
                state = "failed"
        timing = {}
        for i, name in enumerate(PROC_NAMES):
            st = self.stats[i]
            timing[name] = {"count": int(st[0]), "last_us": float(st[1]),
                            "max_us": float(st[2]), "misses": int(st[3])}
            if name != "clock" and st[4] > 0:  # last 500 ticks
                timing[name].update(p50_us=float(st[4]), p99_us=float(st[5]))
        reason = fault_reason(self.bus, self._stall_misses) or self.finished_reason
        if self.outcome is not None:
            reason = self.outcome.get("reason", "")
        elif state == "failed" and not reason:
            reason = "no verdict from the supervisor"
        extra = {"outcome": self.outcome} if self.outcome is not None else {}
        return {
            "state": state,
            "t": float(self.bus.dyn_t[0]),
            "reason": reason,
            "timing": timing,
            "cycles": int(ctl[PERIODS]),
            "misses": int(ctl[MISSES]),
            "lost_rows": int(self.lost_rows),
            **extra,
        }

    def scenario(self) -> dict:
        return self._scenario


def _monitor_main(cfg: ChildConfig, scenario: dict, opts: dict, robot_meta: dict, events,
                  scene: Any = None, verdicts=None) -> None:
    """Entry point of the monitor process (SCHED_OTHER, not pinned to the real-time CPU).

    Tells the supervisor on ``events``: ``("ready", url)`` once serving/recording, or
    ``("input", message)`` if it cannot start (port taken, recording not writable), then
    ``("error", message)`` if the recording fails during the run. ``scene``: the 3D view's
    robot (None: no 3D view); ``cfg``: the children's settings."""
    from multiprocessing import shared_memory

    from spacearm.telemetry import lifeline
    from spacearm.telemetry.outputs import OutputError

    lifeline.hold(cfg.parent_pid)  # dies with the supervisor (a fork of its fork server)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the supervisor stops us with SIGTERM
    try:
        cpus = os.sched_getaffinity(0)
        if cfg.cpu is not None and len(cpus) > 1:
            os.sched_setaffinity(0, cpus - {cfg.cpu})
    except OSError:
        pass
    from spacearm.config.scenario import load_scenario
    from spacearm.control.servo_stability import effective_inertia
    from spacearm.runners.tasks import RowCompleter

    scen = load_scenario(cfg.scenario_path, overrides=cfg.overrides)
    robot = scen.build_robot()
    servo = {"kp": list(scen.servo.kp), "kd": list(scen.servo.kd),
             "inertia": [float(v) for v in effective_inertia(robot)],
             "dt": 1.0 / scen.servo.rate_hz, "lag_s": scen.servo.lag_s,
             "joints": list(robot.joint_names)}
    layout = cfg.layout
    bus_shm = shared_memory.SharedMemory(cfg.bus_name)
    stats_shm = shared_memory.SharedMemory(cfg.stats_name)
    bus = Bus(layout, bus_shm.buf, create=False)
    stats = np.ndarray((len(PROC_NAMES), STATS_FIELDS), dtype=np.float64,
                       buffer=stats_shm.buf)
    source = BusSource(bus, stats, scenario, cfg.servo_dt,
                       completer=RowCompleter(robot, scen) if cfg.defer_log
                       else None, servo=servo,
                       stall_misses=cfg.stall_misses, expect_verdict=verdicts is not None,
                       targets={"algorithm": scen.planner.algorithm,
                                "reactionless": scen.task.reactionless})
    if opts.get("record"):  # a recording with a gap is not the run's recording
        source.on_lost = lambda n: events.put((
            "error", f"{opts['record']}: the recording lost {n} rows (the monitor fell more "
                     f"than {layout.ring_rows} rows behind the run)"))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    if verdicts is not None:  # the supervisor's verdict, once the run is over
        threading.Thread(target=_take_verdict, args=(source, verdicts), name="verdict",
                         daemon=True).start()
    try:
        if opts.get("serve"):
            from spacearm.monitor.server import run_monitor

            def ready(url: str) -> None:
                sys.stdout.flush()
                events.put(("ready", url))

            from spacearm.monitor.view_api import ViewApi

            try:
                run_monitor(source, port=int(opts.get("port") or 0), record=opts.get("record"),
                            on_ready=ready, stop_event=stop, robot_meta=robot_meta,
                            handle_signals=False, view=ViewApi([scene]) if scene else None,
                            allow_embed=bool(opts.get("allow_embed")),
                            on_record_error=lambda msg: events.put(("error", msg)))
            except OutputError as exc:
                events.put(("input", str(exc)))
            except OSError as exc:
                port = opts.get("port") or 0
                events.put(("input", f"--port {port}: cannot serve the monitor on "
                                     f"127.0.0.1:{port} ({exc.strerror or exc})"))
        else:  # record only
            from spacearm.monitor.foxglove import foxglove_channels
            from spacearm.telemetry.mcap import McapRecorder

            try:
                rec = McapRecorder(opts["record"], source.columns, scenario, robot_meta,
                                   params=source.params(),
                                   extra_channels=foxglove_channels(scene) if scene else None)
            except OutputError as exc:
                events.put(("input", str(exc)))
                return
            events.put(("ready", None))
            try:
                while not stop.is_set():
                    rows = source.read_new()
                    if len(rows):
                        rec.add_rows(rows)
                    if source.status()["state"] in OVER_STATES and not len(rows):
                        rec.add_status(source.status())
                        break
                    time.sleep(0.05)
                rec.close()
            except OutputError as exc:
                events.put(("error", str(exc)))
            finally:
                if not rec.closed:
                    with contextlib.suppress(OutputError):
                        rec.close()
    finally:
        del source, bus, stats
        detach(bus_shm, stats_shm)


def _take_verdict(source: BusSource, verdicts) -> None:
    with contextlib.suppress(Exception):
        source.set_outcome(verdicts.get())


class MonitorProcess:
    def __init__(self, proc, events, verdicts=None) -> None:
        self.proc = proc
        self.events = events
        self.verdicts = verdicts
        self.error: str | None = None
        self._stopping = False

    def _take(self, timeout: float | None) -> tuple | None:
        import queue

        try:
            return self.events.get(timeout=timeout) if timeout else self.events.get_nowait()
        except (queue.Empty, OSError, ValueError):
            return None

    def wait_ready(self, timeout: float, interrupted) -> str | None:
        """None once the monitor serves/records; else why it could not start."""
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            ev = self._take(0.1)
            if ev is not None:
                if ev[0] == "ready":
                    return None
                if ev[0] in ("input", "error"):
                    return ev[1]
            if not self.proc.is_alive():
                ev = self._take(0.5)
                if ev is not None and ev[0] != "ready":
                    return ev[1]
                return f"the monitor process died during start-up (exit code {self.proc.exitcode})"
            if interrupted():
                return "interrupted while the monitor started"
        return f"the monitor did not start within {timeout:g} s"

    def poll_error(self) -> str | None:
        """The recording's failure, or the monitor's death, once either happened."""
        if self.error is None:
            ev = self._take(None)
            while ev is not None:
                if ev[0] in ("error", "input") and self.error is None:
                    self.error = ev[1]
                ev = self._take(None)
        if self.error is None and not self._stopping and not self.proc.is_alive() \
                and self.proc.exitcode not in (0, None):
            self.error = f"the monitor process died (exit code {self.proc.exitcode})"
        return self.error

    def send_outcome(self, outcome: dict) -> None:
        """Give the monitor the run's verdict (its status and its recording show it)."""
        if self.verdicts is not None:
            with contextlib.suppress(Exception):
                self.verdicts.put(outcome)

    def stop(self, timeout: float = 10.0) -> None:
        self._stopping = True
        if self.proc.is_alive():
            self.proc.terminate()  # SIGTERM: the monitor closes its recording and exits
            self.proc.join(timeout)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(2.0)

    def wait(self, timeout: float | None = None) -> None:
        self.proc.join(timeout)


def start_monitor_process(ctx, child_cfg: ChildConfig, scen, opts: dict) -> MonitorProcess:
    """Start the monitor's process, with the children's settings (``child_cfg``) and the
    scenario's servo period."""
    robot = scen.build_robot()
    from spacearm.runners.plan import robot_meta as sidecar_robot

    # the recording's "robot" metadata: what an export needs for a run-log sidecar
    robot_meta = {**sidecar_robot(robot), "joints": list(robot.joint_names),
                  "base_link": robot.base_link, "ee_link": robot.ee_link, "n": robot.n,
                  "ee_offset": list(robot.ee_offset)}
    cfg = dataclasses.replace(child_cfg, servo_dt=1.0 / scen.servo.rate_hz)
    from spacearm.model.scene import scene_for_robot

    scene = scene_for_robot(robot)   # the 3D view's robot (link poses are computed in the page)
    events = ctx.Queue()
    verdicts = ctx.Queue()
    p = ctx.Process(target=_monitor_main,
                    args=(cfg, scen.to_dict(), opts, robot_meta, events, scene, verdicts),
                    name="spacearm-monitor", daemon=True)
    p.start()
    return MonitorProcess(p, events, verdicts)
