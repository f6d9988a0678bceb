"""Who may control the drone from the console: one controlling client at a time (pure, time passed in).

Rules (``docs/console.md``):

* The first client to send a control request takes control; while it holds it every other client is
  read-only, and a control request from one of them is refused with the holder's name (HTTP 409).
* The holder keeps control until it releases it, its WebSocket disconnects, or, for a client with no
  WebSocket (a script on the HTTP API), it sends nothing for ``idle_release_s``.
* ``emergency`` is accepted from any client that passed the token check: cutting the motors must
  never wait for a hand-over.
"""

from __future__ import annotations

import dataclasses


class ControlDenied(Exception):
    """Another client holds control (HTTP 409)."""

    def __init__(self, holder: str) -> None:
        super().__init__(f"control is held by {holder}; this console is read-only until it is released")
        self.holder = holder


@dataclasses.dataclass
class _Holder:
    client: str
    last_s: float


class ControlArbiter:
    """Hand-over rules for the console's controlling client."""

    def __init__(self, idle_release_s: float = 10.0) -> None:
        if not idle_release_s > 0.0:
            raise ValueError(f"idle_release_s: must be > 0, got {idle_release_s!r}")
        self.idle_release_s = idle_release_s
        self._holder: _Holder | None = None
        self._connected: dict[str, int] = {}

    def holder(self, now: float) -> str | None:
        self._expire(now)
        return self._holder.client if self._holder is not None else None

    def connect(self, client: str) -> None:
        self._connected[client] = self._connected.get(client, 0) + 1

    def disconnect(self, client: str) -> bool:
        """A WebSocket closed; returns True when that client held control (it is released)."""
        count = self._connected.get(client, 0) - 1
        if count > 0:
            self._connected[client] = count
            return False
        self._connected.pop(client, None)
        if self._holder is not None and self._holder.client == client:
            self._holder = None
            return True
        return False

    def authorize(self, client: str, action: str, now: float) -> None:
        """Allow ``client`` to do ``action`` now (taking control when nobody holds it) or raise."""
        if action == "emergency":
            return
        self.take(client, now)

    def take(self, client: str, now: float) -> None:
        self._expire(now)
        holder = self._holder
        if holder is not None and holder.client != client:
            raise ControlDenied(holder.client)
        self._holder = _Holder(client, now)

    def release(self, client: str) -> bool:
        if self._holder is not None and self._holder.client == client:
            self._holder = None
            return True
        return False

    def _expire(self, now: float) -> None:
        holder = self._holder
        if holder is None or holder.client in self._connected:
            return
        if now - holder.last_s > self.idle_release_s:
            self._holder = None
