"""The monitor's security rules, apart from the server that applies them (docs/monitor.md;
notes T5): the local hosts it answers, the page's Content-Security-Policy, the caps and rates
(:class:`Limits`: clients, bodies, messages, open connections and their idle time), the
per-client token bucket, strict JSON bodies and the all-or-nothing
validation of parameter changes (:func:`validate_changes`)."""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from typing import Any

__all__ = ["CSP", "EMBED_ANCESTORS", "LOCAL_HOSTS", "ConnectionCap", "Limits", "frame_headers",
           "validate_changes"]

LOCAL_HOSTS = ("127.0.0.1", "localhost")
CSP = "default-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'self'"
#: Who may frame the page with ``allow_embed`` (a Jupyter notebook on this machine): pages
#: of localhost origins only, any port, http or https.
EMBED_ANCESTORS = ("'self' http://127.0.0.1:* http://localhost:* https://127.0.0.1:* "
                   "https://localhost:*")


def frame_headers(allow_embed: bool) -> dict[str, str]:
    """The framing policy: by default no page may frame the monitor (CSP ``frame-ancestors
    'none'`` and ``X-Frame-Options: DENY``); with ``allow_embed`` pages of localhost origins
    may (:data:`EMBED_ANCESTORS`; no ``X-Frame-Options``, which cannot name origins)."""
    if not allow_embed:
        return {"Content-Security-Policy": CSP, "X-Frame-Options": "DENY"}
    return {"Content-Security-Policy": CSP.replace("frame-ancestors 'none'",
                                                   f"frame-ancestors {EMBED_ANCESTORS}")}


@dataclass
class Limits:
    """The server's caps and rates (defaults are the documented ones)."""

    max_clients: int = 8            # concurrent WebSocket clients
    max_body: int = 16 * 1024       # bytes of a request body
    max_ws_message: int = 4 * 1024  # bytes of a client WebSocket message
    post_rate: float = 20.0         # POSTs per second per client (token bucket refill)
    post_burst: float = 20.0        # token bucket size
    poll_hz: float = 30.0           # source.read_new() and telemetry fan-out
    max_rows_per_s: float = 100.0   # telemetry rows per second sent to each client
    history_s: float = 60.0         # telemetry kept for clients that connect later
    status_hz: float = 2.0          # status messages per second
    record_status_s: float = 1.0    # status written to the recording every N s
    client_queue: int = 64          # messages queued per client before dropping the oldest
    max_connections: int = 64       # open TCP connections (beyond: closed at once)
    idle_s: float = 15.0            # a connection without a complete request (idle, half-open,
                                    # or trickling a request) is closed after this long
    body_s: float = 10.0            # to send a request body


class TokenBucket:
    def __init__(self, rate: float, burst: float) -> None:
        self.rate, self.burst = rate, burst
        self._state: dict[str, tuple[float, float]] = {}

    def take(self, key: str) -> bool:
        now = time.monotonic()
        tokens, last = self._state.get(key, (self.burst, now))
        tokens = min(self.burst, tokens + (now - last) * self.rate)
        ok = tokens >= 1.0
        self._state[key] = (tokens - 1.0 if ok else tokens, now)
        if len(self._state) > 1024:  # forget idle clients
            self._state = {k: v for k, v in self._state.items() if now - v[1] < 60}
        return ok


def _fmt(v: Any) -> str:
    return json.dumps(v) if isinstance(v, (str, bool)) or v is None else repr(v)


def validate_changes(table: dict[str, dict], changes: Any) -> tuple[dict[str, Any], dict[str, str]]:
    """Check ``changes`` against the parameter ``table``: ``(accepted, errors)``.

    A change is accepted only if the name is known, the value has the declared type (a JSON
    number that is not a boolean for ``float``; an integer for ``int``; ``true``/``false`` for
    ``bool``), is finite and lies within ``[min, max]`` (``(min, max]`` with ``min_exclusive``).
    Nothing is clamped. The caller applies ``accepted`` only when ``errors`` is empty
    (all-or-nothing).
    """
    if not isinstance(changes, dict):
        return {}, {"": "the body must be a JSON object {NAME: value, ...}"}
    ok: dict[str, Any] = {}
    errors: dict[str, str] = {}
    for name, value in changes.items():
        spec = table.get(name)
        if spec is None:
            errors[name] = f"unknown parameter {name!r}"
            continue
        ty = spec.get("type", "float")
        lo, hi = spec.get("min"), spec.get("max")
        if ty == "bool":
            if not isinstance(value, bool):
                errors[name] = f"{name}: expects true or false, got {_fmt(value)}"
            else:
                ok[name] = value
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            kind = "an integer" if ty == "int" else "a number"
            errors[name] = f"{name}: expects {kind}, got {_fmt(value)}"
            continue
        if ty == "int" and not isinstance(value, int):
            errors[name] = f"{name}: expects an integer, got {_fmt(value)}"
            continue
        try:
            x = float(value)
        except OverflowError:
            x = math.inf
        if not math.isfinite(x):
            shown = _fmt(value) if isinstance(value, float) else "a huge integer"
            errors[name] = f"{name}: must be finite, got {shown}"
            continue
        if lo is not None and x < lo:
            errors[name] = f"{name}: {_fmt(value)} is below the minimum {_fmt(lo)}"
        elif lo is not None and x == lo and spec.get("min_exclusive"):
            errors[name] = f"{name}: {_fmt(value)} is not above the minimum {_fmt(lo)}"
        elif hi is not None and x > hi:
            errors[name] = f"{name}: {_fmt(value)} is above the maximum {_fmt(hi)}"
        else:
            ok[name] = int(value) if ty == "int" else x
    return ok, errors


def strict_json(body: bytes) -> Any:
    """Parse JSON; duplicate keys are an error; NaN/Infinity literals parse (rejected later)."""
    def pairs(items: list[tuple[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in items:
            if k in out:
                raise ValueError(f"duplicate key {k!r}")
            out[k] = v
        return out
    return json.loads(body.decode("utf-8"), object_pairs_hook=pairs)




class ConnectionCap:
    """The protocol factory the server listens with: aiohttp's own (``server``), each
    connection counted from its accept to its end; beyond ``cap`` open connections a new one
    is closed at once (the cap bounds the sockets a flood of idle or half-open connections can
    hold; the idle time recycles them)."""

    def __init__(self, server: Any, cap: int) -> None:
        self.server, self.cap = server, int(cap)
        self.open = 0
        self.refused = 0

    def __call__(self) -> Any:
        if self.open >= self.cap:
            self.refused += 1
            return _Refused()
        self.open += 1
        return _Counted(self, self.server())


class _Counted:
    """aiohttp's protocol of one connection, counted by its :class:`ConnectionCap`."""

    def __init__(self, cap: ConnectionCap, proto: Any) -> None:
        self._cap, self._proto, self._done = cap, proto, False

    def connection_made(self, transport: Any) -> None:
        self._proto.connection_made(transport)

    def connection_lost(self, exc: BaseException | None) -> None:
        if not self._done:
            self._done = True
            self._cap.open -= 1
        self._proto.connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        self._proto.data_received(data)

    def eof_received(self) -> Any:
        return self._proto.eof_received()

    def pause_writing(self) -> None:
        self._proto.pause_writing()

    def resume_writing(self) -> None:
        self._proto.resume_writing()


class _Refused:
    """A connection over the cap: closed as soon as it is made."""

    def connection_made(self, transport: Any) -> None:
        transport.abort()

    def connection_lost(self, exc: BaseException | None) -> None:
        pass

    def data_received(self, data: bytes) -> None:  # pragma: no cover
        pass

    def eof_received(self) -> bool:  # pragma: no cover
        return False

    def pause_writing(self) -> None:  # pragma: no cover
        pass

    def resume_writing(self) -> None:  # pragma: no cover
        pass
