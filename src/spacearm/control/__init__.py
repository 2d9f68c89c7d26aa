"""The controllers: the central controller (references, feedback, planner, joint-rate limit),
the computed torque with the free-floating inertia H*, and the joint servo."""
