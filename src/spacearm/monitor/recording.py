"""The monitor's recording: one MCAP file per run (:class:`~spacearm.telemetry.mcap.McapRecorder`)
behind one guard, so that a failing disk never takes the server down.

A write error (:class:`~spacearm.telemetry.outputs.OutputError`, e.g. a full disk) ends the
recording and is said once: in :attr:`Recording.error` (the server's status shows it) and to
``on_error`` (the rt supervisor turns it into the run's failure), else in the log. Any other
exception of the recorder is logged and the server goes on.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from spacearm.telemetry.mcap import McapRecorder
from spacearm.telemetry.outputs import OutputError

__all__ = ["Recording"]

log = logging.getLogger("spacearm.monitor")


class Recording:
    """The recording to ``path`` (``None``: no recording; every call is then a no-op)."""

    def __init__(self, path: str | os.PathLike[str] | None) -> None:
        self.path = Path(path) if path is not None else None
        self.recorder: McapRecorder | None = None
        #: the recording's failure (one line), and who to tell (e.g. the rt supervisor)
        self.error: str | None = None
        self.on_error: Callable[[str], None] | None = None

    @property
    def active(self) -> bool:
        return self.recorder is not None and not self.recorder.closed

    @property
    def closed(self) -> bool:
        """No recording, or a finished one."""
        return self.recorder is None or self.recorder.closed

    def open(self, columns: list[str], scenario: dict, robot_meta: dict | None,
             params: dict, extra_channels: Any = None) -> None:
        """Create the file (an :class:`OutputError` here propagates: the server cannot start)."""
        if self.path is not None:
            self.recorder = McapRecorder(self.path, columns, scenario, robot_meta,
                                         params=params, extra_channels=extra_channels)

    def _call(self, what: str | None, fn: Callable[[], Any]) -> None:
        if not self.active:
            return
        try:
            fn()
        except OutputError as e:
            self.failed(e)
        except Exception:
            if what is not None:   # the status is written again soon: no log line each time
                log.exception("monitor: %s failed", what)

    def add_rows(self, rows: Any) -> None:
        self._call("recording telemetry", lambda: self.recorder.add_rows(rows))

    def add_params(self, t: float | None, changes: dict, values: dict, wall_time: float) -> None:
        self._call("recording a parameter change",
                   lambda: self.recorder.add_params(t, changes, values, wall_time=wall_time))

    def add_status(self, status: dict) -> None:
        self._call(None, lambda: self.recorder.add_status(status))

    def close(self) -> None:
        self._call("closing the recording", lambda: self.recorder.close())

    def failed(self, exc: OutputError) -> None:
        """The recording cannot go on (disk full): say so once, in the status and upwards."""
        if self.error is None:
            self.error = str(exc)
            if self.on_error is not None:  # the rt supervisor says it, in one line
                self.on_error(str(exc))
            else:
                log.error("monitor: %s", exc)
