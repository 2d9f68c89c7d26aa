"""Every native function paired with the reference it stands in for, and the tests that hold
them equal.

A native twin computes what its reference computes, with the same formulas in the same
order, to rounding (``bitwise`` entries: bit for bit). The reference is the readable code that
says what is meant; the twin exists for speed. ``tests/parity/test_registry.py`` iterates over
:data:`REGISTRY`: each entry's reference and binding must resolve, its twin must be loaded
(the test fails when ``SPACEARM_NATIVE=on`` and the build is missing), its parity tests must
exist, and every ``sa_*`` symbol the Python code calls and every method of the C++ ``Engine``
must belong to an entry. The entries are dotted names, not imports, so this layer stays at the
bottom (the references live in higher layers).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["REGISTRY", "NativePair"]


@dataclass(frozen=True)
class NativePair:
    #: what is computed
    name: str
    #: the compiled module: ``"kernels"`` (C, ctypes) or ``"pinfast"`` (C++ extension)
    module: str
    #: native symbols (``sa_*`` functions of the C kernels, ``Engine.*`` / module functions of
    #: the C++ extension)
    symbols: tuple[str, ...]
    #: ``module:attribute`` of the Python code that calls the native symbols
    binding: str
    #: ``module:attribute`` of the reference implementation
    reference: str
    #: the tests comparing them (paths under tests/, ``file::function``)
    tests: tuple[str, ...]
    #: equal bit for bit (else to rounding, the tolerance in the tests)
    bitwise: bool = False


REGISTRY: tuple[NativePair, ...] = (
    NativePair(
        "thin SVD of a small wide matrix (one-sided Jacobi)", "kernels",
        ("sa_svd", "sa_svd2", "sa_max_m", "sa_max_n"),
        "spacearm.native.svd:SvdWorkspace", "numpy.linalg:svd",
        ("unit/test_inverse.py::test_kernel_svd_random",
         "unit/test_inverse.py::test_kernel_svd_rank_deficient_and_tiny",
         "parity/test_svd_robust.py::test_rank_deficient_with_zero_columns",
         "parity/test_svd_robust.py::test_two_svds_side_by_side_equal_one_by_one_bit_for_bit"
         )),
    NativePair(
        "robust inverses pinv / SVF / DLS / variable DLS (eqs. 33-34)", "kernels",
        ("sa_robust_inverse", "sa_filtered_pinv", "sa_pinv_svf", "sa_engage_tol"),
        "spacearm.native.svd:InverseWorkspace", "spacearm.maths.inverse:_np_inverse",
        ("unit/test_inverse.py::test_fast_equals_numpy",
         "unit/test_inverse.py::test_fast_equals_numpy_svf_rank_deficient",
         "unit/test_inverse.py::test_kernel_filtered_pinv_and_pinv_svf")),
    NativePair(
        "momentum quantities I_S, I_M, J_S, J_M, J_G (eqs. 4-7)", "kernels",
        ("sa_fill_qpin", "sa_momentum"),
        "spacearm.model.momentum:Workspace.compute", "spacearm.model.momentum:compute_numpy",
        ("unit/test_momentum.py::test_quantities_match_explicit_sums_and_numpy_reference",)),
    NativePair(
        "base twist from the momentum (eq. 6)", "kernels", ("sa_base_velocity", "sa_inv3"),
        "spacearm.model.momentum:Workspace.base_velocity",
        "spacearm.model.momentum:Workspace.base_velocity",
        ("unit/test_momentum.py::test_base_velocity_from_given_momentum_reproduces_it",
         "parity/test_fast_tprns.py::test_all_numpy_matches_fast")),
    NativePair(
        "total momentum P, L of a log row", "kernels", ("sa_momentum_PL",),
        "spacearm.runners.tasks:JointTask.assemble_row",
        "spacearm.runners.tasks:JointTask.assemble_row",
        ("parity/test_fast_central.py::test_row_momentum_kernel_equals_numpy",)),
    NativePair(
        "central controller cycle around the planner (references, feedback, rate limit)",
        "kernels", ("sa_central_refs", "sa_central_post"),
        "spacearm.control.central:CentralController.step",
        "spacearm.control.central:CentralController.step",
        ("parity/test_fast_central.py::test_controller_fast_paths_equal_reference",
         "parity/test_fast_central.py::test_dynamic_run_equal_across_impls"), bitwise=True),
    NativePair(
        "TP-RNS with SVF (eq. 41) in one call", "kernels", ("sa_tprns_svf",),
        "spacearm.planners.tprns_native:FastTPRNS", "spacearm.planners.tprns:TPRNS.solve",
        ("parity/test_fast_tprns.py::test_zhou2017_random_states",
         "parity/test_fast_tprns.py::test_random_robots",
         "parity/test_fast_tprns.py::test_kernels_disabled_by_environment")),
    NativePair(
        "free-floating forward dynamics step (ABA, Lie-group CF4)", "pinfast",
        ("Engine.advance",),
        "spacearm.plant.dynamics_native:FastFreeFloatingDynamics",
        "spacearm.plant.dynamics:FreeFloatingDynamics.advance",
        ("parity/test_fastdyn.py::test_1000_steps_match_python",
         "parity/test_fastdyn.py::test_python_fallback_matches")),
    NativePair(
        "the State vector of the plant and the dynamics task's checks", "pinfast",
        ("Engine.publish",),
        "spacearm.runners.tasks:DynamicsTask._publish",
        "spacearm.runners.tasks:DynamicsTask._publish",
        ("parity/test_native_off.py::test_dynamic_run_native_off_matches",)),
    NativePair(
        "computed torque with the free-floating inertia H*", "pinfast",
        ("Engine.computed_torque",),
        "spacearm.control.computed_torque:ComputedTorque",
        "spacearm.control.computed_torque:ComputedTorque.torque",
        ("parity/test_computed_torque.py::test_computed_torque_fast_equals_python",
         "parity/test_computed_torque.py::test_non_finite_reported")),
    NativePair(
        "joint task's per-tick servo command and servo (PD + lag + limit)", "pinfast",
        ("servo_tick",),
        "spacearm.runners.tasks:JointTask.step", "spacearm.control.servo:JointServo.step",
        ("parity/test_fastdyn.py::test_servo_tick_matches_numpy",
         "parity/test_fastdyn.py::test_servo_tick_same_state_exact")),
    NativePair(
        "the offline ticks between two control cycles, fused", "pinfast",
        ("Engine.run_ticks",),
        "spacearm.runners.dynamic:TaskSet.run_to_cycle", "spacearm.runners.dynamic:TaskSet.tick",
        ("parity/test_fast_loop.py::test_example1_fused_equals_per_tick",
         "parity/test_fast_loop.py::test_random_robot_fused_equals_per_tick",
         "parity/test_fast_loop.py::test_blow_up_stops_at_the_same_tick"), bitwise=True),
    NativePair(
        "momentum quantities in one C++ pass (computeCentroidalMap + sa_momentum; bit for bit "
        "the kernel path)", "pinfast", ("Momentum.compute",),
        "spacearm.model.momentum:Workspace.compute", "spacearm.model.momentum:compute_numpy",
        ("parity/test_fast_momentum.py::test_native_equals_kernel_path_bit_for_bit",
         "parity/test_fast_momentum.py::test_native_equals_numpy_reference",
         "parity/test_fast_momentum.py::test_panda_on_its_satellite")),
    NativePair(
        "the planning cycle: momentum quantities and TP-RNS with SVF in one call", "pinfast",
        ("Tprns.plan", "Tprns.step"),
        "spacearm.planners.tprns_native:FastTPRNS.plan", "spacearm.planners.base:Planner.plan",
        ("parity/test_fast_tprns.py::test_fused_plan_equals_ctypes_step_bit_for_bit",
         "parity/test_fast_tprns.py::test_zhou2017_random_states",
         "parity/test_fast_tprns.py::test_random_robots",
         "parity/test_fast_tprns.py::test_plan_of_other_planners_is_compute_then_step")),
    NativePair(
        "the central task's cycle (refs, planner or its callback, limits, computed torque, "
        "row)", "pinfast", ("Central.step",),
        "spacearm.runners.tasks_native:NativeCentral",
        "spacearm.runners.tasks:CentralTask.step_reference",
        ("parity/test_fast_loop.py::test_every_planner_native_equals_reference",
         "parity/test_fast_loop.py::test_panda_hold_limits_and_avoidance",
         "parity/test_fast_loop.py::test_closed_loop_rate_limit_and_wrench",
         "parity/test_fast_loop.py::test_bails_and_new_tunables_match_reference"),
        bitwise=True),
    NativePair(
        "the joint task's tick (servo command, servo, the log row)", "pinfast", ("Joint.step",),
        "spacearm.runners.tasks_native:NativeJoint",
        "spacearm.runners.tasks:JointTask.step_reference",
        ("parity/test_fast_loop.py::test_example1_log_every_step_fused_equals_per_tick",
         "parity/test_fast_loop.py::test_bails_and_new_tunables_match_reference"),
        bitwise=True),
    NativePair(
        "the offline loop over the ticks, the Python layer at the run's edges", "pinfast",
        ("Loop.run",), "spacearm.runners.dynamic:TaskSet.run_native",
        "spacearm.runners.dynamic:TaskSet.tick",
        ("parity/test_fast_loop.py::test_example1_fused_equals_per_tick",
         "parity/test_fast_loop.py::test_uneven_end_and_substeps",
         "parity/test_fast_loop.py::test_random_robot_blow_up_same_tick"), bitwise=True),
    NativePair(
        "the global planner's zero-momentum path: the attitude along a joint path with its "
        "exact sensitivities (4th-order Magnus)", "pinfast", ("ZeroMomentum.integrate",),
        "spacearm.planners.optimal.zero_momentum:ZeroMomentumPath.evaluate",
        "spacearm.planners.optimal.zero_momentum:ZeroMomentumPath.evaluate_reference",
        ("parity/test_fast_zero_momentum.py::test_native_integration_equals_reference",
         "parity/test_fast_zero_momentum.py::test_native_integration_on_a_real_arm",
         "parity/test_fast_zero_momentum.py::test_solve_with_the_twin_equals_the_reference_solve"
         )),
    NativePair(
        "the global planner's task matrices G along a path and at q +- eps e_j", "pinfast",
        ("ZeroMomentum.task_matrices",),
        "spacearm.planners.optimal.solve:OptimalProblem.task_matrices",
        "spacearm.planners.optimal.solve:OptimalProblem.scaled_G",
        ("parity/test_fast_zero_momentum.py::test_native_task_matrices_equal_reference",
         "parity/test_fast_zero_momentum.py::test_solve_with_the_twin_equals_the_reference_solve"
         )),
    NativePair(
        "the singularity cost's terms -log det(G G^T) along a path and at q +- eps e_j",
        "pinfast", ("ZeroMomentum.task_logdets",),
        "spacearm.planners.optimal.solve:OptimalProblem.singularity_cost",
        "spacearm.planners.optimal.solve:neg_logdet_gram",
        ("parity/test_fast_zero_momentum.py::test_native_log_dets_equal_reference",
         "parity/test_fast_zero_momentum.py::test_singularity_cost_with_the_twin_equals_the_"
         "reference",
         "parity/test_fast_zero_momentum.py::test_solve_with_the_twin_equals_the_reference_solve"
         )),
)
