"""The paper's three real-time tasks (sec. 4.1, Figs. 3-5) as step functions over the bus.

("Task" here is a process of a real-time run; the robot's tasks - end-effector position, base
attitude - are :class:`~spacearm.control.central.TaskConfig`: docs/architecture.md, "Names".)

* :class:`DynamicsTask` - the forward-dynamics simulator (eq. 1): advances the plant by one
  servo tick in dynamics sub-steps, holding the joint torque on the bus; publishes the state.
* :class:`CentralTask` - the central controller (Fig. 4): on control-cycle ticks, plans with
  the chosen planner on the measured state, integrates the planned joint path and computes
  the computed-torque feed-forward with the free-floating inertia H* (eq. 1 as printed, with
  the base unactuated).
* :class:`JointTask` - the joint controller (Fig. 5): PD + feed-forward servo with torque limit
  and actuator lag; publishes the torque and, on logging ticks, the complete log row.

Each task owns its state and touches only its own bus block; the order on every tick is
dynamics -> central -> joint (the first tick publishes the initial state without stepping).
The offline simulation and the real-time executive run exactly this code, so a lock-step
real-time run reproduces an offline run value for value.
"""

from __future__ import annotations

import ctypes
import math

import numpy as np

from spacearm.config.scenario import Scenario
from spacearm.control.computed_torque import ComputedTorque
from spacearm.control.servo import JointServo
from spacearm.model.robot import SpaceRobot, State
from spacearm.native import kernels
from spacearm.plant.dynamics_native import make_dynamics, servo_tick
from spacearm.plant.perturbation import PlantModel, Sensors, build_plant
from spacearm.runners import tasks_native
from spacearm.telemetry import schema
from spacearm.telemetry.bus import PARAM_NAMES, PROC_NAMES, Bus

_sa_momentum_PL = kernels.symbol("sa_momentum_PL")

_ROW1 = schema.layout(1)
#: the central block of a log row (the same slots for any n: it follows the state and ee)
_C = _ROW1.central
_HEAD = _ROW1.head
#: slices of the central block's fields, relative to the block
_CR = {f.name: slice(_ROW1[f.name].start - _C.start, _ROW1[f.name].stop - _C.start)
       for f in schema.FIELDS if f.group == "central"}

FAULT_NONE, FAULT_NONFINITE, FAULT_RATE, FAULT_PLANNER = 0, 1, 2, 3
#: set by the real-time clock's watchdog and by the supervisor (``rt`` only)
FAULT_STALL, FAULT_DIED = 4, 5
#: a joint beyond its URDF position limit (robot.on_joint_limit)
FAULT_LIMIT = 6
FAULT_TEXT = {
    FAULT_NONFINITE: "non-finite state (NaN or inf)",
    FAULT_RATE: "joint rate beyond the bound simulation.max_joint_rate_rad_s",
    FAULT_PLANNER: "the planner failed",
    FAULT_LIMIT: "a joint beyond its URDF position limit",
    FAULT_STALL: "stalled",
    FAULT_DIED: "the task process died",
}


def fault_detail(fault: int, bus: Bus, robot: SpaceRobot, scenario: Scenario) -> str:
    """The fault's text with what failed, read from the bus: the joint and its rate for a
    rate fault, the joint and its angle for a limit fault."""
    text = FAULT_TEXT.get(fault, "fault")
    n = robot.n
    names = robot.joint_names
    x = np.asarray(bus.x)
    if fault == FAULT_RATE:
        dq = x[13 + n : 13 + 2 * n]
        j = int(np.argmax(np.abs(dq)))
        return (f"joint {j + 1} '{names[j]}' rate {abs(float(dq[j])):.4g} rad/s beyond the "
                f"bound simulation.max_joint_rate_rad_s = "
                f"{scenario.simulation.max_joint_rate_rad_s:g}")
    if fault == FAULT_LIMIT:
        from spacearm.runners.kinematic import limit_policy
        from spacearm.runners.watch import position_tolerance

        stop = scenario.robot.on_joint_limit == "stop"
        tol = position_tolerance(scenario.robot.on_joint_limit)
        what = robot.limit_violation(x[7 : 7 + n], tol)
        if not what:
            what = "command: " + robot.limit_violation(np.asarray(bus.q_ref), tol)
        return f"joint limit: {what} ({limit_policy(stop)})"
    return text
TASK_NAMES = PROC_NAMES[1:]  # ("dynamics", "central", "joint")


def fault_reason(bus: Bus, stall_misses: int | None = None, robot: SpaceRobot | None = None,
                 scenario: Scenario | None = None) -> str:
    """The one-line reason of the fault recorded in the bus's control block ("" if none):
    the simulated time, the task and what happened (the same text everywhere: the run log's
    sidecar, the statistics, the monitor's status and its recording); with the robot and
    the scenario, a rate or joint-limit fault names the joint (:func:`fault_detail`)."""
    from spacearm.telemetry.bus import FAULT, FAULT_TASK

    code = int(bus.control[FAULT])
    if not code:
        return ""
    idx = int(bus.control[FAULT_TASK])
    task = PROC_NAMES[idx] if 0 <= idx < len(PROC_NAMES) else "?"
    what = FAULT_TEXT.get(code, f"fault {code}")
    if robot is not None and scenario is not None and code in (FAULT_RATE, FAULT_LIMIT):
        what = fault_detail(code, bus, robot, scenario)
    if code == FAULT_STALL and stall_misses:
        what += f" ({stall_misses} consecutive deadlines missed)"
    return f"t={bus.dyn_t[0]:.3f} s: {task} task: {what}"


class Timing:
    """The rates of a dynamic run, from the scenario (SI)."""

    def __init__(self, scenario: Scenario) -> None:
        self.servo_dt = 1.0 / scenario.servo.rate_hz
        self.dyn_dt = scenario.simulation.dynamics_dt_s
        self.control_dt = scenario.planner.dt_s
        self.substeps = _ratio(self.servo_dt, self.dyn_dt, "servo period", "dynamics step")
        self.cycle_ticks = _ratio(self.control_dt, self.servo_dt, "control cycle",
                                  "servo period")
        self.total_s = scenario.task.total_s
        self.ticks = int(round(self.total_s / self.servo_dt))


def _ratio(a: float, b: float, what_a: str, what_b: str) -> int:
    k = a / b
    r = int(round(k))
    if r < 1 or abs(k - r) > 1e-9 * max(1.0, k):
        from spacearm.errors import InputError

        raise InputError(f"the {what_a} ({a:g} s) must be a whole multiple of the {what_b} "
                         f"({b:g} s)")
    return r


def default_params(scenario: Scenario) -> dict[str, float]:
    p, task = scenario.planner, scenario.task
    rpy = task.base_attitude_target_rad
    disp = task.ee_displacement_m
    return {"sigma0": p.sigma0, "nu": p.nu, "k_ee": p.k_ee, "k_att": p.k_att,
            "lambda_b": p.lambda_b, "lambda_x": p.lambda_x, "servo_kp_scale": 1.0,
            "servo_kd_scale": 1.0,
            "target_roll_deg": math.degrees(rpy[0]), "target_pitch_deg": math.degrees(rpy[1]),
            "target_yaw_deg": math.degrees(rpy[2]), "target_ee_x_mm": 1000.0 * disp[0],
            "target_ee_y_mm": 1000.0 * disp[1], "target_ee_z_mm": 1000.0 * disp[2]}


def targets_of(params: dict[str, float]) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The targets among the tunables: (end-effector displacement from its start, world, m;
    base attitude ZYX, rad)."""
    disp = tuple(params[f"target_ee_{c}_mm"] / 1000.0 for c in "xyz")
    rpy = tuple(math.radians(params[f"target_{a}_deg"]) for a in ("roll", "pitch", "yaw"))
    return disp, rpy


def attitude_filter(scenario: Scenario):
    """The central task's attitude estimate (:mod:`spacearm.control.estimator`): the time
    constant ``planner.attitude_filter_s``, or derived from ``[plant]``'s sensor noise."""
    from spacearm.control.estimator import AttitudeFilter, filter_time_constant

    p, pl = scenario.planner, scenario.plant
    tau = p.attitude_filter_s
    if tau is None:
        tau = filter_time_constant(pl.attitude_noise_rad, pl.rate_noise_rad_s, p.dt_s,
                                   scenario.task.total_s)
    return AttitudeFilter(tau, p.dt_s)


def joint_filter(scenario: Scenario):
    """The central task's joint-angle estimate (:class:`~spacearm.control.estimator.
    JointFilter`): ``planner.joint_filter_s``, or derived from ``[plant]``'s encoder noise
    (the joint rates are measured exactly: the whole run)."""
    from spacearm.control.estimator import JointFilter, filter_time_constant

    p, pl = scenario.planner, scenario.plant
    tau = p.joint_filter_s
    if tau is None:
        tau = filter_time_constant(pl.joint_noise_rad, 0.0, p.dt_s, scenario.task.total_s)
    return JointFilter(tau, p.dt_s)


def make_replanner(ctrl, scenario: Scenario):
    """The re-planner of a dynamic run of the global planner (None for the other planners):
    periodic with ``planner.replan_period_s``, and on a new target
    (:mod:`spacearm.planners.optimal.replan`). ``ctrl`` is reset (its momentum known)."""
    if scenario.planner.algorithm != "optimal" or getattr(ctrl.planner, "problem", None) is None:
        return None
    from spacearm.planners.optimal.replan import Replanner, ReplanPolicy
    from spacearm.runners.plan import optimal_options

    p, task = scenario.planner, scenario.task
    pr = ctrl.planner.problem
    policy = ReplanPolicy.of(p.replan_period_s, p.dt_s, ctrl.robot.n, p.replan_iterations)
    from spacearm.maths.attitude import quat_from_euler_zyx

    return Replanner(ctrl.planner, policy, dt_s=p.dt_s,
                     rate_limit=scenario.robot.joint_rate_limit_rad_s,
                     options=optimal_options(scenario), ee_target_m=pr.p_target,
                     attitude_target_wxyz=quat_from_euler_zyx(*task.base_attitude_target_rad),
                     reactionless=task.reactionless, momentum=(ctrl.P0, ctrl.L0))


def plant_of(robot: SpaceRobot, scenario: Scenario) -> PlantModel:
    """The robot a dynamic run of ``scenario`` simulates (``[plant]``; the model itself when
    the table is absent), built the same way in every process."""
    return build_plant(robot, scenario.plant)


class DynamicsTask:
    """Forward dynamics of the plant (``[plant]``: the simulated robot, its sensors and
    actuators; :mod:`spacearm.plant.perturbation`): owns the plant state ``(q_pin, v_pin,
    t)``; publishes the true state ``x`` and the measured one ``x_meas``."""

    name = "dynamics"

    def __init__(self, robot: SpaceRobot, scenario: Scenario,
                 plant: PlantModel | None = None) -> None:
        self.timing = Timing(scenario)
        self.n = robot.n
        self.plant = plant if plant is not None else plant_of(robot, scenario)
        self.sensors = Sensors(scenario.plant, robot.n)
        # the C++ step when spacearm.native._pinfast is built (rt and offline alike), else Python
        self.dyn = make_dynamics(self.plant.robot, dt=self.timing.dyn_dt)
        sim = scenario.simulation
        F = np.array([*sim.base_force_N, *sim.base_torque_Nm], dtype=float)
        self.F_b = F if np.any(F != 0.0) else None
        self.max_rate = sim.max_joint_rate_rad_s
        self.max_rate2 = self.max_rate**2
        self.state = State(robot.n)
        self.tick = 0

    def start(self, bus: Bus, state0: State) -> None:
        self.dyn.set_state(state0, t=0.0)
        self.tick = 0
        self._publish(bus)

    def step(self, bus: Bus) -> int:
        """Advance one servo tick; returns a fault code (0 = none)."""
        tau = self.sensors.torque(bus.tau)  # the command, plus the actuators' noise
        for _ in range(self.timing.substeps):
            self.dyn.advance(tau, self.F_b)
        self.tick += 1
        return self._publish(bus)

    def _publish(self, bus: Bus) -> int:
        if self.dyn.uses_native:  # C++: the conversion and checks that Engine.run_ticks applies
            fault = self.dyn.publish(bus.x, self.max_rate2, self.max_rate)
            bus.dyn_t[0] = self.tick * self.timing.servo_dt
            bus.dyn_tick[0] = self.tick
            self.sensors.measure(bus.x, bus.x_meas, self.tick % self.timing.cycle_ticks == 0)
            return fault
        x = self.dyn.get_state(self.state).x
        bus.x[:] = x
        self.sensors.measure(x, bus.x_meas, self.tick % self.timing.cycle_ticks == 0)
        bus.dyn_t[0] = self.tick * self.timing.servo_dt
        bus.dyn_tick[0] = self.tick
        if not math.isfinite(float(x @ x)):
            return FAULT_NONFINITE
        dq = self.state.dq
        if float(dq @ dq) > self.max_rate2 and float(np.max(np.abs(dq))) > self.max_rate:
            return FAULT_RATE
        return FAULT_NONE


class CentralTask:
    """Central controller: planning (references, feedback, planner, rate limit) and computed
    torque, on every ``cycle_ticks``-th tick."""

    name = "central"

    def __init__(self, robot: SpaceRobot, scenario: Scenario) -> None:
        from spacearm.runners.plan import build_controller, timed

        scenario = timed(scenario, robot)  # the solved duration (objective "time")
        self.timing = Timing(scenario)
        self.scenario = scenario
        self.robot = robot
        n = robot.n
        self.ctrl = build_controller(scenario, robot)
        self.att_filter = attitude_filter(scenario)
        self.joint_filter = joint_filter(scenario)
        sim = scenario.simulation
        self.ct = ComputedTorque(robot, kp=np.array(sim.kp), kd=np.array(sim.kd), use_native=None)
        self.state = State(n)
        self.q_ref = np.zeros(n)
        self.dq_ref = np.zeros(n)
        self.dq_prev = np.zeros(n)
        self.ddq_ref = np.zeros(n)
        self._tmp = np.zeros(n)
        self.cycle = 0
        self.params_seq = 0.0
        self.params = default_params(scenario)
        self.row = np.zeros(_C.stop - _C.start)
        self.tau_ff = np.zeros(n)
        #: the global planner's re-plans (set by :meth:`start`; None for the others)
        self.replanner = None
        self._target_request = False
        #: the tick of the last successful plan: ``ctrl.ws`` then holds the momentum
        #: quantities at that tick's state (offline, the joint task's row reuses them)
        self.ws_tick = -1
        from spacearm.runners.watch import position_tolerance

        self.stop_at_limit = scenario.robot.on_joint_limit == "stop"
        tol = position_tolerance("stop" if self.stop_at_limit else "hold")
        lo = np.array(robot.lower_limits, dtype=float)
        hi = np.array(robot.upper_limits, dtype=float)
        self._check_limits = bool(np.any((lo > -1e9) | (hi < 1e9)))
        self._lo_tol, self._hi_tol = lo - tol, hi + tol
        #: the C++ twin of :meth:`step` on the bus of :meth:`start` (None: Python)
        self._native: tasks_native.NativeCentral | None = None
        #: bind the C++ twin at :meth:`start` (False: the Python reference only)
        self.use_native = tasks_native.AVAILABLE

    def _beyond_limits(self, q: np.ndarray) -> bool:
        return bool(np.any(q < self._lo_tol) or np.any(q > self._hi_tol))

    def start(self, bus: Bus) -> None:
        self.state.x[:] = bus.x
        self.ctrl.reset(self.state)
        self.q_ref[:] = self.state.q
        self.cycle = 0
        self.params_seq = float(bus.params_seq[0])
        self.replanner = make_replanner(self.ctrl, self.scenario)
        self._target_request = False
        self.att_filter.reset(self.state.base_quat_wxyz, self.state.base_omega_world)
        self.joint_filter.reset(self.state.q, self.state.dq)
        self.ws_tick = -1
        self._native = tasks_native.bind_central(self, bus) if self.use_native else None

    def sync(self) -> None:
        """Bring the Python attributes up to date with the C++ twin (after native ticks)."""
        if self._native is not None:
            self._native.pull()

    def _apply_params(self, bus: Bus) -> None:
        from dataclasses import replace

        from spacearm.control.central import ControlGains

        new = bus.get_params()
        p = self.ctrl.params
        params = replace(p, sigma0=new["sigma0"], sigma0_J=new["sigma0"], nu=new["nu"],
                         lambda_b=new["lambda_b"], lambda_x=new["lambda_x"])
        self.ctrl.set_params(params, ControlGains(k_ee=new["k_ee"], k_att=new["k_att"]))
        rp = self.replanner
        if rp is not None and targets_of(new) != targets_of(self.params):
            # a new target (through the monitor): re-plan to it from this cycle
            disp, rpy = targets_of(new)
            rp.set_target(rp.segment_start + np.array(disp), rpy)
            self._target_request = True
        self.params = new

    def step(self, bus: Bus, tick: int) -> int:
        """On a control-cycle tick, plan and publish the joint command; returns a fault.
        In C++ when the twin is bound (:mod:`.tasks_native`), else :meth:`step_reference`."""
        nat = self._native
        if nat is None:
            return self.step_reference(bus, tick)
        if bus.back_pressure:  # the twin pushes its row without waiting for the logger
            bus.wait_for_room()
        code = nat.step(tick)
        if code != tasks_native.BAIL:
            return code
        nat.pull()  # the twin left this tick to Python: run it, then hand the state back
        code = self.step_reference(bus, tick)
        if self.ctrl.planner is not nat._keep[1] or self.params_seq != nat.scalars[2]:
            self._native = tasks_native.bind_central(self, bus)  # new planner or gains
        else:
            nat.push()
        return code

    def step_reference(self, bus: Bus, tick: int) -> int:
        """:meth:`step` in Python (the reference of the C++ twin)."""
        if tick % self.timing.cycle_ticks:
            return FAULT_NONE
        if bus.params_seq[0] != self.params_seq:
            self.params_seq = float(bus.params_seq[0])
            self._apply_params(bus)
        t = tick * self.timing.servo_dt
        s = self.state
        s.x[:] = bus.x_meas  # what the sensors measure (the true state for perfect ones)
        if self.att_filter.active:  # the gyro and the star tracker fused
            s.x[3:7] = self.att_filter.update(s.base_quat_wxyz, s.base_omega_world)
        if self.joint_filter.active:  # the encoders and the joint rates fused
            s.q[:] = self.joint_filter.update(s.q, s.dq)
        ctrl = self.ctrl
        tm = self.timing
        rp = self.replanner
        if rp is not None:  # a re-plan whose time has come: its path from this cycle on
            done = rp.take(t)
            ctrl.replan_event = 0.0 if done is None else float(done.code)
            if done is not None and done.trajectory is not None:
                ctrl.follow_planner_paths()
        if self.cycle > 0:  # q_ref += dq_ref dt (the rates of the last cycle)
            np.multiply(self.dq_ref, tm.control_dt, out=self._tmp)
            self.q_ref += self._tmp
        n = self.robot.n
        q_true = bus.x[7 : 7 + n]  # a limit is the plant's joint beyond it, not a noisy reading
        if self._check_limits and (self._beyond_limits(q_true)
                                   or self._beyond_limits(self.q_ref)):
            bus.q_ref[:] = self.q_ref
            return FAULT_LIMIT
        try:  # holding a joint at its limit: from the command q_ref, which the servo tracks
            dq = ctrl.step(t, s, q_limit=self.q_ref)
        except (np.linalg.LinAlgError, FloatingPointError):
            return FAULT_PLANNER
        self.ws_tick = tick
        if self.cycle > 0:  # ddq_ref = (dq - dq_ref) / dt
            np.subtract(dq, self.dq_ref, out=self.ddq_ref)
            self.ddq_ref /= tm.control_dt
        self.dq_ref[:] = dq
        ok = self.ct.torque_into(s, self.q_ref, self.dq_ref, self.ddq_ref, self.tau_ff)
        bus.q_ref[:] = self.q_ref
        bus.dq_ref[:] = self.dq_ref
        bus.tau_ff[:] = self.tau_ff
        self._fill_row(ctrl)
        bus.central_row[:] = self.row
        bus.t_cycle[0] = t
        if rp is not None and rp.pending is None and (
                rp.due(self.cycle) or (self._target_request and rp.room(t))):
            # solved now (deterministic, in iterations), followed from t + the latency on
            self._target_request = False
            rp.request(t, s.base_quat_wxyz, ctrl.ws.r_com_world, self.q_ref)
        self.cycle += 1
        bus.cycle[0] = self.cycle
        return FAULT_NONE if ok else FAULT_NONFINITE

    def _fill_row(self, ctrl) -> None:
        """The central block of a log row (the schema's ``central`` group)."""
        r = self.row
        r[_HEAD] = ctrl.head  # cmd_v, cmd_w, rate_scale, ee_ref, base_ref_q
        ctrl.write_result(r, _CR)


class JointTask:
    """Joint controller (servo at the tick rate) and the log-row assembler."""

    name = "joint"

    def __init__(self, robot: SpaceRobot, scenario: Scenario, log_every_step: bool = False,
                 defer_log: bool = False, plant: PlantModel | None = None) -> None:
        self.timing = Timing(scenario)
        #: leave the log-only columns (ee position, momentum) to the logger (:class:`RowCompleter`)
        self.defer_log = defer_log
        sv = scenario.servo
        self.kp0 = np.array(sv.kp, dtype=float)
        self.kd0 = np.array(sv.kd, dtype=float)
        self.servo = JointServo(robot.n, kp=self.kp0, kd=self.kd0,
                                torque_limit=np.array(sv.torque_limit_Nm, dtype=float),
                                lag_s=sv.lag_s, dt=self.timing.servo_dt)
        self.n = robot.n
        # the log's momentum is the plant's (its true, conserved momentum), the end-effector
        # point the same in both (the plant's geometry is the model's)
        self.plant = plant if plant is not None else plant_of(robot, scenario)
        self.ws = self.plant.robot.workspace()
        self.M = self.plant.robot.total_mass
        self.state = State(robot.n)  # the true state (the log row's)
        self.meas = State(robot.n)  # the measured one (the servo's)
        self._q = self.meas.q  # views of the measured state
        self._dq = self.meas.dq
        self.q_cmd = np.zeros(robot.n)
        self.layout = schema.layout(robot.n)
        self.row = np.zeros(self.layout.width)
        self.log_every_step = log_every_step
        self.params_seq = 0.0
        #: offline only (set by the task set): the central task whose workspace, computed at
        #: the same state on its planning ticks, the row then reuses
        self.shared: CentralTask | None = None
        n = robot.n
        x = self.state.x
        # row[1:14 + 2n] = [p, quat, base v, w, q, dq] of the State vector
        self._row_take = np.r_[0:7, 7 + n : 13 + n, 7 : 7 + n, 13 + n : 13 + 2 * n]
        self._v_b = x[7 + n : 10 + n]  # the true state's (the log's momentum)
        self._w_b = x[10 + n : 13 + n]
        self._dq_b = x[13 + n : 13 + 2 * n]
        self._m3 = np.zeros(3)
        self._mom_args: dict[int, tuple] = {}
        #: the C++ twin of :meth:`step` on the bus of :meth:`start` (None: Python)
        self._native: tasks_native.NativeJoint | None = None
        #: bind the C++ twin at :meth:`start` (False: the Python reference only)
        self.use_native = tasks_native.AVAILABLE

    def start(self, bus: Bus) -> None:
        self.servo.reset()
        self.params_seq = float(bus.params_seq[0])
        self._native = tasks_native.bind_joint(self, bus) if self.use_native else None

    def step(self, bus: Bus, tick: int) -> int:
        """One servo tick (and, on logging ticks, the log row); returns a fault. In C++ when
        the twin is bound (:mod:`.tasks_native`), else :meth:`step_reference`."""
        nat = self._native
        if nat is None:
            return self.step_reference(bus, tick)
        if bus.back_pressure:  # the twin pushes its row without waiting for the logger
            bus.wait_for_room()
        code = nat.step(tick)
        if code != tasks_native.BAIL:
            return code
        nat.pull()
        kp, kd = self.servo.kp, self.servo.kd
        code = self.step_reference(bus, tick)
        if self.servo.kp is not kp or self.servo.kd is not kd:  # new gains: new arrays
            self._native = tasks_native.bind_joint(self, bus)
        else:
            nat.push()
        return code

    def step_reference(self, bus: Bus, tick: int) -> int:
        """:meth:`step` in Python (the reference of the C++ twin)."""
        if bus.params_seq[0] != self.params_seq:
            self.params_seq = float(bus.params_seq[0])
            p = bus.get_params()
            self.servo.kp = self.kp0 * p["servo_kp_scale"]
            self.servo.kd = self.kd0 * p["servo_kd_scale"]
        s = self.state
        s.x[:] = bus.x
        self.meas.x[:] = bus.x_meas
        t = tick * self.timing.servo_dt
        sv = self.servo
        if servo_tick is not None:  # the C++ servo that the fused offline loop runs
            servo_tick(sv.tau, self._q, self._dq, self.q_cmd, bus.q_ref, bus.dq_ref,
                       bus.tau_ff, sv.kp, sv.kd, sv.torque_limit, sv.alpha, t,
                       bus.t_cycle[0])
            tau = sv.tau
        else:
            np.multiply(bus.dq_ref, t - bus.t_cycle[0], out=self.q_cmd)
            self.q_cmd += bus.q_ref
            tau = sv.step(self._q, self._dq, self.q_cmd, bus.dq_ref, bus.tau_ff)
        bus.tau[:] = tau
        bus.joint_tick[0] = tick
        if self.log_every_step or tick % self.timing.cycle_ticks == 0:
            bus.push_row(self.assemble_row(t, s, bus, tick))
        return FAULT_NONE if math.isfinite(float(tau @ tau)) else FAULT_NONFINITE

    def assemble_row(self, t: float, s: State, bus: Bus, tick: int | None = None
                     ) -> np.ndarray:
        """One log row (``schema.columns(n)``) for the state at ``t`` (of ``tick``); with
        ``defer_log`` without its log-only columns (:meth:`_log_only`, :class:`RowCompleter`)."""
        r = self.row
        L = self.layout
        r[L["t"]] = t
        s.x.take(self._row_take, out=r[1 : L["dq"].stop])  # base pose, twist, q, dq
        r[L.central] = bus.central_row  # what the central task computed on the cycle
        if not self.defer_log:
            sh = self.shared
            if sh is not None and tick is not None and sh.ws_tick == tick:
                ws = sh.ctrl.ws  # computed at this very state by this tick's plan
            else:
                ws = self.ws
                ws.compute(s)
            self._log_only(ws)
        r[L["q_ref"]] = self.q_cmd  # the planned joint path at t (what the servo tracks)
        r[L["dq_ref"]] = bus.dq_ref
        r[L["tau"]] = bus.tau
        return r

    def _log_only(self, ws) -> None:
        """The columns nothing in the control chain reads: the end-effector position and the
        total momentum, from ``ws`` computed at the row's state."""
        r, L = self.row, self.layout
        r[L["ee"]] = ws.p_ee_world
        P, Lm = r[L["mom_P"]], r[L["mom_L"]]
        if _sa_momentum_PL is not None:  # in one kernel call, arguments bound once per workspace
            args = self._mom_args.get(id(ws))
            if args is None or args[0] is not ws.I_M:
                args = self._bind_momentum(ws, r[L.group("momentum")])
            _sa_momentum_PL(*args[1])
        else:
            ws.momentum_into(self._v_b, self._w_b, self._dq_b, P, Lm, self._m3)

    def _bind_momentum(self, ws, out: np.ndarray) -> tuple:
        """The ``sa_momentum_PL`` arguments for ``ws`` (its arrays, the measured state's
        views, the row's momentum columns ``out``), kept for the next rows."""
        P = kernels.ptr
        arrays = (ws.A_vw, ws.J_Tw, ws.I_S, ws.I_M, self._v_b, self._w_b, self._dq_b, out)
        for a in arrays:
            assert a.dtype == np.float64 and a.flags.c_contiguous
        entry = (ws.I_M, (ctypes.c_int(self.n), ctypes.c_double(self.M),
                          *(P(a) for a in arrays[:7]), P(out), P(out[3:])),
                 ws, arrays)  # keep ws and the arrays alive with their pointers
        self._mom_args[id(ws)] = entry
        return entry


class RowCompleter:
    """Fills the log-only columns of rows a :class:`JointTask` pushed with ``defer_log``, in
    the logger's process (the rt supervisor, the monitor): the same code on the same state as
    the joint task would run, so the rows are bit for bit those of an offline run."""

    def __init__(self, robot: SpaceRobot, scenario: Scenario) -> None:
        self._jt = JointTask(robot, scenario)
        L = self._jt.layout
        self._state = slice(1, L["dq"].stop)  # base pose, twist, q, dq: the State vector
        self._cols = (L["ee"], L["mom_P"], L["mom_L"])
        self._take = self._jt._row_take

    def fill(self, rows: np.ndarray) -> np.ndarray:
        """Complete ``rows`` (k x log width) in place; returns them."""
        jt = self._jt
        x, row = jt.state.x, jt.row
        for r in rows:
            x[self._take] = r[self._state]
            jt.ws.compute(jt.state)
            row[:] = r
            jt._log_only(jt.ws)
            for c in self._cols:
                r[c] = row[c]
        return rows


__all__ = ["DynamicsTask", "CentralTask", "JointTask", "PARAM_NAMES", "Timing", "TASK_NAMES",
           "FAULT_TEXT", "RowCompleter", "fault_reason", "fault_detail"]
