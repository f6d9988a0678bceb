"""Errors of the wire-format package.

Every error subclasses a builtin (``ValueError``) so callers that only know the standard library
can still catch them; one base class per package (see docs/architecture).
"""

from __future__ import annotations


class ProtocolError(ValueError):
    """Base class of every error raised by :mod:`ardrone_proto`."""


class AtDecodeError(ProtocolError):
    """An AT command text that cannot be read; ``text`` holds the offending command."""

    def __init__(self, message: str, text: str = "") -> None:
        # Bounded: a 64 kB datagram must not be copied into every error (and every log line).
        shown = repr(text[:120]) + ("..." if len(text) > 120 else "")
        super().__init__(f"{message}: {shown}" if text else message)
        self.text = text


class AtEncodeError(ProtocolError):
    """A command that cannot be put on the wire (for example a datagram over 1024 bytes)."""


class NavdataError(ProtocolError):
    """A navdata datagram that cannot be decoded (bad magic, truncated option, bad checksum...)."""


class ChecksumError(NavdataError):
    """The navdata checksum option does not match the sum of the bytes before it."""


class ConfigTextError(ProtocolError):
    """A configuration dump (TCP 5559) or config value that cannot be read."""


class PaveError(ProtocolError):
    """A PaVE video header that cannot be read (bad signature, bad sizes)."""


class NatNetError(ProtocolError):
    """A NatNet datagram that cannot be decoded."""


class LinkError(ProtocolError):
    """Misuse of the sans-I/O drone link state machine."""
