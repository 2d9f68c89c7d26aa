"""The verdict of a run: ``met``, ``missed`` or ``failed`` (or ``interrupted``), one way for
every runner (``plan``, ``simulate``, ``simulate --dynamic``, ``rt``, the sweeps and
``reproduce``) - docs/cli.md, "Outcomes".

A runner collects :class:`RunFacts` (how the run ended, the final distance from the targets,
the watchers of :mod:`spacearm.runners.watch` over its logged rows, the planner's note, stalls,
lost rows, output errors) and :func:`decide` applies the checks below, always in this order:

1. interrupted by a signal -> ``interrupted`` (exit 130 / 143);
2. stopped before its end (a fault: blow-up, non-finite state, singularity the planner could
   not pass, joint limit with ``on_joint_limit = "stop"``, a task process lost, a stall with
   ``on_stall = "stop"``), an output not written completely, log rows lost, any stall (also
   with ``on_stall = "continue"``), a logged joint rate beyond its URDF velocity limit or an
   angle beyond its position limit (:mod:`.watch`'s tolerances), a chattering servo ->
   ``failed`` (exit 1), every such reason named;
   a logged row with two bodies in contact (:class:`~spacearm.runners.watch.ClearanceWatch`:
   a pair of the robot's links, or a link and an obstacle, at a signed distance <= 0) ->
   ``failed``, naming the pair and the time;
3. ran to the end: the final base attitude and end-effector position against their targets
   (the task's acceptance, ``task.attitude_tolerance_deg`` and ``task.ee_tolerance_mm``), and
   the clearances against ``planner.collision_margin_mm``: a target outside or a pair closer
   than its margin -> ``missed`` (exit 3), the reason says which target or pair and by how
   much; else ``met`` (exit 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from spacearm.config.scenario import Scenario
from spacearm.model.robot import SpaceRobot, State

__all__ = [
    "EXIT_STATUS",
    "OUTCOMES",
    "Acceptance",
    "Outcome",
    "RunFacts",
    "decide",
    "exit_status",
    "target_errors",
]

#: the outcomes of a run, and ``interrupted``
OUTCOMES = ("met", "missed", "failed", "interrupted")
#: the command's exit status per outcome (``interrupted``: 130, or 143 for SIGTERM)
EXIT_STATUS = {"met": 0, "failed": 1, "missed": 3, "interrupted": 130}


def exit_status(status: str, reason: str = "") -> int:
    """The exit status of a run that ended with ``status`` (docs/cli.md)."""
    if status == "interrupted":
        return 143 if "SIGTERM" in reason else 130
    return EXIT_STATUS.get(status, 1)


@dataclass(frozen=True)
class Acceptance:
    """What "met" means: the final base attitude within ``attitude_rad`` of its target (the
    geodesic angle) and the end-effector within ``ee_m`` of its target (world)."""

    attitude_rad: float
    ee_m: float

    @classmethod
    def of(cls, scenario: Scenario) -> Acceptance:
        return cls(scenario.task.attitude_tolerance_rad, scenario.task.ee_tolerance_m)

    @property
    def attitude_deg(self) -> float:
        return math.degrees(self.attitude_rad)

    @property
    def ee_mm(self) -> float:
        return self.ee_m * 1e3

    def to_dict(self) -> dict[str, float]:
        return {"attitude_tolerance_deg": self.attitude_deg, "ee_tolerance_mm": self.ee_mm}


def target_errors(robot: SpaceRobot, scenario: Scenario, state: State, ws) -> dict[str, float]:
    """Distance of ``state`` from the task's targets: the base attitude target (deg, the
    geodesic angle) and the end-effector target (mm, world); the run started at rest at
    ``robot.state()`` (base at the origin, attitude 0)."""
    from spacearm.maths.attitude import attitude_error, quat_from_euler_zyx

    s0 = robot.state()
    ws.compute(s0)
    p_target = ws.p_ee_world + np.array(scenario.task.ee_displacement_m)
    q_target = quat_from_euler_zyx(*scenario.task.base_attitude_target_rad)
    ws.compute(state)
    _, ang = attitude_error(q_target, state.base_quat_wxyz)
    out: dict[str, Any] = {
        "target_attitude_error_deg": math.degrees(float(ang)),
        "target_ee_error_mm": float(np.linalg.norm(ws.p_ee_world - p_target)) * 1e3}
    if len(robot.ee_links) > 1:  # every end-effector's (the first's is target_ee_error_mm)
        start, end = ee_points_world(robot, s0), ee_points_world(robot, state)
        disp = np.array(scenario.task.displacements_m, dtype=float)
        out["target_ee_errors_mm"] = {
            link: float(np.linalg.norm(end[i] - start[i] - disp[i])) * 1e3
            for i, link in enumerate(robot.ee_links)}
    return out


def ee_points_world(robot: SpaceRobot, state: State) -> np.ndarray:
    """Every end-effector point of ``robot`` (``robot.ee_links``, in order; k x 3, world, m)
    at ``state``'s pose (Pinocchio's forward kinematics)."""
    import pinocchio as pin

    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.pin_q(state))
    return np.array([data.oMf[f].translation for f in robot.ee_frame_ids])


@dataclass
class RunFacts:
    """What a run ended with, as the verdict needs it.

    ``stop``: why the run stopped before its end (``""``: it ran to the end); ``interrupted``:
    the signal's text; ``t_end_s`` / ``t_task_s``: the simulated time of its last state and
    the end of the task (motion + hold); ``targets``: :func:`target_errors` of the last state
    (None: no state); then the other reasons that fail a run, each a list of lines:
    ``outputs`` (not written completely), ``lost`` (log rows), ``stalls``, ``limits``
    (:class:`~spacearm.runners.watch.LimitWatch`), ``servo`` (an unstable or chattering
    servo); ``notes``: what the result line adds without changing the verdict (the global
    planner's unmet solve tolerances)."""

    stop: str = ""
    interrupted: str = ""
    t_end_s: float = 0.0
    t_task_s: float = 0.0
    targets: dict[str, Any] | None = None
    outputs: list[str] = field(default_factory=list)
    lost: list[str] = field(default_factory=list)
    stalls: list[str] = field(default_factory=list)
    limits: list[str] = field(default_factory=list)
    servo: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    #: pairs that came closer than their collision margin (without contact): not ``met``
    clearance: list[str] = field(default_factory=list)

    @property
    def failures(self) -> list[str]:
        """Every reason that fails the run, in the order of the checks (module doc)."""
        return [f for f in ([self.stop] + self.outputs + self.lost + self.stalls
                            + self.limits + self.servo) if f]


@dataclass(frozen=True)
class Outcome:
    status: str
    reason: str
    acceptance: Acceptance
    notes: tuple[str, ...] = ()

    @property
    def exit_status(self) -> int:
        return exit_status(self.status, self.reason)

    def to_dict(self) -> dict[str, Any]:
        return {"status": self.status, "reason": self.reason, **self.acceptance.to_dict(),
                "notes": list(self.notes)}


def decide(facts: RunFacts, acceptance: Acceptance) -> Outcome:
    """The verdict of a run from its facts, by the checks of the module doc in their order."""
    notes = tuple(facts.notes)
    if facts.interrupted:
        return Outcome("interrupted", facts.interrupted, acceptance, notes)
    failures = facts.failures
    if failures:
        return Outcome("failed", "; ".join(dict.fromkeys(failures)), acceptance, notes)
    tg = facts.targets
    if tg is None:
        return Outcome("failed", "the run logged no state", acceptance, notes)
    missed = []
    att, ee = tg["target_attitude_error_deg"], tg["target_ee_error_mm"]
    if not att <= acceptance.attitude_deg:
        missed.append(f"base attitude {att:.4g} deg from its target (tolerance "
                      f"{acceptance.attitude_deg:g} deg)")
    hands = tg.get("target_ee_errors_mm")
    if hands:  # several end-effectors: each judged, by name
        for link, e in hands.items():
            if not e <= acceptance.ee_mm:
                missed.append(f"end-effector '{link}' {e:.4g} mm from its target (tolerance "
                              f"{acceptance.ee_mm:g} mm)")
    elif not ee <= acceptance.ee_mm:
        missed.append(f"end-effector {ee:.4g} mm from its target (tolerance "
                      f"{acceptance.ee_mm:g} mm)")
    target_missed = bool(missed)
    missed += facts.clearance
    if target_missed:
        short = facts.t_end_s < facts.t_task_s - 1e-9
        if short:
            missed.append(f"the run ended at t={facts.t_end_s:.3f} s, before the task's end at "
                          f"{facts.t_task_s:g} s")
    if missed:
        return Outcome("missed", "; ".join(missed), acceptance, notes)
    return Outcome("met", "", acceptance, notes)


def result_line(name: str, mode: str, algorithm: str, outcome: Outcome,
                summary: dict[str, Any], tail: str = "") -> str:
    """The one line a run prints: the outcome first, then the final errors from the targets,
    then the tracking errors from the references (the optimised path for the global
    planner), the peaks and ``tail``."""
    s = summary
    acc = outcome.acceptance
    head = f"{name}: {outcome.status}"
    if outcome.reason:
        head += f": {outcome.reason}"
    refs = "from the plan's path" if algorithm == "optimal" else "from the references"
    hands = s.get("target_ee_errors_mm")
    ee = (f"end-effector {s.get('target_ee_error_mm', math.nan):.3f} mm" if not hands else
          "end-effectors " + ", ".join(f"'{k}' {v:.3f} mm" for k, v in hands.items()))
    line = (f"{head}; {mode}{algorithm}; from the targets: attitude "
            f"{s.get('target_attitude_error_deg', math.nan):.4f} deg (tolerance "
            f"{acc.attitude_deg:g}), {ee} "
            f"(tolerance {acc.ee_mm:g}); {refs}: attitude "
            f"{s['final_attitude_error_deg']:.4f} deg (max {s['max_attitude_error_deg']:.4f}), "
            f"end-effector {s['final_ee_error_mm']:.3f} mm (max {s['max_ee_error_mm']:.3f}); "
            f"peak joint rate {s['peak_joint_rate_rad_s']:.3f} rad/s{tail}")
    for note in outcome.notes:
        line += f"; note: {note}"
    return line
