"""``groundstation decode FILE [--kind navdata|pave]``: print what a capture holds, as JSON lines.

``--kind navdata`` (default): FILE is one raw navdata datagram, or a pcap / pcapng capture from
which every UDP datagram to or from port 5554 is decoded. One JSON object per datagram, one per
line (see :func:`ardrone_proto.navdata.navdata_to_json`); datagrams from a capture also carry a
``packet`` object (frame index, timestamp, source, destination). A datagram of a capture that does
not decode prints an object with an ``error`` key and the run goes on; a raw file that does not
decode, or a file that cannot be read, is a user error (exit 2).

``--kind pave``: FILE is a raw TCP 5555 byte stream; one object per PaVE frame with its header
fields and payload length. Resynchronisations are reported on stderr.

``--kind auto`` (the default) tells them apart by content: a file that starts with the PaVE
signature ``PaVE`` is a video stream, anything else navdata (a datagram or a capture).
"""

from __future__ import annotations

import argparse
import json
import logging
from dataclasses import fields
from pathlib import Path
from typing import Any

from ardrone_proto.constants import NAVDATA_PORT, PAVE_SIGNATURE
from groundstation.errors import UserError

KINDS = ("auto", "navdata", "pave")
log = logging.getLogger("groundstation.decode")
_PAVE_CHUNK = 65536  # fed in TCP-sized pieces, as a socket would deliver them


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "decode",
        help="decode navdata (raw datagram or pcap/pcapng) or a PaVE video stream to JSON lines",
        description="Decode a navdata datagram, a pcap/pcapng capture of UDP 5554, or a raw TCP 5555 "
        "PaVE stream, printing one JSON object per packet.",
    )
    parser.add_argument("file", metavar="FILE", type=Path, help="raw datagram, pcap/pcapng capture or stream")
    parser.add_argument(
        "--kind",
        choices=KINDS,
        default="auto",
        help="what FILE holds (default auto: a file starting with 'PaVE' is video, else navdata)",
    )
    parser.add_argument(
        "--no-verify-checksum",
        dest="verify_checksum",
        action="store_false",
        help="decode navdata whose checksum does not match (reported as checksum_ok false)",
    )
    parser.set_defaults(func=run)


# A capture is read whole: cap it so /dev/zero or a huge file is a one-line error, not a MemoryError.
MAX_INPUT_BYTES = 256 << 20


def _read(path: Path) -> bytes:
    from sim_backend.safeio import InputFileError, read_capped

    if not path.exists():
        raise UserError(f"{path}: no such file")
    if path.is_dir():
        raise UserError(f"{path}: is a directory")
    try:
        return read_capped(path, MAX_INPUT_BYTES)
    except InputFileError as exc:
        raise UserError(f"{path}: {exc}") from None


def _emit(obj: dict[str, object]) -> None:
    # allow_nan=False: navdata_to_json already maps non-finite floats to null; fail loudly if not.
    print(json.dumps(obj, allow_nan=False, separators=(",", ":")))


def _decode_navdata_file(path: Path, data: bytes, verify: bool) -> int:
    from ardrone_proto.errors import NavdataError
    from ardrone_proto.navdata import MAX_NAVDATA_BYTES, decode_navdata, navdata_to_json
    from groundstation.pcap import PcapError, capture_format, read_udp_datagrams

    if capture_format(data) is None:
        if len(data) > MAX_NAVDATA_BYTES:
            raise UserError(f"{path}: {len(data)} bytes is neither a capture nor one navdata datagram")
        try:
            nav = decode_navdata(data, verify_checksum=verify)
        except NavdataError as exc:
            raise UserError(f"{path}: not a navdata datagram ({exc})") from None
        _emit(navdata_to_json(nav))
        return 0
    count = 0
    try:
        for datagram in read_udp_datagrams(data):
            if NAVDATA_PORT not in (datagram.src[1], datagram.dst[1]):
                continue
            count += 1
            packet: dict[str, object] = {
                "index": datagram.index,
                "timestamp_s": datagram.timestamp_s,
                "src": f"{datagram.src[0]}:{datagram.src[1]}",
                "dst": f"{datagram.dst[0]}:{datagram.dst[1]}",
                "length": len(datagram.payload),
            }
            if datagram.truncated:
                packet["truncated"] = True
            try:
                obj = navdata_to_json(decode_navdata(datagram.payload, verify_checksum=verify))
            except NavdataError as exc:
                obj = {"error": str(exc), "error_type": type(exc).__name__}
            _emit({"packet": packet, **obj})
    except PcapError as exc:
        raise UserError(f"{path}: {exc}") from None
    if count == 0:
        log.warning("groundstation decode: %s: no UDP datagram to or from port %d", path, NAVDATA_PORT)
    return 0


def _json_field(name: str, value: object) -> object:
    if isinstance(value, bytes):
        return value.decode("ascii", "replace") if name == "signature" else value.hex()
    return value


def _decode_pave_file(path: Path, data: bytes) -> int:
    from ardrone_proto.pave import PaveReassembler

    reassembler = PaveReassembler()
    index = 0
    for start in range(0, len(data), _PAVE_CHUNK):
        for frame in reassembler.feed(data[start : start + _PAVE_CHUNK]):
            header = {
                f.name: _json_field(f.name, getattr(frame.header, f.name)) for f in fields(frame.header)
            }
            _emit({"index": index, "header": header, "payload_length": len(frame.payload)})
            index += 1
    if index == 0:
        raise UserError(f"{path}: no PaVE frame found")
    if reassembler.resyncs or reassembler.pending:
        log.warning(
            "groundstation decode: %s: %d resync(s), %d byte(s) skipped, %d byte(s) of an incomplete "
            "frame at the end",
            path,
            reassembler.resyncs,
            reassembler.bytes_skipped,
            reassembler.pending,
        )
    return 0


def run(args: argparse.Namespace) -> int:
    path: Path = args.file
    data = _read(path)
    kind = args.kind
    if kind == "auto":
        kind = "pave" if data.startswith(PAVE_SIGNATURE) else "navdata"
    if kind == "pave":
        return _decode_pave_file(path, data)
    return _decode_navdata_file(path, data, args.verify_checksum)
