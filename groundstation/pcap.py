"""A small reader of packet captures: UDP datagrams out of classic pcap and pcapng files.

Enough to replay what a drone sent (``groundstation decode capture.pcapng``): classic pcap in
either byte order (micro- or nanosecond timestamps), pcapng section header / interface description
/ enhanced packet / simple packet blocks (other blocks skipped), link types Ethernet (with 802.1Q
tags), Linux cooked capture v1 and v2, BSD loopback and raw IPv4, then IPv4 + UDP. Non-IPv4,
non-UDP and non-first IP fragments are skipped. Formats from the pcap and pcapng specifications
(IETF draft-ietf-opsawg-pcap / draft-ietf-opsawg-pcapng).

Pure: bytes in, datagrams out; reading the file is the caller's business.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass

from groundstation.errors import UserError

__all__ = [
    "LINKTYPE_ETHERNET",
    "LINKTYPE_IPV4",
    "LINKTYPE_LINUX_SLL",
    "LINKTYPE_LINUX_SLL2",
    "LINKTYPE_NULL",
    "LINKTYPE_RAW",
    "PcapError",
    "UdpDatagram",
    "capture_format",
    "read_udp_datagrams",
]

LINKTYPE_NULL = 0
LINKTYPE_ETHERNET = 1
LINKTYPE_RAW = 101
LINKTYPE_LINUX_SLL = 113
LINKTYPE_IPV4 = 228
LINKTYPE_LINUX_SLL2 = 276

_PCAP_MAGIC_US = 0xA1B2C3D4
_PCAP_MAGIC_NS = 0xA1B23C4D
_PCAPNG_SHB = 0x0A0D0D0A
_PCAPNG_BOM = 0x1A2B3C4D
_PCAPNG_IDB = 0x00000001
_PCAPNG_SPB = 0x00000003
_PCAPNG_EPB = 0x00000006

_ETHERTYPE_IPV4 = 0x0800
_ETHERTYPE_VLAN = (0x8100, 0x88A8)
_IPPROTO_UDP = 17


class PcapError(UserError):
    """A capture that cannot be read (bad magic, truncated block, unsupported layout)."""


@dataclass(frozen=True)
class UdpDatagram:
    """One UDP datagram found in a capture.

    ``index`` is the 0-based number of its frame in the capture; ``truncated`` when the capture's
    snapshot length cut it short.
    """

    index: int
    timestamp_s: float
    src: tuple[str, int]
    dst: tuple[str, int]
    payload: bytes
    truncated: bool = False


def capture_format(data: bytes) -> str | None:
    """``"pcap"``, ``"pcapng"`` or None (not a capture) from the first bytes."""
    if len(data) < 4:
        return None
    le = struct.unpack_from("<I", data, 0)[0]
    be = struct.unpack_from(">I", data, 0)[0]
    if le in (_PCAP_MAGIC_US, _PCAP_MAGIC_NS) or be in (_PCAP_MAGIC_US, _PCAP_MAGIC_NS):
        return "pcap"
    if le == _PCAPNG_SHB:
        return "pcapng"
    return None


def read_udp_datagrams(data: bytes) -> Iterator[UdpDatagram]:
    """Every IPv4/UDP datagram of a pcap or pcapng capture, in capture order.

    Raises :class:`PcapError` when the bytes are not a capture or a block is malformed (after
    yielding the datagrams before it).
    """
    fmt = capture_format(data)
    if fmt == "pcap":
        frames = _pcap_frames(data)
    elif fmt == "pcapng":
        frames = _pcapng_frames(data)
    else:
        raise PcapError("not a pcap or pcapng capture (unknown magic number)")
    for index, (timestamp_s, linktype, frame, orig_len) in enumerate(frames):
        datagram = _udp_of_frame(index, timestamp_s, linktype, frame, orig_len)
        if datagram is not None:
            yield datagram


def _pcap_frames(data: bytes) -> Iterator[tuple[float, int, bytes, int]]:
    if len(data) < 24:
        raise PcapError("pcap global header truncated")
    magic_le = struct.unpack_from("<I", data, 0)[0]
    order = "<" if magic_le in (_PCAP_MAGIC_US, _PCAP_MAGIC_NS) else ">"
    magic = struct.unpack_from(order + "I", data, 0)[0]
    scale = 1e-9 if magic == _PCAP_MAGIC_NS else 1e-6
    linktype = struct.unpack_from(order + "I", data, 20)[0] & 0x0FFFFFFF  # upper bits: FCS info
    record = struct.Struct(order + "IIII")
    pos = 24
    while pos < len(data):
        if pos + 16 > len(data):
            raise PcapError(f"pcap record header truncated at offset {pos}")
        ts_sec, ts_frac, incl_len, orig_len = record.unpack_from(data, pos)
        start = pos + 16
        if start + incl_len > len(data):
            raise PcapError(f"pcap record at offset {pos} runs past the end of the file")
        yield ts_sec + ts_frac * scale, linktype, data[start : start + incl_len], orig_len
        pos = start + incl_len


def _pcapng_frames(data: bytes) -> Iterator[tuple[float, int, bytes, int]]:
    pos = 0
    order = "<"
    interfaces: list[tuple[int, float]] = []  # (linktype, seconds per timestamp unit)
    while pos < len(data):
        if pos + 12 > len(data):
            raise PcapError(f"pcapng block header truncated at offset {pos}")
        block_type_le = struct.unpack_from("<I", data, pos)[0]
        if block_type_le == _PCAPNG_SHB:
            bom = data[pos + 8 : pos + 12]
            if bom == struct.pack("<I", _PCAPNG_BOM):
                order = "<"
            elif bom == struct.pack(">I", _PCAPNG_BOM):
                order = ">"
            else:
                raise PcapError(f"pcapng section header at offset {pos} has a bad byte-order magic")
            interfaces = []  # interface ids are per section
        block_type, total = struct.unpack_from(order + "II", data, pos)
        if total < 12 or total % 4 or pos + total > len(data):
            raise PcapError(f"pcapng block at offset {pos} has an invalid length {total}")
        body = data[pos + 8 : pos + total - 4]
        if block_type == _PCAPNG_IDB:
            if len(body) < 8:
                raise PcapError(f"pcapng interface block at offset {pos} is too short")
            linktype = struct.unpack_from(order + "H", body, 0)[0]
            interfaces.append((linktype, _if_tsresol(body[8:], order)))
        elif block_type == _PCAPNG_EPB:
            if len(body) < 20:
                raise PcapError(f"pcapng packet block at offset {pos} is too short")
            if_id, ts_hi, ts_lo, cap_len, orig_len = struct.unpack_from(order + "IIIII", body, 0)
            if if_id >= len(interfaces) or 20 + cap_len > len(body):
                raise PcapError(f"pcapng packet block at offset {pos} is inconsistent")
            linktype, unit = interfaces[if_id]
            yield ((ts_hi << 32) | ts_lo) * unit, linktype, body[20 : 20 + cap_len], orig_len
        elif block_type == _PCAPNG_SPB:
            if len(body) < 4 or not interfaces:
                raise PcapError(f"pcapng simple packet block at offset {pos} is inconsistent")
            orig_len = struct.unpack_from(order + "I", body, 0)[0]
            frame = body[4 : 4 + min(orig_len, len(body) - 4)]
            yield 0.0, interfaces[0][0], frame, orig_len
        pos += total


def _if_tsresol(options: bytes, order: str) -> float:
    """The if_tsresol option (code 9) of an interface block: seconds per timestamp unit."""
    pos = 0
    while pos + 4 <= len(options):
        code, length = struct.unpack_from(order + "HH", options, pos)
        if code == 0:
            break
        if code == 9 and length >= 1 and pos + 5 <= len(options):
            value = options[pos + 4]
            return float(2 ** -(value & 0x7F)) if value & 0x80 else float(10 ** -(value & 0x7F))
        pos += 4 + length + (-length % 4)
    return 1e-6


def _ipv4_payload(linktype: int, frame: bytes) -> bytes | None:
    """The IPv4 packet inside a link-layer frame, or None for anything else."""
    if linktype == LINKTYPE_ETHERNET:
        if len(frame) < 14:
            return None
        offset = 12
        ethertype = struct.unpack_from(">H", frame, offset)[0]
        while ethertype in _ETHERTYPE_VLAN and len(frame) >= offset + 6:
            offset += 4
            ethertype = struct.unpack_from(">H", frame, offset)[0]
        return frame[offset + 2 :] if ethertype == _ETHERTYPE_IPV4 else None
    if linktype == LINKTYPE_LINUX_SLL:
        if len(frame) < 16:
            return None
        return frame[16:] if struct.unpack_from(">H", frame, 14)[0] == _ETHERTYPE_IPV4 else None
    if linktype == LINKTYPE_LINUX_SLL2:
        if len(frame) < 20:
            return None
        return frame[20:] if struct.unpack_from(">H", frame, 0)[0] == _ETHERTYPE_IPV4 else None
    if linktype == LINKTYPE_NULL:
        if len(frame) < 4:
            return None
        # The address family is in the capturing host's byte order: AF_INET = 2 either way.
        family_le, family_be = struct.unpack_from("<I", frame, 0)[0], struct.unpack_from(">I", frame, 0)[0]
        return frame[4:] if 2 in (family_le, family_be) else None
    if linktype in (LINKTYPE_RAW, LINKTYPE_IPV4):
        return frame if frame and frame[0] >> 4 == 4 else None
    return None


def _udp_of_frame(
    index: int, timestamp_s: float, linktype: int, frame: bytes, orig_len: int
) -> UdpDatagram | None:
    ip = _ipv4_payload(linktype, frame)
    if ip is None or len(ip) < 20 or ip[0] >> 4 != 4:
        return None
    ihl = (ip[0] & 0x0F) * 4
    total_len, frag, proto = struct.unpack_from(">H2xHxB", ip, 2)
    if ihl < 20 or proto != _IPPROTO_UDP or frag & 0x3FFF:  # MF flag or offset: a fragment
        return None
    udp = ip[ihl:total_len] if total_len >= ihl else ip[ihl:]
    if len(udp) < 8:
        return None
    sport, dport, udp_len = struct.unpack_from(">HHH", udp, 0)
    payload = udp[8:udp_len] if udp_len >= 8 else udp[8:]
    truncated = udp_len > len(udp) or orig_len > len(frame)
    src = ".".join(str(b) for b in ip[12:16])
    dst = ".".join(str(b) for b in ip[16:20])
    return UdpDatagram(index, timestamp_s, (src, sport), (dst, dport), bytes(payload), truncated)
