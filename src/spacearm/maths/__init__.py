"""Mathematics with no robot in it: attitude (quaternions, Euler display, attitude error),
robust inverses (pinv, SVF, DLS) and the reference trajectories."""
