"""Run a scenario: build the robot and controller, simulate, write the run log, summarise."""

from __future__ import annotations

import contextlib
import contextvars
import hashlib
import json
from collections import OrderedDict
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from spacearm.config.scenario import Scenario, several_ee_refusal
from spacearm.control.central import CentralController, ControlGains, TaskConfig
from spacearm.errors import InputError
from spacearm.model.robot import SpaceRobot, State
from spacearm.runners.kinematic import run_kinematic
from spacearm.runners.outcome import (
    Acceptance,
    Outcome,
    RunFacts,
    decide,
    exit_status,
    target_errors,
)
from spacearm.runners.watch import LimitWatch, clearance_watch, collision_model
from spacearm.telemetry import schema
from spacearm.telemetry.outputs import OutputError
from spacearm.telemetry.runlog import MemoryRunLog, RunLogWriter
from spacearm.telemetry.summary import RunSummary

#: the note of a kinematic run whose scenario has a ``[plant]`` (docs/scenario.md)
PLANT_NOT_KINEMATIC = ("[plant] applies to the dynamic runs (simulate --dynamic, rt): this "
                       "kinematic run simulates the model itself, measured perfectly")


@dataclass
class RunResult:
    """What a run ended with: its outcome (``status``: met, missed, failed, interrupted; and
    ``reason``), the summary numbers and the log path."""

    status: str
    reason: str
    #: :meth:`RunSummary.to_dict <spacearm.telemetry.summary.RunSummary.to_dict>` plus
    #: ``status``, ``reason``, ``algorithm``, the targets' errors and the limits (the sidecar's
    #: ``summary``)
    summary: dict[str, Any]
    csv_path: Path | None
    #: rows logged (or summarised, without a log)
    rows: int = 0
    #: the log kept in memory (``memory=True``: rows and sidecar), else ``None``
    log: MemoryRunLog | None = None
    #: the verdict (:mod:`spacearm.runners.outcome`)
    outcome: Outcome | None = None

    @property
    def exit_status(self) -> int:
        """The command's exit status for this run (docs/cli.md, "Outcomes")."""
        return exit_status(self.status, self.reason)


def refuse_several_end_effectors(scenario: Scenario, run: str = "") -> None:
    """InputError (one line) when a scenario with several end-effectors (``robot.ee_links``)
    asks what serves one: a local planner (``--algorithm`` included), the path tube, or a
    ``run`` that is not the kinematic one (``run``: "simulate --dynamic", "rt": the drift
    feedback and the per-step tasks hold one end-effector; docs/scenario.md, "Several
    end-effectors")."""
    if len(scenario.robot.ee_links) <= 1:
        return
    why = several_ee_refusal(scenario.planner)
    if why is not None:
        raise InputError(f"{scenario.path}: planner.{why[0]}: {why[1]}")
    if run:
        raise InputError(f"{scenario.path}: robot.ee_links: {run} runs one end-effector; a "
                         "robot with several runs with `spacearm plan` / `spacearm simulate` "
                         "(the kinematic run of the optimal planner's path)")


def open_run_log(out_csv: str | Path | None, robot: SpaceRobot, scenario: Scenario, *,
                 dynamic: bool, meta: dict[str, Any]) -> RunLogWriter | MemoryRunLog:
    """The run log of a scenario run: the standard columns (+ ``q_ref, dq_ref, tau`` for the
    dynamic simulations) and a sidecar naming the robot, its joints and the scenario; in
    memory (:class:`~spacearm.telemetry.runlog.MemoryRunLog`) when ``out_csv`` is None."""
    row = schema.layout(robot.n, dynamic=dynamic)
    more = more_ee_columns(robot)
    extras = list(row.names[row.mandatory:]) + more
    meta = {**meta, "robot": {**robot_meta(robot),
                              "collision": collision_model(scenario, robot).describe()}}
    kw = dict(robot_urdf_text=robot.urdf_text, base_link=robot.base_link,
              ee_link=robot.ee_link, ee_offset=robot.ee_offset, joints=robot.joint_names,
              algorithm=scenario.planner.algorithm, scenario=scenario.to_dict(), meta=meta)
    if more:
        kw["extra_units"] = dict.fromkeys(more, "m")
    if out_csv is None:
        return MemoryRunLog(robot.n, extras, **kw)
    out_csv = Path(out_csv)
    out_csv.parent.mkdir(parents=True, exist_ok=True)
    return RunLogWriter(out_csv, robot.n, extras, **kw)


def more_ee_columns(robot: SpaceRobot) -> list[str]:
    """The log's columns of the end-effectors after the first (``robot.ee_links``): ``ee2_x,
    ee2_y, ee2_z``, ``ee3_x``, ... (world, m; docs/log-format.md); none for one."""
    return [f"ee{i}_{c}" for i in range(2, len(robot.ee_links) + 1) for c in "xyz"]


def robot_meta(robot: SpaceRobot) -> dict[str, Any]:
    """The sidecar's ``robot``: the loader's notes (what was read as massless, locked, ...),
    the URDF joint limits (rad) and the declared joint damping/friction with whether the
    forward dynamics model them (they do not)."""
    several = {} if len(robot.ee_links) == 1 else {
        "ee_links": list(robot.ee_links),
        "ee_offsets_m": [list(o) for o in robot.ee_offsets]}
    return {
        **several,
        "name": robot.name,
        "notes": list(robot.notes),
        "lower_limits_rad": list(robot.lower_limits),
        "upper_limits_rad": list(robot.upper_limits),
        "joint_dynamics": {
            "modelled": False,
            "declared": {j: {"damping_N_m_s_per_rad": d, "friction_N_m": f}
                         for j, (d, f) in robot.joint_dynamics.items()},
        },
    }


def feedback_gains(scenario: Scenario, *, drift_feedback: bool = True) -> ControlGains:
    """The central controller's feedback gains (1/s): ``planner.k_ee`` and ``k_att``, with
    the global planner's ``planner.drift_gain_1_s`` added to both in its dynamic runs
    (``drift_feedback``: the errors from the optimised path)."""
    p = scenario.planner
    if p.algorithm == "optimal" and drift_feedback:
        return ControlGains(k_ee=p.k_ee + p.drift_gain_1_s, k_att=p.k_att + p.drift_gain_1_s)
    return ControlGains(k_ee=p.k_ee, k_att=p.k_att)


def build_controller(scenario: Scenario, robot: SpaceRobot, *,
                     drift_feedback: bool = True) -> CentralController:
    """The central controller of a scenario. With the global planner, ``drift_feedback``
    adds ``planner.drift_gain_1_s`` to both feedback gains (the dynamic runs); the kinematic
    run follows the optimised path as planned (``drift_feedback=False``)."""
    task = scenario.task
    tc = TaskConfig(
        ee_displacement_m=tuple(task.ee_displacement_m),
        base_attitude_rad=None if task.reactionless else tuple(task.base_attitude_rad),
        reactionless=task.reactionless,
        duration_s=task.duration_s,
        ramp_s=task.ramp_s,
        hold_s=task.hold_s,
    )
    p = scenario.planner
    limit = scenario.robot.joint_rate_limit_rad_s
    gains = feedback_gains(scenario, drift_feedback=drift_feedback)
    ctrl = CentralController(
        robot,
        p.algorithm,
        tc,
        params=p.params(),
        gains=gains,
        rate_limit=None if limit is None else np.array(limit, dtype=float),
        hold_limits=scenario.robot.on_joint_limit == "hold",
        dt=p.dt_s,
        limit_avoidance=p.limit_avoidance,
        collision_avoidance=p.collision_avoidance,
        collision=collision_model(scenario, robot) if p.collision_avoidance else None,
        collision_keeps=p.collision_avoidance_keeps,
    )
    if p.algorithm == "optimal":
        attach_optimal(ctrl, scenario, robot)
    return ctrl


@dataclass(frozen=True)
class SolveSettings:
    """How this process's global-planner solves run (the CLI's): ``progress`` is called with
    a line per solver round; ``warm_start``: initial coefficients and their duration (s) from
    a previous run's sidecar (:func:`read_warm_start`)."""

    progress: Any = None
    warm_start: tuple[np.ndarray, float] | None = None


_SOLVE: contextvars.ContextVar[SolveSettings | None] = contextvars.ContextVar(
    "spacearm_solve", default=None)


@contextlib.contextmanager
def solve_settings(settings: SolveSettings):
    """Run the block's global-planner solves with ``settings``."""
    token = _SOLVE.set(settings)
    try:
        yield
    finally:
        _SOLVE.reset(token)


def read_warm_start(path: str | Path, robot: SpaceRobot) -> tuple[np.ndarray, float]:
    """The solved path of a previous run's sidecar (``RUN.json``, or the CSV beside it):
    its ``optimal.coefficients_rad`` and ``optimal.duration_s`` (InputError: one line naming
    the file and what is wrong)."""
    import json

    p = Path(path)
    if p.suffix != ".json":
        p = p.with_suffix(".json")
    where = f"--warm-start {path}"
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"{where}: cannot read {p} ({exc.strerror or exc})") from None
    except ValueError as exc:
        raise InputError(f"{where}: {p} is not JSON ({exc})") from None
    rec = doc.get("optimal") if isinstance(doc, dict) else None
    if not isinstance(rec, dict) or "coefficients_rad" not in rec:
        raise InputError(f"{where}: {p} is not the sidecar of a global-planner run (no "
                         "'optimal.coefficients_rad')")
    try:
        C = np.array(rec["coefficients_rad"], dtype=float)
        T = float(rec.get("duration_s") or 0.0)
    except (TypeError, ValueError):
        raise InputError(f"{where}: {p}: optimal.coefficients_rad is not a table of "
                         "numbers") from None
    if C.ndim != 2 or C.shape[1] != robot.n or not np.all(np.isfinite(C)):
        raise InputError(f"{where}: {p}: the path is for {C.shape[-1] if C.ndim == 2 else '?'} "
                         f"joints, the robot has {robot.n}")
    return C, T


#: the last global-planner solves of this process, by scenario and warm start
#: (:func:`_solve_key`; the solve is deterministic, so the same key gives the same path): a
#: run whose duration is solved (``objective = "time"``, :func:`timed`) attaches the solve that
#: fixed its duration, a scenario run again (open loop, then dynamic) its first solve
_SOLVED: OrderedDict[str, tuple] = OrderedDict()
_SOLVED_KEEP = 8


def _solve_key(scenario: Scenario, robot: SpaceRobot) -> str:
    settings = _SOLVE.get() or SolveSettings()
    h = hashlib.sha256(json.dumps(scenario.to_dict(), sort_keys=True).encode())
    h.update(robot.urdf_text.encode())
    if settings.warm_start is not None:
        h.update(np.ascontiguousarray(settings.warm_start[0], dtype=float).tobytes())
        h.update(repr(float(settings.warm_start[1] or 0.0)).encode())
    return h.hexdigest()


def forget_solves() -> None:
    """Forget the remembered solves (:data:`_SOLVED`): the next attach solves anew (what a
    benchmark of the cold solve needs)."""
    _SOLVED.clear()


def _remember(key: str, solved: tuple) -> None:
    _SOLVED[key] = solved
    _SOLVED.move_to_end(key)
    while len(_SOLVED) > _SOLVED_KEEP:
        _SOLVED.popitem(last=False)


def timed(scenario: Scenario, robot: SpaceRobot) -> Scenario:
    """The scenario as it runs. With the global planner's ``objective = "time"`` the task's
    duration is the solver's: the minimum duration found, rounded up to whole control cycles
    (``task.duration_s`` is only the solve's start), with the ramps scaled in proportion; the
    solve is remembered, so the run's controller (:func:`build_controller`) attaches it. Every
    runner calls this before it reads the task's duration; other scenarios are returned as
    they are. Deterministic: another process solving the same scenario gets the same
    duration (the real-time tasks do)."""
    p, task = scenario.planner, scenario.task
    if p.algorithm != "optimal" or p.objective != "time":
        return scenario
    key = _solve_key(scenario, robot)
    solved = _SOLVED.get(key)
    if solved is not None and solved[3]:  # already the scenario as it runs
        return scenario
    if solved is None:
        solved = (*_solve(scenario, robot), False)
        _remember(key, solved)
    T = float(solved[1].duration_s)
    run = replace(scenario, task=replace(task, duration_s=T,
                                         ramp_s=task.ramp_s * T / task.duration_s))
    _remember(_solve_key(run, robot), (*solved[:3], True))
    return run


def attach_optimal(ctrl: CentralController, scenario: Scenario, robot: SpaceRobot) -> None:
    """Solve the scenario's task with the global planner and give the path to ``ctrl``
    (with this process's :class:`SolveSettings`; a scenario solved before in this process,
    or from :func:`timed`, attaches that solve)."""
    key = _solve_key(scenario, robot)
    solved = _SOLVED.get(key)
    if solved is None:  # remembered: the same scenario run again (open loop, then dynamic)
        solved = (*_solve(scenario, robot), True)
        _remember(key, solved)
    problem, sol, traj = solved[:3]
    if abs(sol.duration_s - scenario.task.duration_s) > 1e-9:
        raise RuntimeError(f"the global planner's path lasts {sol.duration_s} s, the task "
                           f"{scenario.task.duration_s} s: run the scenario through timed()")
    ctrl.planner.attach(problem, sol, traj)


def _solve(scenario: Scenario, robot: SpaceRobot) -> tuple:
    """(problem, solution, trajectory) of the scenario's task by the global planner."""
    from spacearm.planners.optimal import PathStart, solve_task

    task, p = scenario.task, scenario.planner
    settings = _SOLVE.get() or SolveSettings()
    opts = optimal_options(scenario)
    start = None
    if not task.at_rest:  # the initial momentum (the model's), conserved: the path's
        P, L = robot.workspace().momentum(scenario.initial_state(robot))
        start = PathStart(L=L, v_g=P / robot.total_mass)
    # several end-effectors: one displacement per end-effector, (k, 3)
    disp = (task.ee_displacement_m if len(robot.ee_links) == 1
            else np.array(task.displacements_m, dtype=float))
    problem, sol, traj = solve_task(
        robot, ee_displacement_m=disp, base_attitude_rad=task.base_attitude_rad,
        reactionless=task.reactionless, duration_s=task.duration_s,
        rate_limit=scenario.robot.joint_rate_limit_rad_s, options=opts, step_s=0.5 * p.dt_s,
        start=start, collision=collision_model(scenario, robot), progress=settings.progress,
        torque_limit=scenario.servo.torque_limit_Nm or None,
        warm_start=None if settings.warm_start is None else settings.warm_start[0],
        warm_duration_s=None if settings.warm_start is None else settings.warm_start[1] or None,
        cycle_s=p.dt_s)
    return problem, sol, traj


def optimal_options(scenario: Scenario):
    """The global planner's :class:`~spacearm.planners.optimal.OptimalOptions` of a
    scenario."""
    from spacearm.planners.optimal import OptimalOptions

    task, p = scenario.task, scenario.planner
    return OptimalOptions(attitude_tolerance_rad=p.attitude_tolerance_rad,
                          ee_tolerance_m=p.ee_tolerance_m, path_tolerance_m=p.ee_path_tolerance_m,
                          shape_terms=p.shape_terms if p.shape_terms is not None else (
                              6 if task.reactionless else 4),
                          max_iterations=p.max_iterations, max_rounds=p.max_rounds,
                          time_limit_s=p.time_limit_s,
                          joint_limit_margin_rad=p.joint_limit_margin_rad,
                          ee_path=p.ee_path, objective=p.objective,
                          ramp_fraction=task.ramp_s / task.duration_s)


def optimal_record(ctrl: CentralController) -> dict[str, Any] | None:
    """The global planner's solve record for the sidecar (None for the other planners)."""
    sol = getattr(ctrl.planner, "solution", None)
    if sol is None:
        return None
    return sol.record(ctrl.planner.problem.opt)


class RowBuilder:
    """Fills one kinematic log row (``schema.columns(n, dynamic=False)``) from a state and the
    controller after its cycle."""

    def __init__(self, robot: SpaceRobot, extra: int = 0) -> None:
        self.n = robot.n
        self.layout = schema.layout(robot.n, dynamic=False)
        self.columns = list(self.layout.names)
        self.width = len(self.columns) + extra
        self.row = np.zeros(self.width)
        self._m3 = np.zeros(3)
        #: the end-effectors after the first: their points go to the row's last columns
        #: (:func:`more_ee_columns`, after ``extra``'s others)
        self._robot = robot
        self._more = len(robot.ee_links) - 1
        self._data = robot.model.createData() if self._more else None

    def fill(self, t: float, state: State, ctrl: CentralController) -> np.ndarray:
        r, ws, L = self.row, ctrl.ws, self.layout
        n = self.n
        r[L["t"]] = t
        r[1:14] = state.x[0:7].tolist() + state.x[7 + n : 13 + n].tolist()  # pose, twist
        r[L["q"]] = state.q
        r[L["dq"]] = state.dq
        ws.compute(state)
        r[L["ee"]] = ws.p_ee_world
        r[L["cmd_v"]] = ctrl.cmd_v
        r[L["cmd_w"]] = ctrl.cmd_w
        r[L["rate_scale"]] = ctrl.rate_scale
        r[L["ee_ref"]] = ctrl.ee_ref
        r[L["base_ref_q"]] = ctrl.base_ref_q
        ctrl.write_result(r, L)
        ws.momentum_into(state.base_vel_world, state.base_omega_world, state.dq,
                         r[L["mom_P"]], r[L["mom_L"]], self._m3)
        if self._more:
            rob, d = self._robot, self._data
            pin.framesForwardKinematics(rob.model, d, rob.pin_q(state))
            k0 = self.width - 3 * self._more
            for i, f in enumerate(rob.ee_frame_ids[1:]):
                r[k0 + 3 * i:k0 + 3 * i + 3] = d.oMf[f].translation
        return r


def plan_scenario(
    scenario: Scenario,
    out_csv: str | Path | None,
    *,
    algorithm: str | None = None,
    robot: SpaceRobot | None = None,
    memory: bool = False,
) -> RunResult:
    """Plan and simulate kinematically; write the run log to ``out_csv`` (None: no log, or
    with ``memory`` the log kept in memory: :attr:`RunResult.log`)."""
    if algorithm is not None and algorithm != scenario.planner.algorithm:
        scenario = replace(scenario, planner=replace(scenario.planner, algorithm=algorithm))
    refuse_several_end_effectors(scenario)
    robot = robot or scenario.build_robot()
    scenario = timed(scenario, robot)
    ctrl = build_controller(scenario, robot, drift_feedback=False)
    state = scenario.initial_state(robot)
    rows = RowBuilder(robot, extra=len(more_ee_columns(robot)))
    stats = RunSummary(robot.n, "kinematic")
    writer = None
    record = optimal_record(ctrl)
    if out_csv is not None or memory:
        out_csv = Path(out_csv) if out_csv is not None else None
        meta = {"simulation": "kinematic", "kinematic_mode": scenario.simulation.kinematic,
                "dt_s": scenario.planner.dt_s}
        if record is not None:
            meta["optimal"] = record
        writer = open_run_log(out_csv, robot, scenario, dynamic=False, meta=meta)

    held = [0]  # cycles with a joint held at its limit (robot.on_joint_limit = "hold")
    limits = LimitWatch(robot, dynamic=False, on_joint_limit=scenario.robot.on_joint_limit,
                        clearance=clearance_watch(scenario, robot, dynamic=False))
    last_t = [0.0]

    def on_row(t: float, st: State, c: CentralController) -> None:
        row = rows.fill(t, st, c)
        stats.update(row)
        limits.update(row)
        last_t[0] = t
        held[0] += bool(c.limit_held.any())
        if writer is not None:
            writer.write_row(row)

    facts = RunFacts(t_task_s=scenario.task.total_s, stop="stopped by an error")
    if not scenario.plant.nominal:
        facts.notes.append(PLANT_NOT_KINEMATIC)
    try:
        ended, why = run_kinematic(
            ctrl, state, scenario.planner.dt_s, scenario.task.total_s, on_row,
            mode=scenario.simulation.kinematic,
            max_rate=scenario.simulation.max_joint_rate_rad_s,
            stop_at_limit=scenario.robot.on_joint_limit == "stop",
        )
        facts.stop = "" if ended == "completed" else why
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (cli.Terminated)
        facts.stop, facts.interrupted = "", str(exc) or "interrupted by the user"
        raise
    except OutputError as exc:  # the log could not be written: the run fails with it
        facts.stop = str(exc)
        raise
    finally:
        summary = stats.to_dict()
        result = finish_run(scenario, robot, summary, facts, state, ctrl.ws, limits, record,
                            t_end=last_t[0] if stats.rows else 0.0, has_rows=stats.rows > 0)
        summary["joint_limit_cycles"] = held[0]
        if writer is not None:
            writer.close(status=result.status, reason=result.reason, summary=summary)
    return RunResult(result.status, result.reason, summary, out_csv, stats.rows,
                     writer if isinstance(writer, MemoryRunLog) else None, result)


def finish_run(scenario: Scenario, robot: SpaceRobot, summary: dict[str, Any], facts: RunFacts,
               state: State, ws, limits: LimitWatch, record: dict[str, Any] | None, *,
               t_end: float, has_rows: bool) -> Outcome:
    """The verdict of a run (:mod:`spacearm.runners.outcome`) from its facts so far, its last
    ``state`` and its watchers; fills ``summary`` with the targets' errors, the limits, the
    acceptance and ``status``, ``reason``, ``algorithm`` (the sidecar's summary). The same for
    every runner."""
    facts.t_end_s = t_end
    if has_rows:
        facts.targets = target_errors(robot, scenario, state, ws)
        summary.update(facts.targets)
    summary.update(limits.to_dict())
    # a stop at a joint limit is that limit's violation already: name it once
    facts.limits += limits.texts(positions=not facts.stop)
    if limits.clearance is not None:
        facts.clearance += limits.clearance.misses()
    if record is not None:
        summary["solve_time_s"] = record["solve_time_s"]
        if not record["success"]:
            facts.notes.append(f"optimal planner: {record['reason']}")
    out = decide(facts, Acceptance.of(scenario))
    summary["acceptance"] = out.acceptance.to_dict()
    summary.update(status=out.status, reason=out.reason, algorithm=scenario.planner.algorithm)
    if out.notes:
        summary["notes"] = list(out.notes)
    return out
