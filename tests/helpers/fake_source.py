"""A synthetic run for the monitor's tests: :class:`FakeSource`, a
:class:`~spacearm.monitor.source.MonitorSource` whose rows are sinusoids of wall time and whose
parameters are the bus's (plus an int and a bool, to exercise the monitor's types).

A test stand-in, not the package's: the demo for users plays a real run log
(``python -m spacearm.monitor --play RUN``, :class:`spacearm.monitor.replay.PlaybackSource`).
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np

from spacearm.inputs import TUNABLES, default
from spacearm.maths.attitude import quat_from_euler_zyx
from spacearm.telemetry import schema
from spacearm.telemetry.bus import PARAM_MIN_EXCLUSIVE, PARAM_SPECS

__all__ = ["FAKE_PARAMS", "FakeSource"]


def _fake_params() -> dict[str, tuple[Any, Any, Any, str, str]]:
    """The bus's tunables (ranges and descriptions: :data:`~spacearm.telemetry.bus.PARAM_SPECS`,
    values: the declared defaults, :mod:`spacearm.inputs`) and two parameters only the fake has
    (an int and a bool, to exercise the monitor's types)."""
    values = {t.name: default(t.key) for t in TUNABLES if t.index is None}
    # the targets: a fake run's (no re-plan behind them)
    values.update({"target_roll_deg": 3.0, "target_pitch_deg": 3.0, "target_yaw_deg": 0.0,
                   "target_ee_x_mm": -35.0, "target_ee_y_mm": 105.0, "target_ee_z_mm": 70.0})
    out: dict[str, tuple[Any, Any, Any, str, str]] = {
        k: (values[k], lo, hi, ty, desc) for k, (lo, hi, ty, desc) in PARAM_SPECS.items()}
    out["log_every"] = (1, 1, 1000, "int", "log one row every N control cycles")
    out["inverse_enabled"] = (True, False, True, "bool", "allow the inverse (swapped) planner")
    return out


# name: (value, min, max, type, description)
FAKE_PARAMS: dict[str, tuple[Any, Any, Any, str, str]] = _fake_params()

_TASKS = ("planner", "dynamics", "servo")


class FakeSource:
    """A synthetic 7-joint run: rows are generated from wall time at ``rate_hz`` with sinusoids.

    Parameter changes are applied at the next generated row (its "cycle boundary") and show in
    the data: column ``echo_k_ee`` echoes ``k_ee``, ``echo_k_att`` echoes ``k_att``, the task
    errors shrink as the gains grow and the joint amplitude scales with ``servo_kp_scale``.
    The run ends after ``duration`` s of simulated time (``None``: never) or on :meth:`finish`.
    """

    n_joints = 7

    def __init__(self, rate_hz: float = 100.0, duration: float | None = None,
                 max_backlog: int = 10_000) -> None:
        self.columns: list[str] = [*schema.columns(self.n_joints, dynamic=False),
                                   "echo_k_ee", "echo_k_att"]
        self._idx = {c: i for i, c in enumerate(self.columns)}
        self.rate_hz = float(rate_hz)
        self.duration = duration
        self.max_backlog = int(max_backlog)
        self._lock = threading.Lock()
        self._t0 = time.monotonic()
        self._produced = 0          # rows generated (= control cycles)
        self._dropped = 0           # rows lost to a backlog overflow (like a ring overrun)
        self._values: dict[str, Any] = {k: v[0] for k, v in FAKE_PARAMS.items()}
        self._active: dict[str, Any] = dict(self._values)   # as applied by the "RT side"
        self._pending: dict[str, Any] = {}
        self._state = "running"
        self._reason = ""
        self._t_end: float | None = None
        self.applied: list[dict[str, Any]] = []   # every apply_params call, for tests

    # -- MonitorSource ------------------------------------------------------------------------
    def read_new(self) -> np.ndarray:
        """Rows due since the last call (generated now, from wall time)."""
        with self._lock:
            due = int((time.monotonic() - self._t0) * self.rate_hz)
            if self.duration is not None:
                due = min(due, int(round(self.duration * self.rate_hz)) + 1)
            if self._t_end is not None:
                due = min(due, int(self._t_end * self.rate_hz) + 1)
            k = max(0, due - self._produced)
            if k > self.max_backlog:   # a reader that stalled: the ring overwrote the oldest
                self._dropped += k - self.max_backlog
                self._produced += k - self.max_backlog
                k = self.max_backlog
            out = np.empty((k, len(self.columns)))
            for r in range(k):
                if self._pending:              # cycle boundary: apply queued changes
                    self._active.update(self._pending)
                    self._pending.clear()
                out[r] = self._row(self._produced / self.rate_hz)
                self._produced += 1
            if (self._state == "running" and self.duration is not None
                    and self._produced > round(self.duration * self.rate_hz)):
                self._state, self._reason = "finished", "duration reached"
            return out

    def params(self) -> dict[str, dict]:
        with self._lock:
            return {k: {"value": self._values[k], "min": lo, "max": hi, "type": ty,
                        "description": desc, "min_exclusive": k in PARAM_MIN_EXCLUSIVE}
                    for k, (_, lo, hi, ty, desc) in FAKE_PARAMS.items()}

    def apply_params(self, changes: dict[str, float]) -> None:
        with self._lock:
            self._values.update(changes)
            self._pending.update(changes)
            self.applied.append(dict(changes))

    def status(self) -> dict:
        with self._lock:
            cycles = self._produced
            t = max(0.0, (cycles - 1) / self.rate_hz)
            phase = 0.05 * math.sin(time.monotonic())
            timing = {task: {"p50_us": round(40 * (i + 1) * (1 + phase), 1),
                             "p99_us": round(90 * (i + 1) * (1 + phase), 1),
                             "max_us": round(400 * (i + 1), 1), "misses": i * (cycles // 5000)}
                      for i, task in enumerate(_TASKS)}
            return {"state": self._state, "t": t, "reason": self._reason, "timing": timing,
                    "cycles": cycles, "dropped": self._dropped}

    def scenario(self) -> dict:
        return {"name": "fake", "robot": "fake 7-joint arm", "algorithm": "tp-rns",
                "rate_hz": self.rate_hz, "duration": self.duration,
                "params": {k: v[0] for k, v in FAKE_PARAMS.items()}}

    # -- demo / test control --------------------------------------------------------------------
    def finish(self, state: str = "finished", reason: str = "stopped") -> None:
        """End the run now: no rows after the current time; ``state`` finished or failed."""
        if state not in ("finished", "failed"):
            raise ValueError(f"state must be 'finished' or 'failed', got {state!r}")
        with self._lock:
            if self._state == "running":
                self._t_end = (time.monotonic() - self._t0)
                self._state, self._reason = state, reason

    def _row(self, t: float) -> np.ndarray:
        p = self._active
        c = self._idx
        row = np.zeros(len(self.columns))
        row[c["t"]] = t
        row[c["base_x"]], row[c["base_y"]] = 0.01 * math.sin(0.3 * t), 0.01 * math.cos(0.3 * t)
        row[c["base_z"]] = 0.002 * math.sin(0.7 * t)
        roll, pitch, yaw = (math.radians(5) * math.sin(0.5 * t),
                            math.radians(3) * math.sin(0.8 * t + 1),
                            math.radians(10) * math.sin(0.2 * t))
        q = tuple(quat_from_euler_zyx(roll, pitch, yaw).tolist())
        for a, v in zip("wxyz", q, strict=True):
            row[c[f"base_q{a}"]] = v
            row[c[f"base_ref_q{a}"]] = (1.0 if a == "w" else 0.0)
        row[c["base_wx"]] = math.radians(5) * 0.5 * math.cos(0.5 * t)
        row[c["base_wy"]] = math.radians(3) * 0.8 * math.cos(0.8 * t + 1)
        row[c["base_wz"]] = math.radians(10) * 0.2 * math.cos(0.2 * t)
        amp = 0.3 * min(2.0, float(p["servo_kp_scale"]))
        for j in range(1, self.n_joints + 1):
            w = 0.4 + 0.1 * j
            row[c[f"q{j}"]] = amp * math.sin(w * t + j)
            row[c[f"dq{j}"]] = amp * w * math.cos(w * t + j)
        ref = (0.8 + 0.1 * math.cos(0.5 * t), 0.1 * math.sin(0.5 * t), 0.5)
        err_scale = 1.0 / (1.0 + float(p["k_ee"]))
        for a, v, ph in zip("xyz", ref, (0.0, 1.0, 2.0), strict=True):
            row[c[f"ee_ref_{a}"]] = v
            row[c[f"ee_{a}"]] = v + 0.004 * err_scale * math.sin(1.3 * t + ph)
        row[c["cmd_vx"]], row[c["cmd_vy"]] = -0.05 * math.sin(0.5 * t), 0.05 * math.cos(0.5 * t)
        sv = 0.3 + 0.25 * math.sin(0.15 * t)
        row[c["rate_scale"]] = min(1.0, sv / 0.1)
        for i, s in enumerate((1.2, 0.8, sv), start=1):
            row[c[f"sv_JM_{i}"]] = s
            row[c[f"sv_JMP_{i}"]] = 0.9 * s
        for i, s in enumerate((25.0, 18.0, 9.0), start=1):
            row[c[f"sv_IM_{i}"]] = s
        row[c["singularity"]] = float(sv < float(p["sigma0"]) * 1e6)
        row[c["inverse_engaged"]] = float(bool(p["inverse_enabled"]) and sv < 0.1)
        row[c["ee_err_mm"]] = 4.0 * err_scale * abs(math.sin(1.3 * t))
        row[c["att_err_deg"]] = math.degrees(math.acos(min(1.0, abs(q[0])))) * 2 / (
            1.0 + float(p["k_att"]))
        row[c["mom_L_z"]] = 1e-12 * math.sin(t)
        row[c["echo_k_ee"]] = float(p["k_ee"])
        row[c["echo_k_att"]] = float(p["k_att"])
        return row
