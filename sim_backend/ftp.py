"""A minimal BusyBox-like FTP service (TCP 5551, optionally 21), sans-I/O.

The AR.Drone's BusyBox ftpd on port 5551 serves the update directory, where the SDK, cvdrone and
afParrotSdk2 read ``version.txt`` (``2.4.8\\n``) to learn the firmware version
(``shared/reference/ardrone-protocol.md`` sections 1 and 10 item 7). Anonymous: ``USER`` is
answered with 230 at once (afParrotSdk2 even skips it). The dialogue this implements:
``220`` greeting; ``USER``/``PASS`` -> 230; ``PWD`` -> ``257 "/"``; ``TYPE`` -> 200; ``SIZE f`` ->
``213 n``; ``PASV`` -> ``227 PASV ok (h1,h2,h3,h4,p1,p2)`` (cvdrone parses that exact text);
``RETR f`` -> 150, the bytes on the passive connection, 226; ``QUIT`` -> 221; anything else 502.

:class:`FtpSession` turns control-connection bytes into :class:`FtpAction` values; the socket
owner (``sim_backend.server``) carries them out: write a reply, open a passive listener (and tell
the session its address with :meth:`FtpSession.passive_opened`), send a file on the accepted data
connection, close. Nothing here touches a socket.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

__all__ = [
    "DEFAULT_FILES",
    "FIRMWARE_VERSION",
    "Close",
    "FtpAction",
    "FtpSession",
    "OpenPassive",
    "Reply",
    "Transfer",
    "pasv_reply",
]

FIRMWARE_VERSION = "2.4.8"
DEFAULT_FILES: Mapping[str, bytes] = {"version.txt": (FIRMWARE_VERSION + "\n").encode()}
_MAX_LINE = 1024  # longer control lines are refused (a client never sends one)
MAX_PENDING_BYTES = 64 * 1024  # unprocessed control input held at most (commands after a RETR)


@dataclass(frozen=True)
class Reply:
    """Write ``data`` (one or more CRLF-terminated reply lines) on the control connection."""

    data: bytes


@dataclass(frozen=True)
class OpenPassive:
    """Open a passive data listener; then call :meth:`FtpSession.passive_opened` with its address."""


@dataclass(frozen=True)
class Transfer:
    """Send ``data`` on the passive data connection and close it; then call
    :meth:`FtpSession.transfer_complete` (which gives the 226 and the replies held meanwhile)."""

    data: bytes


@dataclass(frozen=True)
class Close:
    """Close the control connection (and any data listener) after the replies before it."""


FtpAction = Reply | OpenPassive | Transfer | Close


def _line(code: int, text: str) -> bytes:
    return f"{code} {text}\r\n".encode()


def pasv_reply(host: str, port: int) -> bytes:
    """``227 PASV ok (h1,h2,h3,h4,p1,p2)`` for an IPv4 ``host`` and ``port``."""
    octets = host.split(".")
    if len(octets) != 4 or not all(o.isdigit() and 0 <= int(o) <= 255 for o in octets):
        raise ValueError(f"host: PASV needs an IPv4 address, got {host!r}")
    if not 0 < port <= 0xFFFF:
        raise ValueError(f"port: expected 1..65535, got {port}")
    numbers = ",".join([*(str(int(o)) for o in octets), str(port >> 8), str(port & 0xFF)])
    return _line(227, f"PASV ok ({numbers})")


@dataclass
class FtpSession:
    """One control connection's state: the files served and whether a passive listener is open."""

    files: Mapping[str, bytes] = field(default_factory=lambda: dict(DEFAULT_FILES))
    commands: int = 0
    unknown: int = 0
    closed: bool = False
    _buffer: bytearray = field(default_factory=bytearray, init=False, repr=False)
    _passive: bool = field(default=False, init=False, repr=False)
    _transferring: bool = field(default=False, init=False, repr=False)

    def greeting(self) -> list[FtpAction]:
        return [Reply(_line(220, "Operation successful"))]

    def receive(self, data: bytes) -> list[FtpAction]:
        """Bytes from the client's control connection; the actions they call for, in order."""
        if self.closed:
            return []
        self._buffer += data
        if len(self._buffer) > MAX_PENDING_BYTES:
            # Commands piled up (during a RETR that never gets a data connection, or a flood):
            # the session ends rather than buffering without limit (issue 18).
            self._buffer.clear()
            self.closed = True
            return [Reply(_line(421, "Too much pending input, closing")), Close()]
        return self._process()

    def _process(self) -> list[FtpAction]:
        out: list[FtpAction] = []
        # Commands after a RETR wait for its end: a pipelined QUIT must not close the passive
        # listener (resetting a data connection not accepted yet) nor answer before the 226.
        while not self.closed and not self._transferring:
            end = self._buffer.find(b"\n")
            if end < 0:
                if len(self._buffer) > _MAX_LINE:
                    self._buffer.clear()
                    out.append(Reply(_line(500, "Line too long")))
                break
            raw = bytes(self._buffer[:end]).rstrip(b"\r")
            del self._buffer[: end + 1]
            out.extend(self._command(raw.decode("latin-1")))
        return out

    def transfer_complete(self) -> list[FtpAction]:
        """The data of the last :class:`Transfer` has gone and its connection is closed."""
        if not self._transferring:
            raise RuntimeError("transfer_complete() without a Transfer in progress")
        self._transferring = False
        return [Reply(_line(226, "Operation successful")), *self._process()]

    @property
    def transferring(self) -> bool:
        return self._transferring

    def passive_opened(self, host: str, port: int) -> list[FtpAction]:
        """The listener asked for by :class:`OpenPassive` is bound at ``(host, port)``."""
        self._passive = True
        return [Reply(pasv_reply(host, port))]

    def _path(self, arg: str) -> str:
        return arg.strip().lstrip("/")

    def _command(self, line: str) -> list[FtpAction]:
        verb, _sep, arg = line.strip().partition(" ")
        verb = verb.upper()
        self.commands += 1
        if verb in ("USER", "PASS"):
            return [Reply(_line(230, "Operation successful"))]
        if verb == "PWD":
            return [Reply(_line(257, '"/"'))]
        if verb == "TYPE":
            return [Reply(_line(200, "Operation successful"))]
        if verb == "NOOP":
            return [Reply(_line(200, "Operation successful"))]
        if verb == "SIZE":
            data = self.files.get(self._path(arg))
            if data is None:
                return [Reply(_line(550, "No such file"))]
            return [Reply(_line(213, str(len(data))))]
        if verb == "PASV":
            return [OpenPassive()]
        if verb == "RETR":
            name = self._path(arg)
            data = self.files.get(name)
            if data is None:
                return [Reply(_line(550, "No such file"))]
            if not self._passive:
                return [Reply(_line(425, "Use PASV first"))]
            self._passive = False  # one transfer per PASV, as BusyBox
            self._transferring = True
            opening = _line(150, f"Opening BINARY connection for {name} ({len(data)} bytes)")
            return [Reply(opening), Transfer(data)]
        if verb == "QUIT":
            self.closed = True
            return [Reply(_line(221, "Goodbye")), Close()]
        self.unknown += 1
        return [Reply(_line(502, "Command not implemented"))]
