"""What ``spacearm rt`` checks before anything starts: the run's settings (:class:`RtConfig`)
and the plan made from them and the scenario (:class:`RunPlan`: the timing, the ticks and
periods, the bus's layout, the outputs).

Bad input stops here with one :class:`~spacearm.errors.InputError` line: the rates, the
duration, the watchdog, the ``--warm-start``, the output paths, the size of the log against
the free disk, the memory, the monitor's port - before a process or a segment exists.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from spacearm.config.scenario import Scenario, load_scenario
from spacearm.errors import InputError
from spacearm.inputs import ON_STALL
from spacearm.runners.tasks import Timing
from spacearm.telemetry.budget import check_log_size, check_memory
from spacearm.telemetry.bus import BusLayout
from spacearm.telemetry.outputs import check_input, check_output


@dataclass
class RtConfig:
    """The settings of one ``spacearm rt`` run (the command line's, or a caller's)."""

    scenario_path: str
    rate_hz: float = 100.0
    duration_s: float | None = None
    lockstep: bool = False
    warmup: int = 20
    spin_us: float = 400.0  # the clock spins up to this long before each deadline (FIFO only)
    realtime: bool = True  # request SCHED_FIFO / mlockall / affinity
    #: the watchdog: this many deadlines missed in a row is a stall (None: the scenario's
    #: simulation.stall_misses); on_stall "stop": the run fails, "continue": counted
    stall_misses: int | None = None
    on_stall: str | None = None
    #: the joint task leaves the log-only columns (ee position, momentum) to the supervisor;
    #: False puts that work back into the control chain (the benchmark's baseline)
    defer_log: bool = True
    #: rows of the bus's log ring (82 s of a 100 Hz control cycle; ``SPACEARM_RT_RING_ROWS``,
    #: a testing hook, sets it from the command line)
    ring_rows: int = 8192
    extra: dict = field(default_factory=dict)


@dataclass
class RunPlan:
    """What a run will do, validated before anything is started."""

    scen: Scenario
    timing: Timing
    robot: Any
    layout: BusLayout
    per_period: int
    duration: float
    n_ticks: int
    periods: int
    out_csv: Path | None
    #: ``--warm-start``: the global planner's start (coefficients, duration s) or None
    warm: tuple | None = None

    @property
    def servo_hz(self) -> float:
        return 1.0 / self.timing.servo_dt


def plan_run(cfg: RtConfig, out_csv: str | Path | None) -> RunPlan:
    """Load and check the scenario and the settings (InputError for bad ones)."""
    scen: Scenario = load_scenario(cfg.scenario_path, overrides=cfg.extra.get("overrides"))
    check_input(scen.path, "the scenario")  # no output of the run may be one of them
    check_input(scen.robot.urdf, "the robot's URDF")
    timing = Timing(scen)
    servo_hz = 1.0 / timing.servo_dt
    if not (math.isfinite(cfg.rate_hz) and cfg.rate_hz > 0):
        raise InputError(f"--rate: must be a positive number of Hz, got {cfg.rate_hz}")
    per_period = servo_hz / cfg.rate_hz
    if abs(per_period - round(per_period)) > 1e-9 or round(per_period) < 1:
        raise InputError(
            f"--rate {cfg.rate_hz:g}: the servo rate servo.rate_hz = {servo_hz:g} Hz must be a "
            "whole multiple of the clock rate"
        )
    per_period = int(round(per_period))
    if cfg.duration_s is not None and not (math.isfinite(cfg.duration_s)
                                           and cfg.duration_s > 0):
        raise InputError(f"--duration: must be a positive number of seconds, got "
                         f"{cfg.duration_s}")
    from spacearm.config.ranges import check_value

    if cfg.duration_s is not None:
        check_value("--duration", cfg.duration_s, "task.duration_s")
    robot = scen.build_robot()
    from spacearm.runners.plan import SolveSettings, read_warm_start, solve_settings, timed

    warm = None
    if cfg.extra.get("warm_start"):
        if scen.planner.algorithm != "optimal":
            raise InputError(f"--warm-start: only for the global planner (algorithm "
                             f"'optimal'), not {scen.planner.algorithm!r}")
        warm = read_warm_start(cfg.extra["warm_start"], robot)
    with solve_settings(SolveSettings(warm_start=warm)):
        # objective "time": solved here, and in the central task alike
        scen = timed(scen, robot)
    duration = scen.task.total_s if cfg.duration_s is None else cfg.duration_s
    n_ticks = int(round(duration / timing.servo_dt)) + 1
    if out_csv is not None:
        out_csv = check_output(out_csv, "--out", suffix=".csv")
    if not (isinstance(cfg.ring_rows, int) and 16 <= cfg.ring_rows <= 2**24):
        raise InputError(f"ring_rows {cfg.ring_rows!r}: expected a whole number 16..2**24")
    return RunPlan(scen, timing, robot, BusLayout.for_joints(robot.n, ring_rows=cfg.ring_rows),
                   per_period, duration, n_ticks, -(-n_ticks // per_period), out_csv, warm)


def check_watchdog(cfg: RtConfig, scen: Scenario) -> RtConfig:
    """The watchdog's settings: the command line's, else the scenario's."""
    from spacearm.config.ranges import check_value

    if cfg.stall_misses is None:
        cfg = replace(cfg, stall_misses=scen.simulation.stall_misses)
    if cfg.on_stall is None:
        cfg = replace(cfg, on_stall=scen.simulation.on_stall)
    check_value("--stall-misses", cfg.stall_misses, "simulation.stall_misses")
    if int(cfg.stall_misses) != cfg.stall_misses:
        raise InputError(f"--stall-misses: expected a whole number, got {cfg.stall_misses}")
    if cfg.on_stall not in ON_STALL:
        raise InputError(f"--on-stall: expected {' or '.join(ON_STALL)}, got {cfg.on_stall!r}")
    return cfg


def check_outputs(plan: RunPlan, stats_path, monitor: dict | None) -> Path | None:
    """Every output, its size and the memory, and the monitor's port: before anything starts."""
    stats_path = check_output(stats_path, "--stats")
    record = monitor.get("record") if monitor else None
    if record is not None:
        check_output(record, "--record", suffix=".mcap")
    check_log_size(plan.scen, plan.out_csv, "rt", duration_s=plan.duration, record=record)
    check_memory(4 + (monitor is not None), plan.layout.nbytes)
    if monitor is not None and monitor.get("serve"):
        check_port(int(monitor.get("port") or 0))
    return stats_path


def check_port(port: int) -> None:
    """A monitor port that is taken is bad input, found before anything starts."""
    if not port:
        return
    import socket

    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(("127.0.0.1", int(port)))
    except OSError as exc:
        raise InputError(f"--port {port}: cannot serve the monitor on 127.0.0.1:{port} "
                         f"({exc.strerror or exc})") from None
    finally:
        sock.close()
