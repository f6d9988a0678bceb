"""The ``model`` backend: the lockstep plant with the motion-capture wire skipped (issue 17).

Large sweeps (the evaluation set's thousands of cases) fly the same runner, link, estimator,
supervisor and controller as every other backend: this module only changes the plumbing under the
runner. The plant is :class:`sim_backend.modelplant.ModelPlant`, the lockstep emulator whose mocap
frames arrive as objects; they become :class:`~groundstation.mocap.Pose` through the same
:class:`~groundstation.mocap.NatNetReceiver` rules (frame de-duplication, body lookup, plausibility,
axis conversion) without a NatNet encode and decode per frame; AT commands reach the firmware
through the link's :class:`~sim_backend.modelplant.TappingEncoder` without a decode (the runner
builds its link with :attr:`ModelBackend.at_encoder`). Navdata keeps its bytes
(``docs/model_backend.md`` says why and what that costs).

Same seeds, same random draws: a flight on ``model`` follows its ``lockstep`` twin to float
precision (tests/unit/test_model_backend.py flies both and compares the indices).
"""

from __future__ import annotations

from ardrone_proto.constants import AT_PORT, NAVDATA_PORT
from ardrone_proto.link import Channel
from groundstation.backends import (
    _GS_AT_ADDR,
    _GS_NAVDATA_ADDR,
    Received,
    SimOptions,
    in_process_mocap_config,
)
from groundstation.clock import Clock, SimClock
from groundstation.mocap import NatNetReceiver
from sim_backend.modelplant import ModelPlant, TappingEncoder
from sim_backend.models.common import TruthState

_LOOPBACK = "127.0.0.1"


class ModelBackend:
    """The plant in this process on a simulated clock; mocap as frame objects (module docstring)."""

    name = "model"

    def __init__(self, options: SimOptions | None = None) -> None:
        self.options = options if options is not None else SimOptions()
        self.clock: Clock = SimClock()
        self.drone_ip = _LOOPBACK
        self.navdata_port = NAVDATA_PORT
        self.at_port = AT_PORT
        # What the lockstep backend's receiver is configured with: the same conversion rules.
        self.mocap_config = in_process_mocap_config(self.options)
        self._plant: ModelPlant | None = None
        self._mocap: NatNetReceiver | None = None
        self._navdata_source = (_LOOPBACK, NAVDATA_PORT)
        # The runner builds its link with this encoder (open() makes a fresh one per flight).
        self.at_encoder: TappingEncoder | None = None
        self.stats: dict[str, int] = {}

    @property
    def plant(self) -> ModelPlant:
        if self._plant is None:
            raise RuntimeError("the backend is not open")
        return self._plant

    def open(self) -> None:
        plant = self.options.build_emulator(cls=ModelPlant)
        assert isinstance(plant, ModelPlant)
        plant.start(self.clock.now())
        self._plant = plant
        self._mocap = NatNetReceiver(self.mocap_config)
        self.at_encoder = TappingEncoder(first_seq=1, tap=plant.tap)

    def close(self) -> None:
        plant = self._plant
        if plant is not None:
            # What the skipped codecs would have seen (kept after the flight for tests and logs).
            self.stats = {
                "at_datagrams_tapped": plant.tap.hits,
                "mocap_frames_corrupted": plant.frames_corrupted,
            }
        self._plant = None
        self._mocap = None

    def send(self, channel: Channel, data: bytes, now: float) -> None:
        plant = self.plant
        if channel == "navdata":
            plant.receive(NAVDATA_PORT, data, _GS_NAVDATA_ADDR, now)
        else:
            plant.receive(AT_PORT, data, _GS_AT_ADDR, now)

    def wait(self, until: float) -> Received:
        plant = self.plant
        mocap = self._mocap
        assert mocap is not None
        clock = self.clock
        source = self._navdata_source
        while True:
            now, navdata, frames = plant.wait_outputs(clock.now(), until)
            clock.sleep_until(now)
            received = Received(navdata=[(data, source) for data in navdata])
            for frame in frames:
                pose = mocap.receive_frame(frame, now)
                if pose is not None:
                    received.poses.append(pose)
            if received.navdata or received.poses or now >= until:
                return received

    def truth(self) -> TruthState | None:
        return self._plant.truth() if self._plant is not None else None
