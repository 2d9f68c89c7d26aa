"""Reading users' URDF files: validate at the edge, tidy what is reasonably sloppy.

Accepted and tidied (with a note in ``UrdfReport.notes``; ``docs/robot.md`` says why):
  * ``continuous`` joints become ``revolute`` with unbounded position limits (so every joint
    has one angle coordinate, not Pinocchio's (cos, sin) pair);
  * revolute joints without ``<limit>`` get unbounded limits (no velocity limit);
  * ``<visual>`` and ``<collision>`` elements are dropped (meshes that are not there do not
    matter: spacearm needs only kinematics and inertia);
  * a link with ``<mass value="0"/>`` is read as massless (as a link without ``<inertial>``),
    an all-zero inertia with a positive mass as a point mass;
  * ``<dynamics damping= friction=>`` is read and reported: the forward dynamics model no
    joint damping or friction (:attr:`UrdfReport.joint_dynamics`, a note per joint);
  * a ``<xacro:include filename="package://PKG/PATH"/>`` (or ``$(find PKG)/PATH``) of a plain
    URDF is expanded in place (the one xacro feature read: a satellite wrapper around an arm
    shipped by a package, see :func:`resolve_package_uri`).

Joints off the arm's chain (grippers, other arms, a head) are locked by :func:`select_arm`
once the base and end-effector links are known.

Refused (``InputError``, one line naming the file and what to fix): a missing or unreadable
file, malformed XML, a root element that is not ``<robot>``, no links, a negative or
non-finite mass, an inertia that is not symmetric positive semi-definite (or violates the
triangle inequality), joint types other than revolute/continuous/prismatic/fixed, other xacro
elements, and (in :func:`select_arm`) a prismatic or mimic joint on the arm's chain, and a
chain joint that moves no mass.
"""

from __future__ import annotations

import copy
import math
import os
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from spacearm.errors import InputError

_UNBOUNDED = 1.0e10
_XACRO_NS = "http://www.ros.org/wiki/xacro"
PACKAGE_SCHEME = "package://"
#: An inertia's principal moment or triangle-inequality margin may be below zero by this
#: fraction of its largest moment plus :data:`INERTIA_ATOL` (CAD round-off; repaired, noted).
INERTIA_RTOL = 1e-6
#: kg m^2: the absolute part of that tolerance (1 g at 1 cm), far below any arm link's
#: inertia and far above the numerically-zero entries (1e-35) of exported URDFs
INERTIA_ATOL = 1e-7


@dataclass
class UrdfReport:
    """The tidied URDF text and the facts read from it."""

    text: str
    robot_name: str
    root_link: str
    links: list[str]
    parent_of: dict[str, tuple[str, str, str]]  # child link -> (joint name, type, parent link)
    masses: dict[str, float]
    notes: list[str] = field(default_factory=list)
    #: moving joints: name -> (type, lower, upper); revolute limits in rad, prismatic in m
    joint_info: dict[str, tuple[str, float, float]] = field(default_factory=dict)
    #: joints declaring ``<dynamics>``: name -> (damping, friction) as written (SI); not
    #: modelled by the forward dynamics
    joint_dynamics: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: joints with ``<mimic>`` and the joints they mimic (gripper mechanisms)
    mimic: set[str] = field(default_factory=set)
    #: the parsed, tidied tree (what :attr:`text` serialises; its visuals kept)
    tree: ET.Element | None = field(default=None, repr=False)
    #: the massless root link fixed to one child that was dropped (``world``), if any
    dropped_root: str | None = None


def package_roots(name: str) -> list[Path]:
    """Where ``package://NAME/...`` may live, in search order: ``ROS_PACKAGE_PATH`` entries
    (``DIR/NAME``), ``AMENT_PREFIX_PATH`` and ``CMAKE_PREFIX_PATH`` prefixes
    (``PREFIX/share/NAME``), the share directory of wheels installed with cmeel
    (``SITE/cmeel.prefix/share/NAME``, e.g. PyPI's ``example-robot-data``), and an
    importable Python package of that name (e.g. ``SPARTpy``)."""
    out: list[Path] = []
    for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep):
        if d:
            out.append(Path(d) / name)
    for var in ("AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH"):
        for d in os.environ.get(var, "").split(os.pathsep):
            if d:
                out.append(Path(d) / "share" / name)
    for d in sys.path:
        if d:
            out.append(Path(d) / "cmeel.prefix" / "share" / name)
    if name.isidentifier():
        import importlib.util

        try:
            spec = importlib.util.find_spec(name)
        except (ImportError, ValueError):
            spec = None
        if spec is not None and spec.submodule_search_locations:
            out.extend(Path(p) for p in spec.submodule_search_locations)
    return out


def resolve_package_uri(uri: str, where: str = "") -> Path:
    """``package://NAME/PATH`` -> the file ``PATH`` of the installed package ``NAME`` (see
    :func:`package_roots`); ``$(find NAME)/PATH`` is read the same way. Other strings are
    returned as paths. An ``InputError`` when no installed package has the file."""
    text = uri.strip()
    if text.startswith("$(find ") and ")" in text:
        name, _, rest = text[len("$(find "):].partition(")")
        text = PACKAGE_SCHEME + name.strip() + "/" + rest.lstrip("/")
    if not text.startswith(PACKAGE_SCHEME):
        return Path(text)
    name, _, rel = text[len(PACKAGE_SCHEME):].partition("/")
    at = f"{where}: " if where else ""
    if not name or not rel:
        raise InputError(f"{at}{uri}: expected package://PACKAGE/PATH")
    roots = package_roots(name)
    for root in roots:
        if (root / rel).is_file():
            return (root / rel).resolve()
    if any(r.is_dir() for r in roots):
        raise InputError(f"{at}{uri}: package '{name}' is installed but has no file '{rel}'")
    raise InputError(f"{at}{uri}: package '{name}' not found (install it, e.g. pip install "
                     f"{name}, or add its directory to ROS_PACKAGE_PATH)")


def read_urdf_file(path: str | Path) -> tuple[str, Path]:
    """Read a URDF file's text (a path, or ``package://NAME/PATH``); missing or unreadable
    files are an ``InputError``."""
    p = resolve_package_uri(str(path)) if str(path).startswith(
        (PACKAGE_SCHEME, "$(find ")) else Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    if not p.is_file():
        raise InputError(f"{p}: not a file")
    try:
        return p.read_text(encoding="utf-8"), p
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read URDF ({exc.__class__.__name__}: {exc})") from None


def _floats(text: str | None, n: int, where: str, default: float = 0.0) -> list[float]:
    if text is None:
        return [default] * n
    parts = text.split()
    try:
        vals = [float(v) for v in parts]
    except ValueError:
        raise InputError(f"{where}: expected {n} numbers, got {text!r}") from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise InputError(f"{where}: expected {n} finite numbers, got {text!r}")
    return vals


def _expand_includes(root: ET.Element, source: str, base_dir: Path | None, depth: int = 0
                     ) -> list[str]:
    """Splice ``<xacro:include filename=.../>`` of plain URDF files into ``root`` (in place);
    returns the notes. Other xacro elements are refused."""
    notes: list[str] = []
    for idx, el in enumerate(list(root)):
        if not isinstance(el.tag, str) or not el.tag.startswith("{" + _XACRO_NS + "}"):
            continue
        kind = el.tag.split("}", 1)[1]
        if kind != "include":
            raise InputError(f"{source}: <xacro:{kind}> is not supported (spacearm reads "
                             "plain URDF and xacro:include of plain URDF files; expand other "
                             "xacro with the xacro tool first)")
        fname = el.get("filename")
        if not fname:
            raise InputError(f"{source}: <xacro:include> without a filename")
        if depth > 8:
            raise InputError(f"{source}: xacro:include nested deeper than 8 files")
        path = resolve_package_uri(fname, source)
        if not path.is_absolute():
            path = (base_dir or Path.cwd()) / path
        text, p = read_urdf_file(path)
        try:
            sub = ET.fromstring(text)
        except ET.ParseError as exc:
            raise InputError(f"{p}: malformed XML ({exc}) (included by {source})") from None
        if sub.tag != "robot":
            raise InputError(f"{p}: included by {source} but not a URDF <robot>")
        notes += _expand_includes(sub, str(p), p.parent, depth + 1)
        _absolute_meshes(sub, p.parent)
        root.remove(el)
        for k, child in enumerate(list(sub)):
            root.insert(idx + k, child)
        notes.append(f"included '{fname}' ({p})")
    return notes


def _absolute_meshes(root: ET.Element, base_dir: Path) -> None:
    """Relative ``<mesh filename>`` of an included file: made absolute (they are relative to
    that file, not to the one that includes it). ``package://`` and ``file://`` stay."""
    for mesh in root.iter("mesh"):
        fn = mesh.get("filename")
        if fn and "://" not in fn and not fn.startswith("$(") and not Path(fn).is_absolute():
            mesh.set("filename", str((base_dir / fn).resolve()))


def resolve_urdf(text: str, source: str, base_dir: Path | None = None
                 ) -> tuple[ET.Element, list[str]]:
    """The one resolution of a URDF's text, for the model and for drawing alike: parsed, its
    root checked to be ``<robot>``, every ``xacro:include`` spliced in (``package://`` and
    ``$(find)`` resolved from installed packages, relative names from ``base_dir``, default
    the working directory; relative mesh files of included files made absolute). Returns
    the tree (visuals kept) and the notes."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise InputError(f"{source}: malformed XML ({exc})") from None
    if root.tag != "robot":
        raise InputError(f"{source}: not a URDF robot (root element is <{root.tag}>, not <robot>)")
    return root, _expand_includes(root, source, base_dir)


def urdf_text(root: ET.Element, visuals: bool = False) -> str:
    """A tree's URDF text; without ``visuals``, its links' ``<visual>`` and ``<collision>``
    elements are left out (what the model is built from and the run log copies)."""
    if not visuals:
        root = copy.deepcopy(root)
        for lk in root.findall("link"):
            for tag in ("visual", "collision"):
                for el in lk.findall(tag):
                    lk.remove(el)
    return ET.tostring(root, encoding="unicode")


def _check_inertia(inertia: np.ndarray, i_el: ET.Element, where: str) -> str:
    """Refuse an inertia no rigid body has; repair one that misses by round-off.

    A body's inertia ``I`` is physical exactly when ``S = tr(I)/2 * 1 - I`` (its second
    moment of mass) is positive semi-definite: then ``I`` is too (``lambda_i = s_j + s_k``)
    and its principal moments satisfy the triangle inequality. A principal moment or a
    triangle margin below zero by at most :data:`INERTIA_RTOL` of the largest moment plus
    :data:`INERTIA_ATOL` is CAD round-off (iCub's 1e-35, TIAGo's antenna at -3.5e-8 kg m^2):
    ``S``'s negative eigenvalues are set to zero, the element rewritten, and a note returned;
    beyond that the URDF is refused. Returns '' for an inertia that needs nothing."""
    ev = np.linalg.eigvalsh(inertia)
    tol = INERTIA_RTOL * max(abs(ev[-1]), 0.0) + INERTIA_ATOL
    moments = "[" + ", ".join(f"{v:.6g}" for v in ev) + "] kg m^2"
    if ev[0] < -tol:
        raise InputError(
            f"{where}: inertia is not positive semi-definite (principal moments {moments}): "
            f"a negative moment of inertia is not a rigid body (fix the URDF's <inertia>)")
    second = 0.5 * np.trace(inertia) * np.eye(3) - inertia
    sv, vec = np.linalg.eigh(second)
    if sv[0] < -tol:
        raise InputError(
            f"{where}: inertia violates the triangle inequality (principal moments {moments}; "
            f"the largest exceeds the sum of the others by {-2 * sv[0]:.3g} kg m^2): not a "
            "physical rigid body (fix the URDF's <inertia>)")
    if min(ev[0], sv[0]) >= -1e-9 * abs(ev[-1]):
        return ""   # exact up to the eigensolver's own round-off: nothing to repair
    if ev[-1] <= INERTIA_ATOL:   # every moment numerically zero: a point mass
        for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
            i_el.set(k, "0")
        return (f"inertia numerically zero (principal moments {moments}, within "
                f"{INERTIA_ATOL:g} kg m^2 of zero), read as a point mass")
    s_fixed = vec @ np.diag(np.maximum(sv, 0.0)) @ vec.T
    fixed = np.trace(s_fixed) * np.eye(3) - s_fixed
    fixed = 0.5 * (fixed + fixed.T)
    for k, (a, b) in zip(("ixx", "ixy", "ixz", "iyy", "iyz", "izz"),
                         ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)), strict=True):
        i_el.set(k, repr(float(fixed[a, b])))
    new = "[" + ", ".join(f"{v:.6g}" for v in np.linalg.eigvalsh(fixed)) + "] kg m^2"
    what = "a negative principal moment" if ev[0] < 0.0 else "a triangle-inequality margin"
    return (f"inertia with principal moments {moments}: {what} of {min(ev[0], 2 * sv[0]):.3g} "
            f"kg m^2 is round-off (within {tol:.3g} kg m^2 of zero), read as {new}")


def tidy_urdf(text: str, source: str, base_dir: Path | None = None) -> UrdfReport:
    """Validate and tidy URDF ``text``; ``source`` names the file in messages, ``base_dir``
    resolves relative ``xacro:include`` file names (default: the working directory)."""
    root, notes = resolve_urdf(text, source, base_dir)
    name = root.get("name", "robot")
    links = [lk.get("name") for lk in root.findall("link")]
    if not links:
        raise InputError(f"{source}: the robot has no <link> elements")
    if any(n is None for n in links):
        raise InputError(f"{source}: a <link> has no name attribute")
    if len(set(links)) != len(links):
        dup = sorted({n for n in links if links.count(n) > 1})
        raise InputError(f"{source}: duplicate link names {dup}")
    jnames = [j.get("name") for j in root.findall("joint")]
    if any(n is None for n in jnames):
        raise InputError(f"{source}: a <joint> has no name attribute")
    if len(set(jnames)) != len(jnames):
        dup = sorted({n for n in jnames if jnames.count(n) > 1})
        raise InputError(f"{source}: duplicate joint names {dup} (every joint needs its own "
                         "name)")
    masses: dict[str, float] = {}
    for lk in root.findall("link"):
        lname = lk.get("name")
        inertial = lk.find("inertial")
        if inertial is None:
            masses[lname] = 0.0
            continue
        where = f"{source}: link '{lname}'"
        m_el = inertial.find("mass")
        if m_el is None or m_el.get("value") is None:
            raise InputError(f"{where}: <inertial> without <mass value=...>")
        try:
            m = float(m_el.get("value"))
        except ValueError:
            raise InputError(f"{where}: mass {m_el.get('value')!r} is not a number") from None
        if not math.isfinite(m) or m < 0.0:
            raise InputError(f"{where}: mass must be zero or positive and finite, got "
                             f"{m_el.get('value')}")
        if m == 0.0:
            # a frame link (panda_link8, ur5 ee_link, ...): massless, as without <inertial>
            lk.remove(inertial)
            masses[lname] = 0.0
            notes.append(f"link '{lname}': mass 0, read as massless")
            continue
        masses[lname] = m
        org = inertial.find("origin")
        if org is not None:
            _floats(org.get("xyz"), 3, f"{where} inertial origin xyz")
            _floats(org.get("rpy"), 3, f"{where} inertial origin rpy")
        i_el = inertial.find("inertia")
        if i_el is None:
            raise InputError(f"{where}: <inertial> without <inertia>")
        keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        try:
            ixx, ixy, ixz, iyy, iyz, izz = (float(i_el.get(k, "0")) for k in keys)
        except ValueError:
            raise InputError(f"{where}: inertia has a value that is not a number") from None
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        if not np.all(np.isfinite(inertia)):
            raise InputError(f"{where}: inertia has a non-finite value")
        note = _check_inertia(inertia, i_el, where)
        if note:
            notes.append(f"link '{lname}': {note}")
        elif not inertia.any():
            notes.append(f"link '{lname}': zero inertia, read as a point mass of {m:g} kg")
    parent_of: dict[str, tuple[str, str, str]] = {}
    joint_info: dict[str, tuple[str, float, float]] = {}
    joint_dynamics: dict[str, tuple[float, float]] = {}
    mimic: set[str] = set()
    link_set = set(links)
    for j in root.findall("joint"):
        jname = j.get("name")
        jtype = j.get("type")
        where = f"{source}: joint '{jname}'"
        if jname is None or jtype is None:
            raise InputError(f"{source}: a <joint> lacks a name or type attribute")
        par, chi = j.find("parent"), j.find("child")
        if par is None or chi is None:
            raise InputError(f"{where}: missing <parent> or <child>")
        plink, clink = par.get("link"), chi.get("link")
        for lk in (plink, clink):
            if lk not in link_set:
                raise InputError(f"{where}: refers to unknown link '{lk}'")
        if clink in parent_of:
            raise InputError(f"{where}: link '{clink}' has two parent joints")
        org = j.find("origin")
        if org is not None:
            _floats(org.get("xyz"), 3, f"{where} origin xyz")
            _floats(org.get("rpy"), 3, f"{where} origin rpy")
        mim = j.find("mimic")
        if mim is not None:  # a gripper mechanism (the mimicked joint too, even if this
            if jtype != "fixed":  # one is already fixed, as in talos_left_arm)
                mimic.add(jname)
            if mim.get("joint"):
                mimic.add(mim.get("joint"))
        if jtype == "continuous":
            j.set("type", "revolute")
            jtype = "revolute"
            lim = j.find("limit")
            if lim is None:
                lim = ET.SubElement(j, "limit")
                lim.set("effort", str(_UNBOUNDED))
                lim.set("velocity", str(_UNBOUNDED))
            lim.set("lower", str(-_UNBOUNDED))
            lim.set("upper", str(_UNBOUNDED))
            notes.append(f"joint '{jname}': continuous, read as revolute without position limits")
        elif jtype in ("revolute", "prismatic"):
            lim = j.find("limit")
            if lim is None:
                lim = ET.SubElement(j, "limit")
                lim.set("lower", str(-_UNBOUNDED))
                lim.set("upper", str(_UNBOUNDED))
                lim.set("effort", str(_UNBOUNDED))
                lim.set("velocity", str(_UNBOUNDED))
                notes.append(f"joint '{jname}': no <limit>, read as unlimited")
            else:
                for key in ("lower", "upper", "effort", "velocity"):
                    if lim.get(key) is None:
                        lim.set(key, str(-_UNBOUNDED if key == "lower" else _UNBOUNDED))
                    else:
                        _floats(lim.get(key), 1, f"{where} limit {key}")
                lo, hi = float(lim.get("lower")), float(lim.get("upper"))
                if lo > hi:
                    raise InputError(f"{where}: limit lower {lo:g} > upper {hi:g}")
                if lo == hi == 0.0 and jtype == "revolute":
                    # URDF's defaults when a <limit> gives only effort and velocity
                    lim.set("lower", str(-_UNBOUNDED))
                    lim.set("upper", str(_UNBOUNDED))
                    notes.append(f"joint '{jname}': limit lower = upper = 0 (URDF's defaults), "
                                 "read as without position limits")
        elif jtype != "fixed":
            raise InputError(
                f"{where}: joint type '{jtype}' is not supported (use revolute, continuous, "
                "prismatic or fixed)"
            )
        if jtype != "fixed":
            axis = j.find("axis")
            ax = _floats(axis.get("xyz") if axis is not None else None, 3, f"{where} axis",
                         default=float("nan"))
            if axis is None:
                ax = [1.0, 0.0, 0.0]
            if np.linalg.norm(ax) < 1e-9:
                raise InputError(f"{where}: joint axis is zero")
            lim = j.find("limit")
            joint_info[jname] = (jtype, float(lim.get("lower")), float(lim.get("upper")))
            dyn = j.find("dynamics")
            if dyn is not None:
                damping = _floats(dyn.get("damping"), 1, f"{where} dynamics damping")[0]
                friction = _floats(dyn.get("friction"), 1, f"{where} dynamics friction")[0]
                joint_dynamics[jname] = (damping, friction)
        parent_of[clink] = (jname, jtype, plink)
    roots = [lk for lk in links if lk not in parent_of]
    if len(roots) != 1:
        raise InputError(f"{source}: expected one root link, found {len(roots)}: {roots}")
    # A massless root fixed to one child (the usual <link name="world"/> of fixed-base
    # descriptions) is not a body: the free-flyer goes on the child.
    root_kids = [(c, v) for c, v in parent_of.items() if v[2] == roots[0]]
    dropped_root = None
    if masses[roots[0]] <= 0.0 and len(root_kids) == 1 and root_kids[0][1][1] == "fixed":
        child, (jname, _, _) = root_kids[0]
        for el in list(root):
            if (el.tag == "link" and el.get("name") == roots[0]) or (
                el.tag == "joint" and el.get("name") == jname
            ):
                root.remove(el)
        notes.append(f"dropped the massless root link '{roots[0]}' (fixed to '{child}'): the "
                     f"base is '{child}'")
        del parent_of[child]
        links.remove(roots[0])
        del masses[roots[0]]
        dropped_root = roots[0]
        roots = [child]
    return UrdfReport(urdf_text(root), name, roots[0], links, parent_of, masses, notes,
                      joint_info, joint_dynamics, mimic, root, dropped_root)


def _children(report: UrdfReport) -> dict[str, list[str]]:
    children: dict[str, list[str]] = {lk: [] for lk in report.links}
    for c, (_, _, p) in report.parent_of.items():
        children[p].append(c)
    return children


#: Words that name a gripper's moving parts (joint or child link names, any case).
GRIPPER_WORDS = ("gripper", "finger", "jaw", "claw", "thumb", "knuckle", "pinch")
#: A gripper part named so: a branch of at most this many moving joints (TIAGo's fingers
#: have 7, with their "virtual" joints).
_FINGER_JOINTS = 8


def gripper_joints(report: UrdfReport) -> dict[str, str]:
    """The moving joints recognised as a gripper's, each with why: part of a ``<mimic>``
    mechanism; a branch (at most 8 moving joints) whose joint or child link
    is named like a gripper part (:data:`GRIPPER_WORDS`: z1's ``jointGripper``, SO-100's
    ``gripper``, a Jaco's ``..._joint_finger_1``; a child link's name counts for a last
    joint only: SO-100's ``wrist_roll`` turns its link ``gripper``); or one of two or more
    branches at a link that more moving joints lead to than any of them holds (a hand's
    fingers, named or not: TIAGo's)."""
    children = _children(report)
    memo: dict[str, int] = {}

    def height(lk: str) -> int:   # the longest chain of moving joints below link lk
        if lk not in memo:
            memo[lk] = max((int(report.parent_of[c][1] != "fixed") + height(c)
                            for c in children[lk]), default=0)
        return memo[lk]

    def branch(c: str) -> int:   # moving joints of the longest chain through child link c
        return int(report.parent_of[c][1] != "fixed") + height(c)

    def subtree(c: str) -> list[str]:
        out = [report.parent_of[c][0]] if report.parent_of[c][1] != "fixed" else []
        for k in children[c]:
            out += subtree(k)
        return out

    out: dict[str, str] = {j: "a <mimic> mechanism" for j in report.mimic
                           if j in report.joint_info}
    above: dict[str, int] = {report.root_link: 0}   # moving joints from the root to a link
    stack = [report.root_link]
    while stack:
        lk = stack.pop()
        kids = children[lk]
        for c in kids:
            above[c] = above[lk] + int(report.parent_of[c][1] != "fixed")
            stack.append(c)
        for c in kids:
            jname, jtype, _ = report.parent_of[c]
            if jtype == "fixed" or branch(c) > _FINGER_JOINTS:
                continue
            if any(w in jname.lower() or (w in c.lower() and height(c) == 0)
                   for w in GRIPPER_WORDS):
                for j in subtree(c):
                    out.setdefault(j, "named like a gripper part")
        moving = [c for c in kids if branch(c) > 0]
        if len(moving) >= 2 and above[lk] > max(branch(c) for c in moving):
            for c in moving:
                for j in subtree(c):
                    out.setdefault(j, f"one of {len(moving)} finger-like branches at '{lk}'")
    return out


def default_ee_link(report: UrdfReport, source: str) -> tuple[str, list[str]]:
    """The end of the arm and the notes on how it was chosen: from the root, follow the child
    whose subtree holds the longest chain of arm joints (revolute, not a gripper's:
    :func:`gripper_joints`); past the last arm joint, follow a single fixed child (a tool frame
    such as ``panda_hand_tcp``). Of two equally long chains (Baxter's two arms) the first in
    the file is taken, with a note naming the others (choose with ``ee_link``)."""
    notes: list[str] = []
    children = _children(report)
    grip = gripper_joints(report)
    arm = {j for j, (t, _, _) in report.joint_info.items()
           if t == "revolute" and j not in grip}
    if not arm:   # a gripper alone (or a hand): its joints are the arm
        grip = {}
        arm = {j for j, (t, _, _) in report.joint_info.items()
               if t == "revolute" and j not in report.mimic}
    memo: dict[str, int] = {}

    def depth(lk: str) -> int:
        if lk not in memo:
            memo[lk] = max((int(report.parent_of[c][0] in arm) + depth(c)
                            for c in children[lk]), default=0)
        return memo[lk]

    lk = report.root_link
    while True:
        kids = children[lk]
        score = {c: int(report.parent_of[c][0] in arm) + depth(c) for c in kids}
        best = max(score.values(), default=0)
        if best > 0:
            tops = [c for c in kids if score[c] == best]
            if len(tops) > 1:
                notes.append(
                    f"the robot has {len(tops)} arms of {best} joints branching at link '{lk}' "
                    f"(towards {', '.join(repr(t) for t in tops)}): took the first, "
                    f"'{tops[0]}'; choose another with robot.ee_link / --ee-link")
            lk = tops[0]
            continue
        fixed = [c for c in kids if report.parent_of[c][1] == "fixed"]
        if len(fixed) == 1:
            lk = fixed[0]
            continue
        if len(fixed) > 1 and not any(children[c] for c in fixed):
            notes.append(f"ee_link: '{lk}' (the end of the arm; its fixed frames "
                         f"{', '.join(repr(c) for c in fixed)} are choices for robot.ee_link "
                         "/ --ee-link)")
        break
    kept = [j for j, why in grip.items()
            if report.joint_info[j][0] == "revolute" and j not in report.mimic]
    if kept:
        shown = ", ".join(f"'{j}' ({grip[j]})" for j in kept[:4])
        more = f" and {len(kept) - 4} more" if len(kept) > 4 else ""
        notes.append(f"the default chain stops before the gripper: {shown}{more} kept off it "
                     "(locked); to include them give an ee_link beyond them (robot.ee_link / "
                     "--ee-link)")
    return lk, notes


def _lock_origin(j: ET.Element, jtype: str, value: float) -> None:
    """Make moving joint ``j`` fixed at ``value`` (rad or m): its origin becomes
    ``origin * motion(axis, value)``."""
    import pinocchio as pin

    org = j.find("origin")
    xyz = _floats(org.get("xyz") if org is not None else None, 3, "origin")
    rpy = _floats(org.get("rpy") if org is not None else None, 3, "origin")
    axis = j.find("axis")
    ax = np.array(_floats(axis.get("xyz") if axis is not None else "1 0 0", 3, "axis"))
    ax = ax / np.linalg.norm(ax)
    M = pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.array(xyz))
    if jtype == "prismatic":
        M = M * pin.SE3(np.eye(3), ax * value)
    else:
        M = M * pin.SE3(pin.exp3(ax * value), np.zeros(3))
    if org is None:
        org = ET.SubElement(j, "origin")
    org.set("xyz", " ".join(repr(float(v)) for v in M.translation))
    org.set("rpy", " ".join(repr(float(v)) for v in pin.rpy.matrixToRpy(M.rotation)))


def select_arm(report: UrdfReport, source: str, base_link: str, ee_link: str | list[str],
               locked: dict[str, float] | None = None) -> tuple[str, list[str], list[str]]:
    """The serial arm from ``base_link`` (the root) to ``ee_link`` (or the arms to each of a
    list of end-effector links: the union of their chains): every moving joint off
    that chain, and every joint named in ``locked`` (which then leaves the chain), is made
    fixed at ``locked[name]`` (rad or m; default 0, or the nearest limit where 0 is outside)
    with a note. Returns (the URDF text with the locks, the chain's joint names in order, the
    notes). Refuses a prismatic or mimic joint on the chain, a lock value outside its joint's
    limits or naming no moving joint, and a chain joint below which no mass moves."""
    locked = dict(locked or {})
    ee_list = [ee_link] if isinstance(ee_link, str) else list(ee_link)
    chain: list[str] = []
    on_path: set[str] = set()
    for end in ee_list:
        part: list[str] = []
        lk = end
        while lk != base_link:
            jname, jtype, parent = report.parent_of[lk]
            if jtype != "fixed" and jname not in locked:   # a locked one leaves the chain
                part.append(jname)
            on_path.add(jname)
            lk = parent
        part.reverse()
        chain += [j for j in part if j not in chain]   # a shared trunk once, in order
    ee_link = ee_list[0] if len(ee_list) == 1 else ", ".join(f"'{e}'" for e in ee_list)
    notes: list[str] = []
    for jname in chain:
        jtype = report.joint_info[jname][0]
        if jtype == "prismatic":
            raise InputError(
                f"{source}: joint '{jname}' is prismatic and lies on the arm's chain from "
                f"'{base_link}' to '{ee_link}': spacearm's arms have revolute joints (angles in "
                "rad/deg in scenarios and logs); lock it (robot.locked_joints, or "
                f"--locked-joints {jname}=MM) or choose an ee_link before it"
            )
        if jname in report.mimic:
            raise InputError(
                f"{source}: joint '{jname}' on the arm's chain is part of a <mimic> mechanism "
                "(a gripper): choose an ee_link before it"
            )
    root = report.tree
    assert root is not None
    joints = {j.get("name"): j for j in root.findall("joint")}
    unknown = sorted(set(locked) - set(report.joint_info))
    if unknown:
        raise InputError(f"{source}: robot.locked_joints: {unknown} are not moving joints of "
                         f"the robot (those are: {sorted(report.joint_info)})")
    if not chain and any(j in on_path for j in locked):
        raise InputError(f"{source}: robot.locked_joints locks every joint between "
                         f"'{base_link}' and '{ee_link}': no arm is left")
    off = [j for j in report.joint_info if j not in chain]
    for jname in off:
        jtype, lo, hi = report.joint_info[jname]
        unit = "m" if jtype == "prismatic" else "rad"
        value = float(locked.get(jname, 0.0))
        moved = jname not in locked and not lo <= 0.0 <= hi
        if moved:   # the default lock, 0, moved to the nearest limit (as the default q0 is)
            value = lo if 0.0 < lo else hi
        if not math.isfinite(value) or not lo - 1e-12 <= value <= hi + 1e-12:
            raise InputError(
                f"{source}: robot.locked_joints: joint '{jname}' locked at {value:g} {unit} "
                f"is outside its limits [{lo:g}, {hi:g}]")
        j = joints[jname]
        _lock_origin(j, jtype, value)
        j.set("type", "fixed")
        for tag in ("limit", "mimic", "axis", "dynamics", "safety_controller", "calibration"):
            for el in j.findall(tag):
                j.remove(el)
        how = ("on the chain, listed in robot.locked_joints" if jname in on_path
               else (f"off the arm's chain to '{ee_link}'" if len(ee_list) == 1
                     else f"off the arms' chains to {ee_link}"))
        notes.append(f"joint '{jname}' ({jtype}) is {how}: locked at {value:g} {unit}" + (
            f" (its nearest limit: 0 is outside [{lo:g}, {hi:g}]; choose with "
            "robot.locked_joints / --locked-joints)" if moved else ""))
    # every chain joint must move some mass, or the dynamics are singular
    children = _children(report)

    def subtree_mass(lk: str) -> float:
        return report.masses[lk] + sum(subtree_mass(c) for c in children[lk])

    for c, (jname, _, _) in report.parent_of.items():
        if jname in chain and subtree_mass(c) <= 0.0:
            raise InputError(
                f"{source}: joint '{jname}' moves link '{c}' but no mass is attached below it "
                "(add an <inertial> to that link)"
            )
    if report.masses[base_link] <= 0.0:
        rigid = [c for c in children[base_link] if report.parent_of[c][1] == "fixed"
                 or report.parent_of[c][0] in off]
        if not any(subtree_mass(c) > 0.0 for c in rigid):
            raise InputError(f"{source}: the base link '{base_link}' has no mass")
    declared = [f"{j} {report.joint_dynamics[j][0]:g}/{report.joint_dynamics[j][1]:g}"
                for j in chain if any(report.joint_dynamics.get(j, (0.0, 0.0)))]
    if declared:
        notes.append("<dynamics> damping/friction ignored (the forward dynamics model no joint "
                     "damping or friction): " + ", ".join(declared))
    return urdf_text(root), chain, notes
