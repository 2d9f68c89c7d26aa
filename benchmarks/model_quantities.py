"""Benchmark: all momentum quantities (I_S, I_S^-1, I_M, J_S, J_M, J_G, CoM, end-effector) at
a state, median over >= 10,000 random states of the shipped robot.

Ours: ``Workspace.compute`` as the library runs it - with the C++ extension one call
(Pinocchio's C++ ``computeCentroidalMap`` and the C kernel ``sa_momentum``), else Pinocchio's
Python bindings and the kernel through ctypes (printed too, when both exist). Baseline in the
same run: the same quantities through the numpy reference path (Pinocchio for the rigid-body
parts, numpy for the rest). Prints ratios, since the machine is shared. Last line:
``model_quantities median_us=X baseline_median_us=Y speedup=Z``. ``--quick``: 1000 states,
only to show that it runs.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from spacearm.model.momentum import Workspace
from spacearm.model.robot import SpaceRobot


def _states(robot: SpaceRobot, count: int, seed: int) -> list:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        s = robot.state(q=rng.uniform(-np.pi, np.pi, robot.n))
        s.base_pos_world[:] = rng.normal(size=3)
        qq = rng.normal(size=4)
        s.base_quat_wxyz[:] = qq / np.linalg.norm(qq)
        out.append(s)
    return out


def _median_us(fn, states, repeat: int = 1) -> float:
    times = np.empty(len(states))
    clock = time.perf_counter_ns
    for i, s in enumerate(states):
        t0 = clock()
        for _ in range(repeat):
            fn(s)
        times[i] = (clock() - t0) / repeat
    return float(np.median(times)) / 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--states", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="1000 states: check that it runs")
    args = ap.parse_args()
    if args.quick:
        args.states = 1000
    robot = SpaceRobot.builtin("zhou2017")
    states = _states(robot, args.states, args.seed)
    fast = robot.workspace()
    ref = Workspace(robot, use_native=False)
    ctypes_path = Workspace(robot, use_native="kernels") if fast.impl == "pinfast" else None
    for s in states[:200]:  # warm up
        fast.compute(s)
        ref.compute(s)
        if ctypes_path is not None:
            ctypes_path.compute(s)
    sub = states[: max(1000, args.states // 10)]
    base_us = _median_us(ref.compute, sub)
    fast_us = _median_us(fast.compute, states)
    base_us = min(base_us, _median_us(ref.compute, sub))  # before and after: the same load
    print(f"numpy reference path       median_us={base_us:.2f}")
    if ctypes_path is not None:
        k_us = _median_us(ctypes_path.compute, sub)
        print(f"kernels through ctypes     median_us={k_us:.2f}  speedup={base_us / k_us:.1f}x")
    print(f"ours ({fast.impl:<7})           median_us={fast_us:.2f}  "
          f"speedup={base_us / fast_us:.1f}x")
    print(f"model_quantities median_us={fast_us:.2f} baseline_median_us={base_us:.2f} "
          f"speedup={base_us / fast_us:.1f}")


if __name__ == "__main__":
    main()
