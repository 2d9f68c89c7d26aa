"""`spacearm robot info` and the refusal of bad URDFs at the edge."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from helpers.robotgen import random_robot_urdf

from spacearm.cli import main
from spacearm.model.robot import SpaceRobot

SPACEARM = [sys.executable, "-m", "spacearm"]


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*SPACEARM, *args], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONWARNINGS": "ignore"})


def test_info_json_reports_the_paper_end_effector():
    r = run_cli("robot", "info", "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["dof"] == 7
    assert info["total_mass_kg"] == pytest.approx(366.0)
    ee = info["ee_position_mm"]
    for got, want in zip(ee, (985.0, 0.0, 1650.0), strict=True):
        assert abs(got - want) <= 0.5
    sv = info["singular_values"]
    assert set(sv) == {"I_S_kg_m2", "I_M_kg_m2", "J_M_m", "J_M_P_m"}
    assert sv["I_M_kg_m2"][2] == pytest.approx(3.132, abs=1e-3)


def test_info_text_and_user_urdf(tmp_path, capsys):
    p = tmp_path / "r.urdf"
    p.write_text(random_robot_urdf(3, n_joints=5, mesh=True))
    assert main(["robot", "info", "--urdf", str(p), "--ee-link", "ee_link"]) == 0
    out = capsys.readouterr().out
    assert "dof             5" in out and "sv(J_M P)" in out


BAD = {
    "malformed": ("<robot name='x'><link name='a'>", "malformed XML"),
    "not_a_robot": ("<html><body/></html>", "not a URDF robot"),
    "no_links": ("<robot name='x'/>", "no <link>"),
    "negative_mass": (None, "mass must be zero or positive"),
    "not_psd": (None, "not positive semi-definite"),
    "triangle": (None, "triangle inequality"),
    "prismatic": (None, "is prismatic and lies on the arm's chain"),
    "planar": (None, "joint type 'planar' is not supported"),
    "xacro_macro": (None, "<xacro:macro> is not supported"),
}


def _mutated(kind: str) -> str:
    text = random_robot_urdf(1, n_joints=3)
    import xml.etree.ElementTree as ET

    root = ET.fromstring(text)
    link = root.findall("link")[2]
    inertia = link.find("inertial/inertia")
    if kind == "negative_mass":
        link.find("inertial/mass").set("value", "-1")
    elif kind == "not_psd":
        inertia.attrib.update(ixx="1", iyy="1", izz="-1", ixy="0", ixz="0", iyz="0")
    elif kind == "triangle":
        inertia.attrib.update(ixx="1", iyy="1", izz="5", ixy="0", ixz="0", iyz="0")
    elif kind == "two_arms":  # a second arm as long as the first: which one is ambiguous
        text2 = random_robot_urdf(1, n_joints=3).replace("name='", "name='b_").replace(
            'name="', 'name="b_').replace("link='", "link='b_").replace('link="', 'link="b_')
        other = ET.fromstring(text2)
        for el in other:
            if el.get("name") != "b_base_link":
                root.append(el)
        for j in root.findall("joint"):
            if j.find("parent").get("link") == "b_base_link":
                j.find("parent").set("link", "base_link")
    elif kind == "planar":
        root.findall("joint")[1].set("type", "planar")
    elif kind == "xacro_macro":
        root.set("xmlns:xacro", "http://www.ros.org/wiki/xacro")
        text = ET.tostring(root, encoding="unicode").replace(
            "</robot>", "<xacro:macro name='m'/></robot>")
        return text
    elif kind == "branch":
        extra = ET.fromstring(
            "<link name='side'><inertial><mass value='1'/>"
            "<inertia ixx='0.1' iyy='0.1' izz='0.1' ixy='0' ixz='0' iyz='0'/></inertial></link>"
        )
        j = ET.fromstring(
            "<joint name='side_joint' type='revolute'><parent link='base_link'/>"
            "<child link='side'/><axis xyz='0 0 1'/>"
            "<limit lower='-1' upper='1' effort='1' velocity='1'/></joint>"
        )
        root.append(extra)
        root.append(j)
    elif kind == "prismatic":
        root.findall("joint")[1].set("type", "prismatic")
    return ET.tostring(root, encoding="unicode")


@pytest.mark.parametrize("kind", sorted(BAD))
def test_bad_urdf_is_refused_in_one_line(tmp_path, kind):
    text, needle = BAD[kind]
    if text is None:
        text = _mutated(kind)
    p = tmp_path / f"{kind}.urdf"
    p.write_text(text)
    r = run_cli("robot", "info", "--urdf", str(p))
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert str(p) in lines[0] and needle in lines[0], lines[0]
    assert "Traceback" not in r.stderr and r.stdout == ""


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--urdf", "/nonexistent/robot.urdf"], "no such file"),
        (["--ee-link", "nope"], "unknown end-effector link 'nope'"),
        (["--base-link", "nope"], "unknown base link 'nope'"),
    ],
)
def test_bad_arguments_are_refused(args, needle):
    r = run_cli("robot", "info", *args)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and needle in r.stderr


def test_sloppy_urdf_loads_with_notes(tmp_path):
    """Continuous joints, missing limits and missing mesh files are what users bring."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(random_robot_urdf(2, n_joints=4))
    joints = root.findall("joint")
    joints[0].set("type", "continuous")
    joints[1].remove(joints[1].find("limit"))
    vis = ET.SubElement(root.findall("link")[1], "visual")
    ET.SubElement(ET.SubElement(vis, "geometry"), "mesh", filename="package://gone/arm.stl")
    p = tmp_path / "sloppy.urdf"
    p.write_text(ET.tostring(root, encoding="unicode"))
    robot = SpaceRobot.from_urdf(p, ee_link="ee_link")
    assert robot.n == 4
    assert any("continuous" in n for n in robot.notes)
    assert any("no <limit>" in n for n in robot.notes)
    ws = robot.workspace()
    ws.compute(robot.state())
    assert ws.J_G.shape == (3, 4)


def test_massless_world_root_is_dropped(tmp_path):
    """Fixed-base descriptions start with <link name="world"/> fixed to the base: load the
    base as the free-floating body, with a note."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(random_robot_urdf(4, n_joints=3))
    ET.SubElement(root, "link", name="world")
    j = ET.SubElement(root, "joint", name="world_joint", type="fixed")
    ET.SubElement(j, "parent", link="world")
    ET.SubElement(j, "child", link="base_link")
    ET.SubElement(j, "origin", xyz="0 0 1", rpy="0 0 0")
    p = tmp_path / "world.urdf"
    p.write_text(ET.tostring(root, encoding="unicode"))
    robot = SpaceRobot.from_urdf(p, base_link="base_link", ee_link="ee_link")
    plain = SpaceRobot(random_robot_urdf(4, n_joints=3), ee_link="ee_link")
    assert robot.base_link == "base_link" and robot.n == 3
    assert any("world" in n for n in robot.notes)
    assert robot.total_mass == pytest.approx(plain.total_mass)
    a, b = robot.workspace(), plain.workspace()
    a.compute(robot.state())
    b.compute(plain.state())
    import numpy as np

    np.testing.assert_allclose(a.J_G, b.J_G, atol=1e-12)


def test_off_chain_joints_are_locked_not_refused(tmp_path):
    """A side joint on the base (a second arm, a gripper) no longer stops the load: it is
    locked at 0 with a note, and its link's mass stays in the robot (issue 10.1)."""
    for kind, locked in (("branch", "side_joint"), ("two_arms", "b_joint1")):
        p = tmp_path / f"{kind}.urdf"
        p.write_text(_mutated(kind))
        robot = SpaceRobot.from_urdf(p)
        assert robot.n == 3, kind
        assert any(f"joint '{locked}' (revolute) is off the arm's chain" in n
                   for n in robot.notes), robot.notes
        assert robot.total_mass == pytest.approx(sum(robot.link_masses.values()))
        if kind == "two_arms":
            assert any("took the first" in n for n in robot.notes)
