"""Backends: what the ground station talks to. One registry, four names.

| name | talks to | clock |
|---|---|---|
| ``drone`` | a real AR.Drone 2.0 (UDP 5554/5556) and the lab's motion capture | real |
| ``sim`` | the emulator, started here, over loopback UDP on real sockets (+ a fake Motive) | real |
| ``lockstep`` | the same emulator in this process, datagrams passed in memory | simulated |
| ``model`` | that emulator with mocap frames as objects (sweeps; ``backends_model``) | simulated |

Constructors do no I/O; :meth:`Backend.open` does. Together with :mod:`groundstation.runner` these
are the only places that own sockets, threads or a clock.
"""

from __future__ import annotations

import selectors
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Protocol

from ardrone_proto.constants import AT_PORT, DRONE_DEFAULT_IP, NAVDATA_PORT, VIDEO_PORT
from ardrone_proto.link import Channel
from groundstation.clock import Clock, RealClock, SimClock
from groundstation.errors import UserError
from groundstation.mocap import MocapClient, MocapConfig, NatNetReceiver, Pose, open_mocap
from sim_backend.emulator import Emulator, EmulatorConfig, ModelFactory
from sim_backend.faults import FaultConfig
from sim_backend.models.common import TruthState
from sim_backend.motive import MotiveConfig
from sim_backend.server import EmulatorServer

Address = tuple[str, int]
ModelName = Literal["physical", "simplified"]

_LOOPBACK = "127.0.0.1"
# Logical addresses of the ground station inside the lockstep world (no socket is bound).
_GS_NAVDATA_ADDR: Address = (_LOOPBACK, 45554)
_GS_AT_ADDR: Address = (_LOOPBACK, 45556)
_GS_MOCAP_ADDR: Address = (_LOOPBACK, 41511)


_new = object.__new__


@dataclass(frozen=True)
class Received:
    """What arrived while the runner waited: raw navdata datagrams and decoded mocap poses."""

    navdata: list[tuple[bytes, Address]] = field(default_factory=list)
    poses: list[Pose] = field(default_factory=list)


@dataclass(frozen=True)
class SimOptions:
    """How the emulated drone of the ``sim`` and ``lockstep`` backends is built."""

    model: ModelName = "simplified"
    model_file: Path | None = None
    seed: int = 0
    mocap_rate_hz: float = 100.0
    mocap_noise_std_m: float = 0.0
    mocap_latency_s: float = 0.0
    mocap_uptime_s: float = 0.0  # the fake Motive's clock at the emulation's start (its frame times)
    natnet_version: Literal["3.0", "4.1"] = "3.0"
    at_faults: FaultConfig = field(default_factory=FaultConfig)
    navdata_faults: FaultConfig = field(default_factory=FaultConfig)
    mocap_faults: FaultConfig = field(default_factory=FaultConfig)
    mocap_invalid_windows: tuple[tuple[float, float], ...] = ()
    initial_battery_percent: float | None = None
    wind_mps: tuple[float, float] = (0.0, 0.0)
    # Builds the vehicle model instead of ``model``/``model_file`` (robustness studies use it to fly
    # perturbed plants); must be picklable for process-pool sweeps (a module-level callable).
    model_factory: ModelFactory | None = None
    video: bool = False  # serve the emulator's camera on a free TCP port (fly --video)
    # A real room (issue 11): gusts on top of the wind, navdata speed noise (total std).
    gust_mps: float = 0.0
    navdata_noise_std_mps: float = 0.0

    def emulator_config(self) -> EmulatorConfig:
        return EmulatorConfig(
            model=self.model,
            model_file=self.model_file,
            seed=self.seed,
            at_faults=self.at_faults,
            navdata_faults=self.navdata_faults,
            mocap_faults=self.mocap_faults,
            mocap="natnet",
            natnet_version=self.natnet_version,
            mocap_rate_hz=self.mocap_rate_hz,
            initial_battery_percent=self.initial_battery_percent,
        )

    def motive_config(self, *, command_port: int = 1510, data_port: int = 1511) -> MotiveConfig:
        return MotiveConfig(
            natnet_version=self.natnet_version,
            rigid_body_id=1,
            rigid_body_name="ardrone",
            rate_hz=self.mocap_rate_hz,
            position_noise_std_m=self.mocap_noise_std_m,
            latency_s=self.mocap_latency_s,
            uptime_s=self.mocap_uptime_s,
            invalid_windows=self.mocap_invalid_windows,
            seed=self.seed,
            delivery="unicast",
            command_port=command_port,
            data_port=data_port,
        )

    def build_emulator(
        self, *, command_port: int = 1510, data_port: int = 1511, cls: type[Emulator] = Emulator
    ) -> Emulator:
        """The emulated drone; ``cls``: an Emulator subclass (the model backend's plant)."""
        from sim_backend.models.disturbances import DisturbanceFactory
        from sim_backend.motive import FakeMotive

        factory = self.model_factory
        if self.gust_mps > 0.0 or self.navdata_noise_std_mps > 0.0:
            factory = DisturbanceFactory(factory, self.gust_mps, self.navdata_noise_std_mps)
        emulator = cls(
            self.emulator_config(),
            model_factory=factory,
            motive=FakeMotive(self.motive_config(command_port=command_port, data_port=data_port)),
        )
        if self.wind_mps != (0.0, 0.0):
            emulator.model.set_wind(*self.wind_mps)
        return emulator


class Backend(Protocol):
    """The runner's view of a drone: send AT / navdata-trigger bytes, wait for what comes back."""

    name: str
    clock: Clock
    drone_ip: str
    navdata_port: int
    at_port: int
    mocap_config: MocapConfig

    def open(self) -> None: ...

    def close(self) -> None: ...

    def send(self, channel: Channel, data: bytes, now: float) -> None: ...

    def wait(self, until: float) -> Received:
        """Return as soon as something arrived, or at ``until`` (the runner's next deadline)."""
        ...

    def truth(self) -> TruthState | None:
        """The emulated drone's true state (None for a real drone)."""
        ...


# --- real sockets ------------------------------------------------------------------------------


class _SocketBackend:
    """Navdata and AT over UDP sockets on ephemeral local ports, mocap through a client."""

    name = "socket"

    def __init__(self, drone_ip: str, navdata_port: int, at_port: int, mocap_config: MocapConfig) -> None:
        self.clock: Clock = RealClock()
        self.drone_ip = drone_ip
        self.navdata_port = navdata_port
        self.at_port = at_port
        self.mocap_config = mocap_config
        self.video_port: int | None = VIDEO_PORT  # TCP live video (None: not served)
        self._nav_sock: socket.socket | None = None
        self._at_sock: socket.socket | None = None
        self._sel: selectors.BaseSelector | None = None
        self._mocap: MocapClient | None = None
        self.send_errors = 0

    def _local_bind_ip(self) -> str:
        return _LOOPBACK if self.drone_ip.startswith("127.") else "0.0.0.0"

    def open(self) -> None:
        bind_ip = self._local_bind_ip()
        self._nav_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._nav_sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._nav_sock.bind((bind_ip, 0))  # ephemeral: several drones at once (ardrone_autonomy #56)
        self._nav_sock.setblocking(False)
        self._at_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._at_sock.bind((bind_ip, 0))
        self._at_sock.setblocking(False)
        self._sel = selectors.DefaultSelector()
        self._sel.register(self._nav_sock, selectors.EVENT_READ)
        self._mocap = open_mocap(self.mocap_config)
        if self._mocap is not None:
            self._mocap.open()

    def close(self) -> None:
        if self._mocap is not None:
            self._mocap.close()
            self._mocap = None
        if self._sel is not None:
            self._sel.close()
            self._sel = None
        for sock in (self._nav_sock, self._at_sock):
            if sock is not None:
                sock.close()
        self._nav_sock = self._at_sock = None

    def send(self, channel: Channel, data: bytes, now: float) -> None:
        if channel == "navdata":
            sock, port = self._nav_sock, self.navdata_port
        else:
            sock, port = self._at_sock, self.at_port
        if sock is None:
            raise RuntimeError("the backend is not open")
        try:
            sock.sendto(data, (self.drone_ip, port))
        except OSError:
            # A full buffer or an unreachable drone is a lost datagram, as on Wi-Fi: the link's
            # own timers notice and the supervisor acts; it never kills the loop.
            self.send_errors += 1

    def wait(self, until: float) -> Received:
        if self._sel is None or self._nav_sock is None:
            raise RuntimeError("the backend is not open")
        received = Received()
        # Mocap arrives on the client's own sockets: poll it at least every 2 ms.
        while True:
            now = self.clock.now()
            timeout = max(0.0, min(until - now, 0.002 if self._mocap is not None else until - now))
            if self._sel.select(timeout):
                while True:
                    try:
                        data, source = self._nav_sock.recvfrom(65535)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        break
                    received.navdata.append((data, (source[0], source[1])))
            if self._mocap is not None:
                received.poses.extend(self._mocap.poll(self.clock.now()))
            if received.navdata or received.poses or self.clock.now() >= until:
                return received

    def truth(self) -> TruthState | None:
        return None


class DroneBackend(_SocketBackend):
    """A real AR.Drone 2.0."""

    name = "drone"

    def __init__(
        self,
        drone_ip: str,
        mocap_config: MocapConfig,
        *,
        navdata_port: int = NAVDATA_PORT,
        at_port: int = AT_PORT,
    ) -> None:
        # Other ports than 5554/5556: an emulator started with --port-offset or its own ports.
        super().__init__(drone_ip, navdata_port, at_port, mocap_config)


class SimBackend(_SocketBackend):
    """The emulator served on loopback sockets by a thread of this process, plus a fake Motive."""

    name = "sim"

    def __init__(self, options: SimOptions | None = None) -> None:
        self.options = options if options is not None else SimOptions()
        super().__init__(_LOOPBACK, 0, 0, MocapConfig(source="none"))
        self._server: EmulatorServer | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._emulator: Emulator | None = None
        self.video_port = None  # bound by open() when options.video

    def open(self) -> None:
        # Port 0 everywhere: the OS picks free ports, so several runs can share the machine.
        emulator = self.options.build_emulator(command_port=0, data_port=0)
        server = EmulatorServer(
            emulator,
            bind=_LOOPBACK,
            navdata_port=0,
            at_port=0,
            control_port=0,
            mocap_command_port=0,
            mocap_data_port=0,
            video_port=0 if self.options.video else None,
        )
        ports = server.open()
        wait_camera = getattr(server.video_source, "wait_ready", None)
        if wait_camera is not None:
            wait_camera(30.0)  # the camera's worker is up before the flight starts, as on a drone
        self._emulator, self._server = emulator, server
        self.navdata_port, self.at_port, self.video_port = ports.navdata, ports.at, ports.video
        assert ports.mocap_command is not None and ports.mocap_data is not None
        self.mocap_config = MocapConfig(
            source="natnet",
            server_ip=_LOOPBACK,
            local_ip=_LOOPBACK,
            command_port=ports.mocap_command,
            data_port=ports.mocap_data,
            transport="unicast",
            rigid_body_id=1,
            axis_convention="y_up",
            natnet_version=self.options.natnet_version,
        )
        self._stop.clear()
        self._thread = threading.Thread(
            target=server.serve_forever, kwargs={"stop_event": self._stop}, name="emulator", daemon=True
        )
        self._thread.start()
        super().open()

    def close(self) -> None:
        super().close()
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self._server is not None:
            self._server.close()
            self._server = None

    def truth(self) -> TruthState | None:
        return self._emulator.truth() if self._emulator is not None else None


def in_process_mocap_config(options: SimOptions) -> MocapConfig:
    """The receiver configuration of the in-process backends (the emulator's fake Motive, unicast)."""
    return MocapConfig(
        source="natnet",
        server_ip=_LOOPBACK,
        transport="unicast",
        rigid_body_id=1,
        axis_convention="y_up",
        natnet_version=options.natnet_version,
    )


class LockstepBackend:
    """The emulator in this process on a simulated clock: deterministic and faster than real time."""

    name = "lockstep"

    def __init__(self, options: SimOptions | None = None) -> None:
        self.options = options if options is not None else SimOptions()
        self.clock: Clock = SimClock()
        self.drone_ip = _LOOPBACK
        self.navdata_port = NAVDATA_PORT
        self.at_port = AT_PORT
        self.mocap_config = in_process_mocap_config(self.options)
        self._emulator: Emulator | None = None
        self._mocap: NatNetReceiver | None = None

    @property
    def emulator(self) -> Emulator:
        if self._emulator is None:
            raise RuntimeError("the backend is not open")
        return self._emulator

    def open(self) -> None:
        emulator = self.options.build_emulator()
        emulator.start(self.clock.now())
        emulator.add_mocap_destination(_GS_MOCAP_ADDR)
        self._emulator = emulator
        self._mocap = NatNetReceiver(self.mocap_config)

    def close(self) -> None:
        self._emulator = None
        self._mocap = None

    def send(self, channel: Channel, data: bytes, now: float) -> None:
        emulator = self.emulator
        if channel == "navdata":
            emulator.receive(NAVDATA_PORT, data, _GS_NAVDATA_ADDR, now)
        else:
            emulator.receive(AT_PORT, data, _GS_AT_ADDR, now)

    def wait(self, until: float) -> Received:
        emulator = self.emulator
        assert self._mocap is not None
        # Received() with its dict filled directly (once per wait; the same object).
        received: Received = _new(Received)
        received.__dict__.update(navdata=[], poses=[])
        clock = self.clock
        mocap = self._mocap
        while True:
            # Wakes only when the emulator may send something (not at every physics tick between):
            # datagrams_to_send / next_output_time visit by visit, in one call.
            now, outs = emulator.wait_datagrams(clock.now(), until)
            clock.sleep_until(now)
            for out in outs:
                dest = out.dest
                if dest == _GS_NAVDATA_ADDR:
                    received.navdata.append((out.data, (_LOOPBACK, out.src_port)))
                elif dest == _GS_MOCAP_ADDR:
                    pose = mocap.receive(out.data, (_LOOPBACK, out.src_port), now)
                    if pose is not None:
                        received.poses.append(pose)
            if received.navdata or received.poses or now >= until:
                return received

    def truth(self) -> TruthState | None:
        return self._emulator.truth() if self._emulator is not None else None


BackendFactory = Callable[..., Backend]


def _drone(
    *,
    drone_ip: str = DRONE_DEFAULT_IP,
    mocap: MocapConfig | None = None,
    navdata_port: int = NAVDATA_PORT,
    at_port: int = AT_PORT,
    **_: object,
) -> Backend:
    return DroneBackend(
        drone_ip,
        mocap if mocap is not None else MocapConfig(),
        navdata_port=navdata_port,
        at_port=at_port,
    )


def _sim(*, sim: SimOptions | None = None, **_: object) -> Backend:
    return SimBackend(sim)


def _lockstep(*, sim: SimOptions | None = None, **_: object) -> Backend:
    return LockstepBackend(sim)


def _model(*, sim: SimOptions | None = None, **_: object) -> Backend:
    from groundstation.backends_model import ModelBackend  # imports this module

    return ModelBackend(sim)


BACKENDS: dict[str, BackendFactory] = {"drone": _drone, "sim": _sim, "lockstep": _lockstep, "model": _model}


def create_backend(
    name: str,
    *,
    drone_ip: str = DRONE_DEFAULT_IP,
    mocap: MocapConfig | None = None,
    sim: SimOptions | None = None,
    navdata_port: int = NAVDATA_PORT,
    at_port: int = AT_PORT,
) -> Backend:
    """The backend called ``name``; a wrong name is a :class:`UserError` listing the valid ones.

    ``navdata_port``/``at_port``: the drone's UDP ports (``drone`` backend only)."""
    factory = BACKENDS.get(name)
    if factory is None:
        raise UserError(f"unknown backend {name!r}; expected one of: {', '.join(sorted(BACKENDS))}")
    return factory(drone_ip=drone_ip, mocap=mocap, sim=sim, navdata_port=navdata_port, at_port=at_port)
