"""A pure closed-loop harness: controller + Kalman filter + simplified model, no protocol between.

Used to tune the controller profiles and to test that a mission completes. Time is simulated (the
model is stepped at the control period), the plant is
:class:`sim_backend.models.simplified.SimplifiedModel` with its sensor noise, the motion capture is
the true position plus white noise. The competition's bookkeeping runs on the *true* position, as
the benchmark's simulator does: the target advances when the drone is within the checkpoint
radius, the run ends when the last one is entered, and the indices are those of
:class:`groundstation.metrics.RouteIndexAccumulator` (distance to the current segment's line).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from groundstation.control.controller import ControllerProfile, TrajectoryController
from groundstation.control.fsm import FsmState
from groundstation.estimation import Estimator
from groundstation.metrics import RouteIndexAccumulator, RouteIndices
from groundstation.mission import Mission
from sim_backend.models.common import VehicleInput, VehicleModel
from sim_backend.models.simplified import SimplifiedModel, SimplifiedParams


@dataclasses.dataclass(frozen=True)
class ClosedLoopConfig:
    dt_s: float | None = None  # None: the profile's control period
    mocap_std_m: float = 0.002
    mocap_dropout_period: int = 0  # every N-th mocap sample is lost (0: none)
    wind_mps: tuple[float, float] = (0.0, 0.0)
    seed: int = 1
    max_time_s: float = 120.0
    record: bool = False


@dataclasses.dataclass(frozen=True)
class ClosedLoopResult:
    completed: bool  # every checkpoint reached (true position) before max_time_s
    reached: int  # checkpoints reached, start excluded
    indices: RouteIndices
    fsm_done: bool  # the controller's own bookkeeping (on the estimate) also finished
    fsm_states_seen: frozenset[FsmState]
    hover_entries: int  # times the FSM fell back to HOVER after the start
    max_estimate_error_m: float
    rejected_mocap: int
    wind_estimate: tuple[float, float]
    trace: tuple[tuple[float, ...], ...] = ()  # (t, x, y, est_x, est_y, pitch, roll, target) if recorded

    @property
    def d_mean_m(self) -> float:
        return self.indices.d_mean_m

    @property
    def d_max_m(self) -> float:
        return self.indices.d_max_m

    @property
    def route_time_s(self) -> float:
        return self.indices.route_time_s

    @property
    def v_mean_mps(self) -> float:
        return self.indices.v_mean_mps


def fly(
    mission: Mission,
    profile: ControllerProfile,
    design_model: SimplifiedParams,
    plant: SimplifiedParams | None = None,
    config: ClosedLoopConfig | None = None,
    plant_model: VehicleModel | None = None,
) -> ClosedLoopResult:
    """Fly ``mission`` in simulated time.

    The plant is ``plant_model`` when given (any :class:`VehicleModel`, e.g. the physical model),
    else a :class:`SimplifiedModel` of ``plant`` (default: the design model itself).
    """
    cfg = config if config is not None else ClosedLoopConfig()
    dt = cfg.dt_s if cfg.dt_s is not None else profile.control_period_s
    model: VehicleModel = (
        plant_model
        if plant_model is not None
        else SimplifiedModel(plant if plant is not None else design_model, mission.drone, seed=cfg.seed)
    )
    x0, y0 = mission.start
    model.reset(x_m=x0, y_m=y0, z_m=mission.altitude_m)
    model.set_wind(*cfg.wind_mps)
    rng = np.random.default_rng(cfg.seed + 1000)
    estimator = Estimator(design_model, profile.estimator, dt, x0, y0)
    controller = TrajectoryController(mission, profile, design_model)
    controller.reset(0.0)
    targets = mission.checkpoints[1:]
    acc = RouteIndexAccumulator(targets, start=mission.start)
    comp_idx = 0
    pitch = roll = 0.0
    states: set[FsmState] = set()
    hovers = 0
    prev_state = FsmState.HOVER
    max_err = 0.0
    trace: list[tuple[float, ...]] = []
    steps = math.ceil(cfg.max_time_s / dt)
    for k in range(steps + 1):
        t = k * dt
        truth = model.truth()
        sens = model.sensors()
        mocap: tuple[float, float] | None = (
            truth.x_m + cfg.mocap_std_m * float(rng.standard_normal()),
            truth.y_m + cfg.mocap_std_m * float(rng.standard_normal()),
        )
        if cfg.mocap_dropout_period and k % cfg.mocap_dropout_period == 0:
            mocap = None
        est = estimator.step(t, pitch, roll, mocap, (sens.vx_body_mps, sens.vy_body_mps), sens.psi_rad)
        if k > 10:  # after the filter's initial transient
            max_err = max(max_err, math.hypot(est.x_m - truth.x_m, est.y_m - truth.y_m))
        out = controller.step(t, est, sens.psi_rad)
        states.add(out.fsm_state)
        if out.fsm_state is FsmState.HOVER and prev_state is not FsmState.HOVER and k > 0:
            hovers += 1
        prev_state = out.fsm_state
        acc.add(t, truth.x_m, truth.y_m, comp_idx)
        if cfg.record:
            trace.append((t, truth.x_m, truth.y_m, est.x_m, est.y_m, out.pitch, out.roll, float(comp_idx)))
        if math.dist((truth.x_m, truth.y_m), targets[comp_idx]) <= mission.checkpoint_radius_m:
            comp_idx += 1
            if comp_idx == len(targets):
                break
        pitch, roll = out.pitch, out.roll
        model.step(dt, VehicleInput(roll=roll, pitch=pitch))
    return ClosedLoopResult(
        completed=comp_idx == len(targets),
        reached=comp_idx,
        indices=acc.result(),
        fsm_done=controller.done or out.done,
        fsm_states_seen=frozenset(states),
        hover_entries=hovers,
        max_estimate_error_m=max_err,
        rejected_mocap=estimator.rejected_pos,
        wind_estimate=(est.wind_x, est.wind_y),
        trace=tuple(trace),
    )
