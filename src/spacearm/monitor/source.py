"""What the monitor reads: the :class:`MonitorSource` protocol.

The real source is a non-blocking reader of the real-time bus's shared-memory ring buffer
(:class:`spacearm.rt.bus_source.BusSource`); the monitor only ever calls it from its own
(non-real-time) process. A finished run played live is
:class:`spacearm.monitor.replay.PlaybackSource` (``python -m spacearm.monitor --play RUN``); the
tests' synthetic stand-in is ``tests/helpers/fake_source.py``.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["OVER_STATES", "MonitorSource"]


#: the ``state`` of a run that is over: "finished" (a source without a verdict) or the run's
#: outcome ("met", "missed", "failed", "interrupted"); "running" and "finishing" (the tasks
#: are done, the verdict is coming) are not
OVER_STATES = ("finished", "met", "missed", "failed", "interrupted")


@runtime_checkable
class MonitorSource(Protocol):
    """The monitor's view of a run. Every method must return promptly (never block the RT side).

    ``columns`` are the run-log's telemetry columns; ``read_new`` returns the rows produced since
    its last call (``k x len(columns)``, ``k`` may be 0); ``params`` the tunable parameters as
    ``{NAME: {"value", "min", "max", "type", "description"}}`` with ``type`` one of ``"float"``,
    ``"int"``, ``"bool"``; ``apply_params`` takes already validated changes, applied by the RT
    side at its next cycle boundary; ``status`` is ``{"state", "t", "reason", "timing", "cycles"}``
    (``state``: "running", "finishing" or one of :data:`OVER_STATES`; with a verdict also
    ``outcome``) and ``scenario`` the parsed scenario (stored in the recording's metadata).
    """

    columns: list[str]

    def read_new(self) -> np.ndarray: ...

    def params(self) -> dict[str, dict]: ...

    def apply_params(self, changes: dict[str, float]) -> None: ...

    def status(self) -> dict: ...

    def scenario(self) -> dict: ...
