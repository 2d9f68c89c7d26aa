"""The monitor: a non-real-time process that serves a live page of a run, takes online parameter
changes and records MCAP. See ``docs/monitor.md``.

``source`` (the :class:`MonitorSource` protocol) and ``recorder`` need only numpy and ``mcap``;
``server`` needs ``aiohttp`` and is imported lazily. ``python -m spacearm.monitor --play RUN``
plays a finished run through the live monitor (``replay.PlaybackSource``).
"""

from __future__ import annotations

from typing import Any

from spacearm.monitor.source import MonitorSource

__all__ = [
    "Limits",
    "McapRecorder",
    "MonitorServer",
    "MonitorSource",
    "export_mcap",
    "read_mcap",
    "run_monitor",
]

_LAZY = {"Limits": "server", "MonitorServer": "server", "run_monitor": "server",
         "McapRecorder": "recorder", "export_mcap": "recorder", "read_mcap": "recorder"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
