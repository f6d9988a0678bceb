"""AR.Drone 2.0 and NatNet wire formats: bytes in, typed values out; typed values in, bytes out.

This package performs no I/O (no sockets, threads, clocks or sleeps); a test enforces it.
"""

from ardrone_proto.errors import (
    AtDecodeError,
    AtEncodeError,
    ChecksumError,
    ConfigTextError,
    LinkError,
    NatNetError,
    NavdataError,
    PaveError,
    ProtocolError,
)

__all__ = [
    "AtDecodeError",
    "AtEncodeError",
    "ChecksumError",
    "ConfigTextError",
    "LinkError",
    "NatNetError",
    "NavdataError",
    "PaveError",
    "ProtocolError",
]
