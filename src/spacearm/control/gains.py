"""Default joint-servo gains derived from the robot (docs/scenario.md, ``[servo]``).

The servo (:mod:`spacearm.control.servo`) closes a PD loop per joint at the servo period ``dt``
behind a first-order actuator lag ``lag_s``. Absolute gains cannot suit every arm: the same
``kd`` is 100 times too soft for one wrist and 100 times too stiff for another (on a Panda's
wrist, ``kd dt / H*_77 = 15``: a discrete loop far beyond its stability limit). So the default
gains are a bandwidth and a damping ratio scaled by the arm's own inertia::

    kp_j = omega^2 d_j,    kd_j = 2 zeta omega d_j,
    d_j = min over the workspace of 1 / (H*^-1)_jj                       (kg m^2)

with ``H* = H_m - H_bm^T H_b^-1 H_bm`` the joint-space inertia of the free-floating arm (paper
eq. 1 with the base free). ``1 / (H*^-1)_jj`` is the inertia joint j sees with the other
joints free; its minimum is taken over q0 and ``samples`` configurations drawn uniformly
inside the joint limits (angles within +-pi where unlimited; a fixed seed). One joint alone
then closes ``e'' + 2 zeta omega e' + omega^2 e = 0`` or slower. The joints are coupled
through ``H*``: the loop's modes are set by the generalized eigenvalues ``lambda`` of
``(D, H*(q))``, ``D = diag(d)``; their bound ``Lambda`` over the samples is about 2 on every
arm tried (it is 50-140 with ``d = H*_jj(q0)``, which is why the minimum over the workspace
is used). A mode's fastest pole is then at most ``2 zeta omega Lambda``, kept below
``omega_fast = 1 / (dt / 2 + lag_s)``, the frequency at which the loop's delay (half a
zero-order-hold period plus the lag) costs one radian of phase::

    omega = min(omega_design, omega_fast / (2 zeta max(Lambda, 1)))

``omega_design`` (rad/s) defaults to ``omega_fast / 4`` (100 rad/s at 1 kHz with a 2 ms lag):
a quarter radian of delay at the bandwidth. ``zeta`` defaults to 1 (critical damping).
:func:`discrete_radius` computes the exact spectral radius of the sampled, lagged closed
loop (the servo's arithmetic) for a given inertia matrix, which the tests check below 1 on
real arms, and :func:`servo_instability` says which joint leads an unstable loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from spacearm.inputs import default

if TYPE_CHECKING:
    from spacearm.model.robot import SpaceRobot

__all__ = ["ServoDesign", "default_bandwidth", "drift_gain", "design_servo_gains",
           "discrete_radius",
           "fastest_mode", "servo_instability", "workspace_samples", "DEFAULT_DAMPING_RATIO"]

#: default damping ratio of the servo loop (critical damping)
DEFAULT_DAMPING_RATIO = default("servo.damping_ratio")
#: configurations sampled (besides q0) to bound the coupling of the joints
DEFAULT_SAMPLES = 32


@dataclass(frozen=True)
class ServoDesign:
    """The derived gains and what they came from (SI)."""

    kp: tuple[float, ...]  # N m/rad
    kd: tuple[float, ...]  # N m s/rad
    bandwidth_rad_s: float  # omega actually used
    design_bandwidth_rad_s: float  # omega_design before the coupling bound
    damping_ratio: float
    inertia_kg_m2: tuple[float, ...]  # d_j = min over the samples of 1 / (H*^-1)_jj
    coupling: float  # Lambda, the bound of lambda_max(D, H*(q)) over the samples


def fastest_mode(dt: float, lag_s: float) -> float:
    """``omega_fast = 1 / (dt / 2 + lag_s)`` (rad/s): no mode of the loop is faster."""
    return 1.0 / (0.5 * dt + lag_s)


def default_bandwidth(dt: float, lag_s: float) -> float:
    """``omega_design = omega_fast / 4`` (rad/s) for servo period ``dt`` (s) and actuator lag
    ``lag_s`` (s)."""
    return 0.25 * fastest_mode(dt, lag_s)


def drift_gain(control_dt: float, servo_bandwidth_rad_s: float) -> float:
    """The default drift feedback of the global planner's dynamic runs (1/s,
    ``planner.drift_gain_1_s``; docs/optimal.md, "Execution"): a quarter of the fastest the
    loop it closes allows, ``k = min(1 / dt, omega_servo) / 4`` - the error then falls by a
    quarter per control cycle ``dt`` (s), and the outer loop is four times slower than the
    joint servo (bandwidth ``omega_servo``, rad/s) that follows its references."""
    fastest = 1.0 / control_dt
    if servo_bandwidth_rad_s > 0.0:
        fastest = min(fastest, servo_bandwidth_rad_s)
    return 0.25 * fastest


def workspace_samples(robot: SpaceRobot, samples: int = DEFAULT_SAMPLES, seed: int = 0,
                      q0: np.ndarray | tuple[float, ...] | None = None) -> np.ndarray:
    """q0 (default the robot's) and ``samples`` joint-angle vectors drawn uniformly inside
    the limits (rad; +-pi where a joint is unlimited), one per row."""
    lo = np.maximum(np.array(robot.lower_limits), -math.pi)
    hi = np.minimum(np.array(robot.upper_limits), math.pi)
    hi = np.maximum(hi, lo)
    rng = np.random.default_rng(seed)
    qs = lo + (hi - lo) * rng.random((samples, robot.n))
    return np.vstack([np.array(robot.q0 if q0 is None else q0, dtype=float), qs])


def design_servo_gains(robot: SpaceRobot, dt: float, lag_s: float, *,
                       bandwidth_rad_s: float | None = None,
                       damping_ratio: float = DEFAULT_DAMPING_RATIO,
                       samples: int = DEFAULT_SAMPLES,
                       q0: np.ndarray | tuple[float, ...] | None = None) -> ServoDesign:
    """The default servo gains of ``robot`` for servo period ``dt`` (s) and lag ``lag_s`` (s)
    (module docstring), with the start pose ``q0`` (rad; default the robot's) among the
    samples. ``bandwidth_rad_s`` replaces ``omega_design``."""
    w0 = default_bandwidth(dt, lag_s) if bandwidth_rad_s is None else float(bandwidth_rad_s)
    Hs = [robot.joint_space_inertia(q) for q in workspace_samples(robot, samples, q0=q0)]
    d = np.min([1.0 / np.diag(np.linalg.inv(H)) for H in Hs], axis=0)
    s = 1.0 / np.sqrt(d)
    # lambda_max of (D, H): 1 / lambda_min(D^-1/2 H D^-1/2)
    lam = max(1.0, *(1.0 / np.linalg.eigvalsh(s[:, None] * H * s[None, :])[0] for H in Hs))
    w = min(w0, fastest_mode(dt, lag_s) / (2.0 * damping_ratio * lam))
    kp = w * w * d
    kd = 2.0 * damping_ratio * w * d
    return ServoDesign(tuple(float(v) for v in kp), tuple(float(v) for v in kd), float(w),
                       float(w0), float(damping_ratio), tuple(float(v) for v in d), float(lam))


def discrete_radius(H: np.ndarray, kp: np.ndarray, kd: np.ndarray, dt: float,
                    lag_s: float) -> float:
    """Spectral radius of the servo loop sampled at ``dt`` around the inertia ``H`` (n x n):
    per tick ``u = -kp e - kd e'``, the lagged torque ``tau += alpha (u - tau)`` (``alpha =
    1 - exp(-dt / lag_s)``), then ``H e'' = tau`` held over ``dt`` (exact). Below 1: stable."""
    return discrete_mode(H, kp, kd, dt, lag_s)[0]


def servo_instability(robot: SpaceRobot, kp: np.ndarray, kd: np.ndarray, dt: float,
                      lag_s: float, q: np.ndarray | None = None) -> str:
    """'' when the servo loop with gains ``kp``, ``kd`` around the arm's ``H*(q)`` (default
    q0) is stable at ``dt``, else one phrase naming the joint of its unstable mode."""
    r, k = discrete_mode(robot.joint_space_inertia(q), kp, kd, dt, lag_s)
    if r <= 1.0 + 1e-9:
        return ""
    return (f"the servo loop is unstable at its period {dt:g} s (spectral radius {r:.3g} > 1; "
            f"the mode is led by joint {k + 1} '{robot.joint_names[k]}', kd dt / H*_jj = "
            f"{kd[k] * dt / robot.joint_space_inertia(q)[k, k]:.3g})")


def discrete_mode(H: np.ndarray, kp: np.ndarray, kd: np.ndarray, dt: float,
                  lag_s: float) -> tuple[float, int]:
    """:func:`discrete_radius` and the joint leading its slowest-decaying mode."""
    n = len(kp)
    a = 1.0 if lag_s == 0.0 else -math.expm1(-dt / lag_s)
    Hi = np.linalg.inv(H)
    K = np.zeros((n, 3 * n))  # tau+ = K [e, e', tau]
    K[:, :n] = -a * np.diag(kp)
    K[:, n : 2 * n] = -a * np.diag(kd)
    K[:, 2 * n :] = (1.0 - a) * np.eye(n)
    A = np.zeros((3 * n, 3 * n))
    A[:n, :n] = np.eye(n)
    A[:n, n : 2 * n] = dt * np.eye(n)
    A[:n] += 0.5 * dt * dt * Hi @ K
    A[n : 2 * n, n : 2 * n] = np.eye(n)
    A[n : 2 * n] += dt * Hi @ K
    A[2 * n :] = K
    ev, vec = np.linalg.eig(A)
    i = int(np.argmax(np.abs(ev)))
    return float(abs(ev[i])), int(np.argmax(np.abs(vec[:n, i])))
