"""The emulated drone without the motion-capture wire: the model backend's plant (issue 17).

:class:`ModelPlant` *is* the :class:`~sim_backend.emulator.Emulator` (same firmware state machine,
vehicle model, 200 Hz physics, link fault queues, fake Motive, same seeds and the same random
draws in the same order); it differs in one place only: a motion-capture frame is handed over as
the :class:`~ardrone_proto.natnet.FrameOfData` the fake Motive builds, instead of being encoded
to NatNet bytes here and decoded again by the ground station (100 frames a second; with the AT
decode below, ~10 % of a lockstep flight's CPU). AT datagrams (30 Hz) are still encoded by the
ground station's link (its log records them) but reach the firmware as the commands they were
built from, through a :class:`CommandTap`, instead of being decoded here. Navdata (15 Hz) keeps
its wire codec: it costs ~2 % and keeps the link's own checks and the flight log's raw packets
(replay) exact.

The fault queues draw one random number from the datagram's length (the corrupted bit), so a frame
travels as a :class:`Carrier`: a ``bytes`` of the encoded frame's length (zeros) that carries the
frame object. The random streams are then those of the lockstep emulator, draw for draw. A frame
that a fault corrupts loses its payload (the queue copies the bytes) and is counted as bad, which
is what a real receiver does with most corrupted frames (documented in ``docs/model_backend.md``).

Positions and quaternions go through float32 as on the wire, so a pose is bit-equal to the one a
NatNet receiver decodes from the lockstep emulator's datagram (tested).
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from ardrone_proto import natnet
from ardrone_proto.at import AtCommand, AtDatagram, AtEncoder, SequencedCommand
from ardrone_proto.errors import NatNetError
from ardrone_proto.natnet import FrameOfData, RigidBody
from sim_backend.emulator import Emulator, EmulatorConfig, ModelFactory
from sim_backend.firmware import Firmware
from sim_backend.models.common import VehicleModel
from sim_backend.motive import FakeMotive, TruthPose, world_to_motive

# x, y, z, qx, qy, qz, qw as the NatNet rigid-body block packs them.
_F32X7 = struct.Struct("<7f")
_new = object.__new__
_FRAME_DEFAULTS = dict(FrameOfData(frame_number=0).__dict__)


class Carrier(bytes):
    """A stand-in datagram: ``len()`` is the wire length, ``payload`` the decoded object."""

    payload: Any

    @classmethod
    def wrap(cls, payload: Any, length: int) -> Carrier:
        out = cls(length)  # zeros: nobody reads these bytes, the fault queue only measures them
        out.payload = payload
        return out


class FrameMotive(FakeMotive):
    """The fake Motive, with frames kept as objects (see the module docstring).

    The one-body path of :meth:`FakeMotive._sample` (the ground station's): the same noise draws
    and dropout draw in the same order, the same validity windows, frame numbers and clock fields.
    Several bodies (``extra_bodies``) take the wire path of the base class unchanged.
    """

    def __post_init__(self) -> None:
        super().__post_init__()
        self._wire_size: int | None = None

    def _sample(self, now: float, truths: Sequence[TruthPose | None]) -> None:
        if len(truths) != 1 or truths[0] is None:
            super()._sample(now, truths)
            return
        cfg = self.config
        self._frame_number += 1
        self.counters.frames_sampled += 1
        truth = truths[0]
        x, y, z, qx, qy, qz, qw = world_to_motive(truth, cfg.z_up)
        std = cfg.position_noise_std_m
        if std > 0:
            gauss = self._rng.gauss
            x, y, z = x + gauss(0.0, std), y + gauss(0.0, std), z + gauss(0.0, std)
        valid = not self._invalid_at(now)
        if not valid:
            self.counters.frames_invalid += 1
            x = y = z = qx = qy = qz = 0.0
            qw = 1.0
        # The wire's float32, so the pose equals the decoded one bit for bit.
        x, y, z, qx, qy, qz, qw = _F32X7.unpack(_F32X7.pack(x, y, z, qx, qy, qz, qw))
        stamp = truth.t
        clock = cfg.high_res_clock_hz
        exposure = max(0, round(stamp * clock))
        transmit = exposure + round(cfg.latency_s * clock)
        # Built as the decoder builds them (instance dict filled directly, no frozen __init__):
        # every field is set here, the defaults from one reference instance.
        body: RigidBody = _new(RigidBody)
        body.__dict__.update(
            id=cfg.rigid_body_id,
            x=x,
            y=y,
            z=z,
            qx=qx,
            qy=qy,
            qz=qz,
            qw=qw,
            mean_error=0.0,
            tracking_valid=valid,
            params=None,
        )
        frame: FrameOfData = _new(FrameOfData)
        frame.__dict__.update(
            _FRAME_DEFAULTS,
            frame_number=self._frame_number,
            rigid_bodies=(body,),
            timestamp_s=stamp,
            cam_mid_exposure=exposure,
            cam_data_received=transmit,
            transmit=transmit,
        )
        size = self._wire_size
        if size is None:
            # One body in a fixed version: every frame has this length (encoded once, for the
            # fault queue's draw and for RequestFrameOfData's reply).
            self._last_frame = natnet.encode_frame(frame, self._version)
            size = self._wire_size = len(self._last_frame)
        if self._rng.random() < cfg.dropout_probability:
            self.counters.frames_dropped += 1
            return
        self._pending.append((now + cfg.latency_s, Carrier.wrap(frame, size)))


class CommandTap:
    """The AT datagrams a link encoded, each with the commands in it: the plant's firmware looks a
    datagram up here instead of decoding it. A datagram a fault corrupted is not found (its bytes
    changed) and is decoded as on the wire; a duplicated one is found twice, as it is decoded twice.
    """

    def __init__(self, keep: int = 512) -> None:
        # Insertion-ordered: the oldest is evicted; ``keep`` covers any delay the faults allow
        # (at most a few hundred milliseconds of 30 Hz ticks in flight).
        self._by_bytes: dict[bytes, tuple[SequencedCommand, ...]] = {}
        self._keep = keep
        self.hits = 0

    def record(self, datagram: bytes, commands: tuple[SequencedCommand, ...]) -> None:
        table = self._by_bytes
        table[datagram] = commands
        if len(table) > self._keep:
            del table[next(iter(table))]

    def get(self, datagram: bytes) -> tuple[SequencedCommand, ...] | None:
        found = self._by_bytes.get(datagram)
        if found is not None:
            self.hits += 1
        return found


@dataclass
class TappingEncoder(AtEncoder):
    """The link's AT encoder, recording what went into each single-datagram batch in ``tap``.

    The bytes are those of :class:`AtEncoder` (the link, its log and its counters see no change);
    the commands are the objects the decoder would return, since every command keeps its wire
    values (``Pcmd`` stores the float32 the wire carries). Batches spanning datagrams are not
    recorded: the firmware decodes those.
    """

    tap: CommandTap = field(default_factory=CommandTap)

    def encode(self, commands: Iterable[AtCommand]) -> list[bytes]:
        cmds = commands if type(commands) is list else list(commands)
        seq = self.next_seq
        datagrams = super().encode(cmds)
        if len(datagrams) == 1 and self.next_seq == seq + len(cmds):
            self.tap.record(datagrams[0], tuple(SequencedCommand(seq + i, c) for i, c in enumerate(cmds)))
        return datagrams


class TappedFirmware(Firmware):
    """The firmware, reading a datagram's commands from the :class:`CommandTap` when it is there."""

    tap: CommandTap | None = None

    def receive_at(self, data: bytes, now: float) -> AtDatagram:
        tap = self.tap
        commands = tap.get(data) if tap is not None else None
        if commands is None:
            return super().receive_at(data, now)
        self._c["datagrams"] += 1
        self.receive_commands(commands, now)
        return AtDatagram(commands=commands)


class ModelPlant(Emulator):
    """The emulator whose motion capture is delivered as frame objects (module docstring).

    Drive it as the lockstep emulator (:meth:`receive` for AT and navdata-trigger datagrams,
    :meth:`advance`, :meth:`get_timer`) and collect with :meth:`take_outputs`. AT datagrams
    encoded by a :class:`TappingEncoder` on :attr:`tap` reach the firmware without a decode.
    """

    firmware_class = TappedFirmware

    def __init__(
        self,
        config: EmulatorConfig | None = None,
        *,
        model: VehicleModel | None = None,
        model_factory: ModelFactory | None = None,
        motive: FakeMotive | None = None,
    ) -> None:
        if motive is not None and not isinstance(motive, FrameMotive):
            motive = FrameMotive(motive.config)
        super().__init__(config, model=model, model_factory=model_factory, motive=motive)
        if self.motive is not None and not isinstance(self.motive, FrameMotive):
            self.motive = FrameMotive(self.motive.config)
        self.frames_corrupted = 0
        self.tap = CommandTap()
        assert isinstance(self.firmware, TappedFirmware)
        self.firmware.tap = self.tap
        self._natnet_version = self.motive.config.version if self.motive is not None else natnet.V3_0

    def take_outputs(self, now: float) -> tuple[list[bytes], list[FrameOfData]]:
        """Navdata datagrams (to the trigger's source) and mocap frames due by ``now``."""
        self.advance(now)
        return self._collect(self._rel(now))

    def wait_outputs(self, now: float, until: float) -> tuple[float, list[bytes], list[FrameOfData]]:
        """From ``now``, go event by event (physics ticks and deliveries: the times the lockstep
        backend's loop visits, computed as it computes them) until navdata or a frame is due or
        ``until``; returns the time reached and what is due then.

        :meth:`take_outputs` then :meth:`get_timer` in one loop, without building empty lists on
        the ~2 of 3 visits where nothing is delivered (the plumbing was ~10 % of a flight)."""
        epoch = self._epoch
        if epoch is None:
            self.start(now)
            epoch = now
        dt = self._dt
        at_due = self.at_link.next_deadline
        nav_due = self.navdata_link.next_deadline
        mocap_due = self.mocap_link.next_deadline
        while True:
            self.advance(now)
            rel = now - epoch
            nav_next, mocap_next = nav_due(), mocap_due()
            if nav_next <= rel or mocap_next <= rel:
                navdata, frames = self._collect(rel)
                if navdata or frames:
                    return now, navdata, frames
                nav_next, mocap_next = nav_due(), mocap_due()
            if now >= until:
                return now, [], []
            nxt = epoch + min((self._tick + 1) * dt, at_due(), nav_next, mocap_next)
            target = until if until < nxt else nxt
            if target > now:
                now = target

    def _collect(self, rel: float) -> tuple[list[bytes], list[FrameOfData]]:
        navdata = self.navdata_link.deliver(rel)
        if self._dest is None:
            navdata = []  # nobody triggered the stream yet: sent into the void, as the emulator does
        frames: list[FrameOfData] = []
        for data in self.mocap_link.deliver(rel):
            payload = getattr(data, "payload", None)
            if isinstance(payload, FrameOfData):
                frames.append(payload)
                continue
            # A multi-body frame on the wire path, or a stand-in a fault corrupted (its bytes,
            # zeros with a flipped bit, are no frame: dropped as a receiver drops a bad datagram).
            try:
                message = natnet.decode_packet(data, self._natnet_version)
            except NatNetError:
                message = None
            if isinstance(message, FrameOfData):
                frames.append(message)
            else:
                self.frames_corrupted += 1
        return navdata, frames
