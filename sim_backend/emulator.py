"""The AR.Drone 2.0 emulator, sans-I/O: firmware + vehicle model + fixed-step physics (+ mocap).

``Emulator(config)`` never touches a socket or a clock. Datagrams come in with
:meth:`Emulator.receive` (port 5554 = navdata trigger, 5556 = AT commands), go out with
:meth:`Emulator.datagrams_to_send`, TCP 5559 text with :meth:`Emulator.take_control_output`, and
time moves only through the ``now`` arguments (:meth:`Emulator.advance`, :meth:`Emulator.get_timer`).
The same object therefore runs in lockstep (simulated clock, datagrams handed over in memory) and
behind :class:`sim_backend.server.EmulatorServer` (real clock, sockets), with the same bytes.

Time is kept as an integer physics tick count since the epoch (the ``now`` of the first call), so
nothing drifts: tick ``k`` is at ``k * physics_dt_s``; navdata goes out every ``13 * 5 ms`` (demo,
bootstrap) or every ``5 ms`` (full) of ticks, mocap frames every ``1 / mocap_rate_hz``. An input at
``now`` takes effect from the first tick after it. With ``record_inputs`` every input is logged
with its time relative to the epoch, and :func:`replay` feeds such a log to a fresh emulator:
both produce the same navdata bytes, which is how the lockstep/socket equivalence is tested.

Packets are built by :class:`NavdataPacketBuilder`: the options of the current
``general:navdata_options`` mask are encoded once with the navdata codec into a template (rebuilt
only when the mask changes) and each packet packs just the fields that follow the vehicle, then
the checksum. The bytes are exactly those of :func:`encode_options` (``encode_navdata`` over the
option dataclasses), which the unit tests check on random states and on whole flights; it is what
lets full navdata at 200 Hz run in lockstep far faster than real time.

Sign conventions at this boundary: the wire speaks the SDK's senses (PCMD roll > 0 = tilt right,
yaw > 0 = clockwise; navdata phi > 0 = right side down, psi clockwise, vy > 0 = to the right),
while the models (``sim_backend.models.common``) use the world frame x forward, y left, z up with
roll > 0 moving towards +y and yaw > 0 counter-clockwise. The emulator negates roll and yaw on the
way in and phi, psi, vy on the way out, so a client sees the emulated drone exactly as the real one.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import struct
import zlib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from ardrone_proto import navdata as nav
from ardrone_proto.constants import AT_PORT, NAVDATA_CKS_SIZE, NAVDATA_CKS_TAG, NAVDATA_PORT, NavdataTag
from ardrone_proto.natnet import DEFAULT_MULTICAST_GROUP
from sim_backend.faults import FaultConfig, FaultyLink
from sim_backend.firmware import Firmware, FirmwareConfig, NavdataMode
from sim_backend.models.common import SensorReadings, TruthState, VehicleInput, VehicleLimits, VehicleModel
from sim_backend.motive import FakeMotive, MotiveConfig, TruthPose
from sim_backend.shipped import shipped_dir

Address = tuple[str, int]
_Targets = list[tuple[Address, Address | None]]  # (destination, client or None) of mocap frames


# Enum members as plain class attributes: on Python 3.11 a member lookup such as
# ``CtrlState.FLYING`` goes through the enum's descriptor (~0.5 us, ten times a plain
# attribute), and every 5 ms physics tick reads several. Same objects, cheaper to reach.
class _NavdataMode:
    BOOTSTRAP = NavdataMode.BOOTSTRAP
    FULL = NavdataMode.FULL


_BASE_PERIOD_S = 0.005  # the firmware's 200 Hz navdata loop
_DEMO_DIVIDER = 13  # demo navdata = 200 Hz sub-sampled by 13 (about 15 Hz)


@dataclass(frozen=True)
class Outgoing:
    """A datagram to send: from the emulator's logical port ``src_port`` to ``dest``."""

    src_port: int
    dest: Address
    data: bytes


def _outgoing(src_port: int, dest: Address, data: bytes) -> Outgoing:
    """``Outgoing(src_port, dest, data)`` with the instance dict filled directly (per datagram; the
    frozen dataclass's __init__ sets each field through object.__setattr__). The same object."""
    out: Outgoing = object.__new__(Outgoing)
    out.__dict__.update(src_port=src_port, dest=dest, data=data)
    return out


@dataclass(frozen=True)
class InputEvent:
    """One input as the emulator saw it, at ``t_s`` seconds after its epoch."""

    t_s: float
    port: int
    data: bytes
    source: Address


@dataclass(frozen=True)
class EmulatorConfig:
    """How to build an emulator. Everything random is derived from ``seed``."""

    model: Literal["physical", "simplified"] = "physical"
    model_file: Path | None = None  # parameters YAML for the model; None = the model's defaults
    seed: int = 0
    physics_dt_s: float = 0.005
    firmware: FirmwareConfig = field(default_factory=FirmwareConfig)
    drone_config: Mapping[str, str] = field(default_factory=dict)  # initial config-key values
    initial_battery_percent: float | None = None
    at_faults: FaultConfig = field(default_factory=FaultConfig)
    navdata_faults: FaultConfig = field(default_factory=FaultConfig)
    mocap_faults: FaultConfig = field(default_factory=FaultConfig)
    mocap: Literal["none", "natnet"] = "none"
    natnet_version: str = "3.0"
    mocap_rate_hz: float = 100.0
    # How the built-in fake Motive delivers frames. Unicast (to each client after MODELDEF) is the
    # default here, which in-process callers with ephemeral ports rely on; real Motive's default,
    # multicast to ``mocap_multicast_group:DataPort`` (kept on the host by the server), is what
    # ``groundstation emulate`` serves by default.
    mocap_delivery: Literal["multicast", "unicast", "both"] = "unicast"
    mocap_multicast_group: str = DEFAULT_MULTICAST_GROUP
    record_inputs: bool = False
    gps_tag27: bool = False  # full mode: tag 27 as fw 2.4.8's 216-byte GPS block, not zimmu_3000

    def __post_init__(self) -> None:
        dt = self.physics_dt_s
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"physics_dt_s: must be > 0, got {dt!r}")
        ratio = _BASE_PERIOD_S / dt
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"physics_dt_s: {dt} s does not divide the 5 ms navdata period (use 5 ms / n)")
        if self.model not in ("physical", "simplified"):
            raise ValueError(f"model: got {self.model!r}, expected 'physical' or 'simplified'")
        if self.mocap not in ("none", "natnet"):
            raise ValueError(f"mocap: got {self.mocap!r}, expected 'natnet' or 'none'")
        if self.mocap != "none":
            rate = self.mocap_rate_hz
            if not (math.isfinite(rate) and rate > 0):
                raise ValueError(f"mocap_rate_hz: must be > 0, got {rate!r}")
            ticks = 1.0 / (rate * dt)
            if abs(ticks - round(ticks)) > 1e-9 or round(ticks) < 1:
                raise ValueError(
                    f"mocap_rate_hz: a {rate} Hz period is not a whole number of {dt} s physics steps"
                )
            if self.mocap_delivery not in ("multicast", "unicast", "both"):
                raise ValueError(
                    f"mocap_delivery: got {self.mocap_delivery!r}, expected 'multicast', 'unicast' or 'both'"
                )
            try:
                MotiveConfig(multicast_group=self.mocap_multicast_group)  # its validation, not a copy
            except ValueError as exc:
                raise ValueError(f"mocap_{exc}") from None
        if self.initial_battery_percent is not None and not 0 <= self.initial_battery_percent <= 100:
            raise ValueError("initial_battery_percent: expected 0..100")


ModelFactory = Callable[[EmulatorConfig, VehicleLimits], VehicleModel]

DEFAULT_SIMPLIFIED_PARAMS = shipped_dir("models") / "paper_fig6.yaml"
DEFAULT_PHYSICAL_PARAMS = shipped_dir("drones") / "ardrone2_indoor.yaml"


def _with_battery(params: Any, percent: float | None) -> Any:
    if percent is None or not hasattr(params, "battery"):
        return params
    return dataclasses.replace(params, battery=dataclasses.replace(params.battery, initial_percent=percent))


def default_model_factory(config: EmulatorConfig, limits: VehicleLimits) -> VehicleModel:
    """The physical or simplified model of ``config``, with its parameters file if given."""
    if config.model == "simplified":
        from sim_backend.models.simplified import SimplifiedModel, load_simplified_params

        sparams = load_simplified_params(config.model_file or DEFAULT_SIMPLIFIED_PARAMS)
        return SimplifiedModel(_with_battery(sparams, config.initial_battery_percent), limits, config.seed)
    physical: Any = importlib.import_module("sim_backend.models.physical")
    pparams = physical.load_physical_params(config.model_file or DEFAULT_PHYSICAL_PARAMS)
    model: VehicleModel = physical.PhysicalModel(
        _with_battery(pparams, config.initial_battery_percent), limits, config.seed
    )
    return model


_new = object.__new__


class Emulator:
    """One emulated drone; see the module docstring. Deterministic for a given config and inputs."""

    firmware_class: type[Firmware] = Firmware  # the model backend's plant swaps in a subclass

    def __init__(
        self,
        config: EmulatorConfig | None = None,
        *,
        model: VehicleModel | None = None,
        model_factory: ModelFactory | None = None,
        motive: FakeMotive | None = None,
    ) -> None:
        self.config = cfg = config if config is not None else EmulatorConfig()
        self.firmware = self.firmware_class(cfg.firmware, cfg.drone_config)
        limits = self.firmware.take_limits_change() or self.firmware.limits
        if model is None:
            model = (model_factory or default_model_factory)(cfg, limits)
        self.model: VehicleModel = model
        self.firmware.observe_battery(model.battery_percent)
        self._dt = cfg.physics_dt_s
        self._ticks_per_base = round(_BASE_PERIOD_S / self._dt)
        self._mocap_ticks = round(1.0 / (cfg.mocap_rate_hz * self._dt)) if cfg.mocap != "none" else 0
        self._epoch: float | None = None
        self._tick = 0  # ticks done; the state is that at time tick * dt
        self._sequence = 0  # navdata sequence of the last packet (first one sent is 1)
        self._dest: Address | None = None
        self._seed = cfg.seed
        self.at_link = FaultyLink(cfg.at_faults, seed=cfg.seed * 3 + 1)
        self.navdata_link = FaultyLink(cfg.navdata_faults, seed=cfg.seed * 3 + 2)
        self.mocap_link = FaultyLink(cfg.mocap_faults, seed=cfg.seed * 3 + 3)
        if motive is None and cfg.mocap == "natnet":
            motive = FakeMotive(
                MotiveConfig(
                    natnet_version="4.1" if cfg.natnet_version == "4.1" else "3.0",
                    rate_hz=cfg.mocap_rate_hz,
                    seed=cfg.seed,
                    delivery=cfg.mocap_delivery,
                    multicast_group=cfg.mocap_multicast_group,
                )
            )
        self.motive: FakeMotive | None = motive
        self._mocap_dest: list[Address] = []
        # The mocap targets while the fake Motive has no client: (config key, targets), reused.
        self._plain_deliveries: tuple[tuple[str, str, int, int] | None, _Targets] = (None, [])
        self.input_log: list[InputEvent] = []
        self._vinput = VehicleInput(motors_on=False)
        self._control_out: list[bytes] = []
        self._mocap_replies: list[Outgoing] = []
        self.packets_built = 0
        self._packet_builder: NavdataPacketBuilder | None = None
        self._last_wire: VehicleInput | None = None  # the last firmware input and its conversion
        self._last_vin = self._vinput
        # roll and pitch for the firmware without building a TruthState, if the model offers it.
        attitude = getattr(model, "attitude", None)
        self._attitude: Callable[[], tuple[float, float]] | None = attitude if callable(attitude) else None
        # Likewise the sensed altitude (no SensorReadings per tick) and the pose for the fake Motive
        # (no TruthState per frame), when the model offers them.
        # The altitude accessor only when the model's own class has it: a wrapper delegating by
        # __getattr__ (DisturbedModel) may draw noise in sensors(), which must keep happening.
        altitude = getattr(model, "sensed_altitude_m", None)
        own = callable(getattr(type(model), "sensed_altitude_m", None))
        self._altitude: Callable[[], float] | None = altitude if own and callable(altitude) else None
        # All the firmware's per-tick feedback in one call, under the same rule (the model's class).
        feedback = getattr(model, "firmware_feedback", None)
        own = callable(getattr(type(model), "firmware_feedback", None))
        self._feedback: Callable[[], tuple[float, bool, float, float, float]] | None = (
            feedback if own and callable(feedback) else None
        )
        pose = getattr(model, "pose_euler", None)
        self._pose: Callable[[], tuple[float, float, float, float, float, float, float]] | None = (
            pose if callable(pose) else None
        )

    # --- time -----------------------------------------------------------------------------

    def start(self, now: float) -> None:
        """Fix the epoch (time 0 of the emulation) at ``now``; later calls do nothing."""
        if self._epoch is None:
            self._epoch = now
            self.at_link.epoch = self.navdata_link.epoch = self.mocap_link.epoch = 0.0

    def _rel(self, now: float) -> float:
        if self._epoch is None:
            self.start(now)
        assert self._epoch is not None
        return now - self._epoch

    @property
    def time_s(self) -> float:
        """Emulation time of the current state (seconds since the epoch)."""
        return self._tick * self._dt

    def advance(self, now: float) -> None:
        """Integrate physics and run the firmware up to ``now`` (every tick at or before it)."""
        rel = self._rel(now)
        dt = self._dt
        at_link = self.at_link
        # Only receive() queues AT datagrams (a tick never does), so the next delivery is looked
        # up again only after one.
        due = at_link.next_deadline()
        do_tick = self._do_tick
        while True:
            t_tick = (self._tick + 1) * dt
            if due <= rel and due <= t_tick:
                for t_due, data in at_link.deliver_timed(due):
                    self.firmware.receive_at(data, t_due)
                due = at_link.next_deadline()
                continue
            if t_tick > rel:
                break
            do_tick(t_tick)
        # TCP 5559 output stays in the firmware until take_control_output() collects it.

    def get_timer(self) -> float:
        """The next time (same clock as ``now``) at which something is due: a tick or a delivery."""
        if self._epoch is None:
            return math.inf
        nxt = min(
            (self._tick + 1) * self._dt,
            self.at_link.next_deadline(),
            self.navdata_link.next_deadline(),
            self.mocap_link.next_deadline(),
        )
        return self._epoch + nxt

    def next_output_time(self) -> float:
        """The earliest time (same clock as ``now``) at which :meth:`datagrams_to_send` may return
        something: the next navdata tick (when streaming), the next mocap tick, or a delivery due on
        a link (AT deliveries included: they may change the navdata mode). Physics ticks between
        them send nothing, so a lockstep loop may sleep until then instead of waking every tick:
        :meth:`advance` runs every tick up to ``now`` in the same order however it is called."""
        if self._epoch is None:
            return math.inf
        k = self._tick
        nxt = min(
            self.at_link.next_deadline(), self.navdata_link.next_deadline(), self.mocap_link.next_deadline()
        )
        if self._mocap_replies:
            return self._epoch + min(nxt, k * self._dt)
        fw = self.firmware
        if fw.streaming and self._dest is not None:
            period = self._ticks_per_base * (1 if fw.navdata_mode is _NavdataMode.FULL else _DEMO_DIVIDER)
            nxt = min(nxt, (k // period + 1) * period * self._dt)
        if self._mocap_ticks and self.motive is not None:
            m = self._mocap_ticks
            nxt = min(nxt, (k // m + 1) * m * self._dt)
        return self._epoch + nxt

    def _do_tick(self, t: float) -> None:
        fw = self.firmware
        model = self.model
        feedback = self._feedback
        if feedback is not None:
            altitude_m, landed, battery, roll_rad, pitch_rad = feedback()
        else:
            altitude = self._altitude
            altitude_m = altitude() if altitude is not None else model.sensors().altitude_m
            attitude = self._attitude
            if attitude is None:
                truth = model.truth()
                roll_rad, pitch_rad = truth.roll_rad, truth.pitch_rad
            else:
                roll_rad, pitch_rad = attitude()
            landed, battery = model.landed, model.battery_percent
        # Firmware.step(t, VehicleFeedback(...)) without building the feedback object.
        wire = fw.step_values(t, altitude_m, landed, battery, roll_rad, pitch_rad)
        if fw.limits_dirty:  # take_limits_change() has new limits (a plain flag: per tick)
            limits = fw.take_limits_change()
            if limits is not None:
                _apply_limits(model, limits)
        # SDK senses -> model senses (module docstring). The firmware repeats the same input for
        # long stretches (and then hands out the same object), so the last conversion is kept,
        # found by identity. A new one is built with its instance dict filled directly: the wire
        # input is already checked and clamped, and negating keeps it so (VehicleInput's
        # __post_init__ would leave every value as it is).
        if wire is self._last_wire:
            vin = self._last_vin
        else:
            vin = _new(VehicleInput)
            vin.__dict__.update(
                roll=-wire.roll,
                pitch=wire.pitch,
                gaz=wire.gaz,
                yaw=-wire.yaw,
                hover=wire.hover,
                motors_on=wire.motors_on,
            )
            self._last_wire = wire
            self._last_vin = vin
        self._vinput = vin
        model.step(self._dt, vin)
        self._tick += 1
        k = self._tick
        period = self._ticks_per_base * (1 if fw.navdata_mode is _NavdataMode.FULL else _DEMO_DIVIDER)
        if k % period == 0 and fw.streaming and self._dest is not None:
            self.navdata_link.send(self._build_navdata(model.sensors()), t)
        if self._mocap_ticks and k % self._mocap_ticks == 0 and self.motive is not None:
            pose = self._pose
            if pose is not None:
                frames = self.motive.step_euler(t, *pose())  # no TruthPose per frame
            else:
                frames = self.motive.step(t, _truth_pose(model.truth()))
            for data in frames:
                self.mocap_link.send(data, t)

    # --- inputs / outputs -----------------------------------------------------------------

    def receive(self, port: int, data: bytes, source: Address, now: float) -> None:
        """A datagram from ``source`` arrived on the emulator's ``port`` (5554 or 5556) at ``now``."""
        self.advance(now)
        rel = self._rel(now)
        if self.config.record_inputs:
            self.input_log.append(InputEvent(rel, port, bytes(data), source))
        if self.motive is not None and port == self.motive.config.command_port:
            self._mocap_replies.extend(
                Outgoing(port, source, reply) for reply in self.motive.handle_command(data, source, rel)
            )
        elif port == NAVDATA_PORT:
            self._dest = source  # navdata goes to whoever triggered it last
            self.firmware.navdata_trigger(rel)
        elif port == AT_PORT:
            self.at_link.send(bytes(data), rel)
            for t_due, payload in self.at_link.deliver_timed(rel):
                self.firmware.receive_at(payload, t_due)
        else:
            raise ValueError(
                f"port: the emulator receives on {NAVDATA_PORT}, {AT_PORT} and mocap, not {port}"
            )

    def add_mocap_destination(self, dest: Address) -> None:
        if dest not in self._mocap_dest:
            self._mocap_dest.append(dest)

    def datagrams_to_send(self, now: float) -> list[Outgoing]:
        """Everything due by ``now``: navdata (from 5554 to the trigger's source) and mocap frames
        (to ``group:DataPort`` when the fake Motive multicasts, and to its unicast clients)."""
        self.advance(now)
        rel = self._rel(now)
        if (
            not self._mocap_replies
            and self.navdata_link.next_deadline() > rel
            and self.mocap_link.next_deadline() > rel
        ):
            return []  # nothing due (most calls of a lockstep loop)
        return self._due_datagrams(rel)

    def _due_datagrams(self, rel: float) -> list[Outgoing]:
        """:meth:`datagrams_to_send` after its :meth:`advance`, at ``rel`` since the epoch."""
        out: list[Outgoing] = []
        dest = self._dest
        nav_q = self.navdata_link.queue
        if nav_q and nav_q[0][0] <= rel:  # (deliver() of nothing due: an empty list, skipped)
            for data in self.navdata_link.deliver(rel):
                if dest is not None:
                    out.append(_outgoing(NAVDATA_PORT, dest, data))
        if self._mocap_replies:
            out.extend(self._mocap_replies)
            self._mocap_replies.clear()
        mocap_q = self.mocap_link.queue
        mocap = self.mocap_link.deliver(rel) if mocap_q and mocap_q[0][0] <= rel else None
        if mocap and self.motive is not None:
            port = self.motive.config.data_port
            mcfg = self.motive.config
            group: list[Address] = [] if mcfg.delivery == "unicast" else [(mcfg.multicast_group, port)]
            self.motive.expire_clients(rel)
            key = (mcfg.delivery, mcfg.multicast_group, port, len(self._mocap_dest))
            if not self.motive.clients and self._plain_deliveries[0] == key:
                deliveries = self._plain_deliveries[1]  # no client: the same targets as last frame
            else:
                deliveries = [(d, None) for d in group] + list(self.motive.unicast_deliveries())
                taken = {t for t, _c in deliveries}
                deliveries += [(d, None) for d in self._mocap_dest if d not in taken]
                if not self.motive.clients:
                    self._plain_deliveries = (key, deliveries)
            for data in mocap:
                for dest, client in deliveries:
                    payload = data if client is None else self.motive.frame_for(client, data)
                    out.append(_outgoing(port, dest, payload))
        return out

    def wait_datagrams(self, now: float, until: float) -> tuple[float, list[Outgoing]]:
        """The lockstep wait loop in one call: :meth:`datagrams_to_send` at ``now``, then at each
        ``min(until, next_output_time())`` after it, until something is sent or ``until`` is
        reached; returns the time reached and what is sent then. The same times are visited, in
        the same order, as by calling the two methods in that loop (so the same state and bytes),
        without the calls and empty lists of the ~2 of 3 visits where nothing is due."""
        if self._epoch is None:
            self.start(now)
        epoch = self._epoch
        assert epoch is not None
        dt = self._dt
        inf = math.inf
        at_link = self.at_link
        # The links' heaps, read in place: queue[0][0] is next_deadline() (several per tick).
        at_q = at_link.queue
        nav_q = self.navdata_link.queue
        mocap_q = self.mocap_link.queue
        fw = self.firmware
        do_tick = self._do_tick
        mocap_ticks = self._mocap_ticks if self.motive is not None else 0
        full = _NavdataMode.FULL
        while True:
            rel = now - epoch
            # advance(now), inline (its loop: AT deliveries and ticks in time order).
            due = at_q[0][0] if at_q else inf
            while True:
                t_tick = (self._tick + 1) * dt
                if due <= rel and due <= t_tick:
                    for t_due, data in at_link.deliver_timed(due):
                        fw.receive_at(data, t_due)
                    due = at_q[0][0] if at_q else inf
                    continue
                if t_tick > rel:
                    break
                do_tick(t_tick)
            if self._mocap_replies or (nav_q and nav_q[0][0] <= rel) or (mocap_q and mocap_q[0][0] <= rel):
                out = self._due_datagrams(rel)
                if out:
                    return now, out
            if now >= until:
                return now, []
            # next_output_time(), inline (the same expressions in the same order).
            # min(a, b) as ``b if b < a else a``: the builtin's own rule (the first of equal
            # values), without a call (several per visit).
            k = self._tick
            nxt = at_q[0][0] if at_q else inf
            if nav_q and nav_q[0][0] < nxt:
                nxt = nav_q[0][0]
            if mocap_q and mocap_q[0][0] < nxt:
                nxt = mocap_q[0][0]
            if self._mocap_replies:
                if k * dt < nxt:
                    nxt = k * dt
            else:
                if fw.streaming and self._dest is not None:
                    period = self._ticks_per_base * (1 if fw.navdata_mode is full else _DEMO_DIVIDER)
                    t_nav = (k // period + 1) * period * dt
                    if t_nav < nxt:
                        nxt = t_nav
                if mocap_ticks:
                    t_mocap = (k // mocap_ticks + 1) * mocap_ticks * dt
                    if t_mocap < nxt:
                        nxt = t_mocap
            nxt = epoch + nxt
            target = until if not nxt < until else nxt  # min(until, nxt)
            if target > now:  # the simulated clock never goes back
                now = target

    def take_control_output(self) -> list[bytes]:
        """TCP 5559 bytes (config dumps on CTRL 4, custom lists on CTRL 6) to write to clients."""
        self._collect_control()
        out, self._control_out = self._control_out, []
        return out

    def _collect_control(self) -> None:
        self._control_out.extend(self.firmware.take_control_output())

    def truth(self) -> TruthState:
        return self.model.truth()

    @property
    def navdata_sequence(self) -> int:
        return self._sequence

    @property
    def navdata_destination(self) -> Address | None:
        return self._dest

    # --- navdata --------------------------------------------------------------------------

    def _build_navdata(self, sensors: SensorReadings) -> bytes:
        """The next navdata packet for the state whose ``sensors`` were read this tick."""
        fw = self.firmware
        self._sequence += 1
        self.packets_built += 1
        state = fw.state_word
        if fw.navdata_mode is _NavdataMode.BOOTSTRAP:
            return nav.encode_bootstrap(state, self._sequence)
        mask = fw.navdata_mask
        builder = self._packet_builder
        if builder is None or builder.mask != mask:
            # Re-planned only when general:navdata_options changes (gps_tag27 is fixed per emulator).
            builder = self._packet_builder = NavdataPacketBuilder(mask, gps_tag27=self.config.gps_tag27)
        return builder.build(
            state,
            self._sequence,
            sensors,
            flight_state=int(fw.major),
            minor_state=int(fw.minor),
            time_s=self.time_s,
            vinput=self._vinput,
        )

    def _demo(self, s: SensorReadings) -> nav.Demo:
        fw = self.firmware
        return demo_of(s, int(fw.major), int(fw.minor))


def demo_of(s: SensorReadings, flight_state: int, minor_state: int) -> nav.Demo:
    """The demo option for sensor readings ``s`` (model senses -> SDK senses: phi, psi, vy negated)."""
    return nav.Demo(
        flight_state=flight_state,
        minor_state=minor_state,
        battery_percent=round(max(0.0, min(100.0, s.battery_percent))),
        theta_rad=s.theta_rad,
        phi_rad=-s.phi_rad,
        psi_rad=-s.psi_rad,
        altitude_m=s.altitude_m,
        vx_mps=s.vx_body_mps,
        vy_mps=-s.vy_body_mps,
        vz_mps=s.vz_mps,
    )


def _truth_pose(t: TruthState) -> TruthPose:
    """World pose with the ZYX (yaw, pitch, roll) attitude as a quaternion, for the fake Motive."""
    return _pose_of_euler(t.t, t.x_m, t.y_m, t.z_m, t.roll_rad, t.pitch_rad, t.yaw_rad)


def _pose_of_euler(
    t: float, x: float, y: float, z: float, roll: float, pitch: float, yaw: float
) -> TruthPose:
    """:func:`_truth_pose` from the values (what ``model.pose_euler()`` returns)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return TruthPose(
        t,
        x,
        y,
        z,
        qx=sr * cp * cy - cr * sp * sy,
        qy=cr * sp * cy + sr * cp * sy,
        qz=cr * cp * sy - sr * sp * cy,
        qw=cr * cp * cy + sr * sp * sy,
    )


def _apply_limits(model: VehicleModel, limits: VehicleLimits) -> None:
    setter = getattr(model, "set_limits", None)
    if callable(setter):
        setter(limits)
    elif hasattr(model, "limits"):
        model.limits = limits


# Tag -> option class of SDK 2.0 (tags 0..27); tag 27 is the 12-byte zimmu block, or with
# ``gps_tag27`` the 216-byte GPS block of firmware 2.4.8 (what node-ar-drone 0.3.3 expects).
_STATIC_CLASSES: dict[int, type[Any]] = {
    NavdataTag.GYROS_OFFSETS: nav.GyrosOffsets,
    NavdataTag.REFERENCES: nav.References,
    NavdataTag.TRIMS: nav.Trims,
    NavdataTag.RC_REFERENCES: nav.RcReferences,
    NavdataTag.VISION_RAW: nav.VisionRaw,
    NavdataTag.VISION_OF: nav.VisionOf,
    NavdataTag.VISION: nav.Vision,
    NavdataTag.VISION_PERF: nav.VisionPerf,
    NavdataTag.TRACKERS_SEND: nav.TrackersSend,
    NavdataTag.VISION_DETECT: nav.VisionDetect,
    NavdataTag.WATCHDOG: nav.Watchdog,
    NavdataTag.ADC_DATA_FRAME: nav.AdcDataFrame,
    NavdataTag.VIDEO_STREAM: nav.VideoStream,
    NavdataTag.GAMES: nav.Games,
    NavdataTag.PRESSURE_RAW: nav.PressureRaw,
    NavdataTag.MAGNETO: nav.Magneto,
    NavdataTag.WIND_SPEED: nav.WindSpeed,
    NavdataTag.KALMAN_PRESSURE: nav.KalmanPressure,
    NavdataTag.HDVIDEO_STREAM: nav.HdvideoStream,
    NavdataTag.WIFI: nav.Wifi,
    NavdataTag.ZIMMU_3000: nav.Zimmu3000,
}
_STATIC_CACHE: dict[tuple[int, bool], nav.RawOption] = {}
_PHYS_1G = nav.RawOption(
    NavdataTag.PHYS_MEASURES, nav.encode_option(nav.PhysMeasures(phys_accs=(0.0, 0.0, -1000.0)))[4:]
)
_PWM_CACHE: dict[int, nav.RawOption] = {}
_DEMO_ONLY_MASK = (1 << NavdataTag.DEMO) | (1 << NavdataTag.VISION_DETECT)
_SDK20_TAGS = range(28)


def _static_option(tag: int, gps_tag27: bool) -> nav.RawOption:
    """An option that never changes, encoded once with the navdata codec and kept as bytes."""
    key = (tag, gps_tag27)
    cached = _STATIC_CACHE.get(key)
    if cached is None:
        cls = nav.Gps if (tag == NavdataTag.ZIMMU_3000 and gps_tag27) else _STATIC_CLASSES[tag]
        option = cls(link_quality=1) if cls is nav.Wifi else cls()
        cached = nav.RawOption(tag, nav.encode_option(option)[4:])
        _STATIC_CACHE[key] = cached
    return cached


def encode_options(
    state: int,
    sequence: int,
    mask: int,
    *,
    demo: nav.Demo,
    sensors: SensorReadings,
    time_s: float,
    vinput: VehicleInput,
    gps_tag27: bool = False,
) -> bytes:
    """A navdata packet carrying the options selected by ``mask`` (``general:navdata_options``).

    Options are in tag order, as in the real full-mode capture; demo, time, raw_measures,
    euler_angles, pwm and altitude follow the vehicle, the others are what an idle drone sends.
    """
    if mask & _DEMO_ONLY_MASK == _DEMO_ONLY_MASK and mask & ((1 << 28) - 1) == _DEMO_ONLY_MASK:
        return nav.encode_demo_packet(state, sequence, demo)
    options: list[nav.NavdataOption] = []
    for tag in _SDK20_TAGS:
        if not mask & (1 << tag):
            continue
        if tag == NavdataTag.DEMO:
            options.append(demo)
        elif tag == NavdataTag.TIME:
            whole = int(time_s)
            options.append(nav.Time(seconds=whole % 2048, microseconds=int((time_s - whole) * 1e6)))
        elif tag == NavdataTag.RAW_MEASURES:
            # 12.6 V full to 9.0 V (general:vbat_min) empty, roughly linear in percent.
            vbat_mv = round(9000 + 36 * max(0.0, min(100.0, sensors.battery_percent)))
            options.append(nav.RawMeasures(vbat_raw=vbat_mv, alt_temp_raw=round(sensors.altitude_m * 1000)))
        elif tag == NavdataTag.PHYS_MEASURES:
            options.append(_PHYS_1G)
        elif tag == NavdataTag.EULER_ANGLES:
            options.append(
                nav.EulerAngles(
                    theta_a=math.degrees(demo.theta_rad) * 1000.0, phi_a=math.degrees(demo.phi_rad) * 1000.0
                )
            )
        elif tag == NavdataTag.PWM:
            level = 0 if not vinput.motors_on else max(0, min(255, round(160 + 60 * vinput.gaz)))
            pwm = _PWM_CACHE.get(level)
            if pwm is None:
                # Few distinct levels: encode each once with the codec, then reuse the bytes.
                raw = nav.encode_option(nav.Pwm(motor1=level, motor2=level, motor3=level, motor4=level))
                pwm = _PWM_CACHE[level] = nav.RawOption(NavdataTag.PWM, raw[4:])
            options.append(pwm)
        elif tag == NavdataTag.MAGNETO:
            # The compass heading follows psi (degrees; the capture's heading_fusion_unwrapped is
            # psi / 1000 of the demo option), calibrated.
            psi_deg = math.degrees(demo.psi_rad)
            options.append(
                nav.Magneto(
                    heading_unwrapped=psi_deg,
                    heading_gyro_unwrapped=psi_deg,
                    heading_fusion_unwrapped=psi_deg,
                    magneto_calibration_ok=1,
                )
            )
        elif tag == NavdataTag.ALTITUDE:
            mm = round(demo.altitude_m * 1000.0)
            options.append(
                nav.Altitude(altitude_vision=mm, altitude_vz=demo.vz_mps * 1000.0, altitude_raw=mm)
            )
        else:
            options.append(_static_option(tag, gps_tag27))
    return nav.encode_navdata(state, sequence, options)


_OPT_HEADER = struct.Struct("<HH")
_CKS = struct.Struct("<HHI")
_U32 = struct.Struct("<I")
_I32 = struct.Struct("<i")
_HEADER_STATE_SEQ = struct.Struct("<II")  # state and sequence, @4 of the navdata header
_DEMO_DYNAMIC = struct.Struct("<IIfffifff")  # ctrl_state .. vz, @4 of navdata_demo_t
_EULER = struct.Struct("<ff")
_PWM_MOTORS = struct.Struct("<BBBB")
_MAG_HEADINGS = struct.Struct("<fff")
_ALTITUDE_DYNAMIC = struct.Struct("<ifi")  # altitude_vision, altitude_vz, altitude_ref (kept 0)
_RAD_TO_MDEG = 180000.0 / math.pi  # the demo codec's unit conversion, applied in the same order
_ZERO_SENSORS = SensorReadings(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
_IDLE_INPUT = VehicleInput(motors_on=False)


class NavdataPacketBuilder:
    """The packets of :func:`encode_options` for one ``navdata_options`` mask, fast.

    The packet is encoded once with the navdata codec (all options in tag order, checksum last)
    as a template and cut into the static runs between the fields that follow the vehicle (header
    state/sequence, demo, time, raw_measures vbat/altitude, euler angles, pwm motors, altitude).
    :meth:`build` packs only those fields with precompiled structs and joins them with the static
    runs; the checksum is the static runs' byte sum (computed once) plus the packed fields' sum.
    The result is byte-for-byte what :func:`encode_options` (hence ``encode_navdata``) gives for
    the same inputs, about 10x faster.
    """

    def __init__(self, mask: int, *, gps_tag27: bool = False) -> None:
        self.mask = mask
        self.gps_tag27 = gps_tag27
        template = encode_options(
            0,
            0,
            mask,
            demo=demo_of(_ZERO_SENSORS, 0, 0),
            sensors=_ZERO_SENSORS,
            time_s=0.0,
            vinput=_IDLE_INPUT,
            gps_tag27=gps_tag27,
        )
        cks_at = len(template) - 8
        offsets: dict[int, int] = {}
        pos = 16
        while pos < cks_at:
            tag, size = _OPT_HEADER.unpack_from(template, pos)
            offsets[tag] = pos
            pos += size
        self._has_demo = NavdataTag.DEMO in offsets
        self._has_time = NavdataTag.TIME in offsets
        self._has_raw = NavdataTag.RAW_MEASURES in offsets
        self._has_euler = NavdataTag.EULER_ANGLES in offsets
        self._has_pwm = NavdataTag.PWM in offsets
        self._has_alt = NavdataTag.ALTITUDE in offsets
        self._has_mag = NavdataTag.MAGNETO in offsets
        # (offset, length) of every dynamic field, in wire order (tag order = offset order).
        regions: list[tuple[int, int]] = [(4, _HEADER_STATE_SEQ.size)]
        for tag, rel, size in (
            (NavdataTag.DEMO, 4, _DEMO_DYNAMIC.size),
            (NavdataTag.TIME, 4, 4),
            (NavdataTag.RAW_MEASURES, 20, 4),  # vbat_raw
            (NavdataTag.RAW_MEASURES, 46, 4),  # alt_temp_raw
            (NavdataTag.EULER_ANGLES, 4, _EULER.size),
            (NavdataTag.PWM, 4, _PWM_MOTORS.size),
            (NavdataTag.ALTITUDE, 4, _ALTITUDE_DYNAMIC.size),
            (NavdataTag.ALTITUDE, 16, 4),  # altitude_raw
            (NavdataTag.MAGNETO, 46, _MAG_HEADINGS.size),  # heading, gyro and fusion headings
        ):
            if tag in offsets:
                regions.append((offsets[tag] + rel, size))
        if sum(size for _off, size in regions) > 256:
            raise AssertionError("the dynamic fields outgrew build()'s one-call byte sum")
        statics: list[bytes] = []
        pos = 0
        for off, size in regions:
            statics.append(template[pos:off])
            pos = off + size
        statics.append(template[pos:cks_at])
        self._static_sum = sum(nav.checksum_of(run) for run in statics)
        # parts[0::2] are the static runs; build() drops the packed fields into parts[1::2].
        self._parts: list[bytes] = [b""] * (2 * len(statics) - 1)
        self._parts[0::2] = statics
        self.size = len(template)

    def build(
        self,
        state: int,
        sequence: int,
        sensors: SensorReadings,
        *,
        flight_state: int,
        minor_state: int,
        time_s: float,
        vinput: VehicleInput,
    ) -> bytes:
        """One packet; the same bytes as ``encode_options`` with ``demo_of(sensors, ...)``."""
        try:
            dyn = [_HEADER_STATE_SEQ.pack(state, sequence)]
        except struct.error as exc:
            raise ValueError(f"navdata header value out of the u32 range ({exc})") from exc
        s = sensors
        theta = s.theta_rad
        phi = -s.phi_rad
        altitude_m = s.altitude_m
        vz = s.vz_mps
        battery = s.battery_percent
        if self._has_demo:
            dyn.append(
                _DEMO_DYNAMIC.pack(
                    (flight_state << 16) | minor_state,
                    round(max(0.0, min(100.0, battery))),
                    theta * _RAD_TO_MDEG,
                    phi * _RAD_TO_MDEG,
                    -s.psi_rad * _RAD_TO_MDEG,
                    round(altitude_m * 1000.0),
                    s.vx_body_mps * 1000.0,
                    -s.vy_body_mps * 1000.0,
                    vz * 1000.0,
                )
            )
        if self._has_time:
            whole = int(time_s)
            dyn.append(_U32.pack(((whole % 2048) << 21) | (int((time_s - whole) * 1e6) & 0x1FFFFF)))
        if self._has_raw:
            dyn.append(_U32.pack(round(9000 + 36 * max(0.0, min(100.0, battery)))))
            dyn.append(_I32.pack(round(altitude_m * 1000)))
        if self._has_euler:
            dyn.append(_EULER.pack(math.degrees(theta) * 1000.0, math.degrees(phi) * 1000.0))
        if self._has_pwm:
            level = max(0, min(255, round(160 + 60 * vinput.gaz))) if vinput.motors_on else 0
            dyn.append(_PWM_MOTORS.pack(level, level, level, level))
        if self._has_alt:
            mm = round(altitude_m * 1000.0)
            dyn.append(_ALTITUDE_DYNAMIC.pack(mm, vz * 1000.0, 0))
            dyn.append(_I32.pack(mm))
        if self._has_mag:
            psi_deg = math.degrees(-s.psi_rad)
            dyn.append(_MAG_HEADINGS.pack(psi_deg, psi_deg, psi_deg))
        parts = self._parts
        parts[1::2] = dyn
        # The fields are at most 96 bytes: adler32's first half (started at 0) is their exact
        # byte sum below 257 bytes (checksum_of's own trick, in one call).
        cks = (self._static_sum + (zlib.adler32(b"".join(dyn), 0) & 0xFFFF)) & 0xFFFFFFFF
        return b"".join(parts) + _CKS.pack(NAVDATA_CKS_TAG, NAVDATA_CKS_SIZE, cks)


class CodecPathEmulator(Emulator):
    """The emulator with every packet built by :func:`encode_options` (``encode_navdata``): the
    reference the fast packet builder must equal byte for byte, and the benchmark's baseline."""

    def _build_navdata(self, sensors: SensorReadings) -> bytes:
        fw = self.firmware
        self._sequence += 1
        if fw.navdata_mode is _NavdataMode.BOOTSTRAP:
            return nav.encode_bootstrap(int(fw.state), self._sequence)
        return encode_options(
            int(fw.state),
            self._sequence,
            fw.navdata_mask,
            demo=demo_of(sensors, int(fw.major), int(fw.minor)),
            sensors=sensors,
            time_s=self.time_s,
            vinput=self._vinput,
            gps_tag27=self.config.gps_tag27,
        )


def replay(
    config: EmulatorConfig,
    events: Iterable[InputEvent],
    until_s: float,
    *,
    model_factory: ModelFactory | None = None,
) -> list[bytes]:
    """Feed a recorded input log to a fresh emulator in lockstep; the navdata payloads it sends."""
    emu = Emulator(config, model_factory=model_factory)
    emu.start(0.0)
    out: list[bytes] = []
    for ev in events:
        out.extend(o.data for o in emu.datagrams_to_send(ev.t_s) if o.src_port == NAVDATA_PORT)
        emu.receive(ev.port, ev.data, ev.source, ev.t_s)
    out.extend(o.data for o in emu.datagrams_to_send(until_s) if o.src_port == NAVDATA_PORT)
    return out
