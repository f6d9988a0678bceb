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

from ardrone_proto.constants import NAVDATA_PORT
from groundstation.backends import LockstepBackend, Received, SimOptions
from groundstation.mocap import NatNetReceiver
from sim_backend.modelplant import ModelPlant, TappingEncoder

_LOOPBACK = "127.0.0.1"


class ModelBackend(LockstepBackend):
    """The plant in this process on a simulated clock; mocap as frame objects (module docstring).

    The lockstep backend with another plant and another :meth:`wait`: the clock, ports, receiver
    configuration, :meth:`send` and :meth:`truth` are the lockstep backend's own."""

    name = "model"

    def __init__(self, options: SimOptions | None = None) -> None:
        super().__init__(options)
        self._navdata_source = (_LOOPBACK, NAVDATA_PORT)
        # The runner builds its link with this encoder (open() makes a fresh one per flight).
        self.at_encoder: TappingEncoder | None = None
        self.stats: dict[str, int] = {}

    @property
    def plant(self) -> ModelPlant:
        plant = self.emulator
        assert isinstance(plant, ModelPlant)
        return plant

    def open(self) -> None:
        plant = self.options.build_emulator(cls=ModelPlant)
        assert isinstance(plant, ModelPlant)
        plant.start(self.clock.now())
        self._emulator = plant
        self._mocap = NatNetReceiver(self.mocap_config)
        self.at_encoder = TappingEncoder(first_seq=1, tap=plant.tap)

    def close(self) -> None:
        if self._emulator is not None:
            plant = self.plant
            # What the skipped codecs would have seen (kept after the flight for tests and logs).
            self.stats = {
                "at_datagrams_tapped": plant.tap.hits,
                "mocap_frames_corrupted": plant.frames_corrupted,
            }
        super().close()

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
