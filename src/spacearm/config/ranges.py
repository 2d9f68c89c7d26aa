"""The physical range of every number a scenario (or the rt command line) can give.

One table, :data:`RANGES`, is the source of both the check (:func:`check_value`, called by
the scenario parser for every number, element by element for vectors) and the table in
``docs/scenario.md`` (:func:`markdown_table`; a test keeps the two equal). A finite value
outside its range is refused with one line naming the key, the range and its unit: such a
value is a typo or a unit slip (1e300 mm, q0 in radians given as degrees...), never a run.
The bounds are generous on purpose: they stop absurd input, not unusual experiments.
"""

from __future__ import annotations

from spacearm.errors import InputError

__all__ = ["RANGES", "check_value", "markdown_table"]

#: ``"table.key": (min, max, unit, why)``; both bounds inclusive (strict positivity, where a
#: key needs it, is checked by the parser as before).
RANGES: dict[str, tuple[float, float, str, str]] = {
    "robot.ee_offset_m": (-100.0, 100.0, "m", "a point on the last link, within 100 m"),
    "robot.q0_deg": (-3600.0, 3600.0, "deg", "ten turns either way"),
    "robot.joint_rate_limit_rad_s": (0.0, 1e10, "rad/s", "1e10 is a URDF's 'unlimited'"),
    "robot.locked_joints": (-3600.0, 1e5, "deg or mm", "a lock angle or a finger stroke"),
    "task.duration_s": (1e-3, 1e6, "s", "1 ms to 11.6 days of motion"),
    "task.ramp_s": (0.0, 5e5, "s", "at most half the longest motion"),
    "task.hold_s": (0.0, 1e6, "s", "up to 11.6 days"),
    "task.ee_displacement_mm": (-1e5, 1e5, "mm", "100 m: beyond any arm's reach"),
    "task.base_attitude_deg": (-360.0, 360.0, "deg", "one turn about each axis"),
    "task.attitude_tolerance_deg": (0.0, 180.0, "deg", "acceptance: any geodesic angle"),
    "task.ee_tolerance_mm": (0.0, 1e5, "mm", "acceptance: 100 m, beyond any arm's reach"),
    "task.base_rate_deg_s": (-360.0, 360.0, "deg/s", "initial tumble: a turn a second"),
    "task.base_velocity_m_s": (-1000.0, 1000.0, "m/s", "initial drift: 1 km/s"),
    "planner.sigma0": (0.0, 1e3, "", "a singular-value bound of I_M (kg m^2) / J_M (m)"),
    "planner.sigma0_J": (0.0, 1e3, "", "as sigma0"),
    "planner.nu": (0.0, 1e4, "", "SVF shape factor"),
    "planner.damping": (0.0, 1e6, "", "damped least-squares factor"),
    "planner.lambda_max": (0.0, 1e6, "", "maximal damping"),
    "planner.epsilon": (0.0, 1e6, "", "damping region"),
    "planner.lambda_b": (0.0, 1e12, "", "EJ base-task weight"),
    "planner.lambda_x": (0.0, 1e12, "", "EJ end-effector weight"),
    "planner.rank_tol": (0.0, 1.0, "", "relative rank tolerance"),
    "planner.ctp_lambda_max": (0.0, 1e6, "", "CTP maximal damping"),
    "planner.ctp_epsilon": (0.0, 1e6, "", "CTP damping region"),
    "planner.k_ee": (0.0, 1e4, "1/s", "feedback gain; above 1/dt_s it is unstable anyway"),
    "planner.k_att": (0.0, 1e4, "1/s", "feedback gain; above 1/dt_s it is unstable anyway"),
    "planner.limit_avoidance": (0.0, 1e4, "1/s", "null-space pull towards mid-range"),
    "planner.collision_avoidance": (0.0, 1e4, "1/s", "null-space push apart of near pairs"),
    "planner.dt_s": (1e-6, 10.0, "s", "control cycle from 1 us to 10 s"),
    "planner.attitude_tolerance_deg": (0.0, 360.0, "deg", "optimal: final attitude tolerance"),
    "planner.ee_tolerance_mm": (0.0, 1e5, "mm", "optimal: final end-effector tolerance"),
    "planner.ee_path_tolerance_mm": (0.0, 1e5, "mm", "optimal: tube around the straight line"),
    "planner.drift_gain_1_s": (0.0, 1e4, "1/s", "optimal: drift feedback of dynamic runs"),
    "planner.shape_terms": (0.0, 12.0, "", "optimal: polynomial shape terms per joint"),
    "planner.max_iterations": (1.0, 1e5, "iterations", "optimal: SLSQP iterations per round"),
    "planner.max_rounds": (1.0, 100.0, "rounds", "optimal: grid-refinement rounds"),
    "planner.time_limit_s": (0.0, 1e6, "s", "optimal: wall-clock guard (0 = none)"),
    "planner.joint_limit_margin_deg": (0.0, 90.0, "deg", "optimal: kept inside the limits"),
    "planner.replan_period_s": (0.0, 1e6, "s", "optimal: re-solve period (0 = never)"),
    "planner.replan_iterations": (1.0, 1e5, "iterations", "optimal: a re-solve's budget"),
    "planner.attitude_filter_s": (0.0, 1e6, "s", "attitude estimate's time constant"),
    "planner.joint_filter_s": (0.0, 1e6, "s", "joint angles' estimate's time constant"),
    "planner.collision_margin_mm": (0.0, 10000.0, "mm", "clearance every run keeps; 10 m"),
    "simulation.dynamics_dt_s": (1e-7, 1.0, "s", "integration step from 0.1 us to 1 s"),
    "simulation.max_joint_rate_rad_s": (0.0, 1e6, "rad/s", "blow-up bound"),
    "simulation.kp": (0.0, 1e8, "1/s^2", "computed-torque stiffness"),
    "simulation.kd": (0.0, 1e5, "1/s", "computed-torque damping"),
    "simulation.base_force_N": (-1e6, 1e6, "N", "a constant force on the base"),
    "simulation.base_torque_Nm": (-1e6, 1e6, "N m", "a constant torque on the base"),
    "simulation.stall_misses": (1.0, 1e6, "deadlines", "rt watchdog"),
    "servo.rate_hz": (1.0, 1e6, "Hz", "servo rate from 1 Hz to 1 MHz"),
    "servo.kp": (0.0, 1e9, "N m/rad", "servo stiffness"),
    "servo.kd": (0.0, 1e8, "N m s/rad", "servo damping"),
    "servo.torque_limit_Nm": (0.0, 1e10, "N m", "1e10 is a URDF's 'unlimited'"),
    "servo.lag_s": (0.0, 10.0, "s", "actuator lag time constant"),
    "servo.bandwidth_rad_s": (0.0, 1e6, "rad/s", "design bandwidth of the derived gains"),
    "servo.damping_ratio": (0.0, 100.0, "", "damping ratio of the derived gains"),
    "plant.seed": (0.0, 1e15, "", "any whole number an IEEE double holds exactly"),
    "plant.base_inertia_scale": (0.01, 100.0, "", "a hundredth to a hundred times nominal"),
    "plant.arm_inertia_scale": (0.01, 100.0, "", "a hundredth to a hundred times nominal"),
    "plant.com_offset_mm": (0.0, 1e4, "mm", "a CoM moved up to 10 m"),
    "plant.attitude_noise_deg": (0.0, 10.0, "deg", "a star tracker: arc-seconds; 10 deg: none"),
    "plant.rate_noise_deg_s": (0.0, 10.0, "deg/s", "a gyro's noise, far beyond any real one"),
    "plant.joint_noise_deg": (0.0, 10.0, "deg", "an encoder's noise, far beyond any real one"),
    "plant.torque_noise_Nm": (0.0, 1e6, "N m", "the torque limits' range"),
    "plant.links.inertia_scale": (0.01, 100.0, "", "as the base and arm scales"),
    "plant.links.com_offset_mm": (-1e4, 1e4, "mm", "a CoM moved up to 10 m per axis"),
}


def _g(x: float) -> str:
    return f"{x:g}"


def check_value(where: str, x: float, key: str) -> float:
    """``x`` if ``key`` has no range or ``x`` lies in it; else InputError naming ``where``."""
    r = RANGES.get(key)
    if r is None:
        return x
    lo, hi, unit, _ = r
    if not (lo <= x <= hi):
        u = f" {unit}" if unit else ""
        raise InputError(f"{where}: {x:g} is outside the physical range "
                         f"[{_g(lo)}, {_g(hi)}]{u}")
    return x


def markdown_table() -> str:
    """The table of ``docs/scenario.md`` ("Physical ranges"), generated from :data:`RANGES`."""
    lines = ["| key | min | max | unit | why |", "|---|---|---|---|---|"]
    for key, (lo, hi, unit, why) in RANGES.items():
        lines.append(f"| `{key}` | {_g(lo)} | {_g(hi)} | {unit or '-'} | {why} |")
    return "\n".join(lines)
