"""The plant is not the model: the simulated robot of ``[plant]``, its sensors and actuators.

A dynamic run simulates the robot the scenario names (its controllers' model) unless the
scenario's ``[plant]`` table says otherwise (docs/scenario.md, ``[plant]``):

* **mass properties** (:func:`build_plant`): the base link's mass and inertia x
  ``base_inertia_scale``, every other link's x ``arm_inertia_scale`` (or a link's own
  ``inertia_scale``), each link's CoM moved by a random vector of length ``com_offset_mm``
  (direction uniform on the sphere, link frame; or the link's own ``com_offset_mm``).
  Geometry is the model's (:mod:`spacearm.model.variant`);
* **sensors** (:class:`Sensors`): the controllers read a measured state, the true one with
  white Gaussian noise of standard deviation ``attitude_noise_deg`` (a small rotation about
  each world axis, applied to the base attitude), ``rate_noise_deg_s`` (each component of the
  base's world angular velocity) and ``joint_noise_deg`` (each joint angle). The joint angles
  are measured at every servo tick (the servo and, on its cycles, the central controller read
  the same sample), the base attitude and rate at the control cycles (only the central
  controller reads them). Base position, base linear velocity and joint rates are exact;
* **actuators**: each joint receives the commanded torque plus white noise of standard
  deviation ``torque_noise_Nm``, drawn per servo tick and held over it.

Every draw is seeded by ``seed``, in an order that depends only on the scenario: the CoM
directions from the stream ``[seed, 0]`` (one unit vector per link with a mass, in URDF
order, also for links with their own offset), the noise from ``[seed, 1]`` (per servo tick:
the torque noise of the tick's step, then the tick's measurement: joints, then at a control
cycle attitude and rate), numpy's PCG64. The offline run and every process of a real-time
run draw the same numbers in the same order, so ``rt --lockstep`` repeats ``simulate
--dynamic`` byte for byte.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from spacearm.inputs import default
from spacearm.maths.attitude import quat_exp, quat_mul
from spacearm.model.variant import inertial_table, urdf_variant

if TYPE_CHECKING:
    from spacearm.model.robot import SpaceRobot

__all__ = ["LinkPlant", "PlantModel", "PlantSpec", "Sensors", "build_plant"]

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class LinkPlant:
    """One link's own values in ``[plant.links.NAME]``: ``inertia_scale`` (its mass and
    inertia x this, instead of the base's or the arm's scale) and ``com_offset_m`` (its CoM
    moved by this vector, link frame, m, instead of the random one); None: not given."""

    inertia_scale: float | None = None
    com_offset_m: Vec3 | None = None


@dataclass(frozen=True)
class PlantSpec:
    """``[plant]``: how the simulated robot differs from its controllers' model (module doc).
    Values in the file's units; the ``*_rad`` properties give SI."""

    seed: int = int(default("plant.seed"))
    base_inertia_scale: float = default("plant.base_inertia_scale")
    arm_inertia_scale: float = default("plant.arm_inertia_scale")
    com_offset_mm: float = default("plant.com_offset_mm")
    attitude_noise_deg: float = default("plant.attitude_noise_deg")
    rate_noise_deg_s: float = default("plant.rate_noise_deg_s")
    joint_noise_deg: float = default("plant.joint_noise_deg")
    torque_noise_Nm: float = default("plant.torque_noise_Nm")
    links: dict[str, LinkPlant] = field(default_factory=dict)

    @property
    def nominal_model(self) -> bool:
        """The simulated robot is the model (no scale, no CoM offset)."""
        return (self.base_inertia_scale == 1.0 and self.arm_inertia_scale == 1.0
                and self.com_offset_mm == 0.0 and not any(
                    (lp.inertia_scale not in (None, 1.0))
                    or (lp.com_offset_m is not None and any(lp.com_offset_m))
                    for lp in self.links.values()))

    @property
    def noiseless(self) -> bool:
        """Perfect measurements and torques."""
        return not (self.attitude_noise_deg or self.rate_noise_deg_s or self.joint_noise_deg
                    or self.torque_noise_Nm)

    @property
    def nominal(self) -> bool:
        """The plant is the model, measured perfectly (every run before ``[plant]``)."""
        return self.nominal_model and self.noiseless

    @property
    def attitude_noise_rad(self) -> float:
        return math.radians(self.attitude_noise_deg)

    @property
    def rate_noise_rad_s(self) -> float:
        return math.radians(self.rate_noise_deg_s)

    @property
    def joint_noise_rad(self) -> float:
        return math.radians(self.joint_noise_deg)


@dataclass(frozen=True)
class PlantModel:
    """The simulated robot (``robot``: the model itself when ``spec.nominal_model``) and what
    it is (``record()``: the sidecar's ``plant``)."""

    spec: PlantSpec
    robot: SpaceRobot
    nominal: SpaceRobot
    links: dict[str, dict[str, Any]]

    @property
    def is_model(self) -> bool:
        return self.robot is self.nominal

    def record(self) -> dict[str, Any]:
        """JSON-ready: the spec, and per link the mass, CoM and inertia actually simulated
        beside the model's (SI)."""
        s = self.spec
        return {
            "seed": s.seed, "nominal_model": self.is_model, "noiseless": s.noiseless,
            "base_inertia_scale": s.base_inertia_scale,
            "arm_inertia_scale": s.arm_inertia_scale, "com_offset_mm": s.com_offset_mm,
            "attitude_noise_deg": s.attitude_noise_deg,
            "rate_noise_deg_s": s.rate_noise_deg_s, "joint_noise_deg": s.joint_noise_deg,
            "torque_noise_Nm": s.torque_noise_Nm,
            "total_mass_kg": self.robot.total_mass,
            "model_total_mass_kg": self.nominal.total_mass,
            "links": self.links,
        }


def build_plant(robot: SpaceRobot, spec: PlantSpec) -> PlantModel:
    """The plant of ``robot`` under ``spec`` (module doc): a :class:`SpaceRobot` of the same
    arm (chain, links, limits, ``q0``, end-effector) with the perturbed mass properties."""
    from spacearm.model.robot import SpaceRobot

    text = robot.urdf_text
    nominal = inertial_table(text)
    rng = np.random.default_rng([int(spec.seed), 0])
    scales: dict[str, float] = {}
    offsets: dict[str, tuple[float, float, float]] = {}
    r = spec.com_offset_mm / 1000.0
    for name in nominal:  # URDF order: one draw per link with a mass, always
        v = rng.standard_normal(3)
        u = v / max(float(np.linalg.norm(v)), 1e-300)
        own = spec.links.get(name, LinkPlant())
        f = spec.base_inertia_scale if name == robot.base_link else spec.arm_inertia_scale
        scales[name] = own.inertia_scale if own.inertia_scale is not None else f
        off = own.com_offset_m if own.com_offset_m is not None else tuple(float(x) for x
                                                                          in r * u)
        offsets[name] = off
    if spec.nominal_model:
        plant = robot
    else:
        variant = urdf_variant(text, scales, offsets, comment=(
            f"spacearm plant of {robot.name}: base x {spec.base_inertia_scale:g}, arm x "
            f"{spec.arm_inertia_scale:g}, CoM offsets {spec.com_offset_mm:g} mm "
            f"(seed {spec.seed})"))
        plant = SpaceRobot(variant, source=f"{robot.source} [plant]", base_link=robot.base_link,
                           ee_link=robot.ee_link, ee_offset=robot.ee_offset, q0=robot.q0,
                           name=f"{robot.name} (plant)")
        if plant.joint_names != robot.joint_names:  # the same arm (never otherwise)
            raise RuntimeError("the plant's chain differs from the model's")
    actual = inertial_table(plant.urdf_text)
    links = {}
    for name, nom in nominal.items():
        a = actual.get(name, nom)
        links[name] = {"mass_kg": a["mass_kg"], "com_m": a["com_m"],
                       "inertia_kg_m2": a["inertia_kg_m2"], "model_mass_kg": nom["mass_kg"],
                       "model_com_m": nom["com_m"],
                       "model_inertia_kg_m2": nom["inertia_kg_m2"],
                       "inertia_scale": scales[name],
                       "com_offset_mm": [1000.0 * x for x in offsets[name]]}
    return PlantModel(spec, plant, robot, links)


class Sensors:
    """The plant's measurement and torque noise (module doc): one seeded stream, drawn in a
    fixed order. :attr:`active` is False for perfect sensors and actuators (nothing drawn)."""

    def __init__(self, spec: PlantSpec, n: int) -> None:
        self.n = n
        self.sig_att = spec.attitude_noise_rad
        self.sig_rate = spec.rate_noise_rad_s
        self.sig_q = spec.joint_noise_rad
        self.sig_tau = float(spec.torque_noise_Nm)
        self.active = not spec.noiseless
        self.rng = np.random.default_rng([int(spec.seed), 1])
        self._tau = np.zeros(n)

    @property
    def servo_noise(self) -> bool:
        """Something is drawn at every servo tick (joint or torque noise): the C++ fused ticks
        (which neither measure nor add noise) do not apply."""
        return bool(self.sig_q or self.sig_tau)

    def torque(self, tau: np.ndarray) -> np.ndarray:
        """The torque the joints receive over the next tick for the command ``tau`` (N m)."""
        if not self.sig_tau:
            return tau
        np.multiply(self.rng.standard_normal(self.n), self.sig_tau, out=self._tau)
        self._tau += tau
        return self._tau

    def measure(self, x: np.ndarray, out: np.ndarray, cycle: bool) -> None:
        """The measured state vector (``State`` layout) of the true ``x`` into ``out``;
        ``cycle``: a control-cycle tick (the base attitude and rate are measured)."""
        out[:] = x
        if not self.active:
            return
        n = self.n
        if self.sig_q:
            out[7 : 7 + n] += self.sig_q * self.rng.standard_normal(n)
        if cycle:
            if self.sig_att:
                d = self.sig_att * self.rng.standard_normal(3)
                out[3:7] = quat_mul(quat_exp(d), x[3:7])
            if self.sig_rate:
                out[10 + n : 13 + n] += self.sig_rate * self.rng.standard_normal(3)
