"""The virtual bus (paper Fig. 6): one flat float64 buffer shared by the three tasks.

The same layout lives in a numpy array for the offline simulation and in a
``multiprocessing.shared_memory`` segment for the real-time executive, so both run the very
same task code. Layout version 2, for ``n`` joints, ``W`` log-row width and ``R`` ring rows
(offsets in float64 slots, all values SI):

=================  ==========  =====================================================
block              size        content
=================  ==========  =====================================================
header             16          magic, version, n, W, R, P, back-pressure, 0...
dyn                2 + 2S      tick, t (s), state x (S = 13 + 2n; see model.State), then the
                               measured state x_meas (what the controllers read: x itself
                               for perfect sensors; plant/perturbation.py)
central            4 + 3n + C  cycle, t_cycle (s), 0, 0, q_ref, dq_ref, tau_ff, row part
joint              2 + n       tick, 0, tau (N m, held over the next dynamics steps)
params             2 + P       seq, 0, P parameter values (see PARAM_NAMES)
control            8           stop flag, fault code, faulted task, rows written, ...
ring               R x W       log rows (see runlog.py columns), written by the joint task
ring_head          2           total rows pushed, rows the logger has taken
=================  ==========  =====================================================

``C`` = the central controller's part of a log row (the ``central`` group of the telemetry
schema: commands, rate_scale, references, planner diagnostics, task errors) and ``W`` the
dynamic log's width, both from :mod:`spacearm.telemetry.schema`
(:meth:`BusLayout.for_joints`). Writers own their blocks; readers copy out. A version
mismatch is refused.

The ring never loses a row silently: :meth:`Bus.rows_since` returns how many were
overwritten before they were read, and the logger publishes how far it has read
(``ring_head[1]``, :meth:`Bus.taken`). With back-pressure on (header slot 6, set by the
creator: the lock-step run, whose timing does not matter) the writer waits for the logger
instead of overwriting (:meth:`Bus.push_row`); without it (a clocked run) the logger that
falls a ring behind fails the run with the count lost (``spacearm rt``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from spacearm.inputs import TUNABLES
from spacearm.telemetry import schema

MAGIC = 0x5350_4152_4D42  # "SPARMB"
VERSION = 2
HEADER = 16
#: Tunable parameters carried on the bus (issue: monitor), in slot order: the declaration's
#: (:data:`spacearm.inputs.TUNABLES`).
PARAM_NAMES: tuple[str, ...] = tuple(t.name for t in TUNABLES)
#: the task's targets among the tunables: a change re-plans (the global planner only)
TARGET_PARAMS: tuple[str, ...] = tuple(t.name for t in TUNABLES if t.key.startswith("task."))
CONTROL = 8
#: Slots of the control block (READY: the current period's deadline in ns, set by the clock).
STOP, FAULT, FAULT_TASK, FINISHED, TICKS, PERIODS, MISSES, READY = range(CONTROL)
#: The real-time processes, in the order of the statistics segment's rows.
PROC_NAMES = ("clock", "dynamics", "central", "joint")
#: Per process in the statistics segment: count, last_us, max_us, misses, p50_us, p99_us, the
#: task process's phase (rt.children.PHASE), when its loop began (ns, monotonic;
#: rt.children.LOOP_T0), and the clock's heartbeat (ns, monotonic; the supervisor's watchdog
#: over the clock).
STATS_FIELDS = 9
#: Declared ranges of the tunables: name -> (min, max, type, description), the physical
#: range of the input each sets (:mod:`spacearm.inputs`: one range for a scenario and a live
#: change). Changes outside a range are rejected by the monitor (never clamped).
PARAM_SPECS: dict[str, tuple[float, float, str, str]] = {
    t.name: (t.input.lo, t.input.hi, "float", t.doc) for t in TUNABLES}
#: the tunables whose lower bound (0) is exclusive (a weight or a bound that must not be 0)
PARAM_MIN_EXCLUSIVE: frozenset[str] = frozenset(t.name for t in TUNABLES if t.input.positive)


@dataclass(frozen=True)
class BusLayout:
    n: int
    row_width: int
    ring_rows: int
    central_row: int  # C

    @classmethod
    def for_joints(cls, n: int, ring_rows: int = 4096) -> BusLayout:
        """The layout for ``n`` joints, sized by the telemetry schema: ``W`` = the dynamic
        log's width, ``C`` = the width of its central block."""
        row = schema.layout(n)
        c = row.central
        return cls(n=n, row_width=row.width, ring_rows=ring_rows,
                   central_row=c.stop - c.start)

    @property
    def state_size(self) -> int:
        return 13 + 2 * self.n

    @property
    def offsets(self) -> dict[str, tuple[int, int]]:
        n, S, C = self.n, self.state_size, self.central_row
        blocks = [
            ("header", HEADER),
            ("dyn", 2 + 2 * S),
            ("central", 4 + 3 * n + C),
            ("joint", 2 + n),
            ("params", 2 + len(PARAM_NAMES)),
            ("control", CONTROL),
            ("ring", self.ring_rows * self.row_width),
            ("ring_head", 2),
        ]
        out, off = {}, 0
        for name, size in blocks:
            out[name] = (off, size)
            off += size
        out["total"] = (off, 0)
        return out

    @property
    def nbytes(self) -> int:
        return self.offsets["total"][0] * 8


class Bus:
    """Named views over a bus buffer (numpy array or shared-memory ``buf``)."""

    def __init__(self, layout: BusLayout, buffer=None, *, create: bool = True,
                 back_pressure: bool = False) -> None:
        self.layout = layout
        total = layout.offsets["total"][0]
        if buffer is None:
            self.a = np.zeros(total)
        else:
            self.a = np.ndarray((total,), dtype=np.float64, buffer=buffer)
        o = layout.offsets
        n, S = layout.n, layout.state_size

        def blk(name: str) -> np.ndarray:
            off, size = o[name]
            return self.a[off : off + size]

        self.header = blk("header")
        if create:
            self.a[:] = 0.0
            self.header[:7] = (MAGIC, VERSION, n, layout.row_width, layout.ring_rows,
                               len(PARAM_NAMES), float(back_pressure))
        elif int(self.header[0]) != MAGIC or int(self.header[1]) != VERSION:
            raise RuntimeError(
                f"bus layout mismatch (magic {self.header[0]:.0f}, version {self.header[1]:.0f};"
                f" expected version {VERSION})"
            )
        d = blk("dyn")
        self.dyn_tick, self.dyn_t, self.x = d[0:1], d[1:2], d[2 : 2 + S]
        #: the state as the controllers measure it (the dynamics task's sensors)
        self.x_meas = d[2 + S : 2 + 2 * S]
        c = blk("central")
        self.cycle, self.t_cycle = c[0:1], c[1:2]  # c[2:4] reserved (0)
        self.q_ref = c[4 : 4 + n]
        self.dq_ref = c[4 + n : 4 + 2 * n]
        self.tau_ff = c[4 + 2 * n : 4 + 3 * n]
        self.central_row = c[4 + 3 * n :]
        j = blk("joint")
        self.joint_tick, self.tau = j[0:1], j[2 : 2 + n]
        p = blk("params")
        self.params_seq, self.params = p[0:1], p[2:]
        self.control = blk("control")
        self.ring = blk("ring").reshape(layout.ring_rows, layout.row_width)
        self.ring_head = blk("ring_head")
        #: the writer waits for the logger rather than overwrite an unread row
        self.back_pressure = bool(self.header[6])

    # -- the ring buffer of log rows (single writer: the joint task) -----------------------------
    def push_row(self, row: np.ndarray) -> None:
        head = int(self.ring_head[0])
        R = self.layout.ring_rows
        if self.back_pressure:
            self.wait_for_room()
        self.ring[head % R] = row
        self.ring_head[0] = head + 1  # publish after the row is written

    def wait_for_room(self) -> None:
        """With back-pressure on, wait while the logger is a ring behind (or until the stop
        flag): the next row would overwrite one it has not read. The C++ joint twin pushes
        rows itself; its caller waits here first (runners.tasks.JointTask.step)."""
        R = self.layout.ring_rows
        while (int(self.ring_head[0]) - int(self.ring_head[1]) >= R
               and not self.control[STOP]):
            time.sleep(0.0005)

    def taken(self, head: int) -> None:
        """The logger has read every row before ``head`` (the writer may reuse their slots)."""
        self.ring_head[1] = float(head)

    def rows_since(self, start: int) -> tuple[np.ndarray, int, int]:
        """Rows pushed since ``start`` (a copy), the new head, and how many were overwritten
        before they could be read (a reader that falls behind loses the oldest rows)."""
        head = int(self.ring_head[0])
        R = self.layout.ring_rows
        lost = max(0, head - start - R)
        start = max(start, head - R)
        idx = np.arange(start, head) % R
        return self.ring[idx].copy(), head, lost

    def set_params(self, values: dict[str, float]) -> None:
        for k, v in values.items():
            self.params[PARAM_NAMES.index(k)] = float(v)
        self.params_seq[0] += 1

    def get_params(self) -> dict[str, float]:
        return {k: float(self.params[i]) for i, k in enumerate(PARAM_NAMES)}


def detach(*segments) -> None:
    """Close this process's mappings of shared-memory segments (their creator unlinks them)."""
    for shm in segments:
        try:
            shm.close()
        except BufferError:  # a view still alive: the mapping goes with the process
            pass
