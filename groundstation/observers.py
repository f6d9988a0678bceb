"""Observers of the flight: one stream of timestamped records, fanned out, never blocking the tick.

The runner publishes each record once (``sink.log(channel, now, payload)``); what watches the flight
(the MCAP flight log, the operator console, a live Foxglove stream, progress) is a
:class:`RecordSink`. :class:`RecordHub` fans one stream out to several sinks; :class:`QueuedSink`
moves a slow sink's work to its own thread behind a bounded queue that drops the oldest record and
counts the drops, so a stalled browser or disk never holds up the control loop
(``shared/design/architecture.md``, "Growing the flight runtime").
"""

from __future__ import annotations

import collections
import logging
import threading
from collections.abc import Iterable, Mapping
from typing import Any, Protocol

logger = logging.getLogger(__name__)


class RecordSink(Protocol):
    """Anything that takes the runner's records: ``log(channel, time_s, payload)``."""

    def log(self, channel: str, now: float, payload: Mapping[str, Any]) -> None: ...


class RecordHub:
    """Fan one record stream out to several sinks, in order; a failing sink is logged and dropped."""

    def __init__(self, sinks: Iterable[RecordSink] = ()) -> None:
        self.sinks: list[RecordSink] = list(sinks)
        self.failed: list[tuple[RecordSink, str]] = []

    def add(self, sink: RecordSink) -> None:
        self.sinks.append(sink)

    def log(self, channel: str, now: float, payload: Mapping[str, Any]) -> None:
        for sink in list(self.sinks):
            try:
                sink.log(channel, now, payload)
            except Exception as exc:  # an observer's bug must not stop the flight
                logger.exception("observer %r failed; detached", sink)
                self.sinks.remove(sink)
                self.failed.append((sink, repr(exc)))

    def close(self) -> None:
        for sink in self.sinks:
            close = getattr(sink, "close", None)
            if close is not None:
                close()


class QueuedSink:
    """Run ``target.log`` on a thread of its own; the caller only appends to a bounded deque.

    When the queue is full the oldest record is dropped and counted in :attr:`dropped`. The thread
    is a daemon and :meth:`close` drains what is queued, then joins it (bounded by ``timeout_s``).
    """

    def __init__(self, target: RecordSink, *, maxlen: int = 4096, name: str = "observer") -> None:
        self.target = target
        self.dropped = 0
        self.delivered = 0
        self._queue: collections.deque[tuple[str, float, Mapping[str, Any]]] = collections.deque()
        self._maxlen = maxlen
        self._cond = threading.Condition()
        self._closing = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def log(self, channel: str, now: float, payload: Mapping[str, Any]) -> None:
        with self._cond:
            if len(self._queue) >= self._maxlen:
                self._queue.popleft()
                self.dropped += 1
            self._queue.append((channel, now, payload))
            self._cond.notify()

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._queue and not self._closing:
                    self._cond.wait()
                if not self._queue and self._closing:
                    return
                channel, now, payload = self._queue.popleft()
            try:
                self.target.log(channel, now, payload)
                self.delivered += 1
            except Exception:
                logger.exception("queued observer %r failed on %s", self.target, channel)

    def close(self, timeout_s: float = 5.0) -> None:
        with self._cond:
            self._closing = True
            self._cond.notify()
        self._thread.join(timeout_s)
        close = getattr(self.target, "close", None)
        if close is not None:
            close()
