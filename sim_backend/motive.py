"""A fake OptiTrack Motive: streams the emulated drone's true pose as NatNet 3.0 or 4.1.

Two layers (sans-I/O core, thin socket shell), following ``shared/reference/natnet-protocol.md``:

``FakeMotive(config)`` - no sockets, no clock:

- ``handle_command(data, source, now) -> list[bytes]``: replies to send back to ``source`` (a
  client's command socket). NAT_CONNECT (any payload: empty, 264-byte sSender, "Ping...") ->
  SERVERINFO; NAT_REQUEST_MODELDEF -> MODELDEF (one rigid body, zero markers, offset 0, because
  libmotioncapture adds the offset to the position); NAT_REQUEST ``Bitstream,X.Y`` -> honoured
  per client (its unicast frames are encoded in X.Y, code 0; a bare ``Bitstream`` is answered
  ``Bitstream,X.Y``, the client's current version) when the server streams NatNet >= 4
  and X.Y is 3.0 or 4.1 and the client is unicast; refused with code 1 otherwise (a multicast
  stream is shared, so one client cannot change it); ``FrameRate`` -> the rate as a float32;
  other requests (``TimelinePlay`` ...) -> code 0; NAT_KEEPALIVE -> nothing; NAT_DISCONNECT ->
  forgets the client; unknown ids -> NAT_UNRECOGNIZED_REQUEST. A client that has sent nothing for
  ``client_timeout_s`` is expired and gets no more unicast frames.
- Delivery ``both``: multicast to the group for everyone, and unicast only to clients that keep a
  unicast subscription alive (sent NAT_KEEPALIVE), at their command address only: a multicast
  client that asked for MODELDEF is not sent every frame a second time.
- ``step(now, truth) -> list[bytes]``: frame datagrams due at ``now``. ``truth`` is the world pose
  ``(t, x, y, z, qx, qy, qz, qw)`` (a :class:`TruthPose` or any 8-sequence; from Euler angles
  with ``TruthPose.from_euler(t, x, y, z, roll, pitch, yaw)``) sampled at ``now``;
  a frame is taken every ``1/rate_hz`` seconds of ``now``, delayed by ``latency_s``, dropped with
  ``dropout_probability``, and flagged tracking-invalid inside ``invalid_windows``.
- ``get_timer() -> float | None``: when ``step`` next has something to do.
- ``unicast_targets(own_data_address) -> list[(ip, port)]``: where unicast frames go.

``MotiveServer(config)`` - the sockets: ``open()`` binds a command socket and a data socket (on
127.0.0.1 by default, ports from the config, 0 = ephemeral; SERVERINFO then advertises the real
port), ``poll(now, truth)`` answers commands and sends due frames without blocking,
``serve_for(duration_s, truth_fn)`` is a bounded loop for tests, ``close()``.

Frame of reference (the one convention the ground station's ``groundstation.mocap`` inverts):
the emulator's world is x forward, y left, z up. Real Motive streams **Y-up** by default, so with
``z_up=False`` the streamed coordinates are

    (X, Y, Z)_motive = (x, z, -y)_world        (qx, qy, qz, qw)_motive = (qx, qz, -qy, qw)_world

(a proper rotation of -90 deg about x; the quaternion's vector part rotates like a position, so a
level drone at yaw 0 reports the identity, as a Motive rigid body created level does). With
``z_up=True`` (Motive's "Z-up" streaming option) the world pose is streamed unchanged.
Positions are in metres, as NatNet streams them.
"""

from __future__ import annotations

import dataclasses
import math
import random
import select
import socket
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal, TypeAlias

from ardrone_proto import natnet
from ardrone_proto.errors import NatNetError
from ardrone_proto.natnet import (
    DEFAULT_COMMAND_PORT,
    DEFAULT_DATA_PORT,
    DEFAULT_MULTICAST_GROUP,
    RIGID_BODY_TRACKING_VALID,
    FrameOfData,
    MessageId,
    NatNetVersion,
    RigidBody,
    RigidBodyDescription,
    ServerInfo,
)

__all__ = ["FakeMotive", "MotiveConfig", "MotiveCounters", "MotiveServer", "TruthPose", "world_to_motive"]

Address = tuple[str, int]


@dataclass(frozen=True)
class TruthPose:
    """The true pose in the emulator's world frame (x forward, y left, z up), metres."""

    t: float
    x: float
    y: float
    z: float
    qx: float = 0.0
    qy: float = 0.0
    qz: float = 0.0
    qw: float = 1.0

    @classmethod
    def from_euler(
        cls, t: float, x: float, y: float, z: float, roll_rad: float, pitch_rad: float, yaw_rad: float
    ) -> TruthPose:
        """From Z-Y-X (yaw, then pitch, then roll) Euler angles, as ``TruthState`` gives them."""
        cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
        cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
        cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
        return cls(
            t,
            x,
            y,
            z,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        )

    @classmethod
    def of(cls, value: TruthPose | Sequence[float]) -> TruthPose:
        if isinstance(value, TruthPose):
            return value
        if len(value) != 8:
            raise ValueError(f"truth pose must be (t, x, y, z, qx, qy, qz, qw), got {len(value)} values")
        return cls(*(float(v) for v in value))


# One body's pose (a TruthPose or an 8-sequence), or one pose / None per body with extra_bodies.
TruthInput: TypeAlias = "TruthPose | Sequence[float] | Sequence[TruthPose | None] | None"


def world_to_motive(pose: TruthPose, z_up: bool) -> tuple[float, float, float, float, float, float, float]:
    """World (z up) -> streamed (x, y, z, qx, qy, qz, qw); see the module docstring."""
    if z_up:
        return (pose.x, pose.y, pose.z, pose.qx, pose.qy, pose.qz, pose.qw)
    return (pose.x, pose.z, -pose.y, pose.qx, pose.qz, -pose.qy, pose.qw)


@dataclass(frozen=True)
class MotiveConfig:
    """What the fake Motive streams and how. Ports 0 mean "ephemeral" (MotiveServer only)."""

    natnet_version: Literal["3.0", "4.1"] = "3.0"
    rigid_body_id: int = 1
    rigid_body_name: str = "ardrone"
    # More rigid bodies (id, name) after the first, e.g. one per drone of a multi-drone emulator;
    # step() then takes one truth pose (or None: not tracked) per body, first body first.
    extra_bodies: tuple[tuple[int, str], ...] = ()
    rate_hz: float = 100.0
    position_noise_std_m: float = 0.0
    latency_s: float = 0.0
    # Motive's clock when the emulation starts: its frame times count from its own start, not from
    # the client's (a ground station must never read them as its own time).
    uptime_s: float = 0.0
    dropout_probability: float = 0.0
    invalid_windows: tuple[tuple[float, float], ...] = ()  # [start, end) in `now` seconds
    seed: int = 0
    z_up: bool = False
    delivery: Literal["multicast", "unicast", "both"] = "multicast"
    multicast_group: str = DEFAULT_MULTICAST_GROUP
    command_port: int = DEFAULT_COMMAND_PORT
    data_port: int = DEFAULT_DATA_PORT
    high_res_clock_hz: int = 10_000_000
    app_name: str = "Motive"
    # Unicast clients that sent nothing for this long are dropped. Motive's exact period is not
    # documented publicly; NatNet clients keep alive every 1 s (ours) to 3 s (new-natnet-client).
    client_timeout_s: float = 10.0

    def __post_init__(self) -> None:
        if not 0 <= self.rigid_body_id < 2**31:
            raise ValueError(f"rigid_body_id: must be in 0..2**31-1, got {self.rigid_body_id}")
        if not self.rigid_body_name or "\0" in self.rigid_body_name:
            raise ValueError("rigid_body_name: must be a non-empty name without NUL")
        for body_id, name in self.extra_bodies:
            if not 0 <= body_id < 2**31 or not name or "\0" in name:
                raise ValueError(f"extra_bodies: bad (id, name) {(body_id, name)!r}")
        ids = [b for b, _n in self.bodies]
        names = [n for _b, n in self.bodies]
        if len(set(ids)) != len(ids) or len(set(names)) != len(names):
            raise ValueError("extra_bodies: rigid body ids and names must be unique")
        if not (math.isfinite(self.rate_hz) and 0 < self.rate_hz <= 1000):
            raise ValueError(f"rate_hz: must be in (0, 1000], got {self.rate_hz}")
        if not (math.isfinite(self.position_noise_std_m) and self.position_noise_std_m >= 0):
            raise ValueError(f"position_noise_std_m: must be >= 0, got {self.position_noise_std_m}")
        if not (math.isfinite(self.latency_s) and 0 <= self.latency_s <= 10):
            raise ValueError(f"latency_s: must be in [0, 10], got {self.latency_s}")
        if not (math.isfinite(self.uptime_s) and 0 <= self.uptime_s <= 1e7):
            raise ValueError(f"uptime_s: must be in [0, 1e7] s, got {self.uptime_s}")
        if not 0 <= self.dropout_probability < 1:
            raise ValueError(f"dropout_probability: must be in [0, 1), got {self.dropout_probability}")
        for start, end in self.invalid_windows:
            if not (math.isfinite(start) and math.isfinite(end) and start < end):
                raise ValueError(
                    f"invalid_windows: each window must be [start, end) with start < end, got {(start, end)}"
                )
        for name in ("command_port", "data_port"):
            port = getattr(self, name)
            if not 0 <= port <= 65535:
                raise ValueError(f"{name}: must be in 0..65535, got {port}")
        if not (math.isfinite(self.client_timeout_s) and self.client_timeout_s > 0):
            raise ValueError(f"client_timeout_s: must be > 0, got {self.client_timeout_s}")
        if self.high_res_clock_hz <= 0:
            raise ValueError(f"high_res_clock_hz: must be > 0, got {self.high_res_clock_hz}")
        parts = self.multicast_group.split(".")
        if (
            len(parts) != 4
            or not all(p.isdigit() and int(p) < 256 for p in parts)
            or not (224 <= int(parts[0]) <= 239)
        ):
            raise ValueError(f"multicast_group: not an IPv4 multicast address: {self.multicast_group!r}")

    @property
    def version(self) -> NatNetVersion:
        return NatNetVersion.parse(self.natnet_version)

    @property
    def bodies(self) -> tuple[tuple[int, str], ...]:
        """Every streamed rigid body as (id, name), the configured one first."""
        return ((self.rigid_body_id, self.rigid_body_name), *self.extra_bodies)


@dataclass
class MotiveCounters:
    commands: int = 0
    bad_commands: int = 0
    frames_sampled: int = 0
    frames_dropped: int = 0
    frames_invalid: int = 0
    frames_emitted: int = 0
    bitstream_switches: int = 0
    bitstream_refused: int = 0
    clients_expired: int = 0


@dataclass
class _Client:
    got_modeldef: bool = False
    last_seen: float = 0.0
    keeps_alive: bool = False  # sent NAT_KEEPALIVE: a unicast subscriber
    version: NatNetVersion | None = None  # a Bitstream switch; None = the server's version


# Stream versions a client may switch to (the layouts the codec writes and peers were tested on).
_SWITCHABLE = ("3.0", "4.1")


@dataclass
class FakeMotive:
    """Sans-I/O fake Motive server (see the module docstring)."""

    config: MotiveConfig
    counters: MotiveCounters = field(default_factory=MotiveCounters)

    def __post_init__(self) -> None:
        self._version = self.config.version
        self._layout_of: NatNetVersion | None = None  # the version _v41 was read from
        self._v41 = False
        self._rng = random.Random(self.config.seed)
        self._period = 1.0 / self.config.rate_hz
        self._grid_start: float | None = None
        self._grid_index = 0
        self._frame_number = 0
        self._pending: list[tuple[float, bytes]] = []  # (release time, datagram), in order
        self._last_frame: bytes | None = None
        self._reencoded: dict[tuple[bytes, NatNetVersion], bytes] = {}
        self.clients: dict[Address, _Client] = {}

    # --- command channel ---------------------------------------------------------------------

    @property
    def server_info(self) -> ServerInfo:
        return ServerInfo(
            app_name=self.config.app_name,
            app_version=NatNetVersion(3, 1) if self._version.major >= 4 else NatNetVersion(2, 1),
            natnet_version=self._version,
            high_res_clock_hz=self.config.high_res_clock_hz,
            data_port=self.config.data_port,
            is_multicast=self.config.delivery != "unicast",
            multicast_group=self.config.multicast_group,
        )

    def modeldef(self) -> bytes:
        bodies = [RigidBodyDescription(name, body_id) for body_id, name in self.config.bodies]
        return natnet.encode_modeldef(bodies, self._version)

    def handle_command(self, data: bytes, source: Address, now: float) -> list[bytes]:
        """Replies for one datagram received on the command port from ``source``."""
        try:
            message = natnet.decode_packet(data, self._version)
        except NatNetError:
            self.counters.bad_commands += 1
            return []
        self.counters.commands += 1
        client = self.clients.get(source)
        if client is not None:
            client.last_seen = now
        if isinstance(message, natnet.Connect):
            self.clients.setdefault(source, _Client(last_seen=now))
            return [natnet.encode_server_info(self.server_info)]
        if isinstance(message, natnet.RequestModelDef):
            # Frames go to a unicast client only once it has had this reply: libmotioncapture reads
            # the next datagram on its command socket as the MODELDEF.
            self.clients.setdefault(source, _Client(last_seen=now)).got_modeldef = True
            return [self.modeldef()]
        if isinstance(message, natnet.Request):
            return [self._request(message.command, source, now)]
        if isinstance(message, natnet.RequestFrameOfData):
            return [self._last_frame] if self._last_frame is not None else []
        if isinstance(message, natnet.KeepAlive):
            if client is not None:
                client.keeps_alive = True
            return []
        if isinstance(message, natnet.Disconnect):
            self.clients.pop(source, None)
            return []
        if isinstance(message, natnet.UnknownMessage):
            return [natnet.encode_packet(MessageId.NAT_UNRECOGNIZED_REQUEST)]
        return []  # server-to-client messages sent to us: nothing to say

    def _request(self, command: str, source: Address, now: float) -> bytes:
        name, _sep, arg = command.partition(",")
        key = name.strip().lower()
        if key == "framerate":
            return natnet.encode_packet(MessageId.NAT_RESPONSE, struct.pack("<f", self.config.rate_hz))
        if key == "bitstream":
            wanted = arg.strip()
            client = self.clients.setdefault(source, _Client(last_seen=now))
            if not wanted:
                # A bare "Bitstream" asks for the current stream version (natnetsdk's
                # refresh_configuration): the string "Bitstream,X.Y" this client is sent.
                current = client.version or self._version
                return natnet.encode_response(text=f"Bitstream,{current.major}.{current.minor}")
            unicast = self.config.delivery != "multicast"
            if self._version.major >= 4 and unicast and wanted in _SWITCHABLE:
                version = NatNetVersion.parse(wanted)
                client.version = None if version == self._version else version
                self.counters.bitstream_switches += 1
                return natnet.encode_response(0)
            self.counters.bitstream_refused += 1
            return natnet.encode_response(1)
        return natnet.encode_response(0)

    def expire_clients(self, now: float) -> int:
        """Forget clients silent for ``client_timeout_s``; returns how many were dropped."""
        if not self.clients:
            return 0  # (every frame calls this)
        limit = now - self.config.client_timeout_s
        gone = [a for a, c in self.clients.items() if c.last_seen < limit]
        for address in gone:
            del self.clients[address]
        self.counters.clients_expired += len(gone)
        return len(gone)

    def unicast_deliveries(self, own_data_address: Address | None = None) -> list[tuple[Address, Address]]:
        """``(target, client)`` pairs for the unicast frames: in ``unicast`` each client that got
        MODELDEF at ``client_ip:DataPort`` and at its command address; in ``both`` only clients that
        keep alive, at their command address (everyone else reads the multicast group).

        ``own_data_address`` (the server's data socket) is left out: on a single host
        ``client_ip:DataPort`` is that socket, and sending to it would only loop back to ourselves.
        """
        if self.config.delivery == "multicast":
            return []
        both = self.config.delivery == "both"
        out: list[tuple[Address, Address]] = []
        seen: set[Address] = set()
        for address, client in self.clients.items():
            if not client.got_modeldef or (both and not client.keeps_alive):
                continue
            candidates = (address,) if both else ((address[0], self.config.data_port), address)
            for target in candidates:
                if target != own_data_address and target not in seen:
                    seen.add(target)
                    out.append((target, address))
        return out

    def unicast_targets(self, own_data_address: Address | None = None) -> list[Address]:
        """The targets of :meth:`unicast_deliveries`."""
        return [target for target, _client in self.unicast_deliveries(own_data_address)]

    def frame_for(self, client: Address, datagram: bytes) -> bytes:
        """``datagram`` (a frame in the server's version) as ``client`` asked for it (Bitstream)."""
        state = self.clients.get(client)
        if state is None or state.version is None:
            return datagram
        cache = self._reencoded
        key = (datagram, state.version)
        out = cache.get(key)
        if out is None:
            frame = natnet.decode_packet(datagram, self._version)
            assert isinstance(frame, FrameOfData)
            out = natnet.encode_frame(frame, state.version)
            if len(cache) > 64:
                cache.clear()
            cache[key] = out
        return out

    # --- data channel ------------------------------------------------------------------------

    def _invalid_at(self, now: float) -> bool:
        return any(start <= now < end for start, end in self.config.invalid_windows)

    def _body(self, body_id: int, now: float, truth: TruthPose | None) -> RigidBody:
        valid = truth is not None and not self._invalid_at(now)
        if truth is None or not valid:
            # Motive keeps streaming the body with the valid bit clear; its numbers mean nothing.
            self.counters.frames_invalid += 1
            return RigidBody(body_id, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, False)
        x, y, z, qx, qy, qz, qw = world_to_motive(truth, self.config.z_up)
        std = self.config.position_noise_std_m
        if std > 0:
            x, y, z = (v + self._rng.gauss(0.0, std) for v in (x, y, z))
        return RigidBody(body_id, x, y, z, qx, qy, qz, qw, 0.0, True)

    def _sample(self, now: float, truths: Sequence[TruthPose | None]) -> None:
        self._frame_number += 1
        self.counters.frames_sampled += 1
        if len(truths) == 1 and truths[0] is not None:
            truth = truths[0]
            self._sample_one(now, truth.t, *world_to_motive(truth, self.config.z_up))
            return
        pairs = zip(self.config.bodies, truths, strict=True)
        bodies = tuple(self._body(body_id, now, t) for (body_id, _name), t in pairs)
        stamp = next((t.t for t in truths if t is not None), now) + self.config.uptime_s
        clock = self.config.high_res_clock_hz
        exposure = max(0, round(stamp * clock))
        transmit = exposure + round(self.config.latency_s * clock)
        frame = FrameOfData(
            frame_number=self._frame_number,
            rigid_bodies=bodies,
            timestamp_s=stamp,
            cam_mid_exposure=exposure,
            cam_data_received=transmit,
            transmit=transmit,
        )
        self._emit(now, natnet.encode_frame(frame, self._version))

    def _sample_one(
        self,
        now: float,
        stamp: float,
        x: float,
        y: float,
        z: float,
        qx: float,
        qy: float,
        qz: float,
        qw: float,
    ) -> None:
        """The one-body frame of pose ``(x .. qw)`` (streamed axes) stamped ``stamp``, after
        ``_frame_number`` was advanced: noise, validity, encode, dropout."""
        cfg = self.config
        stamp += cfg.uptime_s
        # Noise is drawn before the validity check, as it always was (same seeds).
        std = cfg.position_noise_std_m
        if std > 0:
            gauss = self._rng.gauss  # x, y, z drawn in this order
            x = x + gauss(0.0, std)
            y = y + gauss(0.0, std)
            z = z + gauss(0.0, std)
        valid = not (cfg.invalid_windows and self._invalid_at(now))
        if not valid:
            self.counters.frames_invalid += 1
            x = y = z = qx = qy = qz = 0.0
            qw = 1.0
        # The frame straight from the values (no RigidBody / FrameOfData per frame): the bytes
        # of encode_frame(FrameOfData(...)) with this one body (params = the valid bit).
        clock = cfg.high_res_clock_hz
        exposure = max(0, round(stamp * clock))
        transmit = exposure + round(cfg.latency_s * clock)
        body = (cfg.rigid_body_id, x, y, z, qx, qy, qz, qw, 0.0, RIGID_BODY_TRACKING_VALID if valid else 0)
        version = self._version
        if version is not self._layout_of:  # the one-body layout of the current version, cached
            natnet.encode_rigid_body_frame(version, 0, (body,), 0.0)  # its checks (3.0 or later)
            self._layout_of, self._v41 = version, version.has_byte_counts
        datagram = natnet.encode_one_body_frame(
            self._v41, self._frame_number, body, stamp, exposure, transmit, transmit
        )
        # _emit, inline (per frame)
        self._last_frame = datagram
        if self._rng.random() < cfg.dropout_probability:
            self.counters.frames_dropped += 1
            return
        self._pending.append((now + cfg.latency_s, datagram))

    def _emit(self, now: float, datagram: bytes) -> None:
        self._last_frame = datagram
        # The dropout draw happens for every frame, so a seed gives the same loss pattern whatever
        # the noise setting.
        if self._rng.random() < self.config.dropout_probability:
            self.counters.frames_dropped += 1
            return
        self._pending.append((now + self.config.latency_s, datagram))

    def step_euler(
        self, now: float, t: float, x: float, y: float, z: float, roll: float, pitch: float, yaw: float
    ) -> list[bytes]:
        """``step(now, TruthPose.from_euler(t, x, y, z, roll, pitch, yaw))`` for the one-body stream
        (no ``extra_bodies``), without building the pose: the emulator's per-frame call. The same
        quaternion expressions, draws and bytes."""
        if self.config.extra_bodies or type(self)._sample is not FakeMotive._sample:
            return self.step(now, TruthPose.from_euler(t, x, y, z, roll, pitch, yaw))
        start = self._grid_start
        if start is None:
            start = self._grid_start = now
        period = self._period
        index = self._grid_index
        if now >= start + index * period - 1e-9:  # step()'s grid rule
            cr, sr = math.cos(roll / 2), math.sin(roll / 2)
            cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
            cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
            qx = sr * cp * cy - cr * sp * sy
            qy = cr * sp * cy + sr * cp * sy
            qz = cr * cp * sy - sr * sp * cy
            qw = cr * cp * cy + sr * sp * sy
            self._frame_number += 1
            self.counters.frames_sampled += 1
            if self.config.z_up:
                self._sample_one(now, t, x, y, z, qx, qy, qz, qw)
            else:  # world_to_motive
                self._sample_one(now, t, x, z, -y, qx, qz, -qy, qw)
            index += 1
            self._grid_index = index
            if start + index * period <= now:
                self._grid_start, self._grid_index = now, 1
        pending = self._pending
        if not pending:
            return []
        if len(pending) == 1:
            due_t, data = pending[0]
            if due_t <= now:
                self._pending = []
                self.counters.frames_emitted += 1
                return [data]
            return []
        return self.step(now, None)

    def step(self, now: float, truth: TruthInput) -> list[bytes]:
        """Sample a frame if one is due at ``now`` and return the frames whose latency has passed.

        ``truth``: the pose of the one body; with ``extra_bodies``, a sequence of poses (None = not
        tracked), one per body in :attr:`MotiveConfig.bodies` order."""
        if truth is not None:
            poses: Sequence[TruthPose | None]
            if self.config.extra_bodies:
                poses = [None if t is None else TruthPose.of(t) for t in truth]  # type: ignore[union-attr, arg-type]
                if len(poses) != len(self.config.bodies):
                    raise ValueError(f"truth: expected {len(self.config.bodies)} poses, got {len(poses)}")
            else:
                poses = [TruthPose.of(truth)]  # type: ignore[arg-type]
            if self._grid_start is None:
                self._grid_start = now
            # Grid times are start + k * period (no accumulated rounding); a nanosecond of slack
            # lets a caller stepping at exactly the period hit every sample.
            if now >= self._sample_time(self._grid_index) - 1e-9:
                self._sample(now, poses)
                self._grid_index += 1
                if self._sample_time(self._grid_index) <= now:
                    # After a long gap resume from now instead of bursting the missed frames.
                    self._grid_start, self._grid_index = now, 1
        pending = self._pending
        if not pending:
            return []
        due = [d for t, d in pending if t <= now]
        self._pending = [(t, d) for t, d in pending if t > now] if len(due) < len(pending) else []
        self.counters.frames_emitted += len(due)
        return due

    def _sample_time(self, index: int) -> float:
        assert self._grid_start is not None
        return self._grid_start + index * self._period

    def get_timer(self) -> float | None:
        times = [t for t, _ in self._pending]
        if self._grid_start is not None:
            times.append(self._sample_time(self._grid_index))
        return min(times) if times else None


class MotiveServer:
    """The socket side of :class:`FakeMotive`. Constructing does no I/O; :meth:`open` binds."""

    MAX_DATAGRAMS_PER_POLL = 256

    def __init__(
        self,
        config: MotiveConfig,
        *,
        host: str = "127.0.0.1",
        multicast_interface: str = "127.0.0.1",
    ) -> None:
        self.config = config
        self.host = host
        self.multicast_interface = multicast_interface
        self.motive: FakeMotive | None = None
        self._command: socket.socket | None = None
        self._data: socket.socket | None = None
        self.send_errors = 0
        self.datagrams_sent = 0

    def open(self) -> None:
        if self._command is not None:
            return
        command = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        data = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for sock in (command, data):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                sock.setblocking(False)
            command.bind((self.host, self.config.command_port))
            # Frames leave from a socket bound to DataPort: libNatNet drops frames sent from elsewhere.
            data.bind((self.host, self.config.data_port))
            data.setsockopt(
                socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(self.multicast_interface)
            )
            data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)  # never leaves the host
            data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        except OSError:
            command.close()
            data.close()
            raise
        self._command, self._data = command, data
        cfg = dataclasses.replace(
            self.config, command_port=command.getsockname()[1], data_port=data.getsockname()[1]
        )
        self.config = cfg
        self.motive = FakeMotive(cfg)

    def close(self) -> None:
        for sock in (self._command, self._data):
            if sock is not None:
                sock.close()
        self._command = self._data = None

    def __enter__(self) -> MotiveServer:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def command_address(self) -> Address:
        return self._sockets()[0].getsockname()  # type: ignore[no-any-return]

    @property
    def data_address(self) -> Address:
        return self._sockets()[1].getsockname()  # type: ignore[no-any-return]

    def _sockets(self) -> tuple[socket.socket, socket.socket]:
        if self._command is None or self._data is None:
            raise RuntimeError("MotiveServer is not open")
        return self._command, self._data

    def _send(self, sock: socket.socket, datagram: bytes, target: Address) -> None:
        try:
            sock.sendto(datagram, target)
            self.datagrams_sent += 1
        except OSError:
            # ICMP "port unreachable" from a vanished unicast client surfaces here; count, go on.
            self.send_errors += 1

    def poll(self, now: float, truth: TruthInput = None) -> int:
        """Answer pending commands, then send the frames due at ``now``; never blocks.
        Returns the number of frame datagrams handed to the network."""
        command, data = self._sockets()
        assert self.motive is not None
        for _ in range(self.MAX_DATAGRAMS_PER_POLL):
            try:
                payload, source = command.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                continue  # a previous ICMP error reported on this socket
            for reply in self.motive.handle_command(payload, source, now):
                self._send(command, reply, source)
        for _ in range(self.MAX_DATAGRAMS_PER_POLL):
            try:
                data.recvfrom(65536)  # nothing should arrive here; drain so it cannot fill up
            except OSError:
                break
        frames = self.motive.step(now, truth)
        self.motive.expire_clients(now)
        deliveries = self.motive.unicast_deliveries(self.data_address)
        group: Address = (self.config.multicast_group, self.config.data_port)
        for frame in frames:
            if self.config.delivery != "unicast":
                self._send(data, frame, group)
            for target, client in deliveries:
                self._send(data, self.motive.frame_for(client, frame), target)
        return len(frames)

    def get_timer(self) -> float | None:
        return self.motive.get_timer() if self.motive is not None else None

    def serve_for(
        self,
        duration_s: float,
        truth_fn: Callable[[float], TruthInput],
        clock: Callable[[], float] = time.monotonic,
    ) -> int:
        """Serve in real time for ``duration_s``, asking ``truth_fn(now)`` for the pose each tick.
        Bounded, single-threaded; returns the number of frames sent."""
        command, _ = self._sockets()
        start = clock()
        deadline = start + duration_s
        sent = 0
        while True:
            now = clock()
            if now >= deadline:
                return sent
            sent += self.poll(now, truth_fn(now))
            timer = self.get_timer()
            wait = min(deadline, timer if timer is not None else deadline) - clock()
            if wait > 0:
                select.select([command], [], [], min(wait, 0.05))
