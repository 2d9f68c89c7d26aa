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
from spacearm.model.urdf import UrdfReport, read_urdf_file, tidy_urdf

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
    ) -> None:
        report = tidy_urdf(urdf_text, source)
        self._init_args = dict(
            urdf_text=urdf_text,
            source=source,
            urdf_path=urdf_path,
            base_link=base_link,
            ee_link=ee_link,
            ee_offset=tuple(ee_offset),
            q0=None if q0 is None else tuple(q0),
            name=name,
        )
        self._build(report, source, urdf_path, base_link, ee_link, ee_offset, q0, name)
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
    ) -> SpaceRobot:
        """Load a URDF file. ``base_link`` defaults to the URDF's root link, ``ee_link`` to
        the end of the arm; ``ee_offset`` (m) is the end-effector point in the ``ee_link``
        frame; ``q0`` (rad) the reference joint angles (default zeros)."""
        text, p = read_urdf_file(path)
        return cls(
            text,
            source=str(p),
            urdf_path=str(p.resolve()),
            base_link=base_link,
            ee_link=ee_link,
            ee_offset=ee_offset,
            q0=q0,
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
    ) -> None:
        links = report.links
        if base_link is None:
            base_link = report.root_link
        if base_link not in links:
            raise InputError(f"{source}: unknown base link '{base_link}' (links: {links})")
        if base_link != report.root_link:
            raise InputError(
                f"{source}: base link '{base_link}' is not the URDF's root link "
                f"'{report.root_link}' (the free-flyer attaches to the root)"
            )
        children: dict[str, list[str]] = {lk: [] for lk in links}
        for c, (_, _, p) in report.parent_of.items():
            children[p].append(c)
        moving = [c for c, (_, t, _) in report.parent_of.items() if t != "fixed"]
        if not moving:
            raise InputError(f"{source}: the robot has no moving joints")
        if ee_link is None:
            ee_link = self._default_ee(report, children)
            self._check_branches(report, children, ee_link, source)
        if ee_link not in links:
            raise InputError(f"{source}: unknown end-effector link '{ee_link}' (links: {links})")
        # the moving joints from the base to the end-effector, in chain order
        chain: list[str] = []
        lk = ee_link
        while lk != base_link:
            jname, jtype, parent = report.parent_of[lk]
            if jtype != "fixed":
                chain.append(jname)
            lk = parent
        chain.reverse()
        moving_joints = {report.parent_of[c][0] for c in moving}
        off_chain = sorted(moving_joints - set(chain))
        if off_chain:
            raise InputError(
                f"{source}: moving joints {off_chain} are not on the serial chain from "
                f"'{base_link}' to '{ee_link}'; only one serial arm is supported (make them "
                "fixed or pick another ee_link)"
            )
        if not chain:
            raise InputError(f"{source}: no moving joint between '{base_link}' and '{ee_link}'")
        with _captured_stderr() as said:
            try:
                model = pin.buildModelFromXML(report.text, pin.JointModelFreeFlyer())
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
        if pin_names != chain:
            raise InputError(f"{source}: joint order {pin_names} differs from chain {chain}")
        try:
            off = np.array([float(v) for v in ee_offset], dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"{source}: ee_offset must be 3 numbers (m)") from None
        if off.shape != (3,) or not np.all(np.isfinite(off)):
            raise InputError(f"{source}: ee_offset must be 3 finite numbers (m)")
        if not model.existFrame(ee_link):
            raise InputError(f"{source}: Pinocchio has no frame for link '{ee_link}'")
        fid = model.getFrameId(ee_link)
        link_frame = model.frames[fid]
        placement = link_frame.placement * pin.SE3(np.eye(3), off)
        ee_fid = model.addFrame(
            pin.Frame(_EE_FRAME, link_frame.parentJoint, fid, placement, pin.FrameType.OP_FRAME)
        )
        model.gravity = pin.Motion.Zero()
        if q0 is None:
            q0a = np.zeros(n)
        else:
            q0a = np.array([float(v) for v in q0], dtype=float)
            if q0a.shape != (n,) or not np.all(np.isfinite(q0a)):
                raise InputError(f"{source}: q0 must be {n} finite joint angles (rad)")
        lower = np.array(model.lowerPositionLimit[7:], dtype=float)
        upper = np.array(model.upperPositionLimit[7:], dtype=float)
        vlim = np.array(model.velocityLimit[6:], dtype=float)
        elim = np.array(model.effortLimit[6:], dtype=float)
        # link masses per URDF link (the base includes links fixed to it in Pinocchio's body)
        body_masses = [float(model.inertias[j].mass) for j in range(1, model.njoints)]
        self.model = model
        self.name = name or report.robot_name
        self.source = source
        self.urdf_path = urdf_path
        self.urdf_text = report.text
        self.notes = tuple(report.notes)
        self.base_link = base_link
        self.ee_link = ee_link
        self.ee_offset = tuple(float(v) for v in off)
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
        if self.total_mass <= 0.0:
            raise InputError(f"{source}: total mass is not positive")

    @staticmethod
    def _check_branches(report: UrdfReport, children: dict[str, list[str]], lk: str,
                        source: str) -> None:
        """A default end-effector at a branch point: name the chains that start there."""
        def moves(c: str) -> bool:  # a moving joint anywhere in c's subtree
            return report.parent_of[c][1] != "fixed" or any(moves(k) for k in children[c])

        def end(c: str) -> str:
            while children[c]:
                kids = [k for k in children[c] if moves(k)] or children[c]
                c = kids[0]
            return c

        branches = [c for c in children[lk] if moves(c)]
        if len(branches) > 1:
            ends = [end(c) for c in branches]
            chains = ", ".join(f"'{lk}' -> '{c}' ... '{e}'" for c, e in zip(branches, ends,
                                                                              strict=True))
            raise InputError(
                f"{source}: the robot branches at link '{lk}' into {len(branches)} moving "
                f"chains ({chains}); only one serial arm is supported: pick the arm with "
                f"ee_link (e.g. '{ends[0]}') and make the other chains' joints fixed")

    @staticmethod
    def _default_ee(report: UrdfReport, children: dict[str, list[str]]) -> str:
        """The deepest link of the arm: follow children, preferring moving joints."""
        lk = report.root_link
        while children[lk]:
            kids = children[lk]
            moving = [c for c in kids if report.parent_of[c][1] != "fixed"]
            pick = moving if moving else kids
            if len(pick) > 1 and moving:
                return lk  # a branch: let the chain check report it
            lk = pick[0] if len(pick) == 1 else lk
            if len(pick) > 1:
                break
        return lk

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
