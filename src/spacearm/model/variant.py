"""Variants of a robot's URDF with other mass properties: the one place that scales link masses
and inertias and moves their centres of mass (the sweeps' mass factors, the simulated plant of
``[plant]``; docs/scenario.md).

Geometry (joints, axes, visuals, collisions) is never touched: a variant is the same arm with
other inertial parameters, so the end-effector's kinematics, the joint limits and the chain are
the nominal robot's. A link's inertia tensor is about its CoM (URDF ``<inertial>``), so moving
the CoM moves that tensor with it, and scaling the mass scales the tensor by the same factor
(a body of the same shape, denser or lighter).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping
from typing import Any

__all__ = ["inertial_table", "urdf_links", "urdf_variant"]

_INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def _parse(text: str) -> ET.Element:
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    return ET.fromstring(text, parser=parser)


def urdf_links(text: str) -> list[str]:
    """The link names of a URDF text, in file order."""
    return [ln.get("name") for ln in _parse(text).iter("link") if ln.get("name")]


def _xyz(el: ET.Element | None) -> list[float]:
    if el is None or el.get("xyz") is None:
        return [0.0, 0.0, 0.0]
    return [float(v) for v in el.get("xyz").split()]


def urdf_variant(text: str, scales: Mapping[str, float],
                 com_offsets_m: Mapping[str, Any] | None = None,
                 comment: str | None = None) -> str:
    """``text`` with each link ``L`` of ``scales`` having its mass and inertia x
    ``scales[L]`` and, for each link of ``com_offsets_m``, its ``<inertial>`` origin moved by
    that vector (m, link frame). Links without ``<inertial>`` stay as they are (massless).
    ``comment`` goes first in the document (what the variant is)."""
    root = _parse(text)
    offsets = com_offsets_m or {}
    for link in root.iter("link"):
        name = link.get("name")
        inertial = link.find("inertial")
        if inertial is None:
            continue
        if name in scales:  # rewritten even for 1.0 (the same text for the same variant)
            f = scales[name]
            mass = inertial.find("mass")
            if mass is not None:
                mass.set("value", repr(float(mass.get("value")) * f))
            inertia = inertial.find("inertia")
            if inertia is not None:
                for key in _INERTIA_KEYS:
                    if inertia.get(key) is not None:
                        inertia.set(key, repr(float(inertia.get(key)) * f))
        off = offsets.get(name)
        if off is not None and any(float(v) != 0.0 for v in off):
            origin = inertial.find("origin")
            if origin is None:
                origin = ET.SubElement(inertial, "origin")
            xyz = _xyz(origin)
            origin.set("xyz", " ".join(repr(a + float(b)) for a, b in zip(xyz, off,
                                                                           strict=True)))
    if comment:
        root.insert(0, ET.Comment(f" {comment} "))
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def inertial_table(text: str) -> dict[str, dict[str, Any]]:
    """Each link's inertial parameters as a URDF text gives them: ``mass_kg``, ``com_m``
    (``<inertial>`` origin, link frame) and ``inertia_kg_m2`` (ixx, ixy, ixz, iyy, iyz, izz
    about the CoM); massless links are absent."""
    out: dict[str, dict[str, Any]] = {}
    for link in _parse(text).iter("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        mass = inertial.find("mass")
        inertia = inertial.find("inertia")
        out[link.get("name")] = {
            "mass_kg": float(mass.get("value")) if mass is not None else 0.0,
            "com_m": _xyz(inertial.find("origin")),
            "inertia_kg_m2": [float(inertia.get(k, 0.0)) if inertia is not None else 0.0
                              for k in _INERTIA_KEYS],
        }
    return out
