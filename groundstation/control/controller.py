"""The trajectory controller (seed paper Fig. 9): route geometry + speed planner + FSM + cascade.

``TrajectoryController(mission, profile, design_model).step(now, estimate) -> ControlOutput`` once
per control tick, with the Kalman filter's :class:`~groundstation.estimation.StateEstimate`. Pure:
no clock, no I/O. Controller profiles are versioned YAML files (``configs/controllers/*.yaml``)::

    version: 1
    kind: controller          # optional (lets ``groundstation validate`` tell kinds apart)
    name: high_precision
    control_period_s: 0.03    # the period the profile was tuned at
    arc_d_m: 0.04             # corner arcs pass this far from the checkpoint (R_conf / 2)
    planner: {...}            # PlannerParams
    fsm: {...}                # FsmParams
    midlevel: {...}           # MidLevelParams
    estimator: {...}          # EstimatorConfig
    map_x / map_y: null       # optional SineMap (the paper's regressor) for the map inverse
    map_x_knots / map_y_knots: null   # optional piecewise-linear map, e.g. of another vehicle
    design_model: null        # optional: the model file the profile was tuned on (repo-relative);
                              # null: the mission's design_model. The benchmark honours it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Literal

from groundstation.control.adaptation import AdaptationParams, AxisFit, PlantAdaptation
from groundstation.control.drag_map import drag_map
from groundstation.control.fsm import FsmParams, FsmState, TrajectoryFsm
from groundstation.control.geometry import Route, build_route
from groundstation.control.midlevel import (
    FrictionMap,
    MidLevelController,
    MidLevelParams,
    SineMap,
    SpeedGainMap,
)
from groundstation.control.planner import AxisDrive, PlannerParams, SpeedPlan
from groundstation.estimation import EstimatorConfig, StateEstimate
from sim_backend.models.simplified import AxisParams, SimplifiedParams

if TYPE_CHECKING:
    from groundstation.mission import Mission


def axis_lag_s(axis: AxisParams) -> float:
    """First-order equivalent lag of G(s): the sum of its pole time constants minus the zero's.

    For ``(s/wn)^2 + (2 xi/wn) s + 1`` the poles' time constants add up to ``2 xi / wn``; a zero
    ``s/wz + 1`` leads by ``1/wz``.
    """
    lag = 2.0 * axis.xi / axis.wn_radps
    if axis.wz_radps is not None:
        lag -= 1.0 / axis.wz_radps
    return max(lag, 1e-3)


def _gain_map(fit: AxisFit) -> SpeedGainMap | None:
    """The fit's gain per command-size bin as a map. None: no bins, 1 in every bin, or an axis
    the scalar identification does not find weaker (gain < 1) or slower (lag scale > 1) than the
    design. The map refines an identified weak or slow plant (the quadratic-drag one); it does
    not re-fit the tuned plant, whose profile map may differ from the plant's by design
    (high_speed's sine map_y: on cea2013 its bins read 0.7-1.35 and the scalar y gain touches
    1.17 for ~1 s mid-flight, which the tuned flights have always flown with the scalar gain)."""
    if not fit.gain_map or all(g == 1.0 for g in fit.gain_map):
        return None
    if not (fit.gain < 1.0 or fit.lag_scale > 1.0):
        return None
    return SpeedGainMap(fit.gain_map_speeds_mps, fit.gain_map)


@dataclasses.dataclass(frozen=True)
class MapKnots:
    """A piecewise-linear static map given in the profile (overrides the design model's)."""

    map_command: tuple[float, ...]
    map_speed_mps: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.map_command) != len(self.map_speed_mps) or len(self.map_command) < 2:
            raise ValueError("map_speed_mps: expected one speed per command knot (at least 2)")
        if any(b <= a for a, b in zip(self.map_command, self.map_command[1:], strict=False)):
            raise ValueError("map_command: knots must be strictly increasing")
        if any(not -1.0 <= c <= 1.0 for c in self.map_command):
            raise ValueError("map_command: knots must be within [-1, 1]")


def _friction_map(sine: SineMap | None, knots: MapKnots | None, axis: AxisParams) -> FrictionMap:
    if sine is not None and knots is not None:
        raise ValueError("map: give either a sine map or knots for an axis, not both")
    if sine is not None:
        return FrictionMap.from_sine(sine)
    if knots is not None:
        return FrictionMap.from_axis(
            AxisParams(knots.map_command, knots.map_speed_mps, axis.K, axis.xi, axis.wn_radps, axis.wz_radps)
        )
    return FrictionMap.from_axis(axis)


@dataclasses.dataclass(frozen=True)
class ControllerProfile:
    name: str
    control_period_s: float = 0.03
    arc_d_m: float = 0.05
    planner: PlannerParams = dataclasses.field(default_factory=PlannerParams)
    fsm: FsmParams = dataclasses.field(default_factory=FsmParams)
    midlevel: MidLevelParams = dataclasses.field(default_factory=MidLevelParams)
    estimator: EstimatorConfig = dataclasses.field(default_factory=EstimatorConfig)
    adaptation: AdaptationParams = dataclasses.field(default_factory=AdaptationParams)
    map_x: SineMap | None = None
    map_y: SineMap | None = None
    map_x_knots: MapKnots | None = None
    map_y_knots: MapKnots | None = None
    # A profile tuned on another plant than the mission's design model names it (the paper's Fig. 6
    # rows of the benchmark); relative paths are relative to the repository root.
    design_model: str | None = None
    kind: Literal["controller"] = "controller"

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("name: got '', expected a non-empty string")
        if not 0.005 <= self.control_period_s <= 0.2:
            raise ValueError(f"control_period_s: got {self.control_period_s!r}, expected 0.005 ... 0.2 s")
        if not self.arc_d_m > 0.0:
            raise ValueError(f"arc_d_m: got {self.arc_d_m!r}, expected a positive number")
        if self.design_model is not None and not self.design_model:
            raise ValueError("design_model: got '', expected a model file path or null")


@dataclasses.dataclass(frozen=True)
class ControlOutput:
    pitch: float  # PCMD fractions in [-1, 1] (pitch < 0: towards +x at yaw 0)
    roll: float
    fsm_state: FsmState
    dx_ref: float  # FSM position error command (world, m)
    dy_ref: float
    vx_ref: float  # total speed reference of the speed loop (world, m/s)
    vy_ref: float
    target_index: int  # index into mission.checkpoints of the checkpoint being chased
    done: bool
    vx_plan: float = 0.0  # the FSM's feed-forward speed (world, m/s)
    vy_plan: float = 0.0
    segment_index: int = 0
    hover: bool = False  # send PCMD flag 0 (the drone's own hover) instead of pitch/roll


class TrajectoryController:
    def __init__(self, mission: Mission, profile: ControllerProfile, design_model: SimplifiedParams) -> None:
        if profile.arc_d_m >= mission.checkpoint_radius_m:
            raise ValueError(
                f"arc_d_m: {profile.arc_d_m} m would never enter the {mission.checkpoint_radius_m} m "
                "checkpoint circle; expected less than checkpoint_radius_m"
            )
        self.mission = mission
        self.profile = profile
        self.route: Route = build_route(mission.checkpoints, profile.arc_d_m)
        map_x = _friction_map(profile.map_x, profile.map_x_knots, design_model.x)
        map_y = _friction_map(profile.map_y, profile.map_y_knots, design_model.y)
        frac = profile.midlevel.linear_fraction
        self.drives = (
            AxisDrive(axis_lag_s(design_model.x), frac * min(abs(v) for v in map_x.speed_range)),
            AxisDrive(axis_lag_s(design_model.y), frac * min(abs(v) for v in map_y.speed_range)),
        )
        self.plan = SpeedPlan(self.route, mission.limits, profile.planner, self.drives)
        self.fsm = TrajectoryFsm(self.route, self.plan, mission.checkpoint_radius_m, profile.fsm, self.drives)
        self.link_delay_s = 0.0  # the delay the estimate is propagated over (set by the runner)
        lags = (self.drives[0].lag_s, self.drives[1].lag_s)
        self.midlevel = MidLevelController(profile.midlevel, mission.limits, map_x, map_y, lags)
        # Online identification of the plant flown (issue 11): the inverse map, the feed-forward
        # lag and the planner's limits follow it once it has evidence.
        self.adaptation = PlantAdaptation(
            profile.adaptation,
            map_x,
            map_y,
            (design_model.x, design_model.y),
            tilt_max_rad=mission.drone.euler_angle_max_rad,
        )
        self._design_maps = (map_x, map_y)
        self._design_drives = self.drives
        self._plan_drives = self.drives
        self._plan_limits = mission.limits
        self._replanned_at: float | None = None
        self.replans = 0
        self._gains = (1.0, 1.0)
        self._lag_scales = (1.0, 1.0)
        self._gain_maps: tuple[SpeedGainMap | None, SpeedGainMap | None] = (None, None)
        self._slow = False  # an axis was identified slower than the design (latched)
        # Per axis: the static map identified from the drag law replaced the design's (latched).
        self._map_swapped = [False, False]
        self._adapted: tuple[AxisFit, AxisFit] | None = None  # the fits _adapt last acted on
        self._yaw_rad = 0.0  # the heading of the last step (the body axes of ``observe``)

    @property
    def at_delay_s(self) -> float:
        return self.adaptation.at_delay_s

    @at_delay_s.setter
    def at_delay_s(self, value: float) -> None:
        self.adaptation.at_delay_s = float(value)

    def observe(self, now: float, estimate: StateEstimate, pitch: float, roll: float, active: bool) -> None:
        """The filter's current estimate and the command in effect since the last one (runner
        hook, once per estimate): feeds the online identification."""
        self.adaptation.observe(
            now,
            estimate.vx_body_mps,
            estimate.vy_body_mps,
            pitch,
            roll,
            active,
            self._twin_disturbance(estimate),
        )

    def _twin_disturbance(self, estimate: StateEstimate) -> tuple[float, float]:
        """The filter's wind for the identification's twins (``adaptation.wind_in_twin``)."""
        prm = self.profile.adaptation
        if not prm.wind_in_twin or (prm.wind_in_twin_hover_only and self.fsm.state is not FsmState.HOVER):
            return 0.0, 0.0
        return self._disturbance_body(estimate, self._yaw_rad)

    @property
    def plant_gain(self) -> tuple[float, float]:
        """The identified gain per body axis (1, 1: the design model), for the filter's input."""
        return self._gains

    def plant_fits(self) -> tuple[AxisFit, AxisFit]:
        return self.adaptation.fits()

    @property
    def plant_gain_maps(self) -> tuple[SpeedGainMap | None, SpeedGainMap | None]:
        """The identified gain per command size per body axis (None: none, or 1 everywhere)."""
        return self._gain_maps

    @property
    def plant_maps_swapped(self) -> tuple[bool, bool]:
        """Per body axis: flying the static map identified from the drag law (not the design's)."""
        return self._map_swapped[0], self._map_swapped[1]

    def _swap_maps(self) -> bool:
        """Replace the design map of an axis by the drag law's once that fit is confident, the
        plant was identified slow (the drag law is the physical plant's, not the linear design's)
        and the axis's own time constant is as designed. On a slow axis the scalar gain against
        the design map is what scales the planner down for the slowness; a map that makes it 1
        flew wider (docs/physical_row.md). True when a map changed."""
        fits = self.adaptation.drag_fits()
        if fits is None or not self._slow:
            return False
        changed = False
        tilt = self.mission.drone.euler_angle_max_rad
        max_lag = self.profile.adaptation.drag_swap_max_lag_scale
        for i, fit in enumerate(fits):
            if self._map_swapped[i] or not fit.confident or self._lag_scales[i] > max_lag:
                continue
            fmap = drag_map(fit, tilt, self._design_maps[i].sign)
            self._map_swapped[i] = True
            self.midlevel.set_map(i, fmap)
            self.adaptation.set_map(i, fmap)
            reach = self.profile.midlevel.linear_fraction * min(abs(v) for v in fmap.speed_range)
            drives = list(self._design_drives)
            drives[i] = AxisDrive(drives[i].lag_s, reach)
            self._design_drives = (drives[0], drives[1])
            changed = True
        return changed

    @property
    def plant_lag_scale(self) -> tuple[float, float]:
        """The identified time constant per body axis relative to the design model's (1, 1: as
        designed)."""
        return self._lag_scales

    def _planner_params(self) -> PlannerParams:
        """The profile's planner, braking earlier by the identified lag of the slower axis."""
        scale = max(self._lag_scales)
        base = self.profile.planner
        if scale == 1.0:
            return base
        return dataclasses.replace(base, speed_lag_s=base.speed_lag_s * scale)

    def _adapt(self, now: float) -> None:
        """Hand the identified gains and lags to the cascade; re-plan when the limits moved."""
        if not self.profile.adaptation.enabled:
            return
        fx, fy = self.adaptation.fits()
        # The fits are the same objects until the identification takes a sample (~1 tick in 4):
        # the cascade already has them and the re-plan check would find the same limits.
        if self._adapted is not None and fx is self._adapted[0] and fy is self._adapted[1]:
            return
        self._gains = (fx.gain, fy.gain)
        self._lag_scales = (fx.lag_scale, fy.lag_scale)
        # The command-size gain map (when the profile identifies one) replaces the scalar gain in
        # the cascade's inverse map only: the planner keeps the scalar gain (docs/gain_map.md: the
        # map's top bin is the plant's slow approach to full speed, and planning with it cut the
        # reach and flew wider).
        self._gain_maps = (_gain_map(fx), _gain_map(fy))
        self.midlevel.set_plant(self._gains, self._lag_scales, self._gain_maps)
        if not self._slow and max(self._lag_scales) > 1.0:
            # A slow plant is a property of the plant, not of the moment: latched for the flight.
            self._slow = True
            self.midlevel.set_slow_plant(True)
        swapped = self._swap_maps()
        prm = self.profile.adaptation
        recent = self._replanned_at is not None and now - self._replanned_at < prm.replan_interval_s
        if recent and not swapped:
            self._adapted = None  # checked again next tick, once the interval is over
            return
        self._adapted = (fx, fy)
        # A weaker plant: less reach and proportionally less acceleration (a stronger one is not
        # planned faster than designed: the margins were tuned there). A slower one: the drive's
        # lag is the identified time constant, so the model's accelerations (reach -/+ v) / T
        # fall with it, and braking starts that much earlier (``speed_lag_s``).
        auth = (min(1.0, fx.gain), min(1.0, fy.gain))
        drives = tuple(
            AxisDrive(design.lag_s * lag, design.speed_max_mps * a)
            for a, lag, design in zip(auth, self._lag_scales, self._design_drives, strict=True)
        )
        lim = self.mission.limits
        limits = dataclasses.replace(
            lim, ax_max_mps2=lim.ax_max_mps2 * auth[0], ay_max_mps2=lim.ay_max_mps2 * auth[1]
        )

        def moved(a: float, b: float) -> bool:
            return abs(a - b) > prm.replan_change * abs(b)

        old_d, old_l = self._plan_drives, self._plan_limits
        changed = (
            any(
                moved(n.lag_s, o.lag_s) or moved(n.speed_max_mps, o.speed_max_mps)
                for n, o in zip(drives, old_d, strict=True)
            )
            or moved(limits.ax_max_mps2, old_l.ax_max_mps2)
            or moved(limits.ay_max_mps2, old_l.ay_max_mps2)
        )
        if not changed and not swapped:
            return
        pair = (drives[0], drives[1])
        self.plan = SpeedPlan(self.route, limits, self._planner_params(), pair)
        self.fsm.plan = self.plan
        self.fsm.drives = pair
        self._plan_drives, self._plan_limits = pair, limits
        self._replanned_at = now
        self.replans += 1

    def reset(self, now: float) -> None:
        self.fsm.reset()
        self.fsm.start(now)
        self.midlevel.reset()
        self.adaptation.reset()
        self._adapted = None
        self._gains = (1.0, 1.0)
        self._lag_scales = (1.0, 1.0)
        self._gain_maps = (None, None)
        self.midlevel.set_plant(self._gains, self._lag_scales)
        self._slow = False
        self.midlevel.set_slow_plant(False)
        for i in (0, 1):
            if self._map_swapped[i]:
                self._map_swapped[i] = False
                self.midlevel.set_map(i, self._design_maps[i])
                self.adaptation.set_map(i, self._design_maps[i])
        self._design_drives = self.drives
        if self.replans:
            self.plan = SpeedPlan(self.route, self.mission.limits, self.profile.planner, self._design_drives)
            self.fsm.plan, self.fsm.drives = self.plan, self._design_drives
            self._plan_drives, self._plan_limits = self._design_drives, self.mission.limits

    @property
    def done(self) -> bool:
        return self.fsm.done

    def _disturbance_body(self, estimate: StateEstimate, yaw_rad: float) -> tuple[float, float]:
        """The filter's wind as the steady speed it adds per body axis (the KF's model: the wind
        enters each LTI block's input as ``R(-yaw) w / K``, so at steady state it adds ``w``)."""
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        wx, wy = estimate.wind_x, estimate.wind_y
        return (c * wx + s * wy, -s * wx + c * wy)

    def step(self, now: float, estimate: StateEstimate, yaw_rad: float = 0.0) -> ControlOutput:
        self._yaw_rad = yaw_rad
        self._adapt(now)
        self.fsm.set_conditions(self._disturbance_body(estimate, yaw_rad), self.link_delay_s, yaw_rad)
        ref = self.fsm.step(now, estimate.x_m, estimate.y_m, estimate.vx_mps, estimate.vy_mps)
        out = self.midlevel.step(
            now,
            ref.dx_m,
            ref.dy_m,
            ref.vx_mps,
            ref.vy_mps,
            ref.along,
            estimate.vx_mps,
            estimate.vy_mps,
            yaw_rad,
            ref.ax_mps2,
            ref.ay_mps2,
            self._disturbance_body(estimate, yaw_rad),
        )
        # ControlOutput(...) with its dict filled directly (per tick; the frozen __init__ sets each
        # field through object.__setattr__): every field, hover at its default.
        result: ControlOutput = object.__new__(ControlOutput)
        result.__dict__.update(
            pitch=out.pitch,
            roll=out.roll,
            fsm_state=ref.state,
            dx_ref=ref.dx_m,
            dy_ref=ref.dy_m,
            vx_ref=out.vx_ref_mps,
            vy_ref=out.vy_ref_mps,
            target_index=ref.target_index,
            done=ref.done,
            vx_plan=ref.vx_mps,
            vy_plan=ref.vy_mps,
            segment_index=ref.segment_index,
            hover=False,
        )
        return result
