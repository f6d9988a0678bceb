"""The fake QTM's sans-I/O session and frame encoding, decoded by qtm-rt's own packet parser."""

from __future__ import annotations

import math
import struct

import pytest

from groundstation.mocap_sources import rotation_matrix_to_quaternion
from sim_backend.motive import TruthPose
from sim_backend.qtm import (
    PACKET_COMMAND,
    PACKET_DATA,
    PACKET_ERROR,
    PACKET_EVENT,
    PACKET_XML,
    QtmBody,
    QtmConfig,
    QtmSession,
    encode_frame,
    matrix_to_euler_deg,
    packet,
    quaternion_to_matrix,
)

POSE = TruthPose.from_euler(0.0, 0.5, -1.0, 2.0, 0.3, -0.2, 1.1)


def _command(text: str) -> bytes:
    return packet(PACKET_COMMAND, text.encode() + b"\0")


def _split(data: bytes) -> tuple[int, bytes]:
    size, kind = struct.unpack_from("<II", data)
    assert size == len(data)
    return kind, data[8:]


def _session_reply(session: QtmSession, text: str) -> tuple[int, bytes]:
    (reply,) = session.feed(_command(text), lambda components: None)
    return _split(reply)


def test_session_answers_like_qtm() -> None:
    session = QtmSession(QtmConfig(body_names=("ardrone", "other")))
    assert _split(session.greeting()) == (PACKET_COMMAND, b"QTM RT Interface connected\0")
    assert _session_reply(session, "Version 1.19") == (PACKET_COMMAND, b"Version set to 1.19\0")
    assert _session_reply(session, "Version 9.9")[0] == PACKET_ERROR
    assert _session_reply(session, "ByteOrder") == (PACKET_COMMAND, b"Byte order is little endian\0")
    assert _session_reply(session, "GetState")[0] == PACKET_EVENT
    kind, xml = _session_reply(session, "GetParameters 6D")
    assert kind == PACKET_XML and b"<Bodies>2</Bodies>" in xml and b"<Name>other</Name>" in xml
    assert _session_reply(session, "Calibrate")[0] == PACKET_ERROR
    assert _session_reply(session, "StreamFrames AllFrames 2D")[0] == PACKET_ERROR  # only bodies
    assert session.feed(_command("StreamFrames Frequency:50 UDP:4545 6DEuler"), lambda c: None) == []
    assert session.streaming and session.udp_target == ("", 4545) and session.divisor == 2
    assert session.feed(_command("StreamFrames Stop"), lambda c: None) == [] and not session.streaming


def test_session_survives_garbage() -> None:
    session = QtmSession(QtmConfig())
    (reply,) = session.feed(packet(PACKET_DATA, b"xx"), lambda c: None)  # not a command
    assert _split(reply)[0] == PACKET_ERROR
    (reply,) = session.feed(struct.pack("<II", 3, 1), lambda c: None)  # impossible size
    assert _split(reply)[0] == PACKET_ERROR and session.errors == 2
    assert _session_reply(session, "QTMVersion")[0] == PACKET_COMMAND  # still usable


def test_frames_decode_with_qtm_rt() -> None:
    qtm_packet = pytest.importorskip("qtm_rt.packet")
    data = encode_frame(
        123456789, 42, [QtmBody("a", POSE), QtmBody("b", None)], ("3dnolabels", "6d", "6deuler")
    )
    kind, payload = _split(data)
    assert kind == PACKET_DATA
    frame = qtm_packet.QRTPacket(payload)
    assert frame.timestamp == 123456789 and frame.framenumber == 42
    _info, bodies = frame.get_6d()
    (pos, rot), (lost_pos, _lost_rot) = bodies
    assert (pos.x, pos.y, pos.z) == pytest.approx((500.0, -1000.0, 2000.0), abs=1e-3)
    q = rotation_matrix_to_quaternion(rot.matrix)
    assert q == pytest.approx((POSE.qx, POSE.qy, POSE.qz, POSE.qw), abs=1e-6)
    assert math.isnan(lost_pos.x)
    _info, euler = frame.get_6d_euler()
    _p, angles = euler[0]
    assert (angles.a1, angles.a2, angles.a3) == pytest.approx(
        matrix_to_euler_deg(quaternion_to_matrix(POSE.qx, POSE.qy, POSE.qz, POSE.qw)), abs=1e-4
    )
    info, markers = frame.get_3d_markers_no_label()
    assert info.marker_count == 0 and list(markers) == []
