"""The scenario file: shipped scenarios, defaults, units, overrides and one-line errors."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest

from spacearm.config.scenario import (
    ALGORITHMS,
    Scenario,
    load_scenario,
    parse_scenario,
)
from spacearm.errors import InputError
from spacearm.model.robot import SpaceRobot
from spacearm.planners.base import PlannerParams
from spacearm.planners.registry import ALGORITHMS as REGISTERED

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"
URDF = ROOT / "src" / "spacearm" / "models" / "zhou2017_7dof.urdf"
SHIPPED = sorted(p for p in SCENARIOS.glob("*.toml") if "zhou2017" in p.read_text())

EXPECTED = {
    # name: (ee displacement mm, attitude deg or None = reactionless, k_ee = k_att)
    "paper-example1": ((-35, 105, 70), (3, 3, 0), 0.0),
    "paper-example1-minus105": ((-35, -105, 70), (3, 3, 0), 0.0),
    "paper-example2": ((0, 56, -3.5), (3.5, 3, 0), 0.0),
    "paper-example2-att330": ((0, 56, -3.5), (3, 3, 0), 0.0),
    "paper-example3": ((0, -210, -70), None, 0.0),
    "paper-example3-x210z70": ((-210, 0, -70), None, 0.0),
    "paper-example3-x210y70": ((-210, -70, 0), None, 0.0),
    "closed-loop-example1": ((-35, 105, 70), (3, 3, 0), 2.0),
}

MINIMAL = """
[robot]
builtin = "zhou2017"

[task]
ee_displacement_mm = [-35, 105, 70]
base_attitude_deg = [3, 3, 0]

[planner]
algorithm = "tprns"
"""


def write(tmp_path: Path, text: str, name: str = "case.toml") -> Path:
    p = tmp_path / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text, encoding="utf-8")
    return p


def edit(text: str, table: str, line: str | None = None, remove: str | None = None) -> str:
    """MINIMAL with ``line`` added to ``[table]`` and/or the line starting ``remove`` dropped."""
    lines = text.splitlines()
    if remove is not None:
        lines = [ln for ln in lines if not ln.startswith(remove)]
    if line is not None:
        header = f"[{table}]"
        if header in lines:
            lines.insert(lines.index(header) + 1, line)
        else:
            lines += ["", header, line]
    return "\n".join(lines) + "\n"


def expect_error(path: Path, *fragments: str, overrides: dict | None = None) -> str:
    with pytest.raises(InputError) as info:
        load_scenario(path, overrides)
    msg = str(info.value)
    assert "\n" not in msg, msg
    assert str(path) in msg, msg
    for frag in fragments:
        assert frag in msg, msg
    return msg


# ------------------------------------------------------------------------------ shipped files


def test_all_expected_scenarios_are_shipped():
    assert {p.stem for p in SHIPPED} >= set(EXPECTED)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_scenario_loads_and_builds(path: Path):
    text = path.read_text(encoding="utf-8")
    assert text.startswith("#") and "docs/paper-notes.md" in text.split("[robot]")[0]
    sc = load_scenario(path)
    assert sc.name == path.stem
    robot = sc.build_robot()
    assert robot.n == 7 and sc.robot.n == 7
    assert robot.q0 == pytest.approx(sc.robot.q0_rad)
    assert sc.robot.q0_rad == pytest.approx([math.radians(a) for a in (0, -90, 0, 0, 0, 0, 0)])
    assert sc.robot.builtin == "zhou2017" and sc.robot.ee_link == "tcp"
    t, p = sc.task, sc.planner
    assert (t.duration_s, t.ramp_s, t.hold_s) == (10.0, 2.0, 0.0)
    assert (p.inverse, p.sigma0, p.sigma0_J, p.nu, p.dt_s) == ("svf", 5e-7, 5e-7, 15.0, 0.01)
    json.dumps(sc.to_dict(), allow_nan=False)
    json.dumps(sc.raw, allow_nan=False)
    if path.stem in EXPECTED:
        ee, att, k = EXPECTED[path.stem]
        assert t.ee_displacement_m == pytest.approx([v / 1000 for v in ee])
        if att is None:
            assert t.reactionless and t.base_attitude_rad is None
            assert t.base_attitude_target_rad == (0.0, 0.0, 0.0)
        else:
            assert not t.reactionless
            assert t.base_attitude_rad == pytest.approx([math.radians(a) for a in att])
        assert (p.k_ee, p.k_att) == (k, k)
    if path.stem == "paper-example1":
        assert p.algorithm == "tprns"


# ------------------------------------------------------------------------------ defaults


def test_defaults_are_the_papers(tmp_path):
    sc = load_scenario(write(tmp_path, MINIMAL))
    assert isinstance(sc, Scenario)
    r, t, p, s, v = sc.robot, sc.task, sc.planner, sc.simulation, sc.servo
    assert r.builtin == "zhou2017" and r.urdf is None
    assert r.ee_link == "tcp" and r.ee_offset_m == (0.0, 0.0, 0.0)
    assert r.q0_rad == pytest.approx((0, -math.pi / 2, 0, 0, 0, 0, 0))
    urdf_robot = SpaceRobot.builtin("zhou2017")
    assert r.joint_rate_limit_rad_s == urdf_robot.velocity_limits  # the URDF's limits
    assert (t.duration_s, t.ramp_s, t.hold_s, t.total_s) == (10.0, 2.0, 0.0, 10.0)
    assert (p.k_ee, p.k_att, p.dt_s) == (0.0, 0.0, 0.01)
    assert p.sigma0_J == p.sigma0 == 5e-7
    assert p.params() == PlannerParams(sigma0_J=5e-7)
    assert (s.dynamics_dt_s, s.integrator, s.max_joint_rate_rad_s) == (0.001, "rk4", 10.0)
    assert s.kp == (400.0,) * 7 and s.kd == (40.0,) * 7
    assert s.base_force_N == (0.0, 0.0, 0.0) and s.base_torque_Nm == (0.0, 0.0, 0.0)
    assert (v.rate_hz, v.lag_s) == (1000.0, 0.002)
    from spacearm.control.gains import design_servo_gains

    d = design_servo_gains(sc.build_robot(), 1e-3, 0.002)  # derived from the robot
    assert v.kp == d.kp and v.kd == d.kd and v.gains == "robot"
    assert v.bandwidth_rad_s == d.bandwidth_rad_s and v.damping_ratio == 1.0
    assert v.torque_limit_Nm == urdf_robot.effort_limits  # the URDF's effort limits
    d = sc.to_dict()
    json.dumps(d, allow_nan=False)
    assert Path(d["path"]).is_absolute()
    assert d["planner"]["sigma0_J"] == 5e-7 and d["servo"]["lag_s"] == 0.002
    assert sc.raw["planner"] == {"algorithm": "tprns"}  # the file as read


def test_unit_conversion_and_explicit_values(tmp_path):
    text = MINIMAL + """
[simulation]
kp = [1, 2, 3, 4, 5, 6, 7]
kd = 5
base_force_N = [1, 0, 0]

[servo]
rate_hz = 500
torque_limit_Nm = 50
lag_s = 0
"""
    text = edit(text, "robot", "q0_deg = [10, -90, 0, 0, 0, 0, 0]")
    text = edit(text, "robot", "ee_offset_m = [0, 0, 0.1]")
    text = edit(text, "robot", "joint_rate_limit_rad_s = 0.3")
    text = edit(text, "task", "hold_s = 1.5")
    text = edit(text, "planner", "sigma0_J = 1e-6")
    sc = load_scenario(write(tmp_path, text))
    assert sc.task.ee_displacement_m == pytest.approx((-0.035, 0.105, 0.070))
    assert sc.task.base_attitude_rad == pytest.approx((math.radians(3), math.radians(3), 0.0))
    assert sc.task.total_s == 11.5
    assert sc.robot.q0_rad[0] == pytest.approx(math.radians(10))
    assert sc.robot.joint_rate_limit_rad_s == (0.3,) * 7
    assert sc.planner.sigma0 == 5e-7 and sc.planner.sigma0_J == 1e-6
    assert sc.planner.params().spec_J().sigma0 == 1e-6
    assert sc.simulation.kp == (1, 2, 3, 4, 5, 6, 7) and sc.simulation.kd == (5.0,) * 7
    assert sc.servo.torque_limit_Nm == (50.0,) * 7 and sc.servo.lag_s == 0.0
    robot = sc.build_robot()
    assert robot.q0[0] == pytest.approx(math.radians(10))
    assert robot.ee_offset == pytest.approx((0, 0, 0.1))


@pytest.mark.parametrize("value", ["false", "0", "0.0"])
def test_joint_rate_limit_disabled(tmp_path, value):
    text = edit(MINIMAL, "robot", f"joint_rate_limit_rad_s = {value}")
    assert load_scenario(write(tmp_path, text)).robot.joint_rate_limit_rad_s is None


def test_reactionless_any_algorithm(tmp_path):
    text = edit(MINIMAL, "task", "reactionless = true", remove="base_attitude_deg")
    for alg in ALGORITHMS:
        sc = load_scenario(write(tmp_path, text), {"planner.algorithm": alg})
        assert sc.task.reactionless and sc.planner.algorithm == alg


def test_reactionless_false_with_attitude_is_fine(tmp_path):
    sc = load_scenario(write(tmp_path, edit(MINIMAL, "task", "reactionless = false")))
    assert not sc.task.reactionless


def test_infeasible_targets_are_not_errors(tmp_path):
    text = MINIMAL.replace("[-35, 105, 70]", "[5000, 0, 0]").replace("[3, 3, 0]", "[170, 89, 0]")
    sc = load_scenario(write(tmp_path, text))
    assert sc.task.ee_displacement_m == (5.0, 0.0, 0.0)


# ------------------------------------------------------------------------------ overrides


def test_overrides_apply_before_validation(tmp_path):
    path = write(tmp_path, MINIMAL)
    sc = load_scenario(path, {"planner.algorithm": "ej", "planner.k_ee": 1.5})
    assert sc.planner.algorithm == "ej" and sc.planner.k_ee == 1.5
    assert sc.overrides == {"planner.algorithm": "ej", "planner.k_ee": 1.5}
    assert sc.raw["planner"]["algorithm"] == "tprns"  # raw is the file as read
    assert sc.to_dict()["planner"]["algorithm"] == "ej"
    # None removes a key, e.g. to switch to reactionless
    sc = load_scenario(path, {"task.base_attitude_deg": None, "task.reactionless": True})
    assert sc.task.reactionless
    # overrides are validated like the file
    expect_error(path, "planner.algorithm", "unknown algorithm 'foo'",
                 overrides={"planner.algorithm": "foo"})
    expect_error(path, "planner.k_ee", overrides={"planner.k_ee": "fast"})
    expect_error(path, "override", overrides={"algorithm": "ej"})
    # the file is not modified
    assert path.read_text(encoding="utf-8") == MINIMAL


def test_parse_scenario_directly(tmp_path):
    import tomllib

    data = tomllib.loads(MINIMAL)
    sc = parse_scenario(data, "inline.toml", tmp_path)
    assert sc.name == "inline" and sc.planner.algorithm == "tprns"
    with pytest.raises(InputError, match=r"^inline.toml: planner.algorithm: missing"):
        parse_scenario({"robot": data["robot"], "task": data["task"]}, "inline.toml", tmp_path)


# ------------------------------------------------------------------------------ relative urdf


def test_relative_urdf_resolves_against_the_scenario_file(tmp_path, monkeypatch):
    sub = tmp_path / "sub"
    sub.mkdir()
    shutil.copy(URDF, sub / "arm.urdf")
    text = MINIMAL.replace('builtin = "zhou2017"', 'urdf = "arm.urdf"\nee_link = "tcp"')
    text = edit(text, "robot", "q0_deg = [0, -90, 0, 0, 0, 0, 0]")
    path = write(sub, text, "s.toml")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # the working directory must not matter
    sc = load_scenario(path)
    assert sc.robot.urdf == (sub / "arm.urdf").resolve() and sc.robot.builtin is None
    assert sc.to_dict()["robot"]["urdf"] == str((sub / "arm.urdf").resolve())
    robot = sc.build_robot()
    assert robot.n == 7 and robot.ee_link == "tcp"
    assert robot.q0 == pytest.approx((0, -math.pi / 2, 0, 0, 0, 0, 0))
    # without q0_deg: the URDF robot's default (zeros); limits from the URDF
    sc = load_scenario(write(sub, text.replace("q0_deg = [0, -90, 0, 0, 0, 0, 0]\n", ""), "t.toml"))
    assert sc.robot.q0_rad == (0.0,) * 7
    assert sc.robot.joint_rate_limit_rad_s == robot.velocity_limits


def test_missing_and_bad_urdf(tmp_path):
    text = MINIMAL.replace('builtin = "zhou2017"', 'urdf = "nope.urdf"')
    expect_error(write(tmp_path, text), "robot.urdf", "nope.urdf")
    (tmp_path / "bad.urdf").write_text("<robot name='x'><link name='a'/></robot>")
    text = MINIMAL.replace('builtin = "zhou2017"', 'urdf = "bad.urdf"')
    expect_error(write(tmp_path, text), "robot.urdf", "cannot load the robot")
    text = edit(MINIMAL, "robot", 'ee_link = "no_such_link"')
    expect_error(write(tmp_path, text), "robot.ee_link", "no_such_link")
    text = edit(MINIMAL, "robot", 'base_link = "link3"')
    expect_error(write(tmp_path, text), "robot.base_link", "root link")


# ------------------------------------------------------------------------------ bad inputs

BAD = [
    # (table, line to add or None, line prefix to remove or None, fragments in the message)
    ("robot", "q0_deg = [0, -90, 0]", None, ["robot.q0_deg", "7"]),
    ("robot", "q0_deg = [0, -90, 0, 0, 0, 0, 0, 0]", None, ["robot.q0_deg", "7"]),
    ("robot", 'q0_deg = [0, "a", 0, 0, 0, 0, 0]', None, ["robot.q0_deg", "number"]),
    ("robot", "q0_deg = [nan, 0, 0, 0, 0, 0, 0]", None, ["robot.q0_deg", "finite"]),
    ("robot", "ee_offset_m = [0, 0]", None, ["robot.ee_offset_m", "3 numbers"]),
    ("robot", 'urdf = "x.urdf"', None, ["robot.urdf", "not both"]),
    ("robot", None, "builtin", ["robot.builtin", "missing"]),
    ("robot", 'builtin2 = "x"', None, ["robot.builtin2", "unknown key"]),
    ("robot", "joint_rate_limit_rad_s = true", None, ["robot.joint_rate_limit_rad_s"]),
    ("robot", "joint_rate_limit_rad_s = -1", None, ["robot.joint_rate_limit_rad_s"]),
    ("robot", "joint_rate_limit_rad_s = [1, 1]", None, ["robot.joint_rate_limit_rad_s", "7"]),
    ("robot", "base_link = 3", None, ["robot.base_link", "string"]),
    ("task", "duration_s = 0", None, ["task.duration_s", "> 0"]),
    ("task", "duration_s = -5", None, ["task.duration_s", "> 0"]),
    ("task", 'duration_s = "10"', None, ["task.duration_s", "number", "string"]),
    ("task", "duration_s = true", None, ["task.duration_s", "number", "boolean"]),
    ("task", "duration_s = inf", None, ["task.duration_s", "finite"]),
    ("task", "duration_s = nan", None, ["task.duration_s", "finite"]),
    ("task", "ramp_s = 6", None, ["task.ramp_s", "duration_s / 2"]),
    ("task", "ramp_s = 0", None, ["task.ramp_s", "> 0"]),
    ("task", "hold_s = -1", None, ["task.hold_s", ">= 0"]),
    ("task", "duraton_s = 10", None, ["task.duraton_s", "unknown key", "duration_s"]),
    ("task", None, "ee_displacement_mm", ["task.ee_displacement_mm", "missing"]),
    ("task", None, "base_attitude_deg", ["task.base_attitude_deg", "reactionless"]),
    ("task", "reactionless = true", None, ["task.reactionless", "base_attitude_deg"]),
    ("task", 'reactionless = "yes"', None, ["task.reactionless", "true or false"]),
    ("task", "reactionless = 1", None, ["task.reactionless", "true or false"]),
    ("planner", None, "algorithm", ["planner.algorithm", "missing"]),
    ("planner", "inverse = \"qr\"", None, ["planner.inverse", "unknown inverse 'qr'",
                                          "pinv, svf, dls, dls_variable"]),
    ("planner", "sigma0 = -1e-7", None, ["planner.sigma0", "> 0"]),
    ("planner", "nu = \"15\"", None, ["planner.nu", "number"]),
    ("planner", "k_ee = -1", None, ["planner.k_ee", ">= 0"]),
    ("planner", "k_att = false", None, ["planner.k_att", "boolean"]),
    ("planner", "dt_s = 11", None, ["planner.dt_s", "physical range [1e-06, 10] s"]),
    ("planner", "dt_s = 0", None, ["planner.dt_s", "> 0"]),
    ("planner", "rank_tol = 2", None, ["planner.rank_tol", "physical range [0, 1]"]),
    ("planner", "rank_tol = 1", None, ["planner.rank_tol", "< 1"]),
    ("planner", "lambda_b = -inf", None, ["planner.lambda_b", "finite"]),
    ("simulation", 'integrator = "leapfrog"', None, ["simulation.integrator", "rk4"]),
    ("simulation", "dynamics_dt_s = 0", None, ["simulation.dynamics_dt_s", "> 0"]),
    ("simulation", "dynamics_dt_s = 20", None, ["simulation.dynamics_dt_s", "physical range"]),
    ("simulation", "kp = [1, 2, 3]", None, ["simulation.kp", "7"]),
    ("simulation", "kd = -1", None, ["simulation.kd", ">= 0"]),
    ("simulation", "base_force_N = [0, 0]", None, ["simulation.base_force_N", "3 numbers"]),
    ("simulation", "max_joint_rate_rad_s = 0", None, ["simulation.max_joint_rate_rad_s"]),
    ("simulation", "dt = 0.001", None, ["simulation.dt", "unknown key"]),
    ("servo", "rate_hz = 0", None, ["servo.rate_hz", "> 0"]),
    ("servo", 'kp = "stiff"', None, ["servo.kp", "string"]),
    ("servo", "torque_limit_Nm = 0", None, ["servo.torque_limit_Nm", "> 0"]),
    ("servo", "torque_limit_Nm = [1, 2]", None, ["servo.torque_limit_Nm", "7"]),
    ("servo", "lag_s = -0.1", None, ["servo.lag_s", ">= 0"]),
]


@pytest.mark.parametrize("table,line,remove,fragments", BAD,
                         ids=[f"{b[0]}:{b[1] or '-' + str(b[2])}" for b in BAD])
def test_bad_input_is_one_line_naming_file_and_key(tmp_path, table, line, remove, fragments):
    expect_error(write(tmp_path, edit(MINIMAL, table, line, remove)), *fragments)


def test_unknown_algorithm_message(tmp_path):
    path = write(tmp_path, MINIMAL.replace('"tprns"', '"foo"'), "x.toml")
    msg = expect_error(path)
    assert msg == (f"{path}: planner.algorithm: unknown algorithm 'foo' "
                   f"(expected one of: {', '.join(REGISTERED)})")


def test_unknown_builtin(tmp_path):
    expect_error(write(tmp_path, MINIMAL.replace('"zhou2017"', '"r2d2"')), "robot.builtin",
                 "r2d2", "zhou2017")


def test_unknown_tables_and_structure(tmp_path):
    expect_error(write(tmp_path, MINIMAL + "\n[plannr]\nx = 1\n"), "plannr", "unknown table")
    expect_error(write(tmp_path, 'algorithm = "ej"\n' + MINIMAL), "algorithm", "unknown table")
    expect_error(write(tmp_path, MINIMAL + "\n[planner.extra]\nx = 1\n"), "planner.extra",
                 "unknown key")
    robotless = MINIMAL.replace('[robot]\nbuiltin = "zhou2017"\n', "")
    expect_error(write(tmp_path, robotless), "robot", "missing")
    expect_error(write(tmp_path, "task = 3\n"), "task", "table")


def test_missing_file_and_syntax_error(tmp_path):
    expect_error(tmp_path / "absent.toml", "cannot read")
    expect_error(write(tmp_path, "[task\nduration_s = 1\n"), "TOML syntax error")
    expect_error(write(tmp_path, MINIMAL + "\n[task]\nhold_s = 1\n"), "TOML syntax error")


def test_build_robot_checks_q0_length(tmp_path):
    import dataclasses

    sc = load_scenario(write(tmp_path, MINIMAL))
    bad = dataclasses.replace(sc, robot=dataclasses.replace(sc.robot, q0_rad=(0.0, 0.0)))
    with pytest.raises(InputError, match="robot.q0_deg"):
        bad.build_robot()


def test_the_documented_example_loads(tmp_path):
    doc = (ROOT / "docs" / "scenario.md").read_text(encoding="utf-8")
    block = doc.split("```toml\n", 1)[1].split("```", 1)[0]
    sc = load_scenario(write(tmp_path, block))
    assert sc.planner.algorithm == "tprns" and sc.task.ee_displacement_m[1] == pytest.approx(0.105)


def test_documented_planner_defaults_are_the_codes():
    """docs/scenario.md's [planner] table and PlannerParams say the same defaults (one source:
    the docs once said 0.02 for CTP's damping while the code used 0.1)."""
    import dataclasses
    import re

    from spacearm.planners.base import PlannerParams

    doc = (Path(__file__).resolve().parents[2] / "docs" / "scenario.md").read_text()
    defaults = {f.name: f.default for f in dataclasses.fields(PlannerParams)}
    for key in ("ctp_lambda_max", "ctp_epsilon", "sigma0", "nu", "damping", "lambda_max",
                "epsilon", "rank_tol"):
        m = re.search(rf"^\| `{key}` \|[^|]*\|[^|]*\| ([^|]+) \|", doc, re.M)
        assert m, key
        assert float(m.group(1)) == defaults[key], key
