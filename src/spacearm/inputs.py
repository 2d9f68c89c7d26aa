"""Every input a run takes, declared once: its key, unit, default, physical range and doc.

:data:`INPUTS` holds one :class:`Input` per scenario number (``"table.key"``, in the file's
unit) and per live-only parameter (``"live.*"``: the servo gain scales, which no file sets);
:data:`TUNABLES` the parameters the monitor may change during a run, in the bus's slot order,
each naming the input it sets. From these derive the physical ranges the scenario parser and
the sweeps check (:mod:`spacearm.config.ranges`, and its table in ``docs/scenario.md``), the
bus's parameter block and the ranges the monitor enforces (:mod:`spacearm.telemetry.bus`),
and the defaults of the planners, the controller and the scenario's specs wherever they are
plain numbers; ``tests/unit/test_inputs.py`` checks docs/scenario.md's tables against them.
:data:`TEXTS` declares the inputs that are not numbers (choices, booleans, names, paths): their
defaults and the names a choice allows (or where those live), from which the scenario's
parser and its specs' defaults derive.

A range is inclusive; ``positive`` makes its lower bound 0 exclusive (a weight, a time
constant, a filter bound that must not be 0). ``default`` is ``None`` where the default is
derived (from the robot, another key) or the key is required or optional; ``derived`` then
says how. The base layer: this module imports nothing of spacearm, so every layer reads it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["INPUTS", "ON_JOINT_LIMIT", "ON_STALL", "TEXTS", "Input", "LIVE_TABLE",
           "PLAN_ATTITUDE_FRACTION",
           "PLAN_ATTITUDE_TOLERANCE_RAD", "PLAN_EE_FRACTION", "PLAN_EE_TOLERANCE_M",
           "TASK_ATTITUDE_TOLERANCE_RAD", "TASK_EE_TOLERANCE_M", "TUNABLES", "Tunable", "default",
           "Text", "lookup", "plan_attitude_tolerance_deg", "plan_ee_tolerance_mm", "text",
           "text_default"]

#: the table of the live-only parameters (no scenario key; the monitor's)
LIVE_TABLE = "live"


@dataclass(frozen=True)
class Input:
    """One input: ``key`` = ``"table.key"`` (vectors and per-joint lists: per element)."""

    key: str
    unit: str  # the file's unit; "" = dimensionless
    lo: float
    hi: float
    why: str  # why the range is what it is (docs/scenario.md, "Physical ranges")
    default: float | None = None
    positive: bool = False  # the lower bound (0) is exclusive
    derived: str = ""  # how the default is found when ``default`` is None

    def contains(self, x: float) -> bool:
        """``x`` lies in the range (an exclusive 0 when ``positive``)."""
        return self.lo <= x <= self.hi and not (self.positive and x == self.lo)


def _i(key: str, lo: float, hi: float, unit: str, why: str, default: float | None = None, *,
       positive: bool = False, derived: str = "") -> Input:
    return Input(key, unit, float(lo), float(hi), why,
                 None if default is None else float(default), positive, derived)


#: the global planner's solve tolerances default to these fractions of the task's acceptance
#: (the rest is the execution's budget; docs/scenario.md, ``[planner]``)
PLAN_ATTITUDE_FRACTION = 0.2
PLAN_EE_FRACTION = 0.1

INPUTS: tuple[Input, ...] = (
    _i("robot.ee_offset_m", -100.0, 100.0, "m", "a point on the last link, within 100 m", 0.0),
    _i("robot.ee_offsets_m", -100.0, 100.0, "m", "each a point on its end-effector link, "
       "within 100 m", derived="[0, 0, 0] for every link of robot.ee_links"),
    _i("robot.q0_deg", -3600.0, 3600.0, "deg", "ten turns either way", derived="the robot's"),
    _i("robot.joint_rate_limit_rad_s", 0.0, 1e10, "rad/s", "1e10 is a URDF's 'unlimited'",
       derived="the URDF's velocity limits"),
    _i("robot.locked_joints", -3600.0, 1e5, "deg or mm", "a lock angle or a finger stroke",
       derived="0, or the nearest limit"),
    _i("task.duration_s", 1e-3, 1e6, "s", "1 ms to 11.6 days of motion", 10.0),
    _i("task.ramp_s", 0.0, 5e5, "s", "at most half the longest motion", 2.0, positive=True),
    _i("task.hold_s", 0.0, 1e6, "s", "up to 11.6 days", 0.0),
    _i("task.ee_displacement_mm", -1e5, 1e5, "mm", "100 m: beyond any arm's reach",
       derived="required"),
    _i("task.base_attitude_deg", -360.0, 360.0, "deg", "one turn about each axis",
       derived="required unless reactionless"),
    _i("task.attitude_tolerance_deg", 0.0, 180.0, "deg", "acceptance: any geodesic angle", 0.05,
       positive=True),
    _i("task.ee_tolerance_mm", 0.0, 1e5, "mm", "acceptance: 100 m, beyond any arm's reach", 1.0,
       positive=True),
    _i("task.base_rate_deg_s", -360.0, 360.0, "deg/s", "initial tumble: a turn a second", 0.0),
    _i("task.base_velocity_m_s", -1000.0, 1000.0, "m/s", "initial drift: 1 km/s", 0.0),
    # sigma0: the SVF's gain at a zero singular value is 1/sigma0 (eq. 33), so 0 is the bare
    # pseudo-inverse's infinite gain, and below 1e-12 the bound lies under the rounding of the
    # SVD's singular values (eps * s_max ~ 1e-14 for I_M of 1-100 kg m^2): no filter at all
    _i("planner.sigma0", 1e-12, 1e3, "kg m^2",
       "a singular-value bound of I_M; > 1e-12: above the SVD's rounding", 5e-7),
    _i("planner.sigma0_J", 1e-12, 1e3, "m", "as sigma0, of J_M", derived="= sigma0"),
    _i("planner.nu", 0.0, 1e4, "", "SVF shape factor", 15.0, positive=True),
    _i("planner.damping", 0.0, 1e6, "", "damped least-squares factor", 1e-3),
    _i("planner.lambda_max", 0.0, 1e6, "", "maximal damping", 0.05),
    _i("planner.epsilon", 0.0, 1e6, "", "damping region", 0.05, positive=True),
    _i("planner.lambda_b", 0.0, 1e12, "", "EJ base-task weight", 1.0, positive=True),
    _i("planner.lambda_x", 0.0, 1e12, "", "EJ end-effector weight", 1.0, positive=True),
    _i("planner.rank_tol", 0.0, 1.0, "", "relative rank tolerance", 1e-3, positive=True),
    _i("planner.ctp_lambda_max", 0.0, 1e6, "", "CTP maximal damping", 0.1),
    _i("planner.ctp_epsilon", 0.0, 1e6, "", "CTP damping region", 0.02, positive=True),
    _i("planner.k_ee", 0.0, 1e4, "1/s", "feedback gain; above 1/dt_s it is unstable anyway", 0.0),
    _i("planner.k_att", 0.0, 1e4, "1/s", "feedback gain; above 1/dt_s it is unstable anyway",
       0.0),
    _i("planner.limit_avoidance", 0.0, 1e4, "1/s", "null-space pull towards mid-range", 0.0),
    _i("planner.collision_avoidance", 0.0, 1e4, "1/s", "null-space push apart of near pairs",
       0.0),
    _i("planner.dt_s", 1e-6, 10.0, "s", "control cycle from 1 us to 10 s", 0.01),
    _i("planner.attitude_tolerance_deg", 0.0, 360.0, "deg", "optimal: final attitude tolerance",
       positive=True, derived="a fifth of task.attitude_tolerance_deg"),
    _i("planner.ee_tolerance_mm", 0.0, 1e5, "mm", "optimal: final end-effector tolerance",
       positive=True, derived="a tenth of task.ee_tolerance_mm"),
    _i("planner.ee_path_tolerance_mm", 0.0, 1e5, "mm", "optimal: tube around the straight line",
       positive=True, derived="none (point to point)"),
    _i("planner.drift_gain_1_s", 0.0, 1e4, "1/s", "optimal: drift feedback of dynamic runs",
       derived="from dt_s and the servo"),
    _i("planner.shape_terms", 0.0, 12.0, "", "optimal: polynomial shape terms per joint",
       derived="4; 6 when reactionless"),
    _i("planner.max_iterations", 1.0, 1e5, "iterations", "optimal: SLSQP iterations per round",
       500),
    _i("planner.max_rounds", 1.0, 100.0, "rounds", "optimal: grid-refinement rounds", 4),
    _i("planner.time_limit_s", 0.0, 1e6, "s", "optimal: wall-clock guard (0 = none)", 0.0),
    _i("planner.joint_limit_margin_deg", 0.0, 90.0, "deg", "optimal: kept inside the limits",
       0.5),
    _i("planner.replan_period_s", 0.0, 1e6, "s", "optimal: re-solve period (0 = never)", 0.0),
    _i("planner.replan_iterations", 1.0, 1e5, "iterations", "optimal: a re-solve's budget",
       derived="from the period"),
    _i("planner.attitude_filter_s", 0.0, 1e6, "s", "attitude estimate's time constant",
       derived="from [plant]"),
    _i("planner.joint_filter_s", 0.0, 1e6, "s", "joint angles' estimate's time constant",
       derived="from [plant]"),
    _i("planner.collision_margin_mm", 0.0, 10000.0, "mm", "clearance every run keeps; 10 m",
       derived="1 % of the arm's reach"),
    _i("simulation.dynamics_dt_s", 1e-7, 1.0, "s", "integration step from 0.1 us to 1 s", 0.001),
    _i("simulation.max_joint_rate_rad_s", 0.0, 1e6, "rad/s", "blow-up bound", positive=True,
       derived="above the robot's rate limits"),
    _i("simulation.kp", 0.0, 1e8, "1/s^2", "computed-torque stiffness", 400.0),
    _i("simulation.kd", 0.0, 1e5, "1/s", "computed-torque damping", 40.0),
    _i("simulation.base_force_N", -1e6, 1e6, "N", "a constant force on the base", 0.0),
    _i("simulation.base_torque_Nm", -1e6, 1e6, "N m", "a constant torque on the base", 0.0),
    _i("simulation.stall_misses", 1.0, 1e6, "deadlines", "rt watchdog", 10),
    _i("servo.rate_hz", 1.0, 1e6, "Hz", "servo rate from 1 Hz to 1 MHz", 1000.0),
    _i("servo.kp", 0.0, 1e9, "N m/rad", "servo stiffness", derived="from the robot"),
    _i("servo.kd", 0.0, 1e8, "N m s/rad", "servo damping", derived="from the robot"),
    _i("servo.torque_limit_Nm", 0.0, 1e10, "N m", "1e10 is a URDF's 'unlimited'", positive=True,
       derived="the URDF's effort limits"),
    _i("servo.lag_s", 0.0, 10.0, "s", "actuator lag time constant", 0.002),
    _i("servo.bandwidth_rad_s", 0.0, 1e6, "rad/s", "design bandwidth of the derived gains",
       positive=True, derived="from the robot"),
    _i("servo.damping_ratio", 0.0, 100.0, "", "damping ratio of the derived gains", 1.0,
       positive=True),
    _i("plant.seed", 0.0, 1e15, "", "any whole number an IEEE double holds exactly", 0),
    _i("plant.base_inertia_scale", 0.01, 100.0, "", "a hundredth to a hundred times nominal",
       1.0),
    _i("plant.arm_inertia_scale", 0.01, 100.0, "", "a hundredth to a hundred times nominal", 1.0),
    _i("plant.com_offset_mm", 0.0, 1e4, "mm", "a CoM moved up to 10 m", 0.0),
    _i("plant.attitude_noise_deg", 0.0, 10.0, "deg", "a star tracker: arc-seconds; 10 deg: none",
       0.0),
    _i("plant.rate_noise_deg_s", 0.0, 10.0, "deg/s", "a gyro's noise, far beyond any real one",
       0.0),
    _i("plant.joint_noise_deg", 0.0, 10.0, "deg", "an encoder's noise, far beyond any real one",
       0.0),
    _i("plant.torque_noise_Nm", 0.0, 1e6, "N m", "the torque limits' range", 0.0),
    _i("plant.links.inertia_scale", 0.01, 100.0, "", "as the base and arm scales",
       derived="the plant's scale"),
    _i("plant.links.com_offset_mm", -1e4, 1e4, "mm", "a CoM moved up to 10 m per axis",
       derived="none"),
    # live only (the monitor's; no scenario key): scales on the servo's gains of the run
    _i("live.servo_kp_scale", 0.01, 10.0, "", "scale on the joint servos' stiffness kp", 1.0),
    _i("live.servo_kd_scale", 0.01, 10.0, "", "scale on the joint servos' damping kd", 1.0),
)

_BY_KEY = {i.key: i for i in INPUTS}
assert len(_BY_KEY) == len(INPUTS), "an input declared twice"


@dataclass(frozen=True)
class Text:
    """One input that is not a number: ``kind`` ``"choice"`` (one of ``choices``),
    ``"boolean"``, ``"string"`` (a path, a link's or an obstacle's name), ``"names"`` (an
    array of link names) or ``"pairs"`` (an array of pairs of names). The names a choice
    allows are :attr:`choices` where this module owns them, else :attr:`choices_from` names their one source (``"module:NAME"``, a tuple
    in a layer below the scenario's, e.g. the planner registry), which
    :func:`spacearm.config.ranges.choices` reads. ``default`` is ``None`` where the key is
    required (``required``), optional or derived (``derived`` says how)."""

    key: str
    kind: str
    doc: str
    default: str | bool | None = None
    choices: tuple[str, ...] = ()
    choices_from: str = ""
    noun: str = "value"  # a choice's name in its error (``unknown NOUN 'x'``)
    required: bool = False
    derived: str = ""
    #: where docs/scenario.md lists only some of the names: their source (``"module:NAME"``;
    #: the planner registry's DOCUMENTED, so that a new per-step planner needs no doc edit)
    documented_from: str = ""


def _c(key: str, doc: str, default: str | None = None, *, choices: tuple[str, ...] = (),
       source: str = "", noun: str = "value", required: bool = False,
       documented: str = "") -> Text:
    return Text(key, "choice", doc, default, choices, source, noun, required,
                documented_from=documented)


#: ``robot.on_joint_limit``: stop the run (exit 1) or hold the joint at its limit and go on
ON_JOINT_LIMIT = ("stop", "hold")
#: ``simulation.on_stall``: a stall fails the run, or is counted and the run goes on
ON_STALL = ("stop", "continue")

#: Every input of a scenario that is not a number, in file order of its table.
TEXTS: tuple[Text, ...] = (
    Text("robot.builtin", "choice", "a shipped robot", choices_from="spacearm.model.robot:"
         "BUILTIN_ROBOTS", noun="built-in robot", derived="one of builtin and urdf is required"),
    Text("robot.urdf", "string", "path of a URDF file (relative: to the scenario's directory)",
         derived="one of builtin and urdf is required"),
    Text("robot.base_link", "string", "the free-floating base", derived="the URDF's root link"),
    Text("robot.ee_link", "string", "link carrying the end-effector point",
         derived="the end of the arm"),
    Text("robot.ee_links", "names", "links of several end-effectors (two arms)",
         derived="none: one end-effector, ee_link"),
    _c("robot.on_joint_limit", "what a run does at a URDF position limit", "stop",
       choices=ON_JOINT_LIMIT, noun="joint-limit policy"),
    Text("robot.ignore_collisions", "pairs", "pairs of names whose clearance is not checked",
         derived="none"),
    Text("task.reactionless", "boolean", "the base task is w_b = 0 (attitude held)", False),
    _c("planner.algorithm", "the planner", source="spacearm.planners.registry:ALGORITHMS",
       noun="algorithm", required=True, documented="spacearm.planners.registry:DOCUMENTED"),
    _c("planner.inverse", "robust inverse", "svf", source="spacearm.maths.inverse:METHODS",
       noun="inverse"),
    _c("planner.collision_avoidance_keeps", "what the push apart keeps unchanged", "both",
       source="spacearm.control.central:COLLISION_KEEPS"),
    _c("planner.ee_path", "optimal: what the tube is around", "segment",
       source="spacearm.planners.optimal_modes:EE_PATHS", noun="end-effector path"),
    _c("planner.objective", "optimal: the cost", "smooth",
       source="spacearm.planners.optimal_modes:OBJECTIVES", noun="objective"),
    Text("obstacles.name", "string", "names the obstacle", derived="obstacleK"),
    _c("obstacles.shape", "the obstacle's shape", source="spacearm.model.collision:SHAPES",
       noun="obstacle shape", required=True),
    _c("obstacles.frame", "the frame the obstacle is fixed in", "world",
       source="spacearm.model.collision:FRAMES", noun="obstacle frame"),
    _c("simulation.integrator", "the dynamic simulation's integrator", "rk4", choices=("rk4",),
       noun="integrator"),
    _c("simulation.kinematic", "the kinematic simulation's mode", "continuous",
       choices=("continuous", "sampled"), noun="kinematic mode"),
    _c("simulation.on_stall", "rt: what a stall does", "stop", choices=ON_STALL,
       noun="stall action"),
)

_TEXT_BY_KEY = {t.key: t for t in TEXTS}
assert len(_TEXT_BY_KEY) == len(TEXTS), "a text input declared twice"
assert not _TEXT_BY_KEY.keys() & _BY_KEY.keys(), "an input declared as a number and a text"
assert all(bool(t.choices) != bool(t.choices_from) for t in TEXTS if t.kind == "choice")


def text(key: str) -> Text:
    """The declaration of the non-numeric input ``key``; KeyError if undeclared."""
    return _TEXT_BY_KEY[key]


def text_default(key: str):
    """The plain default of the non-numeric input ``key`` (ValueError if it has none)."""
    d = _TEXT_BY_KEY[key].default
    if d is None:
        raise ValueError(f"{key}: no plain default ({_TEXT_BY_KEY[key].derived or 'none'})")
    return d


@dataclass(frozen=True)
class Tunable:
    """A parameter the monitor may change during a run: ``name`` on the bus, the ``key`` of
    the input it sets (``index``: the component of a vector input) and what it does."""

    name: str
    key: str
    doc: str
    index: int | None = None

    @property
    def input(self) -> Input:
        return _BY_KEY[self.key]


#: The bus's tunables, in slot order (docs/rt.md, the params block; docs/monitor.md).
TUNABLES: tuple[Tunable, ...] = (
    Tunable("sigma0", "planner.sigma0",
            "SVF bound sigma0 of I_M and J_M (eq. 33): gain 1/sigma0 at a zero singular value"),
    Tunable("nu", "planner.nu", "SVF shape factor nu (eq. 33)"),
    Tunable("k_ee", "planner.k_ee", "end-effector position feedback gain (1/s); 0 = open loop"),
    Tunable("k_att", "planner.k_att", "base attitude feedback gain (1/s); 0 = open loop"),
    Tunable("lambda_b", "planner.lambda_b", "EJ weight of the base task (eq. 18)"),
    Tunable("lambda_x", "planner.lambda_x", "EJ weight of the end-effector task (eq. 18)"),
    Tunable("servo_kp_scale", "live.servo_kp_scale", "scale on the joint servos' stiffness kp"),
    Tunable("servo_kd_scale", "live.servo_kd_scale", "scale on the joint servos' damping kd"),
    # the targets: a change makes the global planner re-plan to them (docs/monitor.md)
    Tunable("target_roll_deg", "task.base_attitude_deg",
            "base attitude target: roll (deg, absolute)", 0),
    Tunable("target_pitch_deg", "task.base_attitude_deg", "base attitude target: pitch (deg)", 1),
    Tunable("target_yaw_deg", "task.base_attitude_deg", "base attitude target: yaw (deg)", 2),
    Tunable("target_ee_x_mm", "task.ee_displacement_mm",
            "end-effector target: x from its start (mm, world)", 0),
    Tunable("target_ee_y_mm", "task.ee_displacement_mm",
            "end-effector target: y from its start (mm)", 1),
    Tunable("target_ee_z_mm", "task.ee_displacement_mm",
            "end-effector target: z from its start (mm)", 2),
)
assert all(t.key in _BY_KEY for t in TUNABLES)


def lookup(key: str) -> Input:
    """The declaration of ``key`` (``"table.key"``); KeyError if undeclared."""
    return _BY_KEY[key]


def default(key: str) -> float:
    """The plain default of ``key`` (KeyError if undeclared, ValueError if derived)."""
    d = _BY_KEY[key].default
    if d is None:
        raise ValueError(f"{key}: no plain default ({_BY_KEY[key].derived or 'none'})")
    return d


def plan_attitude_tolerance_deg(task_tolerance_rad: float) -> float:
    """``planner.attitude_tolerance_deg``'s default (deg) for a task's acceptance (rad)."""
    return math.degrees(task_tolerance_rad) * PLAN_ATTITUDE_FRACTION


def plan_ee_tolerance_mm(task_tolerance_m: float) -> float:
    """``planner.ee_tolerance_mm``'s default (mm) for a task's acceptance (m)."""
    return task_tolerance_m * 1e3 * PLAN_EE_FRACTION


#: the acceptance of a task that gives none (SI), and the global planner's solve tolerances
#: then (SI): what the parser resolves for a file without them
TASK_ATTITUDE_TOLERANCE_RAD = math.radians(_BY_KEY["task.attitude_tolerance_deg"].default)
TASK_EE_TOLERANCE_M = _BY_KEY["task.ee_tolerance_mm"].default / 1000.0
PLAN_ATTITUDE_TOLERANCE_RAD = math.radians(plan_attitude_tolerance_deg(TASK_ATTITUDE_TOLERANCE_RAD))
PLAN_EE_TOLERANCE_M = plan_ee_tolerance_mm(TASK_EE_TOLERANCE_M) / 1000.0
