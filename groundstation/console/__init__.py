"""The live operator console: a web page (map, instruments, link health, events, controls) served
for the whole flight by :class:`~groundstation.console.server.ConsoleServer` on its own thread.

The console watches the flight as a :class:`~groundstation.observers.RecordSink` behind a
:class:`~groundstation.observers.QueuedSink` (never blocking the tick) and controls it only by
queueing :class:`~groundstation.operator.OperatorRequest` s that the tick drains. See docs/console.md.
"""

from __future__ import annotations

from typing import IO

from groundstation.console.model import ConsoleModel
from groundstation.console.server import ConsoleServer, VideoFeed, is_loopback
from groundstation.errors import UserError
from groundstation.mission import Mission
from groundstation.observers import QueuedSink, RecordHub, RecordSink
from groundstation.operator import OperatorControl

__all__ = [
    "ConsoleModel",
    "ConsoleServer",
    "LiveConsole",
    "VideoFeed",
    "is_loopback",
    "open_console",
]

class LiveConsole:
    """A started console server and the queued sink that feeds it."""

    def __init__(self, server: ConsoleServer) -> None:
        self.server = server
        self.sink = QueuedSink(server.model, maxlen=8192, name="console-sink")

    def attach(self, log: RecordSink | None) -> RecordHub:
        """The runner's ``log=``: the flight log (if any) and the console, fanned out."""
        hub = RecordHub([log] if log is not None else [])
        hub.add(self.sink)
        return hub

    def close(self, linger_s: float = 1.0) -> None:
        """Deliver what is queued, show the pages the flight's end for ``linger_s``, stop serving."""
        self.sink.close()
        self.server.close(linger_s)


def open_console(
    control: OperatorControl,
    mission: Mission,
    *,
    port: int,
    bind: str,
    out: IO[str] | None,
    manual_flight: bool = False,
) -> LiveConsole:
    """Start the console (bad port or address: :class:`UserError`) and print where it is."""
    if not 0 <= port <= 65535:
        raise UserError(f"--console-port: got {port}, expected 0 to 65535")
    server = ConsoleServer(control, mission, host=bind, port=port, manual_flight=manual_flight)
    server.start()
    if out is not None:
        print(f"operator console: {server.url}", file=out, flush=True)
        if server.token is not None:
            print(
                f"console token (required to control from {bind}): {server.token}",
                file=out,
                flush=True,
            )
    return LiveConsole(server)
