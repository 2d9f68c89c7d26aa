"""The telemetry schema: every column of the run log, declared once.

Each :class:`Field` gives a column (or a block of columns) its name, unit, frame, meaning and
the group that writes it. From this table come the column names of the kinematic, dynamic and
real-time logs (:func:`columns`), their units (:func:`units`), each field's slice of a row
(:class:`RowLayout`), the central controller's part of a row that travels over the bus
(:attr:`RowLayout.central`), the tables of docs/log-format.md (:func:`markdown_table`, checked
by a test) and the sidecar's ``columns`` units.

Adding a column is one edit: append a :class:`Field` to the group that computes it (a new
group, e.g. for a new simulator, goes after the existing ones). Readers look columns up by
name, so appending keeps ``format_version`` (docs/log-format.md, Versioning); the bus block
is sized from the schema and its version follows the layout.

Groups, in row order:

* ``state`` - the plant's state and time (any simulator);
* ``ee`` - the end-effector point at the row's state;
* ``central`` - what the central controller computed on the cycle (commands, references,
  planner diagnostics, task errors): the block the central task publishes on the bus;
* ``momentum`` - the system's total momentum at the row's state;
* ``dynamic`` - the joint servo's reference and torque (dynamic and real-time runs only).

The ``central`` group is split by the docs into the mandatory columns (up to the base
attitude reference) and the standard extras (from ``R1``): :data:`MANDATORY_END`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

__all__ = [
    "FIELDS",
    "GROUPS",
    "Field",
    "RowLayout",
    "columns",
    "layout",
    "markdown_table",
    "names_of",
    "units",
]

_XYZ = ("x", "y", "z")
_WXYZ = ("w", "x", "y", "z")
_123 = ("1", "2", "3")


@dataclass(frozen=True)
class Field:
    """One column, or a block of columns named ``name + suffix`` (``sep`` between).

    ``suffixes`` are the component names (``("x", "y", "z")``); ``per_joint`` blocks have one
    column per joint, ``name1 .. name<n>``.
    """

    name: str
    unit: str
    frame: str
    meaning: str
    group: str
    suffixes: tuple[str, ...] = ()
    sep: str = "_"
    per_joint: bool = False
    #: the docs' name of the block when it is not ``name_x, ...`` (e.g. ``base_x, ...``)
    doc: str = ""

    def names(self, n: int) -> list[str]:
        if self.per_joint:
            return [f"{self.name}{i}" for i in range(1, n + 1)]
        if self.suffixes:
            return [f"{self.name}{self.sep}{s}" for s in self.suffixes]
        return [self.name]

    def size(self, n: int) -> int:
        return n if self.per_joint else max(1, len(self.suffixes))

    def doc_name(self) -> str:
        if self.doc:
            return self.doc
        if self.per_joint:
            return f"`{self.name}1 .. {self.name}n`"
        if self.suffixes:
            if len(self.suffixes) == 3 and self.suffixes == _123:
                return f"`{self.name}{self.sep}1 .. {self.name}{self.sep}3`"
            return "`" + ", ".join(f"{self.name}{self.sep}{s}" for s in self.suffixes) + "`"
        return f"`{self.name}`"


GROUPS = ("state", "ee", "central", "momentum", "dynamic")

FIELDS: tuple[Field, ...] = (
    # -- state ------------------------------------------------------------------------------
    Field("t", "s", "-", "simulation time", "state"),
    Field("base", "m", "world", "origin of the base link frame, in world", "state", _XYZ),
    Field("base_q", "1", "body to world",
          "attitude of the base link frame in world (body to world)", "state", _WXYZ, sep=""),
    Field("base_v", "m/s", "world", "linear velocity of the base link frame origin, world axes",
          "state", _XYZ, sep=""),
    Field("base_w", "rad/s", "world", "angular velocity of the base, world axes", "state", _XYZ,
          sep=""),
    Field("q", "rad", "joint", "joint positions", "state", per_joint=True),
    Field("dq", "rad/s", "joint", "joint rates", "state", per_joint=True),
    # -- ee ---------------------------------------------------------------------------------
    Field("ee", "m", "world",
          "end-effector point (`ee_offset` in the `ee_link` frame), in world", "ee", _XYZ),
    # -- central ----------------------------------------------------------------------------
    Field("cmd_v", "m/s", "world", "end-effector linear velocity command given to the planner "
          "on this row (after feedback), world", "central", _XYZ, sep=""),
    Field("cmd_w", "rad/s", "world", "base angular velocity command given to the planner on "
          "this row (after feedback), world", "central", _XYZ, sep=""),
    Field("rate_scale", "1", "-", "the uniform factor applied to all joint rates to respect the "
          "rate limits; `1` when no limit is engaged", "central"),
    Field("ee_ref", "m", "world", "end-effector reference position, world", "central", _XYZ),
    Field("base_ref_q", "1", "body to world", "base attitude reference, body to world",
          "central", _WXYZ, sep=""),
    Field("R1", "kg m^2/s", "world", "residual of the angular momentum equation (eq. 4): "
          "`I_S w_b - L0 + I_M dq`, world", "central", _XYZ),
    Field("R2", "m/s", "world", "residual of the end-effector equation (eq. 5): "
          "`x_dot - J_S w_b - J_M dq - x0_dot`, world", "central", _XYZ),
    Field("sv_IM", "kg m^2", "-", "singular values of `I_M` (per rad), largest first",
          "central", _123),
    Field("sv_JM", "m", "-", "singular values of `J_M` (per rad), largest first", "central",
          _123),
    Field("sv_JMP", "m", "-", "singular values of `J_M P` (per rad), `P = I - I_M^+ I_M`, "
          "largest first", "central", _123),
    Field("singularity", "1", "-", "`0` none, `1` dynamic (`I_M` or `J_M` loses rank), "
          "`2` algorithmic (`J_M P` loses rank), `3` task (global planner: the zero-momentum "
          "task matrix `G` below its conditioning bound, docs/optimal.md)", "central"),
    Field("inverse_engaged", "1", "-",
          "`1` if a robust inverse filtered or damped noticeably on this row, else `0`",
          "central"),
    Field("att_err_deg", "deg", "-", "base attitude error angle: the geodesic angle between "
          "`base_ref_q*` and `base_q*`, in [0, 180]", "central"),
    Field("ee_err_mm", "mm", "world",
          "end-effector position error: the distance between `ee_ref_*` and `ee_*`", "central"),
    Field("replan", "1", "-", "the global planner's re-plan that takes effect on this row "
          "(docs/optimal.md, \"Re-planning\"): `0` none, `1` applied (its path followed from "
          "here), `2` overran its iteration budget, `3` missed its tolerances (both: the path "
          "kept)", "central"),
    # -- momentum ---------------------------------------------------------------------------
    Field("mom_P", "kg m/s", "world", "total linear momentum of the system, world", "momentum",
          _XYZ),
    Field("mom_L", "kg m^2/s", "world",
          "total angular momentum about the system CoM, world", "momentum", _XYZ),
    # -- dynamic ----------------------------------------------------------------------------
    Field("q_ref", "rad", "joint", "joint position reference given to the joint servo",
          "dynamic", per_joint=True),
    Field("dq_ref", "rad/s", "joint", "joint rate reference (the planner's output)", "dynamic",
          per_joint=True),
    Field("tau", "N m", "joint", "joint torques applied", "dynamic", per_joint=True),
)

#: The last field of the mandatory columns (docs/log-format.md); the standard extras follow.
MANDATORY_END = "base_ref_q"
#: The first field of the central block that the controller's ``head`` does not hold.
HEAD_END = "base_ref_q"

_BY_NAME = {f.name: f for f in FIELDS}
assert len(_BY_NAME) == len(FIELDS)
assert [f.group for f in FIELDS] == sorted((f.group for f in FIELDS), key=GROUPS.index)


def names_of(field: str, n: int = 1) -> list[str]:
    """The column names of one field (``names_of("base_q") == ["base_qw", ...]``)."""
    return _BY_NAME[field].names(n)


def fields(*, dynamic: bool = True) -> tuple[Field, ...]:
    return tuple(f for f in FIELDS if dynamic or f.group != "dynamic")


@dataclass(frozen=True)
class RowLayout:
    """The row of an ``n``-joint log: column names and each field's slice."""

    n: int
    dynamic: bool
    names: tuple[str, ...]
    slices: dict[str, slice]

    @property
    def width(self) -> int:
        return len(self.names)

    def __getitem__(self, field: str) -> slice:
        return self.slices[field]

    def group(self, group: str) -> slice:
        """The contiguous slice of a group's fields."""
        fs = [f for f in fields(dynamic=self.dynamic) if f.group == group]
        return slice(self.slices[fs[0].name].start, self.slices[fs[-1].name].stop)

    @property
    def central(self) -> slice:
        """The central controller's block (published on the bus, copied into each row)."""
        return self.group("central")

    @property
    def head(self) -> slice:
        """Within :attr:`central`, the controller's ``head``: commands, rate scale, references
        (``cmd_v`` .. ``base_ref_q``), relative to the block's start."""
        c0 = self.central.start
        return slice(0, self.slices[HEAD_END].stop - c0)

    @property
    def mandatory(self) -> int:
        """Number of mandatory columns (``31 + 2 n``)."""
        return self.slices[MANDATORY_END].stop


@lru_cache(maxsize=64)
def layout(n: int, dynamic: bool = True) -> RowLayout:
    """The row layout of an ``n``-joint log (``dynamic``: with the servo's columns)."""
    if int(n) != n or n < 1:
        raise ValueError(f"n (number of joints) must be a positive integer, got {n!r}")
    n = int(n)
    names: list[str] = []
    slices: dict[str, slice] = {}
    for f in fields(dynamic=dynamic):
        slices[f.name] = slice(len(names), len(names) + f.size(n))
        names += f.names(n)
    return RowLayout(n, dynamic, tuple(names), slices)


def columns(n: int, dynamic: bool = True) -> list[str]:
    """Column names of an ``n``-joint log, in order."""
    return list(layout(n, dynamic).names)


def units(n: int, dynamic: bool = True) -> dict[str, str]:
    """``{column: unit}`` in column order."""
    out: dict[str, str] = {}
    for f in fields(dynamic=dynamic):
        for name in f.names(n):
            out[name] = f.unit
    return out


def unit_of(column: str) -> str:
    """The unit of a column name of any log (``""`` when the schema does not know it)."""
    for f in FIELDS:
        if column == f.name and not f.suffixes and not f.per_joint:
            return f.unit
        if f.suffixes and column in f.names(1):
            return f.unit
        if f.per_joint and column.startswith(f.name):
            rest = column[len(f.name):]
            if rest.isdigit() and rest[0] != "0":
                return f.unit
    return ""


def markdown_table(group: str | tuple[str, ...], *, frame: bool = True,
                   start: str | None = None, stop: str | None = None) -> str:
    """The docs' table of the fields of ``group`` (from field ``start`` to ``stop``,
    inclusive): ``| column | unit | frame / meaning |`` (or ``meaning``)."""
    groups = (group,) if isinstance(group, str) else group
    fs = [f for f in FIELDS if f.group in groups]
    names = [f.name for f in fs]
    fs = fs[names.index(start) if start else 0: names.index(stop) + 1 if stop else None]
    head = "| column | unit | frame / meaning |" if frame else "| column | unit | meaning |"
    lines = [head, "|---|---|---|"]
    for f in fs:
        lines.append(f"| {f.doc_name()} | {f.unit} | {f.meaning} |")
    return "\n".join(lines)
