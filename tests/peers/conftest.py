"""Shared fixtures of the peer tests: an emulator served on free loopback ports in a thread."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from sim_backend.emulator import Emulator
from sim_backend.server import EmulatorServer

ServeFn = Callable[..., EmulatorServer]


@pytest.fixture
def serve_emulator() -> Iterator[ServeFn]:
    """``serve_emulator(emulator, **server_kwargs)`` opens it on port 0 everywhere and serves it until
    the test ends (stopped, joined and closed even when the test fails)."""
    running: list[tuple[EmulatorServer, threading.Event, threading.Thread]] = []

    def serve(emulator: Emulator, **kwargs: Any) -> EmulatorServer:
        ports = {"navdata_port": 0, "at_port": 0, "control_port": 0}
        srv = EmulatorServer(emulator, **{**ports, **kwargs})
        srv.open()
        stop = threading.Event()
        thread = threading.Thread(target=srv.serve_forever, kwargs={"stop_event": stop}, daemon=True)
        thread.start()
        running.append((srv, stop, thread))
        return srv

    yield serve
    for srv, stop, thread in running:
        stop.set()
        thread.join(timeout=5)
        srv.close()
