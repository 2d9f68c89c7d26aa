"""The monitor's fan-out: one bounded queue per WebSocket client; a slow client loses its
oldest messages, never slows the others or the run."""

from __future__ import annotations

import asyncio
import contextlib
from dataclasses import dataclass, field

from aiohttp import web


@dataclass(eq=False)
class Client:
    ws: web.WebSocketResponse
    queue: asyncio.Queue = field(default_factory=lambda: asyncio.Queue(64))
    sent_columns: bool = False
    dropped: int = 0

    def offer(self, msg: str) -> None:
        try:
            self.queue.put_nowait(msg)
        except asyncio.QueueFull:   # a slow client: drop its oldest message
            with contextlib.suppress(asyncio.QueueEmpty):
                self.queue.get_nowait()
            self.dropped += 1
            self.queue.put_nowait(msg)
