"""Real-time socket front end of the emulator: UDP 5554/5556, TCP 5559.

The emulator (:class:`sim_backend.emulator.Emulator`) does all the work; this only moves bytes
between sockets and it, reading the clock. One thread, one ``selectors`` loop, woken by incoming
data or by the emulator's next deadline (``get_timer``). Nothing happens in the constructor:
:meth:`EmulatorServer.open` binds the sockets (also done by ``with`` and by the serve methods).

Navdata is sent **from the navdata socket** (port 5554 + offset) to whoever triggered it, since
pyardrone drops navdata from any other source. Loopback by default; several drones can run side by
side with ``port_offset`` (each port + offset) or explicit ports (0 = any free port, for tests).
"""

from __future__ import annotations

import contextlib
import math
import selectors
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from ardrone_proto.constants import AT_PORT, CONTROL_PORT, NAVDATA_PORT
from sim_backend.emulator import Emulator

Clock = Callable[[], float]

_MAX_UDP = 65535
_IDLE_WAKE_S = 0.05  # how often a serve loop with nothing due checks its stop condition


@dataclass(frozen=True)
class ServerPorts:
    """The ports actually bound (useful when 0 asked for any free port)."""

    navdata: int
    at: int
    control: int
    mocap_command: int | None
    mocap_data: int | None


class EmulatorServer:
    """Serve one :class:`Emulator` on sockets in real time."""

    def __init__(
        self,
        emulator: Emulator,
        bind: str = "127.0.0.1",
        port_offset: int = 0,
        *,
        navdata_port: int | None = None,
        at_port: int | None = None,
        control_port: int | None = None,
        mocap_command_port: int | None = None,
        mocap_data_port: int | None = None,
        clock: Clock = time.monotonic,
        record_navdata_times: bool = False,
    ) -> None:
        if not 0 <= port_offset < 60000:
            raise ValueError(f"port_offset: expected 0..59999, got {port_offset}")
        self.emulator = emulator
        self.bind = bind
        self._want = {
            "navdata": NAVDATA_PORT + port_offset if navdata_port is None else navdata_port,
            "at": AT_PORT + port_offset if at_port is None else at_port,
            "control": CONTROL_PORT + port_offset if control_port is None else control_port,
        }
        motive = emulator.motive
        self._mocap_ports: tuple[int, int] | None = None
        if motive is not None:
            self._mocap_ports = (
                motive.config.command_port + port_offset
                if mocap_command_port is None
                else mocap_command_port,
                motive.config.data_port + port_offset if mocap_data_port is None else mocap_data_port,
            )
        self.clock = clock
        self._sel: selectors.BaseSelector | None = None
        self._nav_sock: socket.socket | None = None
        self._at_sock: socket.socket | None = None
        self._ctl_listen: socket.socket | None = None
        self._mocap_cmd: socket.socket | None = None
        self._mocap_data: socket.socket | None = None
        self._ctl_clients: list[socket.socket] = []
        self._ports: ServerPorts | None = None
        self.record_navdata_times = record_navdata_times
        self.navdata_send_times: list[float] = []
        self.sent_navdata = 0
        self.received = 0
        self.send_errors = 0

    # --- lifecycle ------------------------------------------------------------------------

    def open(self) -> ServerPorts:
        if self._ports is not None:
            return self._ports
        sel = selectors.DefaultSelector()
        try:
            self._nav_sock = self._udp(self._want["navdata"])
            self._at_sock = self._udp(self._want["at"])
            self._ctl_listen = self._tcp(self._want["control"])
            if self._mocap_ports is not None:
                self._mocap_cmd = self._udp(self._mocap_ports[0])
                self._mocap_data = self._udp(self._mocap_ports[1])
        except OSError:
            self._close_sockets()
            raise
        sel.register(self._nav_sock, selectors.EVENT_READ, "navdata")
        sel.register(self._at_sock, selectors.EVENT_READ, "at")
        sel.register(self._ctl_listen, selectors.EVENT_READ, "control-listen")
        if self._mocap_cmd is not None and self._mocap_data is not None:
            sel.register(self._mocap_cmd, selectors.EVENT_READ, "mocap-command")
            sel.register(self._mocap_data, selectors.EVENT_READ, "mocap-data")
        self._sel = sel
        self._ports = ServerPorts(
            navdata=self._nav_sock.getsockname()[1],
            at=self._at_sock.getsockname()[1],
            control=self._ctl_listen.getsockname()[1],
            mocap_command=self._mocap_cmd.getsockname()[1] if self._mocap_cmd else None,
            mocap_data=self._mocap_data.getsockname()[1] if self._mocap_data else None,
        )
        self.emulator.start(self.clock())
        return self._ports

    @property
    def ports(self) -> ServerPorts:
        if self._ports is None:
            raise RuntimeError("the server is not open")
        return self._ports

    def close(self) -> None:
        if self._sel is not None:
            self._sel.close()
            self._sel = None
        self._close_sockets()
        self._ports = None

    def __enter__(self) -> EmulatorServer:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _udp(self, port: int) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((self.bind, port))
        s.setblocking(False)
        return s

    def _tcp(self, port: int) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((self.bind, port))
        s.listen(8)
        s.setblocking(False)
        return s

    def _close_sockets(self) -> None:
        for conn in self._ctl_clients:
            conn.close()
        self._ctl_clients.clear()
        for s in (self._nav_sock, self._at_sock, self._ctl_listen, self._mocap_cmd, self._mocap_data):
            if s is not None:
                s.close()
        self._nav_sock = self._at_sock = self._ctl_listen = self._mocap_cmd = self._mocap_data = None

    # --- loops ----------------------------------------------------------------------------

    def serve_forever(self, stop_event: threading.Event | None = None, deadline: float | None = None) -> None:
        """Serve until ``stop_event`` is set or the clock passes ``deadline`` (or forever)."""
        self.open()
        while True:
            if stop_event is not None and stop_event.is_set():
                return
            now = self.clock()
            if deadline is not None and now >= deadline:
                return
            limit = deadline if deadline is not None else math.inf
            self.poll(max(0.0, min(limit, now + _IDLE_WAKE_S) - now))

    def run_for(self, seconds: float) -> None:
        """Serve for ``seconds`` of real time."""
        self.open()
        self.serve_forever(deadline=self.clock() + seconds)

    def poll(self, max_wait_s: float = 0.0) -> None:
        """One loop iteration: wait for input or the next deadline (at most ``max_wait_s``)."""
        sel = self._sel
        if sel is None:
            self.open()
            sel = self._sel
            assert sel is not None
        wait = max(0.0, min(max_wait_s, self.emulator.get_timer() - self.clock()))
        for key, _ in sel.select(wait):
            self._on_ready(key.fileobj, key.data)  # type: ignore[arg-type]
        self._flush(self.clock())

    def _on_ready(self, sock: socket.socket, what: str) -> None:
        if what in ("navdata", "at"):
            port = NAVDATA_PORT if what == "navdata" else AT_PORT
            while True:
                try:
                    data, addr = sock.recvfrom(_MAX_UDP)
                except (BlockingIOError, InterruptedError):
                    return
                except OSError:
                    return  # e.g. ICMP port unreachable reported on a UDP socket
                self.received += 1
                self.emulator.receive(port, data, (addr[0], addr[1]), self.clock())
        elif what == "control-listen":
            conn = self._accept(sock)
            if conn is not None:
                self._ctl_clients.append(conn)
                assert self._sel is not None
                self._sel.register(conn, selectors.EVENT_READ, "control-client")
        elif what == "control-client":
            try:
                chunk = sock.recv(4096)  # clients may write to it; nothing is expected
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                chunk = b""
            if not chunk:
                self._drop(sock)
        elif what in ("mocap-command", "mocap-data"):
            while True:
                try:
                    data, addr = sock.recvfrom(_MAX_UDP)
                except OSError:
                    return  # drained (BlockingIOError) or an ICMP error
                motive = self.emulator.motive
                if what == "mocap-command" and motive is not None:
                    self.emulator.receive(motive.config.command_port, data, (addr[0], addr[1]), self.clock())

    @staticmethod
    def _accept(listener: socket.socket) -> socket.socket | None:
        try:
            conn, _ = listener.accept()
        except (BlockingIOError, InterruptedError):
            return None
        conn.setblocking(True)
        conn.settimeout(1.0)  # a stuck client must not stall the loop for long
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return conn

    def _drop(self, sock: socket.socket) -> None:
        if self._sel is not None:
            with contextlib.suppress(KeyError, ValueError):
                self._sel.unregister(sock)
        if sock in self._ctl_clients:
            self._ctl_clients.remove(sock)
        sock.close()

    def _flush(self, now: float) -> None:
        emu = self.emulator
        motive = emu.motive
        own_data = self._mocap_data.getsockname() if self._mocap_data is not None else None
        for out in emu.datagrams_to_send(now):
            if out.src_port == NAVDATA_PORT:
                sock = self._nav_sock
            elif motive is not None and out.src_port == motive.config.command_port:
                sock = self._mocap_cmd
            else:
                sock = self._mocap_data
            if sock is None or out.dest == own_data:
                continue
            try:
                sock.sendto(out.data, out.dest)
            except OSError:
                self.send_errors += 1
                continue
            if out.src_port == NAVDATA_PORT:
                self.sent_navdata += 1
                if self.record_navdata_times:
                    self.navdata_send_times.append(self.clock())
        control = emu.take_control_output()
        for blob in control:
            for conn in list(self._ctl_clients):
                try:
                    conn.sendall(blob)
                except OSError:
                    self._drop(conn)
