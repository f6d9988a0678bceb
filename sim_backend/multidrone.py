"""Several emulated AR.Drone 2.0s at once, with one fake Motive publishing a rigid body for each.

Drone ``i`` (0-based) is its own :class:`~sim_backend.emulator.Emulator` behind its own
:class:`~sim_backend.server.EmulatorServer`, either on the standard ports of its own loopback
address (``hosts``: 127.0.0.2, 127.0.0.3, ... as a lab's drones each have their own address, and
every client can keep the default ports) or on ``bind`` with ports shifted by ``base_offset + i *
port_stride`` (one address, free ports). The drones start ``spacing_m`` apart along x. One
:class:`~sim_backend.motive.MotiveServer` streams rigid body ``i + 1`` named ``ardrone<i+1>`` per
drone (ids and names a Motive operator would create), sampled from each emulator's true state; or, with
``mocap="qtm"``, one fake QTM (:mod:`sim_backend.qtm`) streams the same bodies as 6D (one drone:
the body is ``ardrone``).

Each emulator server runs in its own thread (their loops never wait on each other); the Motive
thread reads ``emulator.truth()`` between physics steps, which is a consistent snapshot (a frozen
value built from the model's state under the GIL, at most one 5 ms step old).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

from sim_backend.emulator import Emulator, EmulatorConfig, _truth_pose
from sim_backend.motive import MotiveConfig, MotiveServer, TruthPose
from sim_backend.qtm import DEFAULT_LITTLE_ENDIAN_PORT, QtmConfig, QtmServer
from sim_backend.server import EmulatorServer, ServerPorts

__all__ = ["MultiDroneConfig", "MultiDroneServer", "body_name"]


def body_name(index: int, count: int = 2) -> str:
    """The rigid body name of drone ``index`` (0-based): ``ardrone`` alone, else ``ardrone<i+1>``."""
    return "ardrone" if count == 1 else f"ardrone{index + 1}"


@dataclass(frozen=True)
class MultiDroneConfig:
    count: int = 2
    emulator: EmulatorConfig = field(default_factory=EmulatorConfig)  # its mocap is ignored
    motive: MotiveConfig = field(default_factory=MotiveConfig)  # bodies are set per drone
    bind: str = "127.0.0.1"
    hosts: tuple[str, ...] = ()  # one address per drone (standard ports); empty: offsets on bind
    base_offset: int = 0
    port_stride: int = 10
    spacing_m: float = 1.0
    video: bool = False
    ftp: bool = False
    mocap: Literal["natnet", "qtm"] = "natnet"  # one fake Motive, or one fake QTM (sim_backend.qtm)
    qtm_port: int = DEFAULT_LITTLE_ENDIAN_PORT

    def __post_init__(self) -> None:
        if not 1 <= self.count <= 64:
            raise ValueError(f"drones: expected 1..64, got {self.count}")
        if self.hosts and len(self.hosts) != self.count:
            raise ValueError(f"drone_hosts: expected {self.count} addresses, got {len(self.hosts)}")
        if not self.hosts and self.port_stride < 10:
            raise ValueError(f"port_stride: expected >= 10 (5551..5559 per drone), got {self.port_stride}")
        top = self.base_offset + (self.count - 1) * (0 if self.hosts else self.port_stride)
        if self.base_offset < 0 or top >= 60000:
            raise ValueError(f"port offsets {self.base_offset}..{top}: expected within 0..59999")

    def offset(self, index: int) -> int:
        return self.base_offset + (0 if self.hosts else index * self.port_stride)

    def host(self, index: int) -> str:
        return self.hosts[index] if self.hosts else self.bind


class MultiDroneServer:
    """``count`` emulators and one fake Motive; constructing does no I/O, :meth:`open` binds."""

    def __init__(self, config: MultiDroneConfig) -> None:
        self.config = config
        emu_cfg = dataclasses.replace(config.emulator, mocap="none")
        self.emulators: list[Emulator] = []
        for i in range(config.count):
            emulator = Emulator(dataclasses.replace(emu_cfg, seed=emu_cfg.seed + i))
            emulator.model.reset(x_m=i * config.spacing_m)
            self.emulators.append(emulator)
        bodies = [(i + 1, body_name(i, config.count)) for i in range(config.count)]
        self.motive_config = dataclasses.replace(
            config.motive,
            rigid_body_id=bodies[0][0],
            rigid_body_name=bodies[0][1],
            extra_bodies=tuple(bodies[1:]),
        )
        self.servers = [
            EmulatorServer(
                e,
                bind=config.host(i),
                port_offset=config.offset(i),
                video=config.video,
                ftp=config.ftp,
            )
            for i, e in enumerate(self.emulators)
        ]
        self.motive = MotiveServer(self.motive_config, host=config.bind)
        self.qtm: QtmServer | None = None
        if config.mocap == "qtm":
            qtm_config = QtmConfig(
                body_names=tuple(n for _i, n in bodies), rate_hz=config.motive.rate_hz, port=config.qtm_port
            )
            self.qtm = QtmServer(qtm_config, host=config.bind)
        self.ports: list[ServerPorts] = []
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()

    def open(self) -> list[ServerPorts]:
        try:
            self.ports = [server.open() for server in self.servers]
            if self.qtm is not None:
                self.qtm.open()
            else:
                self.motive.open()
        except (OSError, ValueError):
            self.close()
            raise
        return self.ports

    def truths(self, now: float) -> Sequence[TruthPose | None]:
        del now  # each emulator's own time is in its truth
        return [_truth_pose(e.truth()) for e in self.emulators]

    def start(self) -> None:
        """Serve every drone and the Motive in background threads until :meth:`stop`."""
        self._stop.clear()
        for i, server in enumerate(self.servers):
            thread = threading.Thread(
                target=server.serve_forever,
                kwargs={"stop_event": self._stop},
                name=f"drone{i + 1}",
                daemon=True,
            )
            thread.start()
            self._threads.append(thread)
        motive = threading.Thread(target=self._serve_motive, name="motive", daemon=True)
        motive.start()
        self._threads.append(motive)

    def _serve_motive(self) -> None:
        while not self._stop.is_set():
            if self.qtm is not None:
                self.qtm.serve_for(0.05, self.truths)
            else:
                self.motive.serve_for(0.05, self.truths)

    def serve(self, deadline: float | None = None) -> None:
        """Serve in background threads until ``deadline`` (monotonic) or Ctrl-C in this thread."""
        self.start()
        try:
            while deadline is None or time.monotonic() < deadline:
                time.sleep(0.05 if deadline is None else max(0.0, min(0.05, deadline - time.monotonic())))
        finally:
            self.stop()

    def stop(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=5.0)
        self._threads.clear()

    def close(self) -> None:
        self.stop()
        for server in self.servers:
            server.close()
        self.motive.close()
        if self.qtm is not None:
            self.qtm.close()

    def __enter__(self) -> MultiDroneServer:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
