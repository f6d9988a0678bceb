"""Flying a step experiment (``kind: step_experiment``) to identify one's own drone.

The runner flies it like a route mission (take-off gate, supervisor, flight log, landing) but the
"controller" is the open-loop schedule of :class:`groundstation.identify.StepExperiment`: hover at
altitude for ``settle_s``, then each piecewise-constant pitch/roll step and its pause, then land.
The flight log then feeds ``groundstation identify LOG --format flightlog``.
"""

from __future__ import annotations

from pathlib import Path

from groundstation.control.controller import ControlOutput
from groundstation.control.fsm import FsmState
from groundstation.estimation import StateEstimate
from groundstation.identify import StepExperiment
from groundstation.mission import Mission
from groundstation.safety import Geofence, SafetyConfig
from sim_backend.shipped import resolve_config


class StepExperimentController:
    """Open-loop commands from the experiment's schedule; ``done`` after the last pause."""

    def __init__(self, experiment: StepExperiment) -> None:
        self.experiment = experiment
        self._t0: float | None = None
        self.done = False

    def reset(self, now: float) -> None:
        self._t0 = now
        self.done = False

    def step(self, now: float, estimate: StateEstimate, yaw_rad: float = 0.0) -> ControlOutput:
        if self._t0 is None:
            self.reset(now)
        assert self._t0 is not None
        exp = self.experiment
        t = now - self._t0 - exp.settle_s  # time since the first step's start
        pitch, roll, hover = exp.command_at(t)
        self.done = t >= exp.duration_s - exp.settle_s
        state = FsmState.DONE if self.done else (FsmState.HOVER if hover else FsmState.STRAIGHT)
        return ControlOutput(
            pitch=pitch,
            roll=roll,
            fsm_state=state,
            dx_ref=0.0,
            dy_ref=0.0,
            vx_ref=0.0,
            vy_ref=0.0,
            target_index=0,
            done=self.done,
            hover=hover,
        )


def experiment_mission(experiment: StepExperiment, start: tuple[float, float] = (0.0, 0.0)) -> Mission:
    """The mission the runner and the supervisor need: altitude, and the room as the geofence.

    Its single "segment" is a 1 cm stub from the start that is never flown (the runner is given no
    targets); the fence is the experiment's room, or a 30 m box around the start without one.
    """
    room = experiment.room
    x0, y0 = start
    fence = (
        Geofence(room.x_min_m, room.x_max_m, room.y_min_m, room.y_max_m, 0.0, experiment.altitude_m + 1.5)
        if room is not None
        else Geofence(x0 - 15.0, x0 + 15.0, y0 - 15.0, y0 + 15.0, 0.0, experiment.altitude_m + 1.5)
    )
    return Mission(
        name=experiment.name,
        checkpoints=(start, (x0 + 0.01, y0)),
        altitude_m=experiment.altitude_m,
        design_model=experiment.design_model,
        safety=SafetyConfig(geofence=fence),
    )


def design_model_path(experiment: StepExperiment, base: Path | None = None) -> Path:
    return resolve_config("models", experiment.design_model, base=base)
