"""Reading users' URDF files: validate at the edge, tidy what is reasonably sloppy.

Accepted and tidied (with a note in ``UrdfReport.notes``):
  * ``continuous`` joints become ``revolute`` with unbounded position limits (so every joint
    has one angle coordinate, not Pinocchio's (cos, sin) pair);
  * revolute joints without ``<limit>`` get unbounded limits (no velocity limit);
  * ``<visual>`` and ``<collision>`` elements are dropped (meshes that are not there do not
    matter: spacearm needs only kinematics and inertia).

Refused (``InputError``, one line naming the file and what to fix): a missing or unreadable
file, malformed XML, a root element that is not ``<robot>``, no links, a non-positive or
non-finite mass, an inertia that is not symmetric positive definite (or violates the triangle
inequality), joint types other than revolute/continuous/fixed, and a moving link that carries
no mass in its whole subtree.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from spacearm.errors import InputError

_UNBOUNDED = 1.0e10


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


def read_urdf_file(path: str | Path) -> tuple[str, Path]:
    """Read a URDF file's text; missing or unreadable files are an ``InputError``."""
    p = Path(path)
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


def tidy_urdf(text: str, source: str) -> UrdfReport:
    """Validate and tidy URDF ``text``; ``source`` names the file in messages."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise InputError(f"{source}: malformed XML ({exc})") from None
    if root.tag != "robot":
        raise InputError(f"{source}: not a URDF robot (root element is <{root.tag}>, not <robot>)")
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
    notes: list[str] = []
    masses: dict[str, float] = {}
    for lk in root.findall("link"):
        lname = lk.get("name")
        for tag in ("visual", "collision"):
            for el in lk.findall(tag):
                lk.remove(el)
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
        if not math.isfinite(m) or m <= 0.0:
            raise InputError(f"{where}: mass must be positive and finite, got {m_el.get('value')}")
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
        ev = np.linalg.eigvalsh(inertia)
        if ev[0] <= 0.0:
            raise InputError(
                f"{where}: inertia is not positive definite (principal moments {ev.tolist()})"
            )
        tol = 1e-9 * ev[-1]
        if ev[0] + ev[1] < ev[2] - tol:
            raise InputError(
                f"{where}: inertia violates the triangle inequality (principal moments "
                f"{ev.tolist()}): not a physical rigid body"
            )
    parent_of: dict[str, tuple[str, str, str]] = {}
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
        elif jtype == "revolute":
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
        elif jtype != "fixed":
            raise InputError(
                f"{where}: joint type '{jtype}' is not supported (use revolute, continuous "
                "or fixed)"
            )
        if jtype != "fixed":
            axis = j.find("axis")
            ax = _floats(axis.get("xyz") if axis is not None else None, 3, f"{where} axis",
                         default=float("nan"))
            if axis is None:
                ax = [1.0, 0.0, 0.0]
            if np.linalg.norm(ax) < 1e-9:
                raise InputError(f"{where}: joint axis is zero")
        parent_of[clink] = (jname, jtype, plink)
    roots = [lk for lk in links if lk not in parent_of]
    if len(roots) != 1:
        raise InputError(f"{source}: expected one root link, found {len(roots)}: {roots}")
    # A massless root fixed to one child (the usual <link name="world"/> of fixed-base
    # descriptions) is not a body: the free-flyer goes on the child.
    root_kids = [(c, v) for c, v in parent_of.items() if v[2] == roots[0]]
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
        roots = [child]
    # every moving joint must carry some mass below it, or the dynamics are singular
    children: dict[str, list[str]] = {lk: [] for lk in links}
    for c, (_, _, p) in parent_of.items():
        children[p].append(c)

    def subtree_mass(lk: str) -> float:
        return masses[lk] + sum(subtree_mass(c) for c in children[lk])

    for c, (jname, jtype, _) in parent_of.items():
        if jtype != "fixed" and subtree_mass(c) <= 0.0:
            raise InputError(
                f"{source}: joint '{jname}' moves link '{c}' but no mass is attached below it "
                "(add an <inertial> to that link)"
            )
    if masses[roots[0]] <= 0.0 and all(
        parent_of[c][1] != "fixed" for c in children[roots[0]]
    ):
        raise InputError(f"{source}: the base link '{roots[0]}' has no mass")
    tidied = ET.tostring(root, encoding="unicode")
    return UrdfReport(tidied, name, roots[0], links, parent_of, masses, notes)
