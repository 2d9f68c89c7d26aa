"""``[plant]`` (issue 22): the simulated robot is not the model; seeded sensors and actuators.

The table exactly as the issue gives it parses to its values; bad values stop with one line;
the plant's mass properties are the model's scaled (base, arm, a link's own), its CoMs moved
by the given length in seeded directions; the sensors' noise is seeded, of the given size and
drawn only when asked for.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from spacearm.config.scenario import load_scenario
from spacearm.errors import InputError
from spacearm.maths.attitude import quat_mul
from spacearm.model.robot import SpaceRobot
from spacearm.plant.perturbation import LinkPlant, PlantSpec, Sensors, build_plant

MINIMAL = """
[robot]
builtin = "zhou2017"

[task]
ee_displacement_mm = [-35, 105, 70]
base_attitude_deg = [3, 3, 0]

[planner]
algorithm = "optimal"
"""

#: the issue's table, verbatim
ISSUE_PLANT = """
[plant]
seed = 7
base_inertia_scale = 1.2      # the base link's mass and inertia x this
arm_inertia_scale = 0.8       # every arm link's mass and inertia x this
com_offset_mm = 0.0           # each link's CoM moved by a random vector of this length
attitude_noise_deg = 0.01     # measured base attitude, white noise (1 sigma, per axis)
rate_noise_deg_s = 0.0        # measured base angular rate
joint_noise_deg = 0.001       # measured joint angles
torque_noise_Nm = 0.0         # applied joint torques
"""


def scenario(tmp_path: Path, extra: str):
    p = tmp_path / "case.toml"
    p.write_text(MINIMAL + extra, encoding="utf-8")
    return load_scenario(p)


def _robot(tmp_path: Path) -> SpaceRobot:
    return scenario(tmp_path, "").build_robot()


def test_the_issue_table_parses_to_its_values(tmp_path):
    s = scenario(tmp_path, ISSUE_PLANT)
    assert s.plant == PlantSpec(seed=7, base_inertia_scale=1.2, arm_inertia_scale=0.8,
                                com_offset_mm=0.0, attitude_noise_deg=0.01,
                                rate_noise_deg_s=0.0, joint_noise_deg=0.001,
                                torque_noise_Nm=0.0)
    assert not s.plant.nominal and not s.plant.nominal_model and not s.plant.noiseless


def test_no_table_is_the_model_measured_perfectly(tmp_path):
    s = scenario(tmp_path, "")
    assert s.plant == PlantSpec() and s.plant.nominal


def test_per_link_values(tmp_path):
    s = scenario(tmp_path, ISSUE_PLANT + "\n[plant.links.link3]\ninertia_scale = 1.5\n"
                 "com_offset_mm = [1.0, 0.0, -2.0]\n")
    assert s.plant.links == {"link3": LinkPlant(1.5, (0.001, 0.0, -0.002))}


@pytest.mark.parametrize("line, where", [
    ("base_inertia_scale = 0.0", "base_inertia_scale"),
    ("arm_inertia_scale = -1.0", "arm_inertia_scale"),
    ("attitude_noise_deg = -0.01", "attitude_noise_deg"),
    ("joint_noise_deg = nan", "joint_noise_deg"),
    ("seed = 1.5", "seed"),
    ("seed = -3", "seed"),
    ("bogus = 1", "bogus"),
    ("links = 3", "links"),
])
def test_bad_values_stop_with_one_line_naming_the_key(tmp_path, line, where):
    with pytest.raises(InputError) as e:
        scenario(tmp_path, f"\n[plant]\n{line}\n")
    msg = str(e.value)
    assert "\n" not in msg and "plant" in msg and where in msg


def test_an_unknown_link_is_named(tmp_path):
    with pytest.raises(InputError) as e:
        scenario(tmp_path, "\n[plant.links.nolink]\ninertia_scale = 1.1\n")
    assert "nolink" in str(e.value) and "link1" in str(e.value)


def test_the_plant_scales_the_base_and_the_arm(tmp_path):
    rob = _robot(tmp_path)
    plant = build_plant(rob, PlantSpec(seed=7, base_inertia_scale=1.2, arm_inertia_scale=0.8))
    assert not plant.is_model and plant.nominal is rob
    masses = {k: v["model_mass_kg"] for k, v in plant.links.items()}
    m_base = masses[rob.base_link]
    m_arm = sum(m for k, m in masses.items() if k != rob.base_link)
    assert math.isclose(plant.robot.total_mass, 1.2 * m_base + 0.8 * m_arm, rel_tol=1e-12)
    assert math.isclose(rob.total_mass, m_base + m_arm, rel_tol=1e-12)  # the model untouched
    for name, link in plant.links.items():
        f = 1.2 if name == rob.base_link else 0.8
        assert math.isclose(link["mass_kg"], f * link["model_mass_kg"], rel_tol=1e-12)
        np.testing.assert_allclose(link["inertia_kg_m2"],
                                   f * np.array(link["model_inertia_kg_m2"]), rtol=1e-12)
        np.testing.assert_array_equal(link["com_m"], link["model_com_m"])
    # the same chain, joints and start
    assert plant.robot.joint_names == rob.joint_names and plant.robot.q0 == rob.q0
    rec = plant.record()
    assert rec["seed"] == 7 and rec["total_mass_kg"] == plant.robot.total_mass
    assert rec["model_total_mass_kg"] == rob.total_mass and not rec["nominal_model"]


def test_com_offsets_have_their_length_and_a_seeded_direction(tmp_path):
    rob = _robot(tmp_path)

    def offsets(seed):
        p = build_plant(rob, PlantSpec(seed=seed, com_offset_mm=5.0))
        return {k: np.subtract(v["com_m"], v["model_com_m"]) for k, v in p.links.items()}

    a, b, c = offsets(7), offsets(7), offsets(8)
    for name in a:
        assert math.isclose(float(np.linalg.norm(a[name])), 0.005, rel_tol=1e-9)
        np.testing.assert_array_equal(a[name], b[name])
    assert any(not np.allclose(a[k], c[k]) for k in a)  # another seed, other directions


def test_a_link_s_own_values_win(tmp_path):
    rob = _robot(tmp_path)
    spec = PlantSpec(seed=1, arm_inertia_scale=0.8, com_offset_mm=5.0,
                     links={"link3": LinkPlant(1.5, (0.001, 0.0, -0.002))})
    p = build_plant(rob, spec)
    l3 = p.links["link3"]
    assert math.isclose(l3["mass_kg"], 1.5 * l3["model_mass_kg"], rel_tol=1e-12)
    np.testing.assert_allclose(np.subtract(l3["com_m"], l3["model_com_m"]),
                               [0.001, 0.0, -0.002], atol=1e-15)
    assert math.isclose(p.links["link2"]["mass_kg"], 0.8 * p.links["link2"]["model_mass_kg"],
                        rel_tol=1e-12)


def test_a_nominal_plant_is_the_model_itself(tmp_path):
    rob = _robot(tmp_path)
    p = build_plant(rob, PlantSpec(seed=3, attitude_noise_deg=0.01))
    assert p.is_model and p.robot is rob


def _x(n: int) -> np.ndarray:
    x = np.zeros(13 + 2 * n)
    x[3] = 1.0  # identity attitude (w, x, y, z)
    x[7:7 + n] = np.linspace(-1.0, 1.0, n)
    return x


def test_sensors_are_seeded_and_of_the_given_size():
    n = 7
    spec = PlantSpec(seed=11, attitude_noise_deg=0.01, rate_noise_deg_s=0.002,
                     joint_noise_deg=0.001)
    x = _x(n)
    a, b = Sensors(spec, n), Sensors(spec, n)
    q_err, att, rate = [], [], []
    out_a, out_b = np.empty_like(x), np.empty_like(x)
    for _ in range(4000):
        a.measure(x, out_a, cycle=True)
        b.measure(x, out_b, cycle=True)
        np.testing.assert_array_equal(out_a, out_b)  # the same seed, the same numbers
        q_err.append(out_a[7:7 + n] - x[7:7 + n])
        # the measured attitude is a small rotation of the true one (identity here)
        dq = quat_mul(out_a[3:7], np.array([1.0, 0.0, 0.0, 0.0]))
        att.append(2.0 * np.asarray(dq[1:4]) * np.sign(dq[0]))
        rate.append(out_a[10 + n:13 + n] - x[10 + n:13 + n])
        np.testing.assert_array_equal(out_a[0:3], x[0:3])  # exact: base position
        np.testing.assert_array_equal(out_a[7 + n:10 + n], x[7 + n:10 + n])  # and velocity
    for vals, sigma in ((q_err, math.radians(0.001)), (att, math.radians(0.01)),
                        (rate, math.radians(0.002))):
        s = np.std(np.array(vals), axis=0)
        np.testing.assert_allclose(s, sigma, rtol=0.08)
        assert abs(float(np.mean(vals))) < 0.1 * sigma
    other = Sensors(PlantSpec(seed=12, joint_noise_deg=0.001), n)
    other.measure(x, out_b, cycle=False)
    a2 = Sensors(PlantSpec(seed=11, joint_noise_deg=0.001), n)
    a2.measure(x, out_a, cycle=False)
    assert not np.array_equal(out_a, out_b)


def test_attitude_is_measured_on_control_cycles_only():
    n = 7
    s = Sensors(PlantSpec(seed=2, attitude_noise_deg=0.01), n)
    x = _x(n)
    out = np.empty_like(x)
    s.measure(x, out, cycle=False)
    np.testing.assert_array_equal(out, x)
    s.measure(x, out, cycle=True)
    assert not np.array_equal(out[3:7], x[3:7])
    assert math.isclose(float(np.linalg.norm(out[3:7])), 1.0, rel_tol=1e-12)


def test_perfect_sensors_draw_nothing():
    n = 7
    s = Sensors(PlantSpec(seed=5), n)
    before = s.rng.bit_generator.state
    x = _x(n)
    out = np.empty_like(x)
    s.measure(x, out, cycle=True)
    tau = np.arange(n, dtype=float)
    assert s.torque(tau) is tau
    np.testing.assert_array_equal(out, x)
    assert s.rng.bit_generator.state == before and not s.active and not s.servo_noise


def test_torque_noise_is_added_to_the_command():
    n = 7
    s = Sensors(PlantSpec(seed=5, torque_noise_Nm=0.5), n)
    tau = np.arange(n, dtype=float)
    d = np.array([s.torque(tau) - tau for _ in range(4000)])
    np.testing.assert_allclose(np.std(d, axis=0), 0.5, rtol=0.08)
    assert s.servo_noise
