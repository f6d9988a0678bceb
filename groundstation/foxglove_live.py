"""A live Foxglove WebSocket stream of a flight (``fly --foxglove``, ``emulate --foxglove``).

:class:`FoxgloveLive` is a record sink that serves the flight log's channels (the project's JSON
channels and the Foxglove well-known ones, :class:`groundstation.flightlog.RecordChannels`) on a
``foxglove-sdk`` WebSocket server (protocol ``foxglove.websocket.v1``), bound to 127.0.0.1 unless
told otherwise. Open it in Foxglove with "Open connection" -> ``ws://127.0.0.1:8765``.

The runner never calls it directly: :func:`live_sink` wraps it in a
:class:`groundstation.observers.QueuedSink`, so the encoding happens on the sink's thread and a slow
or absent viewer never delays the control tick (the SDK drops the oldest messages per client when a
client falls behind).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from groundstation.errors import UserError
from groundstation.flightlog import RecordChannels
from groundstation.observers import QueuedSink

if TYPE_CHECKING:
    from groundstation.mission import Mission

DEFAULT_PORT = 8765
# foxglove-sdk 0.30 negotiates the ws-protocol under its new name; clients offer both.
SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")


class FoxgloveLive:
    """A Foxglove WebSocket server on ``host:port`` (port 0: a free one, see :attr:`port`)."""

    def __init__(
        self,
        *,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        mission: Mission | None = None,
        start_unix_ns: int | None = None,
        name: str = "ardrone-groundstation",
    ) -> None:
        if not 0 <= port <= 65535:
            raise UserError(f"--foxglove-port: got {port}, expected 0..65535")
        import foxglove as fg

        self._context = fg.Context()
        try:
            self._server = fg.start_server(name=name, host=host, port=port, context=self._context)
        except Exception as exc:  # the SDK's own error type: the port is taken, or the address is bad
            raise UserError(f"--foxglove-port: cannot serve on {host}:{port} ({exc})") from None
        self.host = host
        self.port = int(self._server.port)
        self.channels = RecordChannels(
            self._context, time.time_ns() if start_unix_ns is None else start_unix_ns, mission=mission
        )
        self._scene_sent = False
        self.closed = False

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def log(self, channel: str, now: float, payload: Mapping[str, Any]) -> None:
        if self.closed:
            return
        mapper = self.channels.mapper
        if not self._scene_sent and mapper is not None:
            self._scene_sent = True
            mapper.write_mission_scene(self.channels.start_unix_ns)
        self.channels.log(channel, now, payload)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._server.stop()


def live_sink(live: FoxgloveLive, *, maxlen: int = 4096) -> QueuedSink:
    """``live`` behind a bounded drop-oldest queue on its own thread (never blocks the tick)."""
    return QueuedSink(live, maxlen=maxlen, name="foxglove-live")


class EmulatorStream:
    """``emulate --foxglove``: the emulated drone's true state, sampled at ``rate_hz`` on a thread of
    its own and streamed as ``/truth`` (and the Foxglove transform and pose derived from it).

    The emulator's loop is not touched: the thread only reads the model's state (a read of a few
    floats under the GIL) and hands the record to the live sink's queue.
    """

    def __init__(self, truth: Any, live: FoxgloveLive, *, rate_hz: float = 30.0) -> None:
        import threading

        from groundstation.flightlog import truth_record

        self._truth = truth
        self._record = truth_record
        self._live = live
        self._sink = live_sink(live)
        self._period = 1.0 / rate_hz
        self._stop = threading.Event()
        self._origin = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="foxglove-emulator", daemon=True)

    def start(self) -> None:
        self._sink.log(
            "/events",
            0.0,
            {"time_s": 0.0, "source": "emulator", "kind": "start", "detail": "emulated AR.Drone 2.0 serving"},
        )
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self._period):
            self._sink.log("/truth", time.monotonic() - self._origin, self._record(self._truth()))

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5.0)
        self._sink.close()
