"""Watchers over a run's log rows: the joint limits (:class:`LimitWatch`), the clearances
(:class:`ClearanceWatch`) and the joint servo (:class:`ServoWatch`). Every runner (kinematic,
offline dynamic, real time) feeds them the rows it logs, in order, so the verdict of
:mod:`spacearm.runners.outcome` is the same for the same rows whichever runner produced them
(``rt --lockstep`` and ``simulate --dynamic``).

The tolerances are part of the verdict's contract (docs/cli.md, "Outcomes"):

* :data:`VELOCITY_TOLERANCE`: a measured joint rate may exceed its URDF velocity limit by this
  fraction (the servo's tracking of a rate held at the limit), no more;
* :data:`POSITION_TOLERANCE_RAD`: a joint may pass its URDF position limit by this much
  (rounding: a path that ends exactly on a limit), no more; with
  ``robot.on_joint_limit = "hold"``, :data:`HOLD_TOLERANCE_RAD` (the held joint's overshoot);
* clearances (:class:`ClearanceWatch`): a pair of the collision model
  (:class:`~spacearm.model.collision.CollisionModel`) closer than its margin in a logged row
  keeps the run from ``met``; a pair in contact (signed distance <= 0) fails it.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from spacearm.inputs import text_default
from spacearm.model.collision import CollisionModel
from spacearm.model.robot import SpaceRobot
from spacearm.telemetry.schema import layout
from spacearm.telemetry.summary import row_batch

__all__ = [
    "CHATTER_FRACTION",
    "CHATTER_WINDOW_S",
    "ClearanceWatch",
    "HOLD_TOLERANCE_RAD",
    "NOISE_SIGMAS",
    "POSITION_TOLERANCE_RAD",
    "VELOCITY_TOLERANCE",
    "LimitWatch",
    "ServoWatch",
    "Violation",
    "clearance_watch",
    "collision_model",
]

#: a measured joint rate beyond ``(1 + VELOCITY_TOLERANCE)`` times its URDF velocity limit
#: breaks the limit: the planners' rate limiter holds the planned rates within the limit, and
#: the dynamic runs' servo overshoots a rate held there by its tracking error (measured: 2 %
#: and 7.5 % on Example 1 run five times faster, where the limiter engages from the first
#: cycles); a planner whose rates flip at a singularity goes far beyond (RNS on Example 3:
#: 36 %, on the xArm7's reactionless task: 145 %)
VELOCITY_TOLERANCE = 0.1
#: a joint beyond its URDF position limit by more than this (rad) breaks the limit: far above
#: rounding (a path ending exactly on its limit lands 1e-15 rad beyond), far below anything
#: mechanical (0.2 arcsec)
POSITION_TOLERANCE_RAD = 1e-6
#: a held joint (robot.on_joint_limit = "hold") may end this far beyond its limit (rad):
#: rounding in the kinematic simulation, the servo's tracking error in the dynamic one
HOLD_TOLERANCE_RAD = 1e-3
#: limits at or above this are unbounded (URDF convention of the loader: 1e10)
UNBOUNDED = 1e9
#: a joint whose servo torque turns back (the sign of its row-to-row change flips) in more than
#: this fraction of the rows, by more than :data:`CHATTER_STEP` of its limit, chatters: a
#: smooth torque turns back only at its extrema, a torque held over control cycles once per
#: cycle (1/10 of the rows at 1 kHz and 100 Hz), an unstable servo at nearly every row
CHATTER_FRACTION = 0.3
#: the span (s of the run's rows) over which the fraction is judged: any such span of rows
#: (a whole run shorter than it), so that a chattering episode within a longer run counts
CHATTER_WINDOW_S = 1.0
#: the smallest torque change (fraction of the joint's torque limit, at most 1e4 N m) counted
CHATTER_STEP = 1e-4
#: the smallest planned-rate change counted as a turn (fraction of the velocity limit, or of
#: 1 rad/s for an unlimited joint)
PLANNED_STEP = 1e-3
#: with noisy sensors (``[plant]``), a torque change no larger than this many standard
#: deviations of the change the noise explains through the servo, the estimates and the
#: feedback (:mod:`spacearm.runners.noise_floor`) is that noise's dither, not a turn of
#: chatter; an unstable servo's turns grow to its torque limit
NOISE_SIGMAS = 5.0


def position_tolerance(on_joint_limit: str) -> float:
    """The documented position tolerance of a policy (``"stop"`` or ``"hold"``)."""
    return HOLD_TOLERANCE_RAD if on_joint_limit == "hold" else POSITION_TOLERANCE_RAD


@dataclass(frozen=True)
class Violation:
    """The first row that broke a limit: simulated time (s), joint (0-based), value, limit."""

    kind: str  # "velocity" or "position"
    t_s: float
    joint: int
    name: str
    value: float
    limit: float

    def text(self) -> str:
        j = f"joint {self.joint + 1} '{self.name}'"
        if self.kind == "velocity":
            return (f"t={self.t_s:.3f} s: {j} rate {abs(self.value):.4g} rad/s beyond its URDF "
                    f"velocity limit {self.limit:.4g} rad/s (tolerance "
                    f"{100 * VELOCITY_TOLERANCE:g} %)")
        side = "lower" if self.value < self.limit else "upper"
        return (f"t={self.t_s:.3f} s: {j} at {self.value:.6g} rad beyond its {side} URDF limit "
                f"{self.limit:.6g} rad by {abs(self.value - self.limit):.3g} rad")

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "t_s": self.t_s, "joint": self.name,
                "value": self.value, "limit": self.limit}


class LimitWatch:
    """The logged joint rates against the robot's URDF velocity limits and the logged angles
    against its position limits (with the tolerances of the module doc)."""

    def __init__(self, robot: SpaceRobot, *, dynamic: bool,
                 on_joint_limit: str = text_default("robot.on_joint_limit"),
                 clearance: ClearanceWatch | None = None) -> None:
        n = robot.n
        #: the clearances, fed the same rows (None: not checked)
        self.clearance = clearance
        L = layout(n, dynamic=dynamic)
        self._t, self._q, self._dq = L["t"].start, L["q"], L["dq"]
        self.names = robot.joint_names
        v = np.asarray(robot.velocity_limits, dtype=float)
        self.vlim = np.where(v < UNBOUNDED, v, np.inf)
        lo, hi = np.asarray(robot.lower_limits, float), np.asarray(robot.upper_limits, float)
        self.lo = np.where(np.abs(lo) < UNBOUNDED, lo, -np.inf)
        self.hi = np.where(np.abs(hi) < UNBOUNDED, hi, np.inf)
        self.pos_tol = position_tolerance(on_joint_limit)
        self.peak_ratio = np.zeros(n)
        self.velocity_rows = 0
        self.velocity: Violation | None = None
        self.position: Violation | None = None

    def update(self, rows: np.ndarray) -> None:
        rows = row_batch(rows)
        if len(rows) == 0:
            return
        if self.clearance is not None:
            self.clearance.update(rows)
        dq, q = rows[:, self._dq], rows[:, self._q]
        ratio = np.abs(dq) / self.vlim
        self.peak_ratio = np.maximum(self.peak_ratio, np.nanmax(ratio, axis=0))
        over = ratio > 1.0 + VELOCITY_TOLERANCE
        rows_over = over.any(axis=1)
        self.velocity_rows += int(rows_over.sum())
        if self.velocity is None and rows_over.any():
            i = int(np.argmax(rows_over))
            j = int(np.argmax(np.where(over[i], ratio[i], -1.0)))
            self.velocity = Violation("velocity", float(rows[i, self._t]), j, self.names[j],
                                      float(dq[i, j]), float(self.vlim[j]))
        if self.position is None:
            below, above = q < self.lo - self.pos_tol, q > self.hi + self.pos_tol
            bad = (below | above).any(axis=1)
            if bad.any():
                i = int(np.argmax(bad))
                j = int(np.argmax(below[i] | above[i]))
                lim = self.lo[j] if below[i, j] else self.hi[j]
                self.position = Violation("position", float(rows[i, self._t]), j,
                                          self.names[j], float(q[i, j]), float(lim))

    def violations(self) -> list[Violation]:
        return [v for v in (self.velocity, self.position) if v is not None]

    def texts(self, *, positions: bool = True) -> list[str]:
        """One reason per limit broken (the first time, the joint, the value; for the rates
        also how many rows and the peak), for the verdict."""
        out = []
        if self.velocity is not None:
            finite = np.isfinite(self.vlim)
            j = int(np.argmax(np.where(finite, self.peak_ratio, -1.0)))
            out.append(f"{self.velocity.text()}; {self.velocity_rows} row(s) beyond a velocity "
                       f"limit, the peak {self.peak_ratio[j]:.3g} x the limit of joint {j + 1} "
                       f"'{self.names[j]}'")
        if positions and self.position is not None:
            out.append(self.position.text())
        if self.clearance is not None:
            out += self.clearance.contacts()
        return out

    def to_dict(self) -> dict[str, Any]:
        finite = np.isfinite(self.vlim)
        extra = {} if self.clearance is None else self.clearance.to_dict()
        return {**extra,
            "peak_rate_over_velocity_limit": (float(np.max(self.peak_ratio[finite]))
                                              if finite.any() else 0.0),
            "velocity_limit_rows": self.velocity_rows,
            "velocity_tolerance": VELOCITY_TOLERANCE,
            "position_tolerance_rad": self.pos_tol,
            "limit_violations": [v.to_dict() for v in self.violations()],
        }


_MODELS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def collision_model(scenario, robot: SpaceRobot) -> CollisionModel:
    """The collision model of a scenario's run: the robot's geometry, ``[[obstacles]]``,
    ``robot.ignore_collisions`` and ``planner.collision_margin_mm`` (built once per robot and
    these: it is immutable; the planner, the watch and the sidecar share it)."""
    key = (scenario.obstacles, scenario.robot.ignore_collisions,
           scenario.planner.collision_margin_m, str(scenario.path))
    cached = _MODELS.get(robot)
    if cached is not None and cached[0] == key:
        return cached[1]
    cm = CollisionModel(robot, scenario.obstacles, scenario.robot.ignore_collisions,
                        scenario.planner.collision_margin_m, where=str(scenario.path))
    _MODELS[robot] = (key, cm)
    return cm


def clearance_watch(scenario, robot: SpaceRobot, *, dynamic: bool) -> ClearanceWatch | None:
    """The :class:`ClearanceWatch` of a scenario's run (None when no pair is checked)."""
    cm = collision_model(scenario, robot)
    return ClearanceWatch(cm, dynamic=dynamic) if len(cm) else None


class ClearanceWatch:
    """Every checked pair's signed distance (coal, through Pinocchio's
    ``computeDistances`` on the free-flyer model at the logged base pose and joint angles) in
    every logged row: the smallest clearance of the run (pair, time), the first row where a
    pair came closer than its margin, and the first contact (distance <= 0)."""

    def __init__(self, cm: CollisionModel, *, dynamic: bool) -> None:
        L = layout(cm.robot.n, dynamic=dynamic)
        self._t, self._pos, self._quat, self._q = L["t"].start, L["base"], L["base_q"], L["q"]
        self.cm = cm
        self.model = cm.model
        self.data = cm.model.createData()
        self.gdata = pin.GeometryData(cm.gmodel)
        self._qp = pin.neutral(cm.model)
        self.margins = np.asarray(cm.margins, dtype=float)
        self.labels = [p.label for p in cm.pairs]
        self._d = np.zeros(len(cm.pairs))
        obstacles = {o.name for o in cm.obstacles}
        #: the pairs with an obstacle
        self.obstacle_pairs = np.array([p.name_a in obstacles or p.name_b in obstacles
                                        for p in cm.pairs], dtype=bool)
        #: per pair its smallest distance (m) and when (s)
        self.pair_min = np.full(len(cm.pairs), np.inf)
        self.pair_min_t = np.zeros(len(cm.pairs))
        self.min_d = math.inf
        self.min_pair = -1
        self.min_t = 0.0
        #: the first row closer than a margin, and the first in contact: (t, pair, distance)
        self.near: tuple[float, int, float] | None = None
        self.contact: tuple[float, int, float] | None = None
        self.near_rows = 0

    def distances(self, pos, quat_wxyz, q) -> np.ndarray:
        """The pairs' signed distances (m) at a base pose (world) and joint angles."""
        qp = self._qp
        qp[0:3] = pos
        qp[3:6] = quat_wxyz[1:4]  # Pinocchio's quaternion is (x, y, z, w)
        qp[6] = quat_wxyz[0]
        qp[3:7] /= np.linalg.norm(qp[3:7])
        qp[7:] = q
        pin.computeDistances(self.model, self.data, self.cm.gmodel, self.gdata, qp)
        d = self._d
        for k, r in enumerate(self.gdata.distanceResults):
            d[k] = r.min_distance
        return d

    def update(self, rows: np.ndarray) -> None:
        rows = row_batch(rows)
        for row in rows:
            if not np.all(np.isfinite(row[self._q])):
                continue  # a non-finite state fails the run by itself
            d = self.distances(row[self._pos], row[self._quat], row[self._q])
            t = float(row[self._t])
            k = int(np.argmin(d))
            lower = d < self.pair_min
            self.pair_min[lower] = d[lower]
            self.pair_min_t[lower] = t
            if d[k] < self.min_d:
                self.min_d, self.min_pair, self.min_t = float(d[k]), k, t
            under = d < self.margins
            if under.any():
                self.near_rows += 1
                w = int(np.argmax(np.where(under, self.margins - d, -np.inf)))
                if self.near is None:
                    self.near = (t, w, float(d[w]))
                if self.contact is None and d[k] <= 0.0:
                    self.contact = (t, k, float(d[k]))

    def contacts(self) -> list[str]:
        """The failure reason of a run that brought a pair into contact (empty if none)."""
        if self.contact is None:
            return []
        t, k, d = self.contact
        deep = ""
        if self.min_d < d or self.min_pair != k:
            deep = (f", the deepest {self.labels[self.min_pair]} {-self.min_d * 1e3:.3g} mm at "
                    f"t={self.min_t:.3f} s")
        return [f"t={t:.3f} s: {self.labels[k]} in contact (penetration {-d * 1e3:.3g} mm"
                f"{deep})"]

    def misses(self) -> list[str]:
        """Why a run that kept clear of contact is not ``met``: the first row that came
        closer than a margin (empty if none did)."""
        if self.near is None or self.contact is not None:
            return []
        t, k, d = self.near
        return [f"t={t:.3f} s: {self.labels[k]} {d * 1e3:.3g} mm apart, closer than the "
                f"collision margin {self.margins[k] * 1e3:.3g} mm ({self.near_rows} row(s) "
                "closer than a margin)"]

    def to_dict(self) -> dict[str, Any]:
        found = self.min_pair >= 0
        out = {
            "collision_margin_mm": self.cm.margin_m * 1e3,
            "collision_pairs": len(self.labels),
            "min_clearance_mm": self.min_d * 1e3 if found else None,
            "min_clearance_pair": self.labels[self.min_pair] if found else None,
            "min_clearance_t_s": self.min_t if found else None,
            "clearance_margin_rows": self.near_rows,
        }
        if self.obstacle_pairs.any():
            d = np.where(self.obstacle_pairs, self.pair_min, np.inf)
            k = int(np.argmin(d))
            ok = bool(np.isfinite(d[k]))
            out.update(min_obstacle_clearance_mm=float(d[k]) * 1e3 if ok else None,
                       min_obstacle_clearance_pair=self.labels[k] if ok else None,
                       min_obstacle_clearance_t_s=float(self.pair_min_t[k]) if ok else None)
        return out


class ServoWatch:
    """Servo saturation (rows with a torque at its limit) and chatter
    (:data:`CHATTER_FRACTION` of the rows of any :data:`CHATTER_WINDOW_S`, or of the whole
    run when it is shorter) over the ``tau`` columns of a dynamic run's rows, and whether
    the planned rates (``dq_ref``) chatter with it in that window: then the planner, not the
    servo, is the cause (:meth:`chatter_reason`)."""

    def __init__(self, robot: SpaceRobot, torque_limit: np.ndarray,
                 noise: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        """``noise``: for a batch of rows, the standard deviation (rows x n, N m) of the
        row-to-row torque change the measurement noise explains
        (:class:`~spacearm.runners.noise_floor.NoiseFloor`); a turn within
        :data:`NOISE_SIGMAS` of it is not counted. None: perfect sensors."""
        n = robot.n
        L = layout(n, dynamic=True)
        self.n = n
        self.i_t, self.i_tau, self.i_ref = L["t"].start, L["tau"], L["dq_ref"]
        self.tau_limit = np.asarray(torque_limit, dtype=float)
        self.chatter_step = CHATTER_STEP * np.minimum(self.tau_limit, 1e4)
        self.noise = noise
        #: the largest noise dither of the rows so far (N m, 1 sigma, per joint)
        self.noise_dither = np.zeros(n)
        v = np.asarray(robot.velocity_limits, dtype=float)
        self.ref_step = PLANNED_STEP * np.where(v < UNBOUNDED, v, 1.0)
        self.names = robot.joint_names
        self.rows = 0
        self.saturated = 0
        self.turns = np.zeros(n, dtype=np.int64)
        self.ref_turns = np.zeros(n, dtype=np.int64)
        self.turn_amp = np.zeros(n)
        #: rows per window (set from the first rows' spacing)
        self.window_rows = 0
        #: per joint, the largest fraction of torque turns in a window, the planned rates'
        #: turns in that window and the time (s) it ends
        self.window_frac = np.zeros(n)
        self.window_ref = np.zeros(n)
        self.window_t = np.zeros(n)
        self._tail = np.zeros((0, 2 * n))  # the last two (tau, dq_ref) rows of the last batch
        self._tail_step = np.zeros((0, n))  # and their smallest counted torque turns
        self._tail_t = np.zeros(0)  # and their times
        self._hist = np.zeros((0, 2 * n))  # the last window's turns but one (torque, plan)

    def update(self, rows: np.ndarray) -> None:
        rows = row_batch(rows)
        if len(rows) == 0:
            return
        n = self.n
        tau = rows[:, self.i_tau]
        self.saturated += int(np.sum(np.any(np.abs(tau) >= self.tau_limit * (1 - 1e-9),
                                            axis=1)))
        step = np.broadcast_to(self.chatter_step, (len(rows), n))
        if self.noise is not None:  # a turn the sensors' noise explains is its dither
            sig = self.noise(rows)
            np.maximum(self.noise_dither, sig.max(axis=0), out=self.noise_dither)
            step = np.maximum(step, NOISE_SIGMAS * sig)
        seq = np.vstack([self._tail, np.hstack([tau, rows[:, self.i_ref]])])
        steps = np.vstack([self._tail_step, step])
        times = np.concatenate([self._tail_t, rows[:, self.i_t]])
        if not self.window_rows and len(times) >= 2:
            dt_row = float(np.median(np.diff(times)))
            self.window_rows = (max(3, int(round(CHATTER_WINDOW_S / dt_row)))
                                if dt_row > 0.0 else 1 << 30)
        if len(seq) >= 3:
            d = np.diff(seq, axis=0)
            dt, dr = d[:, :n], d[:, n:]
            turn = (dt[1:] * dt[:-1] < 0) & (np.abs(dt[1:]) > steps[2:])
            self.turns += turn.sum(axis=0)
            self.turn_amp = np.maximum(self.turn_amp, np.max(np.abs(dt[1:]) * turn, axis=0))
            # the planned rate changes only on control cycles: a turn is a flip of the sign of
            # its change between two of its changes (rows without a change in between skipped)
            rturn = (dr[1:] * dr[:-1] < 0) & (np.abs(dr[1:]) > self.ref_step)
            self.ref_turns += rturn.sum(axis=0)
            self._windows(np.hstack([turn, rturn]).astype(float), times[2:])
        self._tail = seq[-2:]
        self._tail_step = steps[-2:]
        self._tail_t = times[-2:]
        self.rows += len(rows)

    def _windows(self, flags: np.ndarray, t: np.ndarray) -> None:
        """Slide the window over this batch's turns (``flags``: torque then planned, per
        joint; ``t`` their rows' times)."""
        W, n = self.window_rows, self.n
        seq = np.vstack([self._hist, flags])
        if len(seq) >= W:
            c = np.vstack([np.zeros((1, 2 * n)), np.cumsum(seq, axis=0)])
            sums = (c[W:] - c[:-W]) / W  # windows ending at seq rows W-1, W, ...
            k = np.argmax(sums[:, :n], axis=0)
            best = sums[k, np.arange(n)]
            better = best > self.window_frac
            t_end = np.concatenate([np.full(len(self._hist), np.nan), t])[W - 1:]
            self.window_frac[better] = best[better]
            self.window_ref[better] = sums[k, n + np.arange(n)][better]
            self.window_t[better] = t_end[k][better]
        self._hist = seq[-(W - 1):] if W > 1 else seq[:0]

    def _fractions(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """Per joint, the torque's and the plan's turn fractions the check judges, and
        whether they are a window's (else the whole run's, shorter than a window)."""
        if self.window_rows and self.rows - 2 >= self.window_rows:
            return self.window_frac, self.window_ref, True
        m = max(self.rows - 2, 1)
        return self.turns / m, self.ref_turns / m, False

    def chatter(self) -> list[str]:
        """The joints whose servo torque chatters (:data:`CHATTER_FRACTION`)."""
        if self.rows < 3:
            return []
        frac = self._fractions()[0]
        return [self.names[k] for k in range(self.n) if frac[k] > CHATTER_FRACTION]

    def planned_chatter(self, joint: int) -> float:
        """The fraction of the rows in which the planned rate of ``joint`` turns back (in the
        window where its torque turns back most)."""
        return float(self._fractions()[1][joint])

    def chatter_reason(self, *, algorithm: str, singularity: str, gains: str,
                       noise: str = "") -> str:
        """Why the servo chatters (``""`` if it does not): the planned rates flipping (the
        planner ``algorithm`` at its ``singularity``), the measurement noise through the
        feedback (``noise``: what the plant's sensors and actuators add and which feedback
        passes it, ``[plant]``; the servo loop itself is stable, its gains checked before) or
        the servo gains (``gains``: "robot" derived, "scenario"/"mixed" given)."""
        joints = self.chatter()
        if not joints:
            return ""
        frac, _, windowed = self._fractions()
        k = self.names.index(joints[0])
        where = (f" of the {CHATTER_WINDOW_S:g} s ending at t = {self.window_t[k]:.2f} s"
                 if windowed else "")
        what = (f"servo chatter on joint {k + 1} '{joints[0]}'"
                + (f" and {len(joints) - 1} more" if len(joints) > 1 else "")
                + f" (its torque turns back in {100 * frac[k]:.0f}% of the rows{where}, "
                "by up to "
                f"{self.turn_amp[k]:.3g} N m)")
        planned = self.planned_chatter(k)
        if planned > 0.5 * CHATTER_FRACTION:
            where = (f" at its {singularity} singularity" if singularity not in ("", "none")
                     else "")
            return (f"{what}: the planned joint rates flip (the {algorithm} planner{where}: "
                    f"joint {k + 1}'s planned rate turns back in {100 * planned:.0f}% of the "
                    "rows) and the servo follows them")
        if noise:
            return (f"{what}: {noise} dithers the command back and forth (lower the noise or "
                    "the feedback gains)")
        if gains == "robot":
            return (f"{what}: the servo gains derived for this arm are too high for it "
                    "(lower servo.bandwidth_rad_s, docs/scenario.md)")
        return (f"{what}: the servo gains are too high for the arm (remove servo.kp/kd for the "
                "robot's own, docs/scenario.md)")

    def to_dict(self) -> dict[str, Any]:
        out = {"servo_saturated_rows": self.saturated, "servo_chatter_joints": self.chatter()}
        if self.noise is not None:  # with [plant] sensor noise: the dither it explains
            out["servo_noise_dither_Nm"] = float(self.noise_dither.max())
        return out
