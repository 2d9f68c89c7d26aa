"""SpaceRobot: a URDF on a free-flyer root (Pinocchio), and the state of a free-floating robot.

Frames: the world (inertial) frame is the base frame at t = 0 (notes E1). The base pose is the
base link frame in the world; the base twist is the linear velocity of the base frame origin
and the angular velocity, both in world axes. Quaternions are scalar-first (w, x, y, z).

The model is immutable and picklable (it is rebuilt from its URDF text in another process);
per-thread scratch lives in a :class:`Workspace` made by :meth:`SpaceRobot.workspace`.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from spacearm.errors import InputError
from spacearm.maths.attitude import quat_to_matrix
from spacearm.model.momentum import Workspace
from spacearm.model.pinmap import to_pin_index
from spacearm.model.urdf import (
    UrdfReport,
    default_ee_link,
    read_urdf_file,
    select_arm,
    tidy_urdf,
)
from spacearm.model.urdf import urdf_text as urdf_text_of

BUILTIN_ROBOTS = {"zhou2017": "zhou2017_7dof.urdf"}
#: The paper's initial joint angles (notes E19), deg, for the built-in robot.
ZHOU2017_Q0_DEG = (0.0, -90.0, 0.0, 0.0, 0.0, 0.0, 0.0)
_EE_FRAME = "spacearm_ee_point"


class State:
    """Flat state vector ``x`` (float64, length ``13 + 2n``) with named views.

    Layout: ``[base_pos_world(3), base_quat_wxyz(4), q(n), base_vel_world(3),
    base_omega_world(3), dq(n)]``. The views share memory with ``x``.
    """

    __slots__ = ("x", "n")

    def __init__(self, n: int, x: np.ndarray | None = None) -> None:
        self.n = n
        if x is None:
            x = np.zeros(13 + 2 * n)
            x[3] = 1.0
        elif x.shape != (13 + 2 * n,) or x.dtype != np.float64:
            raise ValueError(f"state vector must be float64 of length {13 + 2 * n}")
        self.x = x

    @staticmethod
    def size(n: int) -> int:
        return 13 + 2 * n

    @property
    def base_pos_world(self) -> np.ndarray:
        return self.x[0:3]

    @property
    def base_quat_wxyz(self) -> np.ndarray:
        return self.x[3:7]

    @property
    def q(self) -> np.ndarray:
        return self.x[7 : 7 + self.n]

    @property
    def pose(self) -> np.ndarray:
        """Configuration part ``[base_pos_world, base_quat_wxyz, q]`` (7 + n)."""
        return self.x[0 : 7 + self.n]

    @property
    def base_vel_world(self) -> np.ndarray:
        return self.x[7 + self.n : 10 + self.n]

    @property
    def base_omega_world(self) -> np.ndarray:
        return self.x[10 + self.n : 13 + self.n]

    @property
    def dq(self) -> np.ndarray:
        return self.x[13 + self.n : 13 + 2 * self.n]

    @property
    def velocity(self) -> np.ndarray:
        """Velocity part ``[base_vel_world, base_omega_world, dq]`` (6 + n)."""
        return self.x[7 + self.n :]

    def copy(self) -> State:
        return State(self.n, self.x.copy())

    def __repr__(self) -> str:
        return (
            f"State(base_pos_world={self.base_pos_world.tolist()}, "
            f"base_quat_wxyz={self.base_quat_wxyz.tolist()}, q={self.q.tolist()}, "
            f"base_vel_world={self.base_vel_world.tolist()}, "
            f"base_omega_world={self.base_omega_world.tolist()}, dq={self.dq.tolist()})"
        )


class SpaceRobot:
    """A free-floating serial robot: base link on a free-flyer root, one arm of ``n`` joints.

    Build with :meth:`from_urdf` or :meth:`builtin`. Attributes are read-only.
    """

    _frozen = False

    def __init__(
        self,
        urdf_text: str,
        *,
        source: str = "<urdf>",
        urdf_path: str | None = None,
        base_link: str | None = None,
        ee_link: str | None = None,
        ee_offset: tuple[float, float, float] | list[float] = (0.0, 0.0, 0.0),
        q0: tuple[float, ...] | list[float] | None = None,
        name: str | None = None,
        locked_joints: dict[str, float] | None = None,
        ee_links: tuple[str, ...] | list[str] | None = None,
        ee_offsets: Any = None,
    ) -> None:
        base_dir = Path(urdf_path).parent if urdf_path else None
        report = tidy_urdf(urdf_text, source, base_dir)
        self._init_args = dict(
            urdf_text=urdf_text,
            source=source,
            urdf_path=urdf_path,
            base_link=base_link,
            ee_link=ee_link,
            ee_offset=tuple(ee_offset),
            q0=None if q0 is None else tuple(q0),
            name=name,
            locked_joints=None if locked_joints is None else dict(locked_joints),
            ee_links=None if ee_links is None else tuple(ee_links),
            ee_offsets=None if ee_offsets is None else tuple(tuple(o) for o in ee_offsets),
        )
        self._build(report, source, urdf_path, base_link, ee_link, ee_offset, q0, name,
                    locked_joints, ee_links, ee_offsets)
        self._frozen = True

    # -- construction -----------------------------------------------------------------------
    @classmethod
    def from_urdf(
        cls,
        path: str | Path,
        *,
        base_link: str | None = None,
        ee_link: str | None = None,
        ee_offset: tuple[float, float, float] | list[float] = (0.0, 0.0, 0.0),
        q0: tuple[float, ...] | list[float] | None = None,
        locked_joints: dict[str, float] | None = None,
        ee_links: tuple[str, ...] | list[str] | None = None,
        ee_offsets: Any = None,
    ) -> SpaceRobot:
        """Load a URDF file (a path or ``package://PACKAGE/PATH``). ``base_link`` defaults to
        the URDF's root link, ``ee_link`` to the end of the arm
        (:func:`~spacearm.model.urdf.default_ee_link`); ``ee_offset`` (m) is the end-effector point
        in the ``ee_link`` frame; ``q0`` (rad) the reference joint angles (default: zeros,
        moved inside the joint limits with a note); ``locked_joints`` the values (rad or m)
        at which joints off the arm's chain are locked (default 0). ``ee_links`` (exclusive
        with ``ee_link``): several end-effectors, the arm's joints the union of the chains
        from the base to each (nothing on them locked), ``ee_offsets`` one point (m) in each
        link's frame (default zeros); the single-end-effector attributes (``ee_link``,
        ``ee_frame_id``, ...) are those of the first."""
        text, p = read_urdf_file(path)
        return cls(
            text,
            source=str(path) if str(path).startswith("package://") else str(p),
            urdf_path=str(p.resolve()),
            base_link=base_link,
            ee_link=ee_link,
            ee_offset=ee_offset,
            q0=q0,
            locked_joints=locked_joints,
            ee_links=ee_links,
            ee_offsets=ee_offsets,
        )

    @classmethod
    def builtin(cls, name: str = "zhou2017", **kwargs: Any) -> SpaceRobot:
        """A shipped robot by name (``zhou2017``: the paper's 7-DOF arm, reconstructed)."""
        if name not in BUILTIN_ROBOTS:
            raise InputError(f"unknown built-in robot '{name}' (known: {sorted(BUILTIN_ROBOTS)})")
        path = resources.files("spacearm") / "models" / BUILTIN_ROBOTS[name]
        text = path.read_text(encoding="utf-8")
        if name == "zhou2017":
            kwargs.setdefault("q0", tuple(math.radians(a) for a in ZHOU2017_Q0_DEG))
            kwargs.setdefault("ee_link", "tcp")
        return cls(text, source=f"builtin:{name}", urdf_path=str(path), name=name, **kwargs)

    def _build(
        self,
        report: UrdfReport,
        source: str,
        urdf_path: str | None,
        base_link: str | None,
        ee_link: str | None,
        ee_offset: Any,
        q0: Any,
        name: str | None,
        locked_joints: dict[str, float] | None = None,
        ee_links: Any = None,
        ee_offsets: Any = None,
    ) -> None:
        links = report.links
        if base_link is None:
            base_link = report.root_link
        if base_link is not None and base_link == report.dropped_root:
            raise InputError(
                f"{source}: base link '{base_link}' is the URDF's massless root link, dropped "
                f"when loading (a fixed-base anchor fixed to '{report.root_link}', not a body): "
                f"the base is '{report.root_link}'; omit the base link or give that one")
        if base_link not in links:
            raise InputError(f"{source}: unknown base link '{base_link}' (links: {links})")
        if base_link != report.root_link:
            raise InputError(
                f"{source}: base link '{base_link}' is not the URDF's root link "
                f"'{report.root_link}' (the free-flyer attaches to the root)"
            )
        if not report.joint_info:
            raise InputError(f"{source}: the robot has no moving joints")
        if ee_links is not None:
            if ee_link is not None:
                raise InputError(f"{source}: give either ee_link or ee_links, not both")
            ee_links = list(ee_links)
            if not ee_links or not all(isinstance(e, str) for e in ee_links):
                raise InputError(f"{source}: ee_links must be a list of link names")
            dup = sorted({e for e in ee_links if ee_links.count(e) > 1})
            if dup:
                raise InputError(f"{source}: ee_links names {dup} twice")
            if ee_offsets is None:
                ee_offsets = [(0.0, 0.0, 0.0)] * len(ee_links)
            ee_offsets = list(ee_offsets)
            if len(ee_offsets) != len(ee_links):
                raise InputError(f"{source}: ee_offsets: expected {len(ee_links)} points (one "
                                 f"per end-effector link), got {len(ee_offsets)}")
            ee_link, ee_offset = ee_links[0], ee_offsets[0]
        elif ee_offsets is not None:
            raise InputError(f"{source}: ee_offsets needs ee_links")
        default_chain = ee_link is None
        if ee_link is None:
            ee_link, ee_notes = default_ee_link(report, source)
            report.notes.extend(ee_notes)
        if ee_link is not None and ee_link == report.dropped_root:
            raise InputError(
                f"{source}: end-effector link '{ee_link}' is the URDF's massless root link, "
                f"dropped when loading (the base is '{report.root_link}')")
        ees = list(ee_links) if ee_links is not None else [ee_link]
        offs = list(ee_offsets) if ee_links is not None else [ee_offset]
        for e in ees:
            if e is not None and e == report.dropped_root:
                raise InputError(
                    f"{source}: end-effector link '{e}' is the URDF's massless root link, "
                    f"dropped when loading (the base is '{report.root_link}')")
            if e not in links:
                raise InputError(f"{source}: unknown end-effector link '{e}' (links: {links})")
        text, chain, arm_notes = select_arm(report, source, base_link,
                                            ees if ee_links is not None else ee_link,
                                            locked_joints)
        if not chain:
            raise InputError(f"{source}: no moving joint between '{base_link}' and '{ee_link}'")
        with _captured_stderr() as said:
            try:
                model = pin.buildModelFromXML(text, pin.JointModelFreeFlyer())
            except Exception as exc:  # pinocchio's parser errors are RuntimeError/ValueError
                model, err = None, exc
        if model is None:
            detail = said()  # urdfdom's own message (C++, to stderr), as one line
            detail = f"{detail}; " if detail else ""
            raise InputError(f"{source}: Pinocchio cannot read the URDF ({detail}{err})")
        n = len(chain)
        if model.nq != 7 + n or model.nv != 6 + n:
            raise InputError(f"{source}: unexpected joint coordinates (nq={model.nq})")
        pin_names = [model.names[j] for j in range(2, model.njoints)]
        if len(ees) > 1 and sorted(pin_names) == sorted(chain):
            chain = pin_names   # several chains: Pinocchio's depth-first order of the tree
        if pin_names != chain:
            raise InputError(f"{source}: joint order {pin_names} differs from chain {chain}")
        ee_fids, ee_parents, ee_offs = [], [], []
        for i, (e, o) in enumerate(zip(ees, offs, strict=True)):
            key = "ee_offset" if len(ees) == 1 else f"ee_offsets[{i}]"
            try:
                off = np.array([float(v) for v in o], dtype=float)
            except (TypeError, ValueError):
                raise InputError(f"{source}: {key} must be 3 numbers (m)") from None
            if off.shape != (3,) or not np.all(np.isfinite(off)):
                raise InputError(f"{source}: {key} must be 3 finite numbers (m)")
            # by type: a joint and a link may share a name (z1's 'gripperStator')
            if not model.existFrame(e, pin.FrameType.BODY):
                raise InputError(f"{source}: Pinocchio has no frame for link '{e}'")
            fid = model.getFrameId(e, pin.FrameType.BODY)
            link_frame = model.frames[fid]
            if link_frame.parentJoint < 2:
                raise InputError(f"{source}: end-effector link '{e}' is not below the base "
                                 f"'{base_link}' (no moving joint between them)")
            placement = link_frame.placement * pin.SE3(np.eye(3), off)
            ee_fids.append(int(model.addFrame(
                pin.Frame(_EE_FRAME if i == 0 else f"{_EE_FRAME}_{i + 1}",
                          link_frame.parentJoint, fid, placement, pin.FrameType.OP_FRAME))))
            ee_parents.append(int(link_frame.parentJoint))
            ee_offs.append(off)
        ee_fid, off = ee_fids[0], ee_offs[0]
        link_frame = model.frames[model.frames[ee_fid].parentFrame]
        model.gravity = pin.Motion.Zero()
        lower = np.array(model.lowerPositionLimit[7:], dtype=float)
        upper = np.array(model.upperPositionLimit[7:], dtype=float)
        notes = list(report.notes) + arm_notes
        if q0 is None:
            # zeros, each moved to the nearest point inside its limits (the Panda's joint 4
            # has no zero inside its range)
            q0a = np.clip(np.zeros(n), lower, upper)
            moved = [k for k in range(n) if q0a[k] != 0.0]
            if moved:
                notes.append("default q0: zero moved inside the limits for " + ", ".join(
                    f"'{chain[k]}' ({math.degrees(q0a[k]):.4g} deg)" for k in moved))
        else:
            q0a = np.array([float(v) for v in q0], dtype=float)
            if q0a.shape != (n,) or not np.all(np.isfinite(q0a)):
                raise InputError(f"{source}: q0 must be {n} finite joint angles (rad)")
            bad = joint_outside(q0a, lower, upper, chain)
            if bad:
                raise InputError(f"{source}: q0: {bad}")
        vlim = np.array(model.velocityLimit[6:], dtype=float)
        elim = np.array(model.effortLimit[6:], dtype=float)
        # link masses per URDF link (the base includes links fixed to it in Pinocchio's body)
        body_masses = [float(model.inertias[j].mass) for j in range(1, model.njoints)]
        self.model = model
        self.name = name or report.robot_name
        self.source = source
        self.urdf_path = urdf_path
        self.urdf_text = text
        #: the same arm (resolved, tidied, locked) with the URDF's ``<visual>`` elements: what
        #: the 3D view, the recording and ``view`` draw (:mod:`spacearm.model.scene`)
        self.display_urdf_text = urdf_text_of(report.tree, visuals=True)
        #: the default chain was taken (no ``ee_link`` given)
        self.default_chain = default_chain
        self.notes = tuple(notes)
        self.base_link = base_link
        self.ee_link = ee_link
        self.ee_offset = tuple(float(v) for v in off)
        #: every end-effector link (one: ``(ee_link,)``), its point (m, in that link's frame)
        #: and its frame in :attr:`model`; the single-end-effector attributes are the first's
        self.ee_links = tuple(ees)
        self.ee_offsets = tuple(tuple(float(v) for v in o) for o in ee_offs)
        self.ee_frame_ids = tuple(ee_fids)
        self.ee_parent_joints = tuple(ee_parents)
        self.ee_points_in_joint = tuple(
            tuple(float(v) for v in model.frames[f].placement.translation) for f in ee_fids)
        self.joint_names = tuple(chain)
        self.n = n
        self.q0 = tuple(float(v) for v in q0a)
        self.link_masses = dict(report.masses)
        self.body_masses = tuple(body_masses)  # base body then one per joint (with fixed kids)
        self.total_mass = float(sum(body_masses))
        self.lower_limits = tuple(float(v) for v in lower)
        self.upper_limits = tuple(float(v) for v in upper)
        self.velocity_limits = tuple(float(v) for v in vlim)
        self.effort_limits = tuple(float(v) for v in elim)
        self.ee_frame_id = int(ee_fid)
        self.ee_parent_joint = int(link_frame.parentJoint)
        ee_placement = model.frames[ee_fid].placement
        self.ee_point_in_joint = tuple(float(v) for v in ee_placement.translation)
        support = set(model.supports[self.ee_parent_joint])
        self.ee_mask = tuple(1.0 if (k + 2) in support else 0.0 for k in range(n))
        #: URDF ``<dynamics damping friction>`` of the chain joints (N m s/rad, N m), as
        #: declared; the forward dynamics do not model them (a note says so)
        self.joint_dynamics = {j: report.joint_dynamics[j] for j in chain
                               if j in report.joint_dynamics}
        if self.total_mass <= 0.0:
            raise InputError(f"{source}: total mass is not positive")
        # the arm's joint-space inertia H* must be positive definite (a chain joint that
        # moves only a point mass on its own axis has none)
        H = self._h_star(q0a)
        try:
            if not np.all(np.isfinite(H)):
                raise np.linalg.LinAlgError("non-finite entries")
            ev, vec = np.linalg.eigh(H)
        except np.linalg.LinAlgError as exc:
            raise InputError(f"{source}: the joint-space inertia at q0 cannot be computed "
                             f"({exc}): are the masses and inertias in kg and kg m^2?") from None
        if not ev[0] > 1e-12 * max(ev[-1], 1e-300):
            k = int(np.argmax(np.abs(vec[:, 0])))
            raise InputError(f"{source}: joint '{chain[k]}' moves no inertia about its axis "
                             f"(the joint-space inertia is singular at q0: smallest eigenvalue "
                             f"{ev[0]:.3g} kg m^2); give its links an <inertia>")

    def _h_star(self, q: np.ndarray) -> np.ndarray:
        """The arm's joint-space inertia ``H* = H_m - H_bm^T H_b^-1 H_bm`` (n x n, kg m^2 for
        revolute joints) at joint angles ``q`` (rad); the base pose does not matter."""
        model = self.model
        qp = pin.neutral(model)
        qp[7:] = q
        M = pin.crba(model, model.createData(), qp)
        M = np.triu(M) + np.triu(M, 1).T
        Hb, Hbm, Hm = M[:6, :6], M[:6, 6:], M[6:, 6:]
        H = Hm - Hbm.T @ np.linalg.solve(Hb, Hbm)
        return 0.5 * (H + H.T)

    def joint_space_inertia(self, q: Any = None) -> np.ndarray:
        """``H*`` (n x n, kg m^2) at the joint angles ``q`` (rad; default ``q0``): the inertia
        the joint torques see with the base free (paper eq. 1 with ``F_b = 0``)."""
        return self._h_star(np.asarray(self.q0 if q is None else q, dtype=float))

    def limit_violation(self, q: Any, tol: float = 0.0) -> str:
        """'' when every angle of ``q`` (rad) is inside the URDF limits (widened by ``tol``),
        else one phrase naming the first joint outside."""
        q = np.asarray(q, dtype=float)
        lo, hi = np.array(self.lower_limits), np.array(self.upper_limits)
        if not joint_outside(q, lo - tol, hi + tol, self.joint_names):
            return ""
        far = (q < lo - tol) | (q > hi + tol)  # name a joint beyond the tolerance
        return joint_outside(np.where(far, q, np.clip(q, lo, hi)), lo, hi, self.joint_names)

    # -- immutability and pickling ------------------------------------------------------------
    def __setattr__(self, key: str, value: Any) -> None:
        if self._frozen:
            raise AttributeError("SpaceRobot is immutable")
        object.__setattr__(self, key, value)

    def __reduce__(self):
        return (_rebuild, (self._init_args,))

    def __repr__(self) -> str:
        return (
            f"SpaceRobot({self.name!r}, n={self.n}, base_link={self.base_link!r}, "
            f"ee_link={self.ee_link!r}, total_mass={self.total_mass:.3f} kg)"
        )

    # -- states and scratch -------------------------------------------------------------------
    def state(
        self,
        q: Any = None,
        *,
        base_pos_world: Any = (0.0, 0.0, 0.0),
        base_quat_wxyz: Any = (1.0, 0.0, 0.0, 0.0),
        dq: Any = None,
        base_vel_world: Any = (0.0, 0.0, 0.0),
        base_omega_world: Any = (0.0, 0.0, 0.0),
    ) -> State:
        """A new state; ``q`` defaults to the robot's ``q0``."""
        s = State(self.n)
        s.base_pos_world[:] = base_pos_world
        s.base_quat_wxyz[:] = base_quat_wxyz
        s.q[:] = self.q0 if q is None else q
        if dq is not None:
            s.dq[:] = dq
        s.base_vel_world[:] = base_vel_world
        s.base_omega_world[:] = base_omega_world
        return s

    def workspace(self) -> Workspace:
        """Scratch buffers and a Pinocchio ``Data`` for one thread of computation."""
        return Workspace(self)

    def pin_q(self, state: State) -> np.ndarray:
        """Pinocchio's configuration ``[p, qx, qy, qz, qw, q]`` for ``state``."""
        return state.x[to_pin_index(self.n)]

    def pin_v(self, state: State) -> np.ndarray:
        """Pinocchio's velocity ``[R^T v_b, R^T w_b, dq]`` (base-frame twist of the origin)."""
        R = quat_to_matrix(state.base_quat_wxyz)
        return np.concatenate(
            [R.T @ state.base_vel_world, R.T @ state.base_omega_world, state.dq]
        )


def joint_kinds(urdf: str | Path | None = None, builtin: str | None = None) -> dict[str, str]:
    """``{joint: "revolute" | "prismatic"}`` of the moving joints of a URDF file (a path or
    ``package://``) or of a built-in robot, before any is locked."""
    if builtin is not None:
        if builtin not in BUILTIN_ROBOTS:
            raise InputError(f"unknown built-in robot '{builtin}' "
                             f"(known: {sorted(BUILTIN_ROBOTS)})")
        text = (resources.files("spacearm") / "models" / BUILTIN_ROBOTS[builtin]).read_text(
            encoding="utf-8")
        report = tidy_urdf(text, f"builtin:{builtin}")
    else:
        text, p = read_urdf_file(str(urdf))
        report = tidy_urdf(text, str(urdf), p.parent)
    return {j: t for j, (t, _, _) in report.joint_info.items()}


def locks_in_si(kinds: dict[str, str], locks: dict[str, float]) -> dict[str, float]:
    """Lock values as users write them (deg for a revolute joint, mm for a prismatic one, as
    ``robot.locked_joints`` and ``--locked-joints``) in SI (rad, m), for
    :meth:`SpaceRobot.from_urdf`'s ``locked_joints``."""
    return {j: v / 1000.0 if kinds.get(j) == "prismatic" else math.radians(v)
            for j, v in locks.items()}


def joint_outside(q: np.ndarray, lower: np.ndarray, upper: np.ndarray, names: Any) -> str:
    """'' if ``lower <= q <= upper``, else a phrase naming the first joint outside (rad, deg)."""
    for k, (v, lo, hi) in enumerate(zip(q, lower, upper, strict=True)):
        if not lo <= v <= hi:
            side, lim = ("lower", lo) if v < lo else ("upper", hi)
            return (f"joint {k + 1} '{names[k]}' at {v:.6g} rad ({math.degrees(v):.4g} deg) is "
                    f"beyond its {side} limit {lim:.6g} rad ({math.degrees(lim):.4g} deg)")
    return ""


@contextlib.contextmanager
def _captured_stderr():
    """Capture what C++ code writes to file descriptor 2 (urdfdom prints its parse errors
    there); yields a function returning it as one line."""
    import tempfile

    saved: list[str] = []
    try:
        sys.stderr.flush()
        fd = os.dup(2)
    except (OSError, ValueError):
        yield lambda: ""
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield lambda: saved[0] if saved else ""
        finally:
            os.dup2(fd, 2)
            os.close(fd)
            tmp.seek(0)
            text = tmp.read().decode("utf-8", "replace")
            lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
            keep = [ln for ln in lines if not ln.startswith("at line ")]
            saved.append(" ".join(keep).removeprefix("Error:").strip())


def _rebuild(args: dict[str, Any]) -> SpaceRobot:
    return SpaceRobot(**args)
