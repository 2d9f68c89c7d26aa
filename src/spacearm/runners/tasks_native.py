"""The C++ twins of the tasks' steps of :mod:`spacearm.runners.tasks` and of the offline loop of
:mod:`spacearm.runners.dynamic` (``spacearm.native._pinfast``: ``Central``, ``Joint``, ``Loop``).

Each twin runs, on the same arrays (the bus's, the task's, the controller's, bound once), the
operations of its reference in the reference's order, with the very C kernels and Pinocchio
functions the reference calls: :meth:`CentralTask.step <spacearm.runners.tasks.CentralTask.step>`
(momentum quantities, references and feedback, the planner, rate limit, joint-limit hold,
computed torque, the row's central block), :meth:`JointTask.step
<spacearm.runners.tasks.JointTask.step>` (servo command and servo, the log row) and
:meth:`TaskSet.tick <spacearm.runners.dynamic.TaskSet.tick>` tick after tick (the dynamics
task's CF4 sub-steps and checks, then the two others). So a run gives the same log bit for bit
with or without them (tests/parity/test_fast_loop.py); only the Python per cycle is gone.

The planner: TP-RNS with SVF runs in C++ (``_pinfast.Tprns``); every other planner (and the
joint-limit avoidance, whose SVD is LAPACK's, and the collision push of step 2c, whose
distances are coal's) is called back in Python from the C++ cycle, the rest of the cycle
staying native. What the twins do not cover, they do not bind (the binders
return None and the task runs its Python step): the global planner (its own references, a
clock, re-planning), references other than a line and a SLERP on one trapezoid, a run with a
nonzero momentum (``task.base_rate_deg_s`` / ``base_velocity_m_s``: the planners' and the base
twist's ``L0``, ``P0``), a plant measured or actuated with noise (``[plant]``: the twins read
the true state ``bus.x``, the references the measured ``bus.x_meas``; an attitude estimate
filter), a Python-only build. A plant whose mass properties differ from the model's but whose
sensors are perfect runs natively (the dynamics and the log's momentum are the plant's, the
controllers' the model's, as in Python). A tick
they cannot finish exactly as the reference would (new tunables from the monitor, a zero
attitude-error quaternion, a servo torque that might not be finite) comes back as
:data:`BAIL` with nothing of it kept, and the task runs that tick in Python.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from spacearm.maths.trajectory import HoldAttitude
from spacearm.native import kernels, loader
from spacearm.telemetry import schema

if TYPE_CHECKING:
    from spacearm.runners.dynamic import TaskSet
    from spacearm.runners.tasks import CentralTask, JointTask
    from spacearm.telemetry.bus import Bus

__all__ = ["AVAILABLE", "BAIL", "NativeCentral", "NativeJoint", "NativeLoop", "bind_central",
           "bind_joint", "bind_loop"]

_pinfast = loader.pinfast() if kernels.lib is not None else None
_Central = getattr(_pinfast, "Central", None) if _pinfast is not None else None
_Joint = getattr(_pinfast, "Joint", None) if _pinfast is not None else None
_Loop = getattr(_pinfast, "Loop", None) if _pinfast is not None else None
#: the C++ twins are built and loaded (not with ``SPACEARM_NATIVE=off``)
AVAILABLE: bool = None not in (_Central, _Joint, _Loop)
#: the code of a tick the twin leaves to the Python reference (nothing of it kept)
BAIL = -1

_ROW1 = schema.layout(1)
_C0 = _ROW1.central.start


def _rel(name: str) -> int:
    return _ROW1[name].start - _C0


class NativeCentral:
    """The C++ cycle of one :class:`~spacearm.runners.tasks.CentralTask` on one bus.

    :attr:`step` is the C++ method (``step(tick) -> code``); the task's and controller's
    scalars live in :attr:`scalars` while it runs: :meth:`pull` copies them into the Python
    objects, :meth:`push` back."""

    # the slots of the scalars array (pinfast.cpp, Central::S_*)
    FIELDS = ("cycle", "ws_tick", "params_seq", "rate_scale", "ee_err_m", "att_err_rad",
              "rate_limit_engaged_cycles", "limit_held_cycles", "singularity", "engaged")

    def __init__(self, task: CentralTask, bus: Bus, fused_planner, callback) -> None:
        ctrl = task.ctrl
        ws = ctrl.ws
        res = ctrl.planner.result
        ee, att = ctrl.ee_path, ctrl.att_path
        self.task = task
        self.scalars = np.zeros(len(self.FIELDS))
        hold = type(att) is HoldAttitude
        arrays = {
            "bus_x": bus.x, "bus_q_ref": bus.q_ref, "bus_dq_ref": bus.dq_ref,
            "bus_tau_ff": bus.tau_ff, "bus_central_row": bus.central_row,
            "bus_t_cycle": bus.t_cycle, "bus_cycle": bus.cycle, "bus_params_seq": bus.params_seq,
            "state_x": task.state.x, "q_ref": task.q_ref, "dq_ref": task.dq_ref,
            "ddq_ref": task.ddq_ref, "tau_ff": task.tau_ff, "row": task.row,
            "lo_tol": task._lo_tol, "hi_tol": task._hi_tol,
            "head": ctrl.head, "dq": ctrl.dq, "v_b": ctrl.v_b, "w_b": ctrl.w_b,
            "err": ctrl._c_err, "par": ctrl._c_par, "p0": ee.p0, "displacement": ee.displacement,
            "rotvec": np.zeros(3) if hold else att.rotvec, "q0": att.q0,
            "rate_limit": ctrl.rate_limit, "dq_plan": res.dq, "R1": res.R1, "R2": res.R2,
            "sv_I_M": res.sv_I_M, "sv_J_M": res.sv_J_M, "sv_J_M_P": res.sv_J_M_P,
            "lo": ctrl._lo, "hi": ctrl._hi, "rlo": ctrl._rlo, "rhi": ctrl._rhi,
            "limit_held": ctrl.limit_held, "kp": task.ct.kp, "kd": task.ct.kd,
            "scalars": self.scalars,
        }
        tm = task.timing
        cfg = {
            "cycle_ticks": tm.cycle_ticks, "servo_dt": tm.servo_dt, "control_dt": tm.control_dt,
            "limit_dt": ctrl._limit_dt, "k_ee": ctrl.gains.k_ee, "k_att": ctrl.gains.k_att,
            "check_limits": float(task._check_limits), "hold_limits": float(ctrl.hold_limits),
            "reactionless": float(ctrl.task.reactionless),
            "row_len": len(task.row), "head_len": len(ctrl.head),
            "o_head": _ROW1.head.start, "o_R1": _rel("R1"), "o_R2": _rel("R2"),
            "o_svI": _rel("sv_IM"), "o_svJ": _rel("sv_JM"), "o_svJP": _rel("sv_JMP"),
            "o_sing": _rel("singularity"), "o_eng": _rel("inverse_engaged"),
            "o_att": _rel("att_err_deg"), "o_ee": _rel("ee_err_mm"),
        }
        self._keep = (arrays, ctrl.planner)
        self.core = _Central(ws.pinfast, task.ct._eng, fused_planner, callback, arrays, cfg)
        self.step = self.core.step
        self.push()

    def pull(self) -> None:
        """The scalars into the task and its controller (before Python reads them)."""
        t, ctrl = self.task, self.task.ctrl
        s = self.scalars.tolist()
        t.cycle, t.ws_tick, t.params_seq = int(s[0]), int(s[1]), s[2]
        ctrl.rate_scale, ctrl.ee_err_m, ctrl.att_err_rad = s[3], s[4], s[5]
        ctrl.rate_limit_engaged_cycles, ctrl.limit_held_cycles = int(s[6]), int(s[7])
        if t.ws_tick >= 0:
            ctrl.result = ctrl.planner.result

    def push(self) -> None:
        """The task's and controller's scalars into the twin (after Python ran a step)."""
        t, ctrl = self.task, self.task.ctrl
        res = ctrl.result
        self.scalars[:] = (t.cycle, t.ws_tick, t.params_seq, ctrl.rate_scale, ctrl.ee_err_m,
                           ctrl.att_err_rad, ctrl.rate_limit_engaged_cycles,
                           ctrl.limit_held_cycles, 0 if res is None else res.singularity,
                           0 if res is None else float(res.inverse_engaged))


def bind_central(task: CentralTask, bus: Bus) -> NativeCentral | None:
    """The C++ cycle for ``task`` on ``bus`` (after ``task.start``), or None where it does not
    apply (see the module doc): then the task runs its Python step."""
    ctrl = task.ctrl
    ws = ctrl.ws
    planner = ctrl.planner
    if (_Central is None or task.ct._eng is None or getattr(ws, "pinfast", None) is None
            or ctrl.impl != "native" or getattr(planner, "set_time", None) is not None
            or task.replanner is not None or ctrl.moving or task.att_filter.active
            or task.joint_filter.active
            or not task.scenario.plant.noiseless
            or not ctrl._bind_c() or planner.result.dq is not ctrl._c_objs[4]):
        return None
    fused = None
    fast = getattr(planner, "_native", None)
    if fast is not None and not ctrl.k_avoid and not ctrl.k_repel:
        fused = fast.fused(ws)
    callback = None
    if fused is None:
        state, dq_plan = task.state, planner.result.dq

        def callback():  # CentralController._step around the planner, in Python
            res = ctrl.planner.step(ws, ctrl.cmd_w, ctrl.cmd_v)
            if ctrl.k_avoid:
                ctrl._avoid(res.dq, state.q)
            if ctrl.k_repel:  # step 2c, the collision push (issue 20)
                ctrl._repel(res.dq, state, True)
            ctrl.result = res
            if res.dq is not dq_plan:
                dq_plan[:] = res.dq
            return res.singularity, bool(res.inverse_engaged)

    return NativeCentral(task, bus, fused, callback)


class NativeJoint:
    """The C++ tick of one :class:`~spacearm.runners.tasks.JointTask` on one bus
    (:attr:`step`: ``step(tick) -> code``); its scalar (the parameters' sequence number) in
    :attr:`scalars`."""

    def __init__(self, task: JointTask, bus: Bus, shared: NativeCentral | None) -> None:
        L = task.layout
        sv = task.servo
        self.task = task
        self.scalars = np.array([task.params_seq])
        arrays = {
            "bus_x": bus.x, "bus_q_ref": bus.q_ref, "bus_dq_ref": bus.dq_ref,
            "bus_tau_ff": bus.tau_ff, "bus_t_cycle": bus.t_cycle, "bus_tau": bus.tau,
            "bus_joint_tick": bus.joint_tick, "bus_central_row": bus.central_row,
            "bus_ring": bus.ring, "bus_ring_head": bus.ring_head,
            "bus_params_seq": bus.params_seq, "state_x": task.state.x, "q_cmd": task.q_cmd,
            "row": task.row, "tau": sv.tau, "kp": sv.kp, "kd": sv.kd, "limit": sv.torque_limit,
            "scalars": self.scalars,
            "take": np.ascontiguousarray(task._row_take, dtype=np.int64),
        }
        cfg = {
            "n": task.n, "cycle_ticks": task.timing.cycle_ticks,
            "ring_rows": bus.layout.ring_rows, "width": L.width,
            "servo_dt": task.timing.servo_dt, "alpha": sv.alpha,
            "log_every_step": int(task.log_every_step), "defer_log": int(task.defer_log),
            "o_central": L.central.start, "central_len": L.central.stop - L.central.start,
            "o_ee": L["ee"].start, "o_mom": L.group("momentum").start,
            "o_q_ref": L["q_ref"].start, "o_dq_ref": L["dq_ref"].start, "o_tau": L["tau"].start,
            "o_state": 1,
        }
        self._keep = arrays
        mom = None if task.defer_log else task.ws.pinfast
        self.core = _Joint(mom, None if shared is None else shared.core, arrays, cfg)
        self.step = self.core.step

    def pull(self) -> None:
        self.task.params_seq = float(self.scalars[0])

    def push(self) -> None:
        self.scalars[0] = self.task.params_seq


def bind_joint(task: JointTask, bus: Bus) -> NativeJoint | None:
    """The C++ tick for ``task`` on ``bus`` (after ``task.start``), or None where it does not
    apply: then the task runs its Python step."""
    from spacearm.plant.dynamics_native import servo_tick

    if _Joint is None or servo_tick is None or not task.plant.spec.noiseless:
        return None  # (noisy sensors: the servo reads the measured state, the twin bus.x)
    if not task.defer_log and getattr(task.ws, "pinfast", None) is None:
        return None
    shared = task.shared._native if task.shared is not None else None
    L = task.layout
    if L.group("momentum").stop - L.group("momentum").start != 6 or L["t"].start != 0:
        return None
    return NativeJoint(task, bus, shared)


class NativeLoop:
    """The offline ticks of a :class:`~spacearm.runners.dynamic.TaskSet` in C++
    (``Loop.run``); the dynamics task's time and tick in :attr:`scalars` while it runs."""

    def __init__(self, tasks: TaskSet) -> None:
        d = tasks.dynamics
        dyn = d.dyn
        bus = tasks.bus
        self.tasks = tasks
        self.scalars = np.zeros(2)
        arrays = {"q": dyn._q, "v": dyn._v, "bus_tau": bus.tau, "bus_x": bus.x,
                  "bus_dyn_t": bus.dyn_t, "bus_dyn_tick": bus.dyn_tick,
                  "bus_ring_head": bus.ring_head, "scalars": self.scalars, "fb": d.F_b}
        cfg = {"substeps": d.timing.substeps, "dt": dyn.dt, "servo_dt": d.timing.servo_dt,
               "max_rate2": d.max_rate2, "max_rate": d.max_rate}
        self._keep = arrays
        #: the twins it runs (rebinding either means a new loop)
        self.cores = (tasks.central._native.core, tasks.joint._native.core)
        self.core = _Loop(dyn._eng, *self.cores, arrays, cfg)

    def run(self, k: int, last: int, rows: int) -> tuple[int, int, int]:
        """``Loop.run`` from the completed tick ``k`` (see pinfast.cpp): (tick, task, code)."""
        d = self.tasks.dynamics
        self.scalars[0], self.scalars[1] = d.dyn.t, d.tick
        try:
            return self.core.run(k, last, rows)
        finally:
            d.dyn.t, d.tick = float(self.scalars[0]), int(self.scalars[1])


def bind_loop(tasks: TaskSet) -> NativeLoop | None:
    """The C++ offline loop for ``tasks`` (started), or None unless the dynamics, the central
    and the joint task all run natively (then the Python loop runs)."""
    d = tasks.dynamics
    if (_Loop is None or not d.dyn.uses_native or d.sensors.active or tasks.central._native is None
            or tasks.joint._native is None):
        return None
    if d.dyn._q.dtype != np.float64 or not d.dyn._q.flags.c_contiguous:
        return None
    return NativeLoop(tasks)
