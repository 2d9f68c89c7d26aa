"""What the monitor's server and its handlers share: :class:`MonitorHub`.

The server (:mod:`.server`) binds, polls the source and fans rows out; the handlers
(:mod:`.handlers`) answer requests. Both read and write the same state through one hub: the
source and its last status and parameters, the limits, the token and the allowed hosts and
origins, the connected clients and the history a new client is sent, the recording and the
log of accepted parameter changes. Neither knows the other.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from spacearm.monitor.fanout import Client
from spacearm.monitor.recording import Recording
from spacearm.monitor.security import Limits, TokenBucket
from spacearm.monitor.source import MonitorSource
from spacearm.telemetry.display import describe, display_columns, plots_for
from spacearm.telemetry.mcap import dumps_clean

__all__ = ["MonitorHub"]

log = logging.getLogger("spacearm.monitor")


class MonitorHub:
    """The state of one monitor, shared by its server and its handlers."""

    def __init__(self, source: MonitorSource, token: str, limits: Limits,
                 record_path: Path | None, allow_embed: bool) -> None:
        self.source = source
        self.token = token
        self.limits = limits
        self.allow_embed = allow_embed
        self.record_path = record_path
        self.recording = Recording(record_path)
        self.columns = list(source.columns)   # the source's (recorded) columns
        #: what the page gets: the columns with the display ones appended, their schema
        #: entries and the plots (spacearm.telemetry.display)
        self.page_columns = display_columns(self.columns)
        self.schema = describe(self.page_columns)
        self.plots = plots_for(self.page_columns)
        #: the bound port (0 until the server binds) and what the guard accepts then
        self.port = 0
        self.allowed_hosts: frozenset[str] = frozenset()
        self.allowed_origins: frozenset[str] = frozenset()
        self.clients: set[Client] = set()
        self.bucket = TokenBucket(limits.post_rate, limits.post_burst)
        #: the rows sent so far (downsampled), for a client that connects later
        self.history: deque[list] = deque(
            maxlen=max(1, int(limits.history_s * limits.max_rows_per_s)))
        self.last_status: dict = {}
        self.last_params: dict = {}
        self.param_log: list[dict] = []   # accepted changes (also recorded), newest last

    @property
    def cookie_name(self) -> str:
        # Cookies are not port-scoped: name per port so two monitors don't overwrite each other.
        return f"spacearm_monitor_{self.port}"

    def safe(self, fn: Callable[[], Any], default: Any) -> Any:
        """``fn()``, or ``default`` when it raises: the source must never take the monitor
        down (the failure is logged)."""
        try:
            return fn()
        except Exception:
            log.exception("monitor: source call %s failed", getattr(fn, "__name__", fn))
            return default

    def status(self) -> dict:
        """The run's last status with the monitor's own (recording, clients)."""
        st = dict(self.last_status) if self.last_status else dict(
            self.safe(self.source.status, {"state": "unknown"}))
        st["recording"] = str(self.record_path) if self.record_path else None
        st["recording_closed"] = self.recording.closed
        if self.recording.error:
            st["recording_error"] = self.recording.error
        st["clients"] = len(self.clients)
        return st

    def broadcast(self, msg: str) -> None:
        for c in list(self.clients):
            c.offer(msg)

    def telemetry_msg(self, client: Client, rows: list) -> str:
        """A telemetry message for ``client``: its first carries the page's columns."""
        if not client.sent_columns:
            client.sent_columns = True
            return dumps_clean({"type": "telemetry", "columns": self.page_columns,
                                "rows": rows})
        return dumps_clean({"type": "telemetry", "rows": rows})
