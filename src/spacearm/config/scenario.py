"""The scenario file: a TOML description of one run (robot, task, planner, simulation, servo).

The schema is documented in ``docs/scenario.md``; the paper's examples are in ``scenarios/``
(read as in docs/paper-notes.md, notes X1-X7). Values are given in the file's units (mm, deg) and
stored in SI (m, rad). Every problem raises :class:`~spacearm.errors.InputError` with one line
``<file>: <table.key>: <what was expected>``. Nothing is written.

Infeasible or contradictory targets are not errors here: they are what the planners are for.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

from spacearm import inputs as _inputs
from spacearm.config.ranges import RANGES, choices
from spacearm.config.toml_reader import (
    MAX_TOML_DEPTH,  # noqa: F401 (re-exported: the reader's limit, config/toml_reader.py)
    check_keys,
    close_hint,
    fail_at,
    finite_number,
    is_number,
    one_line,
    read_toml,
    value_kind,
)
from spacearm.errors import InputError
from spacearm.inputs import default as _d
from spacearm.inputs import text, text_default
from spacearm.model.collision import Obstacle, default_margin
from spacearm.model.robot import SpaceRobot, State
from spacearm.planners.base import PlannerParams
from spacearm.plant.perturbation import LinkPlant, PlantSpec

__all__ = [
    "ALGORITHMS",
    "INTEGRATORS",
    "TABLES",
    "LinkPlant",
    "PlannerSpec",
    "PlantSpec",
    "RobotSpec",
    "Scenario",
    "ServoSpec",
    "SimulationSpec",
    "TaskSpec",
    "load_scenario",
    "parse_scenario",
]

#: Planner algorithms: those of the registry (spacearm.planners.registry).
ALGORITHMS: tuple[str, ...] = choices("planner.algorithm")
#: Integrators accepted by ``[simulation] integrator`` (spacearm.inputs.TEXTS).
INTEGRATORS: tuple[str, ...] = choices("simulation.integrator")
#: Kinematic integration modes of ``[simulation] kinematic``.
KINEMATIC_MODES: tuple[str, ...] = choices("simulation.kinematic")
#: Top-level tables, in file order; ``simulation``, ``servo`` and ``plant`` are optional.
TABLES: tuple[str, ...] = ("robot", "task", "planner", "simulation", "servo", "plant")
#: the array of tables ``[[obstacles]]`` (docs/scenario.md)
ARRAYS: tuple[str, ...] = ("obstacles",)
#: ``planner.ee_path`` and ``planner.objective`` (the global planner's; docs/optimal.md). With
#: ``"time"`` the run's duration is the solved one (``spacearm.runners.plan.timed``).
EE_PATHS: tuple[str, ...] = choices("planner.ee_path")
OBJECTIVES: tuple[str, ...] = choices("planner.objective")

_PP = {f.name: f.default for f in dataclasses.fields(PlannerParams)}
#: ``simulation.max_joint_rate_rad_s``: the blow-up bound of every mode (rad/s) is by default
#: the larger of this and :data:`BLOW_UP_FACTOR` times the robot's largest finite joint-rate
#: limit (URDF velocity limit or ``robot.joint_rate_limit_rad_s``), so that it lies above them
DEFAULT_MAX_JOINT_RATE = 10.0
BLOW_UP_FACTOR = 2.0
#: ``task.attitude_tolerance_deg`` / ``task.ee_tolerance_mm``: the acceptance defaults
#: (:mod:`spacearm.inputs`, as every plain default below)
DEFAULT_ATTITUDE_TOLERANCE_DEG = _d("task.attitude_tolerance_deg")
DEFAULT_EE_TOLERANCE_MM = _d("task.ee_tolerance_mm")
#: the global planner's solve tolerances default to these fractions of the acceptance
PLAN_ATTITUDE_FRACTION = _inputs.PLAN_ATTITUDE_FRACTION
PLAN_EE_FRACTION = _inputs.PLAN_EE_FRACTION
Vec3 = tuple[float, float, float]


# ------------------------------------------------------------------------------ the specs


@dataclass(frozen=True)
class RobotSpec:
    """``[robot]``, resolved. Exactly one of ``builtin`` / ``urdf`` (absolute path) is set.

    ``base_link``/``ee_link``: as resolved by the model; ``ee_offset_m``: end-effector point in
    the ``ee_link`` frame (m); ``q0_rad``: initial joint angles (n), inside the URDF's joint
    limits; ``joint_rate_limit_rad_s``: per-joint limits (n; URDF value 1e10 = unlimited) or
    ``None`` when disabled; ``locked_joints``: joints off the arm's chain and the value they
    are locked at (rad, or m for prismatic ones; others at 0); ``on_joint_limit``: what a run
    does when a joint reaches a URDF position limit (``"stop"`` or ``"hold"``).
    """

    builtin: str | None
    urdf: Path | None
    base_link: str
    ee_link: str
    ee_offset_m: Vec3
    q0_rad: tuple[float, ...]
    joint_rate_limit_rad_s: tuple[float, ...] | None
    n: int
    locked_joints: dict[str, float] = field(default_factory=dict)
    on_joint_limit: str = text_default("robot.on_joint_limit")
    #: pairs of names (links or obstacles) whose clearance is not checked
    ignore_collisions: tuple[tuple[str, str], ...] = ()
    #: ``robot.ee_links``: every end-effector link (empty: the one ``ee_link``) and its point
    #: (m, in that link's frame); ``ee_link``/``ee_offset_m`` are then the first's
    ee_links: tuple[str, ...] = ()
    ee_offsets_m: tuple[Vec3, ...] = ()

    def build(self) -> SpaceRobot:
        """A fresh :class:`SpaceRobot` with ``q0 = q0_rad`` (InputError if the length differs)."""
        if len(self.q0_rad) != self.n:
            where = self.builtin or self.urdf
            raise InputError(f"{where}: robot.q0_deg: expected {self.n} joint angles (deg), "
                             f"got {len(self.q0_rad)}")
        kw: dict[str, Any] = {
            "base_link": self.base_link,
            "ee_link": self.ee_link,
            "ee_offset": self.ee_offset_m,
            "q0": self.q0_rad,
            "locked_joints": dict(self.locked_joints) or None,
        }
        if self.ee_links:
            del kw["ee_link"], kw["ee_offset"]
            kw.update(ee_links=self.ee_links, ee_offsets=self.ee_offsets_m)
        if self.builtin is not None:
            return SpaceRobot.builtin(self.builtin, **kw)
        return SpaceRobot.from_urdf(str(self.urdf), **kw)


class _Tolerances:
    """The file's units (deg, mm) of a spec's ``attitude_tolerance_rad`` and
    ``ee_tolerance_m`` (the task's acceptance, the planner's own)."""

    attitude_tolerance_rad: float
    ee_tolerance_m: float

    @property
    def attitude_tolerance_deg(self) -> float:
        """``attitude_tolerance_rad`` in the file's unit (deg)."""
        return math.degrees(self.attitude_tolerance_rad)

    @property
    def ee_tolerance_mm(self) -> float:
        """``ee_tolerance_m`` in the file's unit (mm)."""
        return self.ee_tolerance_m * 1000.0


@dataclass(frozen=True)
class TaskSpec(_Tolerances):
    """``[task]`` in SI. The motion lasts ``duration_s`` (trapezoids with ``ramp_s`` ramps),
    then the references hold for ``hold_s``. ``ee_displacement_m``: end-effector displacement
    (world). ``base_attitude_rad``: target (roll, pitch, yaw), R = Rz(yaw) Ry(pitch) Rx(roll)
    from the initial attitude 0 (notes E14); ``None`` when ``reactionless`` (w_b = 0).
    ``attitude_tolerance_rad``, ``ee_tolerance_m``: the acceptance of the final state
    (:mod:`spacearm.runners.outcome`)."""

    duration_s: float
    ramp_s: float
    hold_s: float
    ee_displacement_m: Vec3
    base_attitude_rad: Vec3 | None
    reactionless: bool
    #: the task's acceptance (what "met" means, docs/scenario.md): the final base attitude
    #: within this geodesic angle of its target, the end-effector within this distance
    attitude_tolerance_rad: float = _inputs.TASK_ATTITUDE_TOLERANCE_RAD
    ee_tolerance_m: float = _inputs.TASK_EE_TOLERANCE_M
    #: the base's angular velocity (world axes, rad/s) and the linear velocity of its frame
    #: origin (world, m/s) at t = 0, the joints at rest: the system's momentum, conserved
    #: from then on (docs/paper-notes.md, "Nonzero momentum")
    base_rate_rad_s: Vec3 = (0.0, 0.0, 0.0)
    base_velocity_m_s: Vec3 = (0.0, 0.0, 0.0)
    #: with ``robot.ee_links``: one displacement (world, m) per end-effector, in their order
    #: (``ee_displacement_m`` is the first's); empty for one end-effector
    ee_displacements_m: tuple[Vec3, ...] = ()

    @property
    def displacements_m(self) -> tuple[Vec3, ...]:
        """Every end-effector's displacement (world, m): one per end-effector."""
        return self.ee_displacements_m or (self.ee_displacement_m,)

    @property
    def base_rate_deg_s(self) -> Vec3:
        """``base_rate_rad_s`` in the file's unit (deg/s)."""
        return _vec3([math.degrees(w) for w in self.base_rate_rad_s])

    @property
    def at_rest(self) -> bool:
        """The robot starts at rest (zero momentum, the paper's case)."""
        return not any(self.base_rate_rad_s) and not any(self.base_velocity_m_s)

    @property
    def base_attitude_target_rad(self) -> Vec3:
        """The attitude target, (0, 0, 0) when reactionless."""
        return self.base_attitude_rad if self.base_attitude_rad is not None else (0.0, 0.0, 0.0)

    @property
    def total_s(self) -> float:
        """Motion plus hold time (s)."""
        return self.duration_s + self.hold_s


@dataclass(frozen=True)
class PlannerSpec(_Tolerances):
    """``[planner]``, resolved (``sigma0_J`` filled). ``k_ee``, ``k_att`` (1/s): feedback gains
    on the end-effector position and attitude errors, 0 = open loop; ``dt_s``: control cycle;
    ``limit_avoidance`` (1/s): gain of the null-space pull away from the joint limits (0 =
    off; :class:`~spacearm.control.central.CentralController`); ``collision_avoidance`` (1/s):
    gain of the null-space push apart of the pairs near their clearance margin (0 = off)."""

    algorithm: str
    inverse: str = text_default("planner.inverse")
    sigma0: float = _PP["sigma0"]
    sigma0_J: float = _PP["sigma0"]
    nu: float = _PP["nu"]
    damping: float = _PP["damping"]
    lambda_max: float = _PP["lambda_max"]
    epsilon: float = _PP["epsilon"]
    lambda_b: float = _PP["lambda_b"]
    lambda_x: float = _PP["lambda_x"]
    rank_tol: float = _PP["rank_tol"]
    ctp_lambda_max: float = _PP["ctp_lambda_max"]
    ctp_epsilon: float = _PP["ctp_epsilon"]
    k_ee: float = _d("planner.k_ee")
    k_att: float = _d("planner.k_att")
    dt_s: float = _d("planner.dt_s")
    limit_avoidance: float = _d("planner.limit_avoidance")
    collision_avoidance: float = _d("planner.collision_avoidance")
    #: what the push apart keeps: ``"both"`` tasks, or the ``"attitude"`` task alone
    collision_avoidance_keeps: str = text_default("planner.collision_avoidance_keeps")
    # the global planner (algorithm "optimal"; docs/optimal.md)
    attitude_tolerance_rad: float = _inputs.PLAN_ATTITUDE_TOLERANCE_RAD
    ee_tolerance_m: float = _inputs.PLAN_EE_TOLERANCE_M
    ee_path_tolerance_m: float | None = None
    #: ``optimal``: the drift feedback of the dynamic runs (1/s; filled from the control period
    #: and the servo when the file does not give it: :func:`spacearm.control.gains.drift_gain`)
    drift_gain_1_s: float | None = None
    shape_terms: int | None = None  # None: 4, or 6 for reactionless tasks
    #: the global planner's budget, in solver iterations (deterministic): per round, rounds
    max_iterations: int = int(_d("planner.max_iterations"))
    max_rounds: int = int(_d("planner.max_rounds"))
    #: a wall-clock guard on the global planner's solve (s; 0 = none): a separate failure
    time_limit_s: float = _d("planner.time_limit_s")
    #: how far inside the URDF position limits the global planner keeps the joints (rad)
    joint_limit_margin_rad: float = math.radians(_d("planner.joint_limit_margin_deg"))
    #: the global planner re-solves from the measured state every this many seconds of a
    #: dynamic run (0 = never); ``replan_iterations``: the re-solve's budget in SLSQP
    #: iterations (None: derived from the period, planners/optimal/replan.py)
    replan_period_s: float = _d("planner.replan_period_s")
    replan_iterations: int | None = None
    #: the dynamic runs' attitude estimate: the complementary filter's time constant (s; 0:
    #: the star tracker's measurement as it is; None: derived from ``[plant]``'s sensor
    #: noise, control/estimator.py)
    attitude_filter_s: float | None = None
    #: the joint angles' estimate: the same filter on the encoders and the joint rates (s;
    #: 0: the encoders as they are; None: derived from ``[plant]``, control/estimator.py)
    joint_filter_s: float | None = None
    #: the clearance every run keeps between the robot's links and from the obstacles (m;
    #: filled from the robot when the file does not give it:
    #: :func:`spacearm.model.collision.default_margin`)
    collision_margin_m: float | None = None
    #: ``optimal``: what the end-effector tube is around (``"segment"``: the straight segment;
    #: ``"trajectory"``: the timed reference ``ee(0) + s(t) D``)
    ee_path: str = text_default("planner.ee_path")
    #: ``optimal``: the cost (``"smooth"``, ``"joint_travel"``, ``"base_rate"``)
    objective: str = text_default("planner.objective")

    @property
    def joint_limit_margin_deg(self) -> float:
        """``joint_limit_margin_rad`` in the file's unit (deg)."""
        return math.degrees(self.joint_limit_margin_rad)

    def params(self) -> PlannerParams:
        """The :class:`PlannerParams` for the planner."""
        return PlannerParams(**{name: getattr(self, name) for name in _PP})


@dataclass(frozen=True)
class SimulationSpec:
    """``[simulation]``: ``kinematic``: how the kinematic simulation integrates the planner
    ("continuous": the planning law as an ODE, RK4 re-planning at every stage; "sampled": the
    planned rates held over each control cycle, as a sampled controller commands them); the
    dynamic simulation's ``dynamics_dt_s``, ``integrator`` (CF4 Lie-group RK4);
    ``max_joint_rate_rad_s``: blow-up bound;
    ``kp`` (1/s^2), ``kd`` (1/s): computed-torque gains per joint; ``base_force_N``,
    ``base_torque_Nm``: constant external wrench on the base (world)."""

    dynamics_dt_s: float = _d("simulation.dynamics_dt_s")
    integrator: str = text_default("simulation.integrator")
    kinematic: str = text_default("simulation.kinematic")
    max_joint_rate_rad_s: float = DEFAULT_MAX_JOINT_RATE
    kp: tuple[float, ...] = ()
    kd: tuple[float, ...] = ()
    base_force_N: Vec3 = (0.0, 0.0, 0.0)
    base_torque_Nm: Vec3 = (0.0, 0.0, 0.0)
    #: ``spacearm rt``'s watchdog: ``stall_misses`` deadlines missed in a row is a stall;
    #: ``on_stall``: "stop" (the run fails) or "continue" (counted and reported)
    stall_misses: int = int(_d("simulation.stall_misses"))
    on_stall: str = text_default("simulation.on_stall")


@dataclass(frozen=True)
class ServoSpec:
    """``[servo]``: the joint controller. ``kp`` (N m/rad), ``kd`` (N m s/rad) per joint, by
    default derived from the robot (:mod:`spacearm.control.gains`: bandwidth ``bandwidth_rad_s``,
    damping ratio ``damping_ratio``, scaled by the joint-space inertia); ``gains``: "robot"
    (both derived), "scenario" (both given) or "mixed"; ``design_inertia_kg_m2`` and
    ``coupling``: what the derivation used; ``torque_limit_Nm`` per joint (URDF value 1e10 =
    unlimited); ``lag_s``: first-order actuator lag time constant (0 = none)."""

    rate_hz: float = _d("servo.rate_hz")
    kp: tuple[float, ...] = ()
    kd: tuple[float, ...] = ()
    torque_limit_Nm: tuple[float, ...] = ()
    lag_s: float = _d("servo.lag_s")
    bandwidth_rad_s: float = 0.0
    damping_ratio: float = _d("servo.damping_ratio")
    gains: str = "robot"
    design_inertia_kg_m2: tuple[float, ...] = ()
    coupling: float = 1.0



@dataclass(frozen=True)
class Scenario:
    """A validated scenario. ``raw``: the TOML as read (before overrides), for the run log;
    ``overrides``: what :func:`load_scenario` applied on top."""

    path: Path
    name: str
    robot: RobotSpec
    task: TaskSpec
    planner: PlannerSpec
    simulation: SimulationSpec
    servo: ServoSpec
    raw: dict[str, Any] = field(repr=False, compare=False)
    #: ``[plant]``: the simulated robot and its sensors (nominal: the model itself)
    plant: PlantSpec = field(default_factory=PlantSpec)
    overrides: dict[str, Any] = field(default_factory=dict, compare=False)
    #: ``[[obstacles]]`` (:class:`spacearm.model.collision.Obstacle`, SI)
    obstacles: tuple[Obstacle, ...] = ()

    def build_robot(self) -> SpaceRobot:
        """The robot, with ``q0`` from ``robot.q0_deg`` (rad)."""
        return self.robot.build()

    def initial_state(self, robot: SpaceRobot) -> State:
        """The state of every run at t = 0: the joints at ``robot.q0`` and at rest, the base
        frame at the world origin with the identity attitude (the world frame is the base
        frame at t = 0, notes E1), its twist ``task.base_velocity_m_s`` and
        ``task.base_rate_deg_s`` (world axes; zero: the paper's start at rest)."""
        return robot.state(base_vel_world=self.task.base_velocity_m_s,
                           base_omega_world=self.task.base_rate_rad_s)

    def to_dict(self) -> dict[str, Any]:
        """The resolved values (defaults filled, SI, paths absolute), JSON-serialisable."""
        out: dict[str, Any] = {"name": self.name, "path": str(self.path.resolve())}
        for key in TABLES:
            out[key] = _jsonable(dataclasses.asdict(getattr(self, key)))
        # one end-effector: the record as before issue 23 (no several-end-effector keys)
        for key, field_ in (("robot", "ee_links"), ("robot", "ee_offsets_m"),
                            ("task", "ee_displacements_m")):
            if not out[key][field_]:
                del out[key][field_]
        out["obstacles"] = [_jsonable(dataclasses.asdict(o)) for o in self.obstacles]
        out["overrides"] = _jsonable(dict(self.overrides))
        return out


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, Path):
        return str(v)
    return v


# ------------------------------------------------------------------------------ loading


def load_scenario(path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Read and validate a scenario file.

    ``overrides`` maps ``"table.key"`` to a value (``None`` removes the key), applied before
    validation, e.g. ``{"planner.algorithm": "tprns"}``.
    """
    p = Path(path)
    source = str(path)
    _, raw = read_toml(p, "scenario file")
    data = apply_overrides(raw, overrides or {}, source)
    return parse_scenario(data, source, p.resolve().parent, raw=raw, overrides=overrides)


def apply_overrides(data: dict[str, Any], overrides: dict[str, Any], source: str) -> dict:
    """A deep copy of ``data`` with ``{"table.key": value}`` set (``None``: key removed)."""
    out = copy.deepcopy(data)
    for dotted, value in overrides.items():
        parts = str(dotted).split(".")
        if len(parts) != 2 or not all(parts):
            raise InputError(f"{source}: override {dotted!r}: expected 'table.key'")
        table, key = parts
        tab = out.setdefault(table, {})
        if not isinstance(tab, dict):
            raise InputError(f"{source}: {table}: expected a table")
        if value is None:
            tab.pop(key, None)
        else:
            tab[key] = value
    return out


def parse_scenario(
    data: dict[str, Any],
    source: str,
    base_dir: Path,
    *,
    raw: dict[str, Any] | None = None,
    overrides: dict[str, Any] | None = None,
) -> Scenario:
    """Validate a parsed TOML dict. ``source`` names the file in errors (and gives ``path`` and
    ``name``); a relative ``robot.urdf`` is resolved against ``base_dir``. Loads the robot to
    check the per-joint vectors and fill the URDF defaults."""
    if not isinstance(data, dict):
        raise InputError(f"{source}: expected a TOML document of tables")
    for key, value in data.items():
        if key in ARRAYS:
            continue
        if key not in TABLES:
            hint = close_hint(key, TABLES + ARRAYS)
            raise InputError(
                f"{source}: {key}: unknown table{hint} (expected: "
                f"{', '.join(TABLES + ARRAYS)})"
            )
        if not isinstance(value, dict):
            raise InputError(f"{source}: {key}: expected a table [{key}], got {value_kind(value)}")
    t_rob = _Table(source, "robot", data.get("robot"), _ROBOT_KEYS, required=True)
    t_task = _Table(source, "task", data.get("task"), _TASK_KEYS)
    t_plan = _Table(source, "planner", data.get("planner"), _PLANNER_KEYS)
    t_sim = _Table(source, "simulation", data.get("simulation"), _SIM_KEYS)
    t_servo = _Table(source, "servo", data.get("servo"), _SERVO_KEYS)
    t_plant = _Table(source, "plant", data.get("plant"), _PLANT_KEYS)

    task = _parse_task(t_task)
    planner = _parse_planner(t_plan, task)
    robot_spec, robot = _parse_robot(t_rob, base_dir)
    n = robot.n
    _check_end_effectors(t_task, t_plan, robot_spec, task, planner)
    _warn_rank(source, robot, task)
    simulation = _parse_simulation(t_sim, task, n, robot_spec, robot)
    servo = _parse_servo(t_servo, n, robot, robot_spec.q0_rad)
    plant = _parse_plant(t_plant, robot)
    obstacles = _parse_obstacles(source, data.get("obstacles"))
    if planner.collision_margin_m is None:
        planner = dataclasses.replace(planner, collision_margin_m=default_margin(robot))
    if planner.drift_gain_1_s is None:
        from spacearm.control.gains import drift_gain

        planner = dataclasses.replace(planner, drift_gain_1_s=drift_gain(
            planner.dt_s, servo.bandwidth_rad_s))
    _check_ignored(t_rob, robot_spec, robot, obstacles)
    p = Path(source)
    return Scenario(
        path=p,
        name=p.stem,
        robot=robot_spec,
        task=task,
        planner=planner,
        simulation=simulation,
        servo=servo,
        plant=plant,
        raw=copy.deepcopy(data if raw is None else raw),
        overrides=dict(overrides or {}),
        obstacles=obstacles,
    )


# ------------------------------------------------------------------------------ the tables

_ROBOT_KEYS = ("builtin", "urdf", "base_link", "ee_link", "ee_offset_m", "q0_deg",
               "joint_rate_limit_rad_s", "locked_joints", "on_joint_limit", "ignore_collisions",
               "ee_links", "ee_offsets_m")
#: ``robot.on_joint_limit``: stop the run (exit 1) or hold the joint at its limit and go on
ON_JOINT_LIMIT: tuple[str, ...] = choices("robot.on_joint_limit")
_TASK_KEYS = ("duration_s", "ramp_s", "hold_s", "ee_displacement_mm", "base_attitude_deg",
              "reactionless", "attitude_tolerance_deg", "ee_tolerance_mm", "base_rate_deg_s",
              "base_velocity_m_s")
_PLANNER_KEYS = ("algorithm", "inverse", "sigma0", "sigma0_J", "nu", "damping", "lambda_max",
                 "epsilon", "lambda_b", "lambda_x", "rank_tol", "ctp_lambda_max", "ctp_epsilon",
                 "k_ee", "k_att", "dt_s", "limit_avoidance", "collision_avoidance",
                 "collision_avoidance_keeps",
                 "attitude_tolerance_deg",
                 "ee_tolerance_mm", "ee_path_tolerance_mm", "drift_gain_1_s", "shape_terms",
                 "max_iterations", "max_rounds", "time_limit_s", "joint_limit_margin_deg",
                 "replan_period_s", "replan_iterations", "attitude_filter_s", "joint_filter_s",
                 "collision_margin_mm", "ee_path", "objective")
_OBSTACLE_KEYS = ("name", "shape", "size_m", "radius_m", "length_m", "position_m", "rpy_deg",
                  "frame")
_SIM_KEYS = ("dynamics_dt_s", "integrator", "kinematic", "max_joint_rate_rad_s", "kp", "kd",
             "base_force_N", "base_torque_Nm", "stall_misses", "on_stall")
_SERVO_KEYS = ("rate_hz", "kp", "kd", "torque_limit_Nm", "lag_s", "bandwidth_rad_s",
               "damping_ratio")
_PLANT_KEYS = ("seed", "base_inertia_scale", "arm_inertia_scale", "com_offset_mm",
               "attitude_noise_deg", "rate_noise_deg_s", "joint_noise_deg", "torque_noise_Nm",
               "links")
_PLANT_LINK_KEYS = ("inertia_scale", "com_offset_mm")


def _parse_robot(t: _Table, base_dir: Path) -> tuple[RobotSpec, SpaceRobot]:
    builtin = t.string("builtin")
    urdf = t.string("urdf")
    if builtin is not None and urdf is not None:
        t.fail("urdf", "give either robot.builtin or robot.urdf, not both")
    if builtin is None and urdf is None:
        t.fail("builtin", "missing (expected builtin = \"zhou2017\" or urdf = \"path\")")
    if builtin is not None and builtin not in choices("robot.builtin"):
        t.fail("builtin", f"unknown built-in robot {builtin!r} "
                          f"(expected one of: {', '.join(sorted(choices('robot.builtin')))})")
    urdf_path: Path | None = None
    if urdf is not None and urdf.strip().startswith(("package://", "$(find ")):
        from spacearm.model.urdf import resolve_package_uri

        try:
            urdf_path = resolve_package_uri(urdf)
        except InputError as exc:
            t.fail("urdf", str(exc))
    elif urdf is not None:
        if not urdf.strip():
            t.fail("urdf", "expected a file path, got an empty string")
        urdf_path = Path(urdf).expanduser()
        if not urdf_path.is_absolute():
            urdf_path = base_dir / urdf_path
        urdf_path = urdf_path.resolve()
        if not urdf_path.is_file():
            t.fail("urdf", f"file not found: {urdf_path}")
    base_link = t.string("base_link")
    ee_link = t.string("ee_link")
    offset = t.vector("ee_offset_m", 3, "m")
    ee_links, offsets = _ee_links(t)
    if ee_links is not None and ee_link is not None:
        t.fail("ee_links", "give either robot.ee_link or robot.ee_links, not both")
    if ee_links is not None and offset is not None:
        t.fail("ee_offset_m", "with robot.ee_links give robot.ee_offsets_m (one point per "
                              "end-effector link), not robot.ee_offset_m")
    q0_deg = t.numbers("q0_deg", "deg")
    rate = t.get("joint_rate_limit_rad_s")
    on_limit = t.choice("on_joint_limit")
    locked_raw = t.get("locked_joints")
    locked_in: dict[str, float] = {}
    if locked_raw is not None:
        if not isinstance(locked_raw, dict):
            t.fail("locked_joints", f"expected a table {{joint = value}} (deg, or mm for a "
                                    f"prismatic joint), got {value_kind(locked_raw)}")
        for jn, v in locked_raw.items():
            locked_in[jn] = t._float("locked_joints", v, "deg or mm", f" for joint {jn!r}")

    kw: dict[str, Any] = {}
    if base_link is not None:
        kw["base_link"] = base_link
    if ee_link is not None:
        kw["ee_link"] = ee_link
    if offset is not None:
        kw["ee_offset"] = offset
    if ee_links is not None:
        kw["ee_links"] = ee_links
        kw["ee_offsets"] = offsets
    locked: dict[str, float] = {}
    if locked_in:
        from spacearm.model.robot import joint_kinds, locks_in_si

        # units: a prismatic joint's value is in mm, a revolute one's in deg
        try:
            kinds = joint_kinds(urdf_path, builtin)
        except InputError as exc:
            t.fail("builtin" if builtin is not None else "urdf",
                   f"cannot load the robot: {one_line(str(exc))}")
        locked = locks_in_si(kinds, locked_in)
        kw["locked_joints"] = locked
    try:
        if builtin is not None:
            robot = SpaceRobot.builtin(builtin, **kw)
        else:
            robot = SpaceRobot.from_urdf(str(urdf_path), **kw)
    except InputError as exc:
        msg = str(exc)
        key = "builtin" if builtin is not None else "urdf"
        if ee_link is not None and f"'{ee_link}'" in msg:
            key = "ee_link"
        elif ee_links is not None and (any(f"'{e}'" in msg for e in ee_links)
                                       or "ee_links" in msg):
            key = "ee_links"
        elif ee_links is not None and "ee_offsets" in msg:
            key = "ee_offsets_m"
        elif base_link is not None and f"'{base_link}'" in msg:
            key = "base_link"
        elif offset is not None and "ee_offset" in msg:
            key = "ee_offset_m"
        elif "locked_joints" in msg:
            key = "locked_joints"
        t.fail(key, f"cannot load the robot: {one_line(msg)}")
    n = robot.n
    if q0_deg is None:
        q0_rad = tuple(robot.q0)
    else:
        if len(q0_deg) != n:
            t.fail("q0_deg", f"expected {n} joint angles (deg) for the robot's {n} joints "
                             f"{list(robot.joint_names)}, got {len(q0_deg)}")
        q0_rad = tuple(math.radians(a) for a in q0_deg)
        outside = robot.limit_violation(q0_rad)
        if outside:
            t.fail("q0_deg", f"{outside} (the URDF's joint limits)")
    limits: tuple[float, ...] | None
    if rate is None:
        limits = tuple(robot.velocity_limits)
    elif rate is False or (is_number(rate) and rate == 0):
        limits = None
    elif rate is True:
        t.fail("joint_rate_limit_rad_s", "expected a number (rad/s), "
                                         f"{n} numbers or false, got true")
    else:
        limits = t.per_joint("joint_rate_limit_rad_s", n, "rad/s", positive=True,
                             allow_false=True)
    spec = RobotSpec(
        builtin=builtin,
        urdf=urdf_path,
        base_link=robot.base_link,
        ee_link=robot.ee_link,
        ee_offset_m=_vec3(robot.ee_offset),
        q0_rad=q0_rad,
        joint_rate_limit_rad_s=limits,
        n=n,
        locked_joints=locked,
        on_joint_limit=on_limit,
        ignore_collisions=_ignore_pairs(t),
        ee_links=tuple(robot.ee_links) if ee_links is not None else (),
        ee_offsets_m=(tuple(_vec3(o) for o in robot.ee_offsets) if ee_links is not None
                      else ()),
    )
    return spec, robot


def _ee_links(t: _Table) -> tuple[list[str] | None, list[tuple[float, ...]] | None]:
    """``robot.ee_links`` (a list of link names) and ``robot.ee_offsets_m`` (one 3-vector, m,
    per link; default zeros)."""
    links, offs = t.get("ee_links"), t.get("ee_offsets_m")
    if links is None:
        if offs is not None:
            t.fail("ee_offsets_m", "needs robot.ee_links (one point per end-effector link)")
        return None, None
    if (not isinstance(links, list) or not links
            or not all(isinstance(x, str) and x for x in links)):
        t.fail("ee_links", f"expected an array of link names, e.g. [\"left_gripper\", "
                           f"\"right_gripper\"], got {links!r}")
    dup = sorted({x for x in links if links.count(x) > 1})
    if dup:
        t.fail("ee_links", f"names {', '.join(repr(x) for x in dup)} twice")
    if offs is None:
        return list(links), [(0.0, 0.0, 0.0)] * len(links)
    return list(links), _vectors(t, "ee_offsets_m", offs, len(links), "m", "robot.ee_offsets_m",
                                 "end-effector link")


def _vectors(t: _Table, key: str, v: Any, count: int, unit: str, range_key: str,
             each: str) -> list[tuple[float, ...]]:
    """``count`` 3-vectors (an array of arrays of 3 numbers), each within ``range_key``'s
    physical range."""
    what = f"{count} arrays of 3 numbers ({unit}), one per {each}"
    if not isinstance(v, list) or not all(isinstance(x, list) for x in v):
        t.fail(key, f"expected {what}, got {value_kind(v)}")
    if len(v) != count:
        t.fail(key, f"expected {what}, got {len(v)}")
    r = RANGES[range_key]
    out = []
    for i, vec in enumerate(v):
        if len(vec) != 3:
            t.fail(key, f"expected {what}; at index {i} got {len(vec)} numbers")
        xs = tuple(t._float(key, x, unit, f" at index {i}") for x in vec)
        for x in xs:
            if not r[0] <= x <= r[1]:
                t.fail(key, f"{x!r} at index {i} is outside the physical range [{r[0]:g}, "
                            f"{r[1]:g}] {r[2]} (docs/scenario.md, Physical ranges)")
        out.append(xs)
    return out


def _check_end_effectors(t_task: _Table, t_plan: _Table, spec: RobotSpec, task: TaskSpec,
                         planner: PlannerSpec) -> None:
    """One displacement per end-effector; several end-effectors only where the planner and
    its options handle them (docs/scenario.md, "Several end-effectors")."""
    k = len(spec.ee_links)
    if not k:
        if task.ee_displacements_m:
            t_task.fail("ee_displacement_mm", "one 3-vector per end-effector needs "
                                              "robot.ee_links; give [x, y, z] (mm)")
        return
    if len(task.ee_displacements_m) != k:
        got = (f"{len(task.ee_displacements_m)} vectors" if task.ee_displacements_m
               else "one 3-vector")
        t_task.fail("ee_displacement_mm", f"expected {k} arrays of 3 numbers (mm), one per "
                                          f"end-effector of robot.ee_links "
                                          f"{list(spec.ee_links)}, got {got}")
    if k > 1:
        why = several_ee_refusal(planner)
        if why:
            t_plan.fail(why[0], why[1])


def several_ee_refusal(planner: PlannerSpec) -> tuple[str, str] | None:
    """``(key, why)`` when the planner settings cannot serve several end-effectors, else
    None: the local planners and the global planner's single-end-effector path tube."""
    if planner.algorithm != "optimal":
        return ("algorithm", f"{planner.algorithm!r} plans for one end-effector; this robot "
                             "has several (robot.ee_links): use algorithm = \"optimal\"")
    if planner.ee_path_tolerance_m is not None:
        return ("ee_path_tolerance_mm", "the end-effector path tube is for one end-effector; "
                                        "with several (robot.ee_links) remove it")
    return None


def _ignore_pairs(t: _Table) -> tuple[tuple[str, str], ...]:
    v = t.get("ignore_collisions")
    if v is None:
        return ()
    what = 'an array of pairs of link or obstacle names, e.g. [["link1", "link3"]]'
    if not isinstance(v, list):
        t.fail("ignore_collisions", f"expected {what}, got {value_kind(v)}")
    out = []
    for i, pair in enumerate(v):
        if (not isinstance(pair, list) or len(pair) != 2
                or not all(isinstance(x, str) for x in pair)):
            t.fail("ignore_collisions", f"expected {what}; at index {i} got {pair!r}")
        out.append((pair[0], pair[1]))
    return tuple(out)


def _check_ignored(t: _Table, spec: RobotSpec, robot: SpaceRobot, obstacles) -> None:
    """Every name of ``robot.ignore_collisions`` is a link of the robot or an obstacle."""
    links = {f.name for f in robot.model.frames}
    for i, o in enumerate(obstacles):
        if o.name in links:
            raise InputError(f"{t.source}: obstacles[{i}].name: {o.name!r} is the name of a "
                             "link of the robot (expected another name)")
    names = links | {o.name for o in obstacles}
    for a, b in spec.ignore_collisions:
        for nm in (a, b):
            if nm not in names:
                t.fail("ignore_collisions", f"'{nm}' is neither a link of the robot nor an "
                                            "obstacle's name")


def _parse_obstacles(source: str, data: Any) -> tuple[Obstacle, ...]:
    """``[[obstacles]]``: each a box, sphere or cylinder (docs/scenario.md)."""
    if data is None:
        return ()
    if not isinstance(data, list):
        raise InputError(f"{source}: obstacles: expected an array of tables [[obstacles]], "
                         f"got {value_kind(data)}")
    out: list[Obstacle] = []
    names: set[str] = set()
    for i, item in enumerate(data):
        where = f"obstacles[{i}]"
        if not isinstance(item, dict):
            raise InputError(f"{source}: {where}: expected a table [[obstacles]], got "
                             f"{value_kind(item)}")
        t = _Table(source, where, item, _OBSTACLE_KEYS, declared="obstacles")
        name = t.string("name") or f"obstacle{i + 1}"
        if name in names:
            t.fail("name", f"the name {name!r} is given to two obstacles")
        names.add(name)
        shape = t.choice("shape")
        frame = t.choice("frame")
        pos = t.vector("position_m", 3, "m", required=True)
        rpy = t.vector("rpy_deg", 3, "deg") or (0.0, 0.0, 0.0)
        need = {"box": ("size_m",), "sphere": ("radius_m",),
                "cylinder": ("radius_m", "length_m")}[shape]
        for key in ("size_m", "radius_m", "length_m"):
            if key in item and key not in need:
                t.fail(key, f"not a dimension of a {shape} (expected: {', '.join(need)})")
        kw: dict[str, Any] = {}
        if shape == "box":
            size = t.vector("size_m", 3, "m", required=True)
            if min(size) <= 0:
                t.fail("size_m", f"expected 3 numbers > 0 (m), got {list(size)}")
            kw["size_m"] = tuple(size)
        else:
            for key in need:
                t._require(key, "a number > 0 (m)")
                kw[key] = t.number(key, 0.0, "m", minimum=0.0, strict=True)
        out.append(Obstacle(name=name, shape=shape, position_m=_vec3(pos),
                            rpy_rad=_vec3([math.radians(a) for a in rpy]), frame=frame, **kw))
    return tuple(out)


def _parse_task(t: _Table) -> TaskSpec:
    duration = t.number("duration_s", _d("task.duration_s"), "s", minimum=0.0, strict=True)
    ramp = t.number("ramp_s", _d("task.ramp_s"), "s", minimum=0.0, strict=True)
    if ramp > duration / 2:
        t.fail("ramp_s", f"expected 0 < ramp_s <= duration_s / 2 = {duration / 2:g} s, "
                         f"got {ramp:g}")
    hold = t.number("hold_s", _d("task.hold_s"), "s", minimum=0.0)
    raw_disp = t.get("ee_displacement_mm")
    several: tuple[Vec3, ...] = ()
    if isinstance(raw_disp, list) and raw_disp and all(isinstance(x, list) for x in raw_disp):
        # one 3-vector per end-effector (robot.ee_links; the count is checked against it)
        vecs = _vectors(t, "ee_displacement_mm", raw_disp, len(raw_disp), "mm",
                        "task.ee_displacement_mm", "end-effector")
        several = tuple(_vec3([v / 1000.0 for v in d]) for d in vecs)
        disp = vecs[0]
    else:
        disp = t.vector("ee_displacement_mm", 3, "mm", required=True)
    att = t.vector("base_attitude_deg", 3, "deg")
    reactionless = t.boolean("reactionless")
    if reactionless and att is not None:
        t.fail("reactionless", "reactionless = true holds the base attitude (w_b = 0); "
                               "remove task.base_attitude_deg")
    if not reactionless and att is None:
        t.fail("base_attitude_deg", "missing (expected base_attitude_deg = [roll, pitch, yaw] "
                                    "in deg, or reactionless = true)")
    att_tol = t.number("attitude_tolerance_deg", DEFAULT_ATTITUDE_TOLERANCE_DEG, "deg",
                       minimum=0.0, strict=True)
    ee_tol = t.number("ee_tolerance_mm", DEFAULT_EE_TOLERANCE_MM, "mm", minimum=0.0,
                      strict=True)
    rate = t.vector("base_rate_deg_s", 3, "deg/s") or (0.0, 0.0, 0.0)
    vel = t.vector("base_velocity_m_s", 3, "m/s") or (0.0, 0.0, 0.0)
    return TaskSpec(
        duration_s=duration,
        ramp_s=ramp,
        hold_s=hold,
        ee_displacement_m=_vec3([v / 1000.0 for v in disp]),
        base_attitude_rad=None if att is None else _vec3([math.radians(a) for a in att]),
        reactionless=reactionless,
        attitude_tolerance_rad=math.radians(att_tol),
        ee_tolerance_m=ee_tol / 1000.0,
        base_rate_rad_s=_vec3([math.radians(w) for w in rate]),
        base_velocity_m_s=_vec3(vel),
        ee_displacements_m=several,
    )


def _parse_planner(t: _Table, task: TaskSpec) -> PlannerSpec:
    algorithm = t.choice("algorithm")
    inverse = t.choice("inverse")
    sigma0 = t.number("sigma0", _PP["sigma0"], minimum=0.0, strict=True)
    sigma0_J = t.number("sigma0_J", sigma0, minimum=0.0, strict=True)
    vals: dict[str, float] = {}
    for key, strict in (("nu", True), ("damping", False), ("lambda_max", False),
                        ("epsilon", True), ("lambda_b", True), ("lambda_x", True),
                        ("rank_tol", True), ("ctp_lambda_max", False), ("ctp_epsilon", True)):
        vals[key] = t.number(key, _PP[key], minimum=0.0, strict=strict)
    if vals["rank_tol"] >= 1.0:
        t.fail("rank_tol", f"expected 0 < rank_tol < 1, got {vals['rank_tol']:g}")
    k_ee = t.number("k_ee", PlannerSpec.k_ee, "1/s", minimum=0.0)
    k_att = t.number("k_att", PlannerSpec.k_att, "1/s", minimum=0.0)
    avoid = t.number("limit_avoidance", PlannerSpec.limit_avoidance, "1/s", minimum=0.0)
    repel = t.number("collision_avoidance", PlannerSpec.collision_avoidance, "1/s",
                     minimum=0.0)
    keeps = t.choice("collision_avoidance_keeps")
    dt = t.number("dt_s", PlannerSpec.dt_s, "s", minimum=0.0, strict=True)
    if dt > task.duration_s:
        t.fail("dt_s", f"expected dt_s <= task.duration_s = {task.duration_s:g} s, got {dt:g}")
    # the global planner's solve tolerances: tighter than the task's acceptance, by default a
    # fraction of it (the rest is the execution's budget; docs/scenario.md)
    att_tol = t.number("attitude_tolerance_deg",
                       _inputs.plan_attitude_tolerance_deg(task.attitude_tolerance_rad), "deg",
                       minimum=0.0, strict=True)
    ee_tol = t.number("ee_tolerance_mm", _inputs.plan_ee_tolerance_mm(task.ee_tolerance_m), "mm",
                      minimum=0.0, strict=True)
    tube = None
    if t.get("ee_path_tolerance_mm") is not None:
        tube = t.number("ee_path_tolerance_mm", 0.0, "mm", minimum=0.0, strict=True) / 1000.0
    drift = (None if t.get("drift_gain_1_s") is None
             else t.number("drift_gain_1_s", 0.0, "1/s", minimum=0.0))
    terms = None
    if t.get("shape_terms") is not None:
        terms = t.number("shape_terms", 4, minimum=0.0)
        if terms != int(terms) or terms > 12:
            t.fail("shape_terms", "expected a whole number from 0 to 12, got "
                                  f"{t.get('shape_terms')!r}")
        terms = int(terms)
    iters = t.whole("max_iterations", PlannerSpec.max_iterations, "iterations")
    rounds = t.whole("max_rounds", PlannerSpec.max_rounds, "rounds")
    for key, v in (("max_iterations", iters), ("max_rounds", rounds)):
        if v < 1:
            t.fail(key, f"expected a whole number >= 1, got {t.get(key)!r}")
    guard = t.number("time_limit_s", PlannerSpec.time_limit_s, "s", minimum=0.0)
    margin = t.number("joint_limit_margin_deg", math.degrees(PlannerSpec.joint_limit_margin_rad),
                      "deg", minimum=0.0)
    replan = t.number("replan_period_s", PlannerSpec.replan_period_s, "s", minimum=0.0)
    if replan:
        k = replan / dt
        if abs(k - round(k)) > 1e-9 * max(1.0, k) or round(k) < 2:
            t.fail("replan_period_s", f"expected 0 (no re-planning) or a whole multiple of "
                                      f"planner.dt_s = {dt:g} s, at least twice it, got "
                                      f"{replan:g}")
        if replan >= task.duration_s:
            t.fail("replan_period_s", f"expected a period shorter than task.duration_s = "
                                      f"{task.duration_s:g} s (0: no re-planning), got "
                                      f"{replan:g}")
    replan_iters = None
    if t.get("replan_iterations") is not None:
        replan_iters = t.whole("replan_iterations", 1, "iterations")
        if replan_iters < 1:
            t.fail("replan_iterations", f"expected a whole number >= 1, got "
                                        f"{t.get('replan_iterations')!r}")
    filt = None
    if t.get("attitude_filter_s") is not None:
        filt = t.number("attitude_filter_s", 0.0, "s", minimum=0.0)
    jfilt = None
    if t.get("joint_filter_s") is not None:
        jfilt = t.number("joint_filter_s", 0.0, "s", minimum=0.0)
    ee_path = t.choice("ee_path")
    objective = t.choice("objective")
    if objective == "time" and not task.at_rest:
        t.fail("objective", '"time" plans from rest with zero momentum (its free duration '
                            "would move the momentum's drift); this task starts moving "
                            "(task.base_rate_deg_s / base_velocity_m_s)")
    if ee_path == "trajectory" and tube is None:
        t.fail("ee_path", '"trajectory" needs planner.ee_path_tolerance_mm (the tube\'s radius '
                          "around the timed reference)")
    clearance = None
    if t.get("collision_margin_mm") is not None:
        clearance = t.number("collision_margin_mm", 0.0, "mm", minimum=0.0) / 1000.0
    return PlannerSpec(algorithm=algorithm, inverse=inverse, sigma0=sigma0, sigma0_J=sigma0_J,
                       k_ee=k_ee, k_att=k_att, dt_s=dt, limit_avoidance=avoid,
                       collision_avoidance=repel, collision_avoidance_keeps=keeps,
                       attitude_tolerance_rad=math.radians(
                           att_tol), ee_tolerance_m=ee_tol / 1000.0, ee_path_tolerance_m=tube,
                       drift_gain_1_s=drift, shape_terms=terms, max_iterations=iters,
                       max_rounds=rounds, time_limit_s=guard,
                       joint_limit_margin_rad=math.radians(margin), replan_period_s=replan,
                       replan_iterations=replan_iters, attitude_filter_s=filt,
                       joint_filter_s=jfilt,
                       collision_margin_m=clearance, ee_path=ee_path, objective=objective,
                       **vals)


def default_blow_up_bound(robot: SpaceRobot, rate_limits: tuple[float, ...] | None) -> float:
    """The default ``simulation.max_joint_rate_rad_s`` (rad/s): above every finite joint-rate
    limit of the robot (its URDF velocity limits and the scenario's rate limits)."""
    lims = [v for v in (*robot.velocity_limits, *(rate_limits or ())) if v < 1e9]
    return max(DEFAULT_MAX_JOINT_RATE, BLOW_UP_FACTOR * max(lims, default=0.0))


def _parse_simulation(t: _Table, task: TaskSpec, n: int, robot_spec: RobotSpec,
                      robot: SpaceRobot) -> SimulationSpec:
    dt = t.number("dynamics_dt_s", SimulationSpec.dynamics_dt_s, "s", minimum=0.0, strict=True)
    if dt > task.duration_s:
        t.fail("dynamics_dt_s", f"expected dynamics_dt_s <= task.duration_s = "
                                f"{task.duration_s:g} s, got {dt:g}")
    return SimulationSpec(
        dynamics_dt_s=dt,
        integrator=t.choice("integrator"),
        kinematic=t.choice("kinematic"),
        max_joint_rate_rad_s=t.number(
            "max_joint_rate_rad_s",
            default_blow_up_bound(robot, robot_spec.joint_rate_limit_rad_s), "rad/s",
            minimum=0.0, strict=True),
        kp=t.per_joint("kp", n, "1/s^2", default=_d("simulation.kp")),
        kd=t.per_joint("kd", n, "1/s", default=_d("simulation.kd")),
        base_force_N=_vec3(t.vector("base_force_N", 3, "N") or (0.0, 0.0, 0.0)),
        base_torque_Nm=_vec3(t.vector("base_torque_Nm", 3, "N m") or (0.0, 0.0, 0.0)),
        stall_misses=t.whole("stall_misses", SimulationSpec.stall_misses, "deadlines"),
        on_stall=t.choice("on_stall"),
    )


def _parse_servo(t: _Table, n: int, robot: SpaceRobot, q0: tuple[float, ...]) -> ServoSpec:
    from spacearm.control.gains import DEFAULT_DAMPING_RATIO, design_servo_gains

    if t.get("torque_limit_Nm") is None:
        torque = tuple(robot.effort_limits)
    else:
        torque = t.per_joint("torque_limit_Nm", n, "N m", positive=True)
    rate = t.number("rate_hz", ServoSpec.rate_hz, "Hz", minimum=0.0, strict=True)
    lag = t.number("lag_s", ServoSpec.lag_s, "s", minimum=0.0)
    bw = t.get("bandwidth_rad_s")
    bw = None if bw is None else t.number("bandwidth_rad_s", 0.0, "rad/s", minimum=0.0,
                                          strict=True)
    zeta = t.number("damping_ratio", DEFAULT_DAMPING_RATIO, minimum=0.0, strict=True)
    design = design_servo_gains(robot, 1.0 / rate, lag, bandwidth_rad_s=bw, damping_ratio=zeta,
                                q0=q0)
    given = [k for k in ("kp", "kd") if t.get(k) is not None]
    kp = t.per_joint("kp", n, "N m/rad") if "kp" in given else design.kp
    kd = t.per_joint("kd", n, "N m s/rad") if "kd" in given else design.kd
    return ServoSpec(
        rate_hz=rate,
        kp=kp,
        kd=kd,
        torque_limit_Nm=torque,
        lag_s=lag,
        bandwidth_rad_s=design.bandwidth_rad_s,
        damping_ratio=zeta,
        gains={0: "robot", 1: "mixed", 2: "scenario"}[len(given)],
        design_inertia_kg_m2=design.inertia_kg_m2,
        coupling=design.coupling,
    )


def _parse_plant(t: _Table, robot: SpaceRobot) -> PlantSpec:
    d = PlantSpec()
    seed = t.whole("seed", d.seed)
    if seed < 0:
        t.fail("seed", f"expected a whole number >= 0, got {t.get('seed')!r}")
    vals: dict[str, float] = {}
    for key, strict in (("base_inertia_scale", True), ("arm_inertia_scale", True),
                        ("com_offset_mm", False), ("attitude_noise_deg", False),
                        ("rate_noise_deg_s", False), ("joint_noise_deg", False),
                        ("torque_noise_Nm", False)):
        unit = key.rsplit("_", 1)[-1] if not key.endswith("scale") else ""
        unit = {"mm": "mm", "deg": "deg", "s": "deg/s", "Nm": "N m"}.get(unit, "")
        vals[key] = t.number(key, getattr(d, key), unit, minimum=0.0, strict=strict)
    links: dict[str, LinkPlant] = {}
    raw = t.get("links")
    if raw is not None:
        if not isinstance(raw, dict):
            t.fail("links", f"expected a table of links ([plant.links.NAME] with "
                            f"inertia_scale, com_offset_mm), got {value_kind(raw)}")
        from spacearm.model.variant import urdf_links

        known = urdf_links(robot.urdf_text)
        for name, tab in raw.items():
            if name not in known:
                t.fail(f"links.{name}", f"unknown link{close_hint(name, tuple(known))} (the "
                                        f"robot's links: {', '.join(known)})")
            lt = _Table(t.source, f"plant.links.{name}", tab if isinstance(tab, dict) else None,
                        _PLANT_LINK_KEYS)
            if not isinstance(tab, dict):
                t.fail(f"links.{name}", f"expected a table (inertia_scale, com_offset_mm), "
                                        f"got {value_kind(tab)}")
            scale = None
            if lt.get("inertia_scale") is not None:
                scale = lt.number("inertia_scale", 1.0, minimum=0.0, strict=True)
                _check_range(lt, "inertia_scale", scale, "plant.links.inertia_scale")
            off = lt.vector("com_offset_mm", 3, "mm")
            if off is not None:
                for x in off:
                    _check_range(lt, "com_offset_mm", x, "plant.links.com_offset_mm")
            links[name] = LinkPlant(scale, None if off is None else _vec3(
                [x / 1000.0 for x in off]))
    return PlantSpec(seed=seed, links=links, **vals)


def _check_range(t: _Table, key: str, x: float, range_key: str) -> None:
    r = RANGES[range_key]
    if not r[0] <= x <= r[1]:
        ru = f" {r[2]}" if r[2] else ""
        t.fail(key, f"{x:g} is outside the physical range [{r[0]:g}, {r[1]:g}]{ru} "
                    f"(docs/scenario.md, Physical ranges)")


# ------------------------------------------------------------------------------ helpers


#: Task-space dimensions the two tasks ask for: end-effector position (3) + base attitude (3,
#: or the reactionless w_b = 0).
TASK_DIM = 6


def _warn_rank(source: str, robot: SpaceRobot, task: TaskSpec) -> None:
    """Fewer joints than the two tasks need: both cannot be met; say so (a warning: the
    planners still run, which is what a study of such an arm wants)."""
    if robot.n >= TASK_DIM:
        return
    import warnings

    base = "w_b = 0 (reactionless)" if task.reactionless else "3 base attitude"
    warnings.warn(
        f"{source}: the arm has {robot.n} joint(s), fewer than the {TASK_DIM} the two tasks "
        f"need (3 end-effector position + {base}): the stacked task Jacobian has rank at "
        f"most {robot.n} < {TASK_DIM}, so the tasks cannot both be tracked",
        UserWarning, stacklevel=3)


def _vec3(v: Any) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


class _Table:
    """One table's keys, with typed getters that raise the one-line InputError."""

    def __init__(self, source: str, name: str, data: dict[str, Any] | None,
                 keys: tuple[str, ...], *, required: bool = False,
                 declared: str | None = None) -> None:
        self.source = source
        self.name = name
        #: the table's name in the declaration of the inputs (``obstacles`` for each item)
        self.declared = declared or name
        if data is None and required:
            raise InputError(f"{source}: {name}: missing table [{name}]")
        self.data = data or {}
        check_keys(self.data, keys, self.fail)

    def fail(self, key: str, what: str) -> NoReturn:
        fail_at(self.source, f"{self.name}.{key}", what)

    def get(self, key: str) -> Any:
        return self.data.get(key)

    def _require(self, key: str, what: str) -> Any:
        if key not in self.data:
            self.fail(key, f"missing (expected {what})")
        return self.data[key]

    def string(self, key: str) -> str | None:
        v = self.data.get(key)
        if v is not None and not isinstance(v, str):
            self.fail(key, f"expected a string, got {value_kind(v)}")
        return v

    def boolean(self, key: str) -> bool:
        """The boolean input ``key``, its default declared (:data:`spacearm.inputs.TEXTS`)."""
        v = self.data.get(key, text_default(f"{self.declared}.{key}"))
        if not isinstance(v, bool):
            self.fail(key, f"expected true or false, got {value_kind(v)}")
        return v

    def choice(self, key: str) -> str:
        """The choice input ``key``: its names, default (or that it is required) and noun as
        declared (:data:`spacearm.inputs.TEXTS`, the names from their one source)."""
        d = text(f"{self.declared}.{key}")
        options = choices(d.key)
        opts = ", ".join(options)
        if d.required:
            v = self._require(key, f"one of: {opts}")
        else:
            v = self.data.get(key, d.default)
        if not isinstance(v, str):
            self.fail(key, f"expected a string, one of: {opts}; got {value_kind(v)}")
        if v not in options:
            self.fail(key, f"unknown {d.noun} {v!r} (expected one of: {opts})")
        return v

    def _float(self, key: str, v: Any, unit: str, where: str = "") -> float:
        return finite_number(v, unit, lambda why: self.fail(key, why), where)

    def _in_range(self, key: str, x: float, v: Any, where: str = "") -> float:
        """``x`` if within the key's physical range (:data:`spacearm.config.ranges.RANGES`)."""
        r = RANGES.get(f"{self.name}.{key}")
        if r is not None and not (r[0] <= x <= r[1]):
            ru = f" {r[2]}" if r[2] else ""
            self.fail(key, f"{v!r}{where} is outside the physical range [{r[0]:g}, {r[1]:g}]"
                           f"{ru} (docs/scenario.md, Physical ranges)")
        return x

    def number(self, key: str, default: float, unit: str = "", *, minimum: float | None = None,
               strict: bool = False) -> float:
        if key not in self.data:
            return float(default)
        x = self._float(key, self.data[key], unit)
        if minimum is not None and (x < minimum or (strict and x == minimum)):
            rel = ">" if strict else ">="
            u = f" ({unit})" if unit else ""
            self.fail(key, f"expected a number {rel} {minimum:g}{u}, got {self.data[key]!r}")
        return self._in_range(key, x, self.data[key])

    def whole(self, key: str, default: int, unit: str = "") -> int:
        """A whole number (within its range in :mod:`spacearm.config.ranges`)."""
        x = self.number(key, default, unit)
        if x != int(x):
            self.fail(key, f"expected a whole number, got {self.data[key]!r}")
        return int(x)

    def numbers(self, key: str, unit: str) -> tuple[float, ...] | None:
        if key not in self.data:
            return None
        v = self.data[key]
        if not isinstance(v, list):
            self.fail(key, f"expected an array of numbers ({unit}), got {value_kind(v)}")
        return tuple(self._in_range(key, self._float(key, x, unit, f" at index {i}"), x,
                                    f" at index {i}") for i, x in enumerate(v))

    def vector(self, key: str, size: int, unit: str, *,
               required: bool = False) -> tuple[float, ...] | None:
        if required:
            self._require(key, f"{size} numbers ({unit})")
        v = self.numbers(key, unit)
        if v is not None and len(v) != size:
            self.fail(key, f"expected {size} numbers ({unit}), got {len(v)}")
        return v

    def per_joint(self, key: str, n: int, unit: str, *, default: float | None = None,
                  positive: bool = False, allow_false: bool = False) -> tuple[float, ...]:
        """A number (all joints) or n numbers, each >= 0 (> 0 if ``positive``)."""
        rel = "> 0" if positive else ">= 0"
        alt = " or false" if allow_false else ""
        what = f"a number {rel} ({unit}) or {n} such numbers{alt}"
        if key not in self.data:
            if default is None:
                self.fail(key, f"missing (expected {what})")
            return (float(default),) * n
        v = self.data[key]
        if isinstance(v, list):
            vals = tuple(self._float(key, x, unit, f" at index {i}") for i, x in enumerate(v))
            if len(vals) != n:
                self.fail(key, f"expected {n} numbers ({unit}), one per joint, got {len(vals)}")
        elif is_number(v):
            vals = (self._float(key, v, unit),) * n
        else:
            self.fail(key, f"expected {what}, got {value_kind(v)}")
        for x in vals:
            if x < 0 or (positive and x == 0):
                self.fail(key, f"expected {what}, got {v!r}")
        for x in vals:
            self._in_range(key, x, x)
        return vals
