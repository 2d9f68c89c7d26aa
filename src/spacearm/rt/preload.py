"""What the fork server of ``spacearm rt`` imports before it forks the run's processes
(:mod:`spacearm.rt.launcher`). First the lifeline (the server dies with the supervisor, and
each child with the server, from its first instruction), then, single-threaded BLAS for the
real-time processes, the code they run: the tasks, the scenario, the bus, the monitor's source.
"""

import os

from spacearm.telemetry import lifeline

lifeline.arm_fork_server()
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import spacearm.rt.executive  # noqa: E402,F401  (all of rt: the children, rt.children, and theirs)
