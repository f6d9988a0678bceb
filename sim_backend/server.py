"""Real-time socket front end of the emulator: UDP 5554/5556, TCP 5559, video TCP 5555, FTP 5551.

The emulator (:class:`sim_backend.emulator.Emulator`) does all the work; this only moves bytes
between sockets and it, reading the clock. One thread, one ``selectors`` loop, woken by incoming
data or by the emulator's next deadline (``get_timer``). Nothing happens in the constructor:
:meth:`EmulatorServer.open` binds the sockets (also done by ``with`` and by the serve methods).

Navdata is sent **from the navdata socket** (port 5554 + offset) to whoever triggered it, since
pyardrone drops navdata from any other source. Loopback by default; several drones can run side by
side with ``port_offset`` (each port + offset) or explicit ports (0 = any free port, for tests).

The fake Motive (``emulator.motive``) answers on its command socket; frames leave from its data
socket, to each unicast client and/or, when its delivery is multicast or both (Motive's default),
to ``group:DataPort``. That data socket then sends multicast on the loopback interface only
(IP_MULTICAST_IF 127.0.0.1, TTL 0, loop on), as :class:`sim_backend.motive.MotiveServer` does, and
the fake Motive is told the bound data port, so SERVERINFO and the group destination carry it.

Video (:mod:`sim_backend.video`) and FTP (:mod:`sim_backend.ftp`) are served on 5555 and 5551
(+ offset) by a server on the standard ports; a server whose navdata port is given explicitly
(tests, the ``sim`` backend) serves them only when their ports are given too (or ``video=True`` /
``ftp=True``), so that existing callers on free ports never collide on 5555/5551. Every video
connection gets its own :class:`~sim_backend.video.VideoSession` starting with an IDR frame, frames
are written non-blocking from a per-client queue of at most ``video_backlog_frames`` whole frames
(a frame that does not fit is dropped whole and the next frame is an IDR). FTP control and data
connections are non-blocking too; replies after a RETR wait until its data has gone.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import logging
import math
import selectors
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from ardrone_proto.constants import AT_PORT, CONTROL_PORT, FTP_PORT, NAVDATA_PORT, VIDEO_PORT
from sim_backend.emulator import Emulator
from sim_backend.ftp import Close, FtpAction, FtpSession, OpenPassive, Reply, Transfer
from sim_backend.pacing import Sleep, default_spin_s, finish_wait, select_timeout
from sim_backend.video import VideoConfig, VideoSession, make_video_source

Clock = Callable[[], float]

_MAX_UDP = 65535
_IDLE_WAKE_S = 0.05  # how often a serve loop with nothing due checks its stop condition
_MULTICAST_INTERFACE = "127.0.0.1"  # multicast never leaves the host
MAX_PORT_OFFSET = 65535 - CONTROL_PORT  # 5559, the highest standard port an offset is added to

# Hostile or slow clients (issue 18): nothing a client does may stall the loop or grow without limit.
MAX_CLIENTS_PER_LISTENER = 16  # connections past this are accepted and closed at once
CONTROL_OUT_MAX_BYTES = 256 * 1024  # TCP 5559 bytes queued per client (a dump is ~10 kB)
FTP_OUT_MAX_BYTES = 256 * 1024  # FTP replies queued per control connection
_ACCEPT_BACKOFF_S = 0.2  # a listener that hit EMFILE sleeps this long before accepting again
_FD_EXHAUSTED = frozenset({errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM})

logger = logging.getLogger(__name__)


def _multicast_on_loopback(sock: socket.socket) -> None:
    """Send ``sock``'s multicast on loopback only and loop it back to local members."""
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(_MULTICAST_INTERFACE))
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)


class PortInUseError(OSError):
    """A port the emulator needs is held by another process: it refuses to start rather than share it."""

    def __init__(self, name: str, port: int, bind: str) -> None:
        super().__init__(errno.EADDRINUSE, f"{name} port {port} on {bind} is already in use")
        self.name = name
        self.port = port
        self.option = f"{name.replace(' ', '-')}-port"  # the emulate option that moves it

    def __str__(self) -> str:
        return str(self.strerror)


@dataclass(frozen=True)
class ServerPorts:
    """The ports actually bound (useful when 0 asked for any free port)."""

    navdata: int
    at: int
    control: int
    mocap_command: int | None
    mocap_data: int | None
    video: int | None = None
    ftp: int | None = None
    ftp_media: int | None = None  # the optional second FTP port (21 + offset on a drone)


@dataclass(eq=False)
class _VideoClient:
    sock: socket.socket
    session: VideoSession
    queue: deque[bytes] = field(default_factory=deque)  # whole frames not started yet
    current: memoryview | None = None  # the frame being written
    writing: bool = False  # registered for EVENT_WRITE
    frames_sent: int = 0


@dataclass(eq=False)
class _FtpClient:
    sock: socket.socket
    session: FtpSession
    out: bytearray = field(default_factory=bytearray)
    listener: socket.socket | None = None
    data_conn: socket.socket | None = None
    transfer: Transfer | None = None
    data_out: memoryview | None = None
    close_after: bool = False
    writing: bool = False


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
        video_port: int | None = None,
        ftp_port: int | None = None,
        ftp_media_port: int | None = None,
        video: bool | None = None,
        ftp: bool | None = None,
        video_config: VideoConfig | None = None,
        video_backlog_frames: int = 15,
        video_send_buffer_bytes: int | None = None,
        video_camera: bool | None = None,
        clock: Clock = time.monotonic,
        sleep: Sleep = time.sleep,
        spin_s: float | None = None,
        record_navdata_times: bool = False,
    ) -> None:
        if not 0 <= port_offset <= MAX_PORT_OFFSET:
            raise ValueError(f"port_offset: expected 0..{MAX_PORT_OFFSET}, got {port_offset}")
        if video_backlog_frames < 1:
            raise ValueError(f"video_backlog_frames: expected >= 1, got {video_backlog_frames}")
        standard = navdata_port is None  # standard ports (+ offset): video and FTP by default
        serve_video = (standard or video_port is not None) if video is None else video
        serve_ftp = (standard or ftp_port is not None) if ftp is None else ftp
        self._video_want = (
            (VIDEO_PORT + port_offset if video_port is None else video_port) if serve_video else None
        )
        self._ftp_want = (FTP_PORT + port_offset if ftp_port is None else ftp_port) if serve_ftp else None
        self._ftp_media_want = ftp_media_port if serve_ftp else None
        # The synthetic camera when PyAV is there (video_camera None), else the grey stream.
        self.video_source = (
            make_video_source(video_config, emulator, camera=video_camera) if serve_video else None
        )
        self.video_backlog_frames = video_backlog_frames
        self.video_send_buffer_bytes = video_send_buffer_bytes  # SO_SNDBUF of video connections
        self.emulator = emulator
        self.bind = bind
        self._want = {
            "navdata": NAVDATA_PORT + port_offset if navdata_port is None else navdata_port,
            "at": AT_PORT + port_offset if at_port is None else at_port,
            "control": CONTROL_PORT + port_offset if control_port is None else control_port,
        }
        motive = emulator.motive
        self._mocap_ports: tuple[int, int] | None = None
        self._multicast = motive is not None and motive.config.delivery != "unicast"
        if motive is not None:
            self._mocap_ports = (
                motive.config.command_port + port_offset
                if mocap_command_port is None
                else mocap_command_port,
                motive.config.data_port + port_offset if mocap_data_port is None else mocap_data_port,
            )
        if spin_s is not None and not 0.0 <= spin_s <= 0.002:
            raise ValueError(f"spin_s: expected 0..0.002 s, got {spin_s}")
        self.clock = clock
        self.sleep = sleep  # with clock: the loop's time, replaceable together in tests
        self.spin_s = spin_s  # None: the policy's default (pacing.default_spin_s: none today)
        self._spin = default_spin_s() if spin_s is None else spin_s
        self._sel: selectors.BaseSelector | None = None
        self._nav_sock: socket.socket | None = None
        self._at_sock: socket.socket | None = None
        self._ctl_listen: socket.socket | None = None
        self._mocap_cmd: socket.socket | None = None
        self._mocap_data: socket.socket | None = None
        self._ctl_clients: list[socket.socket] = []
        self._ctl_out: dict[socket.socket, bytearray] = {}  # bounded per-client send queues
        self._paused: dict[socket.socket, tuple[object, float]] = {}  # listeners after EMFILE
        self.connections_refused = 0  # over MAX_CLIENTS_PER_LISTENER
        self.clients_dropped_slow = 0  # a send queue over its bound
        self.accept_errors = 0  # EMFILE and the like
        self.receive_errors = 0  # datagrams the emulator raised on (a defect, logged)
        self._ports: ServerPorts | None = None
        self.record_navdata_times = record_navdata_times
        self.navdata_send_times: list[float] = []
        self.sent_navdata = 0
        self.received = 0
        self.send_errors = 0
        self._video_listen: socket.socket | None = None
        self._ftp_listeners: list[socket.socket] = []
        self._video_clients: dict[socket.socket, _VideoClient] = {}
        self._ftp_clients: dict[socket.socket, _FtpClient] = {}
        self.video_frames_dropped = 0
        self.video_connections = 0
        self.ftp_connections = 0

    # --- lifecycle ------------------------------------------------------------------------

    def open(self) -> ServerPorts:
        if self._ports is not None:
            return self._ports
        sel = selectors.DefaultSelector()
        try:
            self._nav_sock = self._udp(self._want["navdata"], "navdata")
            self._at_sock = self._udp(self._want["at"], "at")
            self._ctl_listen = self._tcp(self._want["control"], "control")
            if self._mocap_ports is not None:
                self._mocap_cmd = self._udp(self._mocap_ports[0], "mocap command")
                # Multicast: the NatNet clients of this host bind the data port too (SO_REUSEADDR on
                # both sides, as Motive and libNatNet do); unicast data needs no sharing.
                self._mocap_data = self._udp(self._mocap_ports[1], "mocap data", shared=self._multicast)
                if self._multicast:
                    _multicast_on_loopback(self._mocap_data)
            if self._video_want is not None:
                self._video_listen = self._tcp(self._video_want, "video")
            for port, name in ((self._ftp_want, "ftp"), (self._ftp_media_want, "ftp media")):
                if port is not None:
                    self._ftp_listeners.append(self._tcp(port, name))
        except OSError:
            self._close_sockets()
            raise
        sel.register(self._nav_sock, selectors.EVENT_READ, "navdata")
        sel.register(self._at_sock, selectors.EVENT_READ, "at")
        sel.register(self._ctl_listen, selectors.EVENT_READ, "control-listen")
        if self._mocap_cmd is not None and self._mocap_data is not None:
            sel.register(self._mocap_cmd, selectors.EVENT_READ, "mocap-command")
            sel.register(self._mocap_data, selectors.EVENT_READ, "mocap-data")
        if self._video_listen is not None:
            sel.register(self._video_listen, selectors.EVENT_READ, "video-listen")
        for listener in self._ftp_listeners:
            sel.register(listener, selectors.EVENT_READ, "ftp-listen")
        self._sel = sel
        motive = self.emulator.motive
        if self._multicast and motive is not None and self._mocap_data is not None:
            # The group destination and SERVERINFO's DataPort must be the port actually bound. The
            # emulator's other ports are logical (5554, 5556, the command port) and route datagrams
            # by number, so the data port must not take one of them.
            data_port = self._mocap_data.getsockname()[1]
            if data_port in (NAVDATA_PORT, AT_PORT, motive.config.command_port):
                self.close()
                raise ValueError(
                    f"mocap data port {data_port} clashes with the emulator's navdata, AT or "
                    "NatNet command port; choose another --mocap-data-port or --port-offset"
                )
            motive.config = dataclasses.replace(motive.config, data_port=data_port)
        ftp_ports = [s.getsockname()[1] for s in self._ftp_listeners]
        self._ports = ServerPorts(
            navdata=self._nav_sock.getsockname()[1],
            at=self._at_sock.getsockname()[1],
            control=self._ctl_listen.getsockname()[1],
            mocap_command=self._mocap_cmd.getsockname()[1] if self._mocap_cmd else None,
            mocap_data=self._mocap_data.getsockname()[1] if self._mocap_data else None,
            video=self._video_listen.getsockname()[1] if self._video_listen else None,
            ftp=ftp_ports[0] if self._ftp_want is not None else None,
            ftp_media=ftp_ports[-1] if self._ftp_media_want is not None else None,
        )
        now = self.clock()
        self.emulator.start(now)
        if self.video_source is not None:
            self.video_source.start(now)
        return self._ports

    @property
    def ports(self) -> ServerPorts:
        if self._ports is None:
            raise RuntimeError("the server is not open")
        return self._ports

    def close(self) -> None:
        if self.video_source is not None:
            self.video_source.close()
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

    def _bind(self, s: socket.socket, port: int, name: str, backlog: int | None = None) -> None:
        try:
            s.bind((self.bind, port))
            if backlog is not None:
                s.listen(backlog)  # TCP: a listener bound over SO_REUSEADDR can still collide here
        except OSError as exc:
            s.close()
            if exc.errno == errno.EADDRINUSE:
                raise PortInUseError(name, port, self.bind) from None
            raise

    def _udp(self, port: int, name: str, *, shared: bool = False) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if shared:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        # Otherwise no SO_REUSEADDR: a second emulator on the same unicast port would silently take
        # half of the first one's datagrams; the bind must fail instead.
        self._bind(s, port, name)
        s.setblocking(False)
        return s

    def _tcp(self, port: int, name: str) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        # TCP: SO_REUSEADDR only lets a restart bind over TIME_WAIT; two listeners still collide.
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._bind(s, port, name, backlog=8)
        s.setblocking(False)
        return s

    def _close_sockets(self) -> None:
        for conn in self._ctl_clients:
            conn.close()
        self._ctl_clients.clear()
        self._ctl_out.clear()
        self._paused.clear()
        for vc in self._video_clients.values():
            vc.sock.close()
        self._video_clients.clear()
        for fc in self._ftp_clients.values():
            for sock in (fc.sock, fc.listener, fc.data_conn):
                if sock is not None:
                    sock.close()
        self._ftp_clients.clear()
        for listener in self._ftp_listeners:
            listener.close()
        self._ftp_listeners.clear()
        for s in (
            self._nav_sock,
            self._at_sock,
            self._ctl_listen,
            self._mocap_cmd,
            self._mocap_data,
            self._video_listen,
        ):
            if s is not None:
                s.close()
        self._nav_sock = self._at_sock = self._ctl_listen = self._mocap_cmd = self._mocap_data = None
        self._video_listen = None

    # --- loops ----------------------------------------------------------------------------

    def serve_forever(self, stop_event: threading.Event | None = None, deadline: float | None = None) -> None:
        """Serve until ``stop_event`` is set or the clock passes ``deadline`` (or forever)."""
        self.open()
        self._spin = default_spin_s() if self.spin_s is None else self.spin_s  # this thread's policy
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
        timer = self.emulator.get_timer()
        if self.video_source is not None:
            timer = min(timer, self.video_source.get_timer())
        now = self.clock()
        for listener, (data, until) in list(self._paused.items()):
            if now >= until:
                del self._paused[listener]
                if listener.fileno() >= 0:
                    sel.register(listener, selectors.EVENT_READ, data)
            else:
                timer = min(timer, until)
        wait = max(0.0, min(max_wait_s, timer - now))
        deadline_set_wait = timer - now <= max_wait_s  # a deadline, not the idle cap, ends this wait
        # Absolute deadline (sim_backend.pacing): whole milliseconds on the selector (epoll rounds
        # up), stopping spin_s short of the deadline; then, if no input came, sleep + spin to it.
        ready = sel.select(select_timeout(wait, self._spin if deadline_set_wait else 0.0))
        for key, events in ready:
            self._on_ready(key.fileobj, key.data, events)  # type: ignore[arg-type]
        if not ready and deadline_set_wait:
            finish_wait(timer, self.clock, self.sleep, self._spin)
        self._flush(self.clock())

    def _on_ready(self, sock: socket.socket, what: object, events: int = selectors.EVENT_READ) -> None:
        if isinstance(what, tuple):
            kind, client = what
            if kind == "video-client":
                self._on_video_client(client, events)
            else:
                self._on_ftp(kind, client, events)
        elif what == "video-listen":
            self._accept_video(sock)
        elif what == "ftp-listen":
            self._accept_ftp(sock)
        elif what in ("navdata", "at"):
            port = NAVDATA_PORT if what == "navdata" else AT_PORT
            while True:
                try:
                    data, addr = sock.recvfrom(_MAX_UDP)
                except (BlockingIOError, InterruptedError):
                    return
                except OSError:
                    return  # e.g. ICMP port unreachable reported on a UDP socket
                self.received += 1
                self._receive(port, data, (addr[0], addr[1]))
        elif what == "control-listen":
            conn = self._accept_nonblocking(sock, "control-listen", len(self._ctl_clients))
            if conn is not None:
                self._ctl_clients.append(conn)
                self._ctl_out[conn] = bytearray()
                assert self._sel is not None
                self._sel.register(conn, selectors.EVENT_READ, "control-client")
        elif what == "control-client":
            if events & selectors.EVENT_READ:
                try:
                    chunk: bytes | None = sock.recv(4096)  # clients may write; nothing is expected
                except (BlockingIOError, InterruptedError):
                    chunk = None
                except OSError:
                    chunk = b""
                if chunk == b"":
                    self._drop(sock)
                    return
            if events & selectors.EVENT_WRITE:
                self._ctl_write(sock)
        elif what in ("mocap-command", "mocap-data"):
            while True:
                try:
                    data, addr = sock.recvfrom(_MAX_UDP)
                except OSError:
                    return  # drained (BlockingIOError) or an ICMP error
                motive = self.emulator.motive
                if what == "mocap-command" and motive is not None:
                    self._receive(motive.config.command_port, data, (addr[0], addr[1]))

    def _receive(self, port: int, data: bytes, addr: tuple[str, int]) -> None:
        """One datagram to the emulator; a defect it raises on costs that datagram, not the server."""
        try:
            self.emulator.receive(port, data, addr, self.clock())
        except Exception:
            self.receive_errors += 1
            if self.receive_errors <= 10:  # bounded: a flood of them must not flood the log
                logger.exception("emulator: datagram of %d bytes to port %d dropped", len(data), port)

    def _drop(self, sock: socket.socket) -> None:
        if self._sel is not None:
            with contextlib.suppress(KeyError, ValueError):
                self._sel.unregister(sock)
        if sock in self._ctl_clients:
            self._ctl_clients.remove(sock)
        self._ctl_out.pop(sock, None)
        sock.close()

    def _ctl_queue(self, conn: socket.socket, blob: bytes) -> None:
        out = self._ctl_out.get(conn)
        if out is None:
            return
        if len(out) + len(blob) > CONTROL_OUT_MAX_BYTES:
            # A client that does not read (slowloris) is dropped; the others and navdata go on.
            self.clients_dropped_slow += 1
            self._drop(conn)
            return
        out += blob
        self._ctl_write(conn)

    def _ctl_write(self, conn: socket.socket) -> None:
        out = self._ctl_out.get(conn)
        if out is None:
            return
        try:
            while out:
                del out[: conn.send(out)]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            self._drop(conn)
            return
        if self._sel is not None:
            mask = selectors.EVENT_READ | (selectors.EVENT_WRITE if out else 0)
            with contextlib.suppress(KeyError, ValueError):
                self._sel.modify(conn, mask, "control-client")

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
                self._ctl_queue(conn, blob)
        if self.video_source is not None:
            slots = self.video_source.due(now)  # the camera runs with or without viewers
            if slots:
                for vc in list(self._video_clients.values()):
                    for slot in slots:
                        if len(vc.queue) >= self.video_backlog_frames:
                            vc.session.drop(slot)  # whole frames only; the next one is an IDR
                            self.video_frames_dropped += 1
                        elif frame := vc.session.encode(slot):  # b"": waiting for an IDR
                            vc.queue.append(frame)
                    self._video_write(vc)

    # --- video (TCP 5555) -----------------------------------------------------------------

    def _accept_video(self, listener: socket.socket) -> None:
        conn = self._accept_nonblocking(listener, "video-listen", len(self._video_clients))
        if conn is None or self.video_source is None or self._sel is None:
            return
        if self.video_send_buffer_bytes is not None:
            conn.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.video_send_buffer_bytes)
        vc = _VideoClient(conn, self.video_source.session())
        self._video_clients[conn] = vc
        self.video_connections += 1
        self._sel.register(conn, selectors.EVENT_READ, ("video-client", vc))

    def _on_video_client(self, vc: _VideoClient, events: int) -> None:
        if events & selectors.EVENT_READ:
            try:
                chunk = vc.sock.recv(4096)  # e.g. the Windows SDK's "Init"; nothing is expected
            except (BlockingIOError, InterruptedError):
                chunk = None
            except OSError:
                chunk = b""
            if chunk == b"":
                self._close_video(vc)
                return
        if events & selectors.EVENT_WRITE:
            self._video_write(vc)

    def _video_write(self, vc: _VideoClient) -> None:
        while True:
            if vc.current is None:
                if not vc.queue:
                    break
                vc.current = memoryview(vc.queue.popleft())
            try:
                n = vc.sock.send(vc.current)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self._close_video(vc)
                return
            vc.current = vc.current[n:]
            if not vc.current:
                vc.current = None
                vc.frames_sent += 1
        pending = vc.current is not None or bool(vc.queue)
        if pending != vc.writing and self._sel is not None:
            vc.writing = pending
            mask = selectors.EVENT_READ | (selectors.EVENT_WRITE if pending else 0)
            self._sel.modify(vc.sock, mask, ("video-client", vc))

    def _close_video(self, vc: _VideoClient) -> None:
        self._video_clients.pop(vc.sock, None)
        self._unregister_close(vc.sock)

    @property
    def video_clients(self) -> int:
        return len(self._video_clients)

    # --- FTP (TCP 5551, 21) ---------------------------------------------------------------

    def _accept_ftp(self, listener: socket.socket) -> None:
        conn = self._accept_nonblocking(listener, "ftp-listen", len(self._ftp_clients))
        if conn is None or self._sel is None:
            return
        fc = _FtpClient(conn, FtpSession())
        self._ftp_clients[conn] = fc
        self.ftp_connections += 1
        self._sel.register(conn, selectors.EVENT_READ, ("ftp-control", fc))
        self._ftp_do(fc, fc.session.greeting())

    def _on_ftp(self, kind: str, fc: _FtpClient, events: int) -> None:
        if kind == "ftp-control":
            if events & selectors.EVENT_READ:
                try:
                    chunk: bytes | None = fc.sock.recv(4096)
                except (BlockingIOError, InterruptedError):
                    chunk = None
                except OSError:
                    chunk = b""
                if chunk == b"":
                    self._close_ftp(fc)
                    return
                if chunk:
                    self._ftp_do(fc, fc.session.receive(chunk))  # held by the session during a RETR
            if events & selectors.EVENT_WRITE and fc.sock.fileno() >= 0:
                self._ftp_write(fc)
        elif kind == "ftp-pasv" and fc.listener is not None:
            conn = self._accept_nonblocking(fc.listener, ("ftp-pasv", fc), 0)
            if conn is None:
                return
            self._unregister_close(fc.listener)  # one data connection per PASV
            fc.listener = None
            if fc.data_conn is not None:
                self._unregister_close(fc.data_conn)
            fc.data_conn = conn
            if self._sel is not None:
                self._sel.register(conn, selectors.EVENT_READ, ("ftp-data", fc))
            self._ftp_data_write(fc)
        elif kind == "ftp-data" and fc.data_conn is not None:
            if events & selectors.EVENT_READ and fc.data_out is None:
                try:
                    chunk = fc.data_conn.recv(4096)
                except (BlockingIOError, InterruptedError):
                    return
                except OSError:
                    chunk = b""
                if chunk == b"":
                    self._unregister_close(fc.data_conn)
                    fc.data_conn = None
                return
            self._ftp_data_write(fc)

    def _ftp_do(self, fc: _FtpClient, actions: list[FtpAction]) -> None:
        for action in actions:
            if isinstance(action, Reply):
                fc.out += action.data
            elif isinstance(action, OpenPassive):
                if fc.listener is not None:
                    self._unregister_close(fc.listener)
                host = fc.sock.getsockname()[0]  # our own address as the client reached it
                try:
                    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                except OSError:  # out of descriptors: refuse this PASV, keep serving
                    self.accept_errors += 1
                    fc.out += b"425 Can't open passive connection\r\n"
                    continue
                listener.bind((host, 0))
                listener.listen(1)
                listener.setblocking(False)
                fc.listener = listener
                if self._sel is not None:
                    self._sel.register(listener, selectors.EVENT_READ, ("ftp-pasv", fc))
                self._ftp_do(fc, fc.session.passive_opened(host, listener.getsockname()[1]))
            elif isinstance(action, Transfer):
                if fc.data_conn is None and fc.listener is None:
                    # The client closed its data connection before RETR: nothing can carry the file.
                    fc.out += b"425 Can't open data connection\r\n"
                    self._ftp_do(fc, fc.session.transfer_complete()[1:])  # the held commands, no 226
                    continue
                fc.transfer = action
                self._ftp_data_write(fc)
            elif isinstance(action, Close):
                fc.close_after = True
        self._ftp_write(fc)

    def _ftp_data_write(self, fc: _FtpClient) -> None:
        if fc.transfer is None or fc.data_conn is None:
            return  # waiting for RETR, or for the client to connect to the passive port
        if fc.data_out is None:
            fc.data_out = memoryview(fc.transfer.data)
        try:
            while fc.data_out:
                fc.data_out = fc.data_out[fc.data_conn.send(fc.data_out) :]
        except (BlockingIOError, InterruptedError):
            if self._sel is not None:
                self._sel.modify(fc.data_conn, selectors.EVENT_WRITE, ("ftp-data", fc))
            return
        except OSError:
            pass  # the client went away: the transfer still ends
        self._unregister_close(fc.data_conn)  # end of file = the data connection closes
        fc.data_conn = None
        fc.data_out = None
        fc.transfer = None
        self._ftp_do(fc, fc.session.transfer_complete())

    def _ftp_write(self, fc: _FtpClient) -> None:
        if fc.sock.fileno() < 0:
            return
        if len(fc.out) > FTP_OUT_MAX_BYTES:
            # Commands sent without reading the replies: drop the client, not the memory bound.
            self.clients_dropped_slow += 1
            self._close_ftp(fc)
            return
        try:
            while fc.out:
                del fc.out[: fc.sock.send(fc.out)]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            self._close_ftp(fc)
            return
        if not fc.out and fc.close_after:
            self._close_ftp(fc)
            return
        pending = bool(fc.out)
        if pending != fc.writing and self._sel is not None:
            fc.writing = pending
            mask = selectors.EVENT_READ | (selectors.EVENT_WRITE if pending else 0)
            self._sel.modify(fc.sock, mask, ("ftp-control", fc))

    def _close_ftp(self, fc: _FtpClient) -> None:
        self._ftp_clients.pop(fc.sock, None)
        for sock in (fc.listener, fc.data_conn, fc.sock):
            if sock is not None:
                self._unregister_close(sock)
        fc.listener = fc.data_conn = None

    # --- helpers --------------------------------------------------------------------------

    def _accept_nonblocking(
        self, listener: socket.socket, data: object, clients: int
    ) -> socket.socket | None:
        """Accept one connection, non-blocking; ``None`` when there is none, when ``clients`` is
        at the cap (the connection is closed at once), or when descriptors ran out (EMFILE): the
        listener then sleeps ``_ACCEPT_BACKOFF_S`` instead of waking the loop in a busy spin."""
        try:
            conn, _ = listener.accept()
        except (BlockingIOError, InterruptedError):
            return None
        except OSError as exc:
            self.accept_errors += 1
            if exc.errno in _FD_EXHAUSTED and self._sel is not None:
                with contextlib.suppress(KeyError, ValueError):
                    self._sel.unregister(listener)
                    self._paused[listener] = (data, self.clock() + _ACCEPT_BACKOFF_S)
            return None
        if clients >= MAX_CLIENTS_PER_LISTENER:
            self.connections_refused += 1
            conn.close()
            return None
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return conn

    def _unregister_close(self, sock: socket.socket) -> None:
        if self._sel is not None:
            with contextlib.suppress(KeyError, ValueError):
                self._sel.unregister(sock)
        sock.close()
