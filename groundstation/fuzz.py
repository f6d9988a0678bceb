"""The decoders the network (or a capture file) reaches, as fuzz targets; shared by the test suite
(``tests/unit/test_decoder_fuzz.py``, hypothesis) and ``bench/bench_fuzz.py`` (>= 20k cases each).

Each :class:`Target` takes bytes and either returns or raises one of its documented errors (h11's
invariant: "any bytes either parse or raise our error"); the ones that sit on a live input (the
link, the mocap receivers, the emulated firmware and Motive) must not raise at all. Seeds are built
with the project's own encoders, so the fuzzers start from well-formed messages and mutate them;
:data:`REGRESSIONS` are the minimal inputs that broke a decoder once (issue 18).
"""

from __future__ import annotations

import json
import math
import random
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from ardrone_proto import natnet
from ardrone_proto.at import AtEncoder, Config, Ctrl, Pcmd, Ref
from ardrone_proto.config import ConfigDumpReader, default_config, format_config_dump, parse_config_dump
from ardrone_proto.constants import NAVDATA_PORT
from ardrone_proto.errors import ProtocolError
from ardrone_proto.link import DroneLink, LinkConfig
from ardrone_proto.natnet import FrameOfData, RigidBody, RigidBodyDescription, ServerInfo
from ardrone_proto.navdata import Demo, decode_navdata, encode_demo_packet
from ardrone_proto.pave import PaveHeader, PaveReassembler, decode_pave_header, encode_pave_frame
from groundstation.mocap import JsonUdpReceiver, MocapConfig, NatNetReceiver
from groundstation.pcap import PcapError, read_udp_datagrams
from sim_backend.firmware import Firmware
from sim_backend.motive import FakeMotive, MotiveConfig

_DRONE = ("127.0.0.1", NAVDATA_PORT)
_MOTIVE = ("127.0.0.1", 1511)


@dataclass(frozen=True)
class Target:
    """``run(data)`` feeds one input; ``allowed`` are the exceptions its contract lets it raise."""

    name: str
    run: Callable[[bytes], object]
    seeds: tuple[bytes, ...]
    allowed: tuple[type[BaseException], ...] = ()
    text: bool = False  # a text protocol: mutate with digits, quotes, separators too


def _navdata_seeds() -> tuple[bytes, ...]:
    flying = Demo(
        flight_state=3,
        battery_percent=80,
        theta_rad=0.1,
        phi_rad=-0.1,
        psi_rad=1.0,
        altitude_m=1.0,
        vx_mps=0.5,
        vy_mps=-0.2,
        vz_mps=0.0,
    )
    landed = Demo(flight_state=2)
    return (encode_demo_packet(0x0000_0005, 7, flying), encode_demo_packet(0x8000_0000, 8, landed))


def _pave_seeds() -> tuple[bytes, ...]:
    payload = b"\x00\x00\x00\x01\x67" + bytes(59)
    frame = encode_pave_frame(PaveHeader(payload_size=len(payload), frame_number=3), payload)
    return (frame, frame + frame[:40])


def _natnet_seeds() -> tuple[bytes, ...]:
    body = RigidBody(id=1, x=0.5, y=1.0, z=-0.2, qx=0.0, qy=0.0, qz=0.0, qw=1.0)
    frame = FrameOfData(frame_number=42, rigid_bodies=(body,))
    return (
        natnet.encode_frame(frame),
        natnet.encode_frame(frame, natnet.V4_1),
        natnet.encode_modeldef((RigidBodyDescription(name="ardrone", id=1),)),
        natnet.encode_server_info(
            ServerInfo(
                app_name="Motive", app_version=natnet.NatNetVersion(3, 0, 0, 0), natnet_version=natnet.V3_0
            )
        ),
        natnet.encode_connect(),
        natnet.encode_request(natnet.MessageId.NAT_REQUEST_MODELDEF),
    )


def _at_seeds() -> tuple[bytes, ...]:
    enc = AtEncoder()
    return (
        b"".join(enc.encode([Ref(takeoff=True), Pcmd.progressive(0.1, -0.2, 0.0, 0.05)])),
        b"".join(enc.encode([Config("control:altitude_max", "3000"), Ctrl(4, 0)])),
        b'AT*CONFIG=5,"control:euler_angle_max","0.2"\rAT*COMWDG=6\r',
    )


def _config_seeds() -> tuple[bytes, ...]:
    dump = format_config_dump(default_config())
    return (dump, dump[: len(dump) // 2] + b"\x00")


def _json_seeds() -> tuple[bytes, ...]:
    doc = {"t": 1.5, "bodies": {"ardrone": {"p": [0.1, 0.2, 1.0], "q": [0, 0, 0, 1], "valid": True}}}
    return (json.dumps(doc).encode(), b'{"t": 2, "bodies": {"ardrone": {"valid": false}}}')


def _pcap_seeds() -> tuple[bytes, ...]:
    navdata = _navdata_seeds()[0]
    udp = struct.pack(">HHHH", NAVDATA_PORT, NAVDATA_PORT, 8 + len(navdata), 0) + navdata
    ip = struct.pack(">BBHHHBBH4s4s", 0x45, 0, 20 + len(udp), 0, 0, 64, 17, 0,
                     bytes([192, 168, 1, 1]), bytes([192, 168, 1, 2]))  # fmt: skip
    frame = b"\x00" * 12 + b"\x08\x00" + ip + udp
    header = struct.pack("<IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 65535, 1)
    record = struct.pack("<IIII", 1, 500, len(frame), len(frame)) + frame
    return (header + record, header + record + record)


def _link_target() -> Callable[[bytes], object]:
    link = DroneLink(LinkConfig(drone_ip=_DRONE[0]))
    clock = [0.0]

    def run(data: bytes) -> object:
        clock[0] += 0.01
        return link.receive_navdata(data, _DRONE, clock[0])

    return run


def _firmware_target() -> Callable[[bytes], object]:
    firmware = Firmware()
    clock = [0.0]

    def run(data: bytes) -> object:
        clock[0] += 0.01
        return firmware.receive_at(data, clock[0])

    return run


def _motive_target() -> Callable[[bytes], object]:
    motive = FakeMotive(MotiveConfig())
    clock = [0.0]

    def run(data: bytes) -> object:
        clock[0] += 0.01
        return motive.handle_command(data, ("127.0.0.1", 50000), clock[0])

    return run


def _natnet_receiver_target() -> Callable[[bytes], object]:
    config = MocapConfig(source="natnet", server_ip="127.0.0.1", rigid_body_id=1, natnet_version="3.0")
    rx = NatNetReceiver(config)
    return lambda data: rx.receive(data, _MOTIVE, 1.0)


def _json_target() -> Callable[[bytes], object]:
    rx = JsonUdpReceiver(MocapConfig(source="json_udp", server_ip="127.0.0.1", rigid_body_name="ardrone"))
    return lambda data: rx.receive(data, _MOTIVE, 1.0)


def _pave_stream_target() -> Callable[[bytes], object]:
    def run(data: bytes) -> object:
        return PaveReassembler().feed(data)  # a fresh one: each case is a whole stream

    return run


def _dump_reader_target(data: bytes) -> object:
    reader = ConfigDumpReader()
    reader.feed(data)
    return parse_config_dump(data)


def targets() -> list[Target]:
    """Fresh targets (the stateful ones carry their state from one case to the next, as live)."""
    nav, pave, nat, at = _navdata_seeds(), _pave_seeds(), _natnet_seeds(), _at_seeds()
    return [
        Target("navdata", decode_navdata, nav, (ProtocolError,)),
        Target("navdata-link", _link_target(), nav),
        Target("pave-header", decode_pave_header, pave, (ProtocolError,)),
        Target("pave-stream", _pave_stream_target(), pave, (ProtocolError,)),
        Target("natnet-3.0", lambda d: natnet.decode_packet(d, natnet.V3_0), nat, (ProtocolError,)),
        Target("natnet-4.1", lambda d: natnet.decode_packet(d, natnet.V4_1), nat, (ProtocolError,)),
        Target("natnet-receiver", _natnet_receiver_target(), nat),
        Target("natnet-commands", _motive_target(), nat),
        Target("at-emulator", _firmware_target(), at, text=True),
        Target("config-dump", _dump_reader_target, _config_seeds(), (ProtocolError,), text=True),
        Target("json-mocap", _json_target(), _json_seeds(), text=True),
        Target("pcap", lambda d: list(read_udp_datagrams(d)), _pcap_seeds(), (PcapError,)),
    ]


def _body(x: float, y: float) -> RigidBody:
    return RigidBody(id=1, x=x, y=y, z=0.0, qx=0.0, qy=0.0, qz=0.0, qw=1.0, tracking_valid=True)


# The minimal inputs that broke a decoder (issue 18), and their neighbours.
REGRESSIONS: dict[str, tuple[bytes, ...]] = {
    "at-emulator": (
        b"AT*A=" + b"1" * 4301 + b"\r",
        b"AT*REF=1," + b"9" * 5000 + b"\r",
        b"AT*PCMD=" + b"0" * 6000 + b"1,1,0,0,0,0\r",
        b'AT*CONFIG=1,"control:altitude_max","99999999999999999999999"\r',
        b'AT*CONFIG=2,"control:altitude_max","' + b"9" * 5000 + b'"\r',
        b'AT*CONFIG=3,"control:euler_angle_max","1e39"\r',
        b"AT*" + b"A" * 70000,
    ),
    "natnet-receiver": (
        natnet.encode_frame(FrameOfData(frame_number=7, rigid_bodies=(_body(math.nan, 1.0),))),
        natnet.encode_frame(FrameOfData(frame_number=8, rigid_bodies=(_body(1e30, math.inf),))),
    ),
    "json-mocap": (
        b'{"t": 1, "bodies": {"ardrone": {"p": [1e308, 0, 0], "q": [0, 0, 0, 1]}}}',
        b'{"t": 1, "bodies": {"ardrone": {"p": [' + b"9" * 5000 + b', 0, 0], "q": [0, 0, 0, 1]}}}',
        b"[" * 100_000,
    ),
    "config-dump": (b"control:altitude_max = " + b"9" * 5000 + b"\n\x00",),
}


# --- mutation (the bench's generator; hypothesis draws its own in the tests) -------------------

_INTERESTING_F32 = (math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 1e-45)
_TEXT_INSERTS = (b"9" * 4301, b"-", b",", b'"', b"=", b"\r", b"\x00", b"AT*", b"[" * 2000, b"1e999", b"nan")


def mutate(rng: random.Random, seed: bytes, text: bool) -> bytes:
    """One to four random edits of ``seed``: bit flips, boundary bytes, NaN/inf float32s, cuts,
    splices, and for text protocols long digit runs and separators."""
    data = bytearray(seed)
    for _ in range(rng.randint(1, 4)):
        op = rng.randrange(8 if text else 6)
        n = len(data)
        if op == 0 and n:
            i = rng.randrange(n)
            data[i] ^= 1 << rng.randrange(8)
        elif op == 1 and n:
            data[rng.randrange(n)] = rng.choice((0, 1, 0x7F, 0x80, 0xFE, 0xFF))
        elif op == 2 and n >= 4:
            i = rng.randrange(n - 3) & ~3
            data[i : i + 4] = struct.pack("<f", rng.choice(_INTERESTING_F32))
        elif op == 3 and n:
            del data[rng.randrange(n) :]
        elif op == 4:
            data += rng.randbytes(rng.randrange(1, 64))
        elif op == 5 and n:
            i, j = sorted((rng.randrange(n), rng.randrange(n)))
            data[i:i] = data[i:j] * rng.randint(1, 3)
        else:
            i = rng.randrange(n + 1)
            data[i:i] = rng.choice(_TEXT_INSERTS)
    return bytes(data[:65535])  # a UDP datagram's limit


def cases(target: Target, n: int, seed: int = 0) -> Sequence[bytes]:
    """``n`` inputs for ``target``: the regressions, random bytes, and mutated seeds."""
    rng = random.Random(seed)
    out = list(REGRESSIONS.get(target.name, ()))
    while len(out) < n:
        if rng.random() < 0.1:
            out.append(rng.randbytes(rng.randrange(0, 600)))
        else:
            out.append(mutate(rng, rng.choice(target.seeds), target.text))
    return out
