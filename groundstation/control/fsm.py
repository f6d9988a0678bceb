"""The high-level finite-state machine of the seed paper's Fig. 10, table-driven.

States: IDLE (not started), HOVER (hold a point, Eq. 2), STRAIGHT (follow a segment, Eq. 3), TURN
(follow a corner arc, Eq. 4), DONE (last checkpoint reached; hold it). Every transition is an entry
of :data:`TRANSITIONS` ``(state, event) -> state``; an event the table does not list for the current
state is a programming error (:class:`FsmError`), the explicit error state of h11's machines.

References are orthogonal, as the paper builds them: the position error points from the drone to
the nearest point of the path (across the track), the speed reference is along the track.

Checkpoint bookkeeping is exactly the competition's: ``target_index`` (into the mission's
checkpoints; 0 is the start) advances by one when the evidence is within ``checkpoint_radius_m`` of
the current target, whatever the state; the mission is done when the last one is reached. The
evidence is the competition's own when the runner feeds it (:meth:`TrajectoryFsm.observe_measured`,
the measured mocap samples the competition counts on, so the two counts never disagree); otherwise
(closed-loop studies, no mocap) the state passed to :meth:`TrajectoryFsm.step`, less a margin. The
state passed to ``step`` is what the machine *controls* (the runner's delay-predicted state); it
never counts a checkpoint when the measurement is fed: with 150 ms of link delay it runs ~5 cm off
the measured path, and counting on it turned away from circles the competition never saw entered.

The path never lets a checkpoint be skipped. A turn that ends before the (lagging) measurement
confirms its checkpoint goes on to the next leg, watching: once the evidence is past the checkpoint
(on the outgoing leg and receding from it) without having entered the circle, the machine goes back
to HOVER over that checkpoint and resumes only once it has been reached; so does a pivot or the last
checkpoint overflown. Every wait is bounded: each miss and each ``hover_max_s`` spent over an
unreached checkpoint is one attempt (the hover point is re-aimed by the measured offset), and after
``checkpoint_attempts`` the machine gives up (FAILED, :attr:`TrajectoryFsm.failure` says why) so the
runner lands instead of hovering until the mission timeout.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math

from groundstation.control.geometry import Point, Route
from groundstation.control.planner import AxisDrive, SpeedPlan, slowdown_scale, wind_speed_cap

_log = logging.getLogger(__name__)


class FsmError(RuntimeError):
    """An event that the transition table does not allow in the current state (a bug of ours)."""


class FsmState(enum.Enum):
    IDLE = "idle"
    HOVER = "hover"
    STRAIGHT = "straight"
    TURN = "turn"
    DONE = "done"
    FAILED = "failed"  # a checkpoint could not be reached in the attempts allowed: hold, land


class FsmEvent(enum.Enum):
    START = "start"  # the mission begins: hold the start point first
    SETTLED = "settled"  # at the hover point, slow, and the leg to resume is allowed
    TURN_ENTRY = "turn_entry"  # the straight reached the corner arc's entry tangent point
    # The arc was swept and its checkpoint reached, or not yet confirmed by the (lagging)
    # measurement, which has not passed it yet: fly on, watching.
    TURN_DONE = "turn_done"
    PIVOT_DONE = "pivot_done"  # a sharp corner's checkpoint was reached (or anticipated): next leg
    MISSED = "missed"  # a checkpoint was passed without being reached: go back to it
    OFF_TRACK = "off_track"  # too far from the path: hover at its nearest point
    LAST_REACHED = "last_reached"  # the final checkpoint was reached
    RETRY = "retry"  # hover_max_s over an unreached checkpoint: re-aim, one more attempt
    GIVE_UP = "give_up"  # the attempts are spent: hold and report (the runner lands)


S, E = FsmState, FsmEvent
TRANSITIONS: dict[tuple[FsmState, FsmEvent], FsmState] = {
    (S.IDLE, E.START): S.HOVER,
    (S.HOVER, E.SETTLED): S.STRAIGHT,
    (S.HOVER, E.LAST_REACHED): S.DONE,
    (S.HOVER, E.RETRY): S.HOVER,
    (S.HOVER, E.GIVE_UP): S.FAILED,
    (S.STRAIGHT, E.TURN_ENTRY): S.TURN,
    (S.STRAIGHT, E.PIVOT_DONE): S.STRAIGHT,
    (S.STRAIGHT, E.MISSED): S.HOVER,
    (S.STRAIGHT, E.OFF_TRACK): S.HOVER,
    (S.STRAIGHT, E.LAST_REACHED): S.DONE,
    (S.TURN, E.TURN_DONE): S.STRAIGHT,
    (S.TURN, E.MISSED): S.HOVER,
    (S.TURN, E.OFF_TRACK): S.HOVER,
    (S.TURN, E.LAST_REACHED): S.DONE,
}


@dataclasses.dataclass(frozen=True)
class FsmParams:
    max_cross_track_m: float = 1.0  # STRAIGHT/TURN -> HOVER beyond this distance from the path
    max_behind_m: float = 1.0  # STRAIGHT -> HOVER this far behind the segment start
    overshoot_m: float = 0.3  # a pivot/last checkpoint missed by flying this far past it
    settle_radius_m: float = 0.05  # HOVER -> STRAIGHT inside this distance of the hover point
    settle_speed_mps: float = 0.3  # ... and below this speed
    # A bounded wait (issue 11): after ``settle_timeout_s`` in HOVER the settle test is relaxed to
    # ``relaxed_settle_radius_m`` / twice the speed, after ``hover_max_s`` a leg that is allowed
    # resumes whatever the state. A leg that is not allowed yet hovers over its own checkpoint,
    # which the hover loop's integral action reaches.
    # The controller counts a checkpoint only this far inside its circle (on the estimate), so the
    # true path enters the circle with margin although the competition counts on the measurement.
    checkpoint_margin_m: float = 0.02
    # The mission ends this far inside the last circle (measured; :class:`FinishGate`): the
    # competition still counts it at the rim, the true path then enters with margin too.
    finish_margin_m: float = 0.015
    # The approach to the last checkpoint: within ``approach_distance_m`` of it, a cross-track
    # error beyond ``approach_error_fraction`` of the circle's inner radius (the radius less the
    # margin) is pressed harder by the position loop, up to ``1 + approach_error_gain`` times at
    # the inner radius, so the path comes back inside before the checkpoint instead of passing it
    # on the rim at full speed.
    approach_distance_m: float = 1.5
    approach_error_fraction: float = 0.5
    approach_error_gain: float = 2.0
    settle_timeout_s: float = 4.0
    relaxed_settle_radius_m: float = 0.15
    hover_max_s: float = 10.0
    # Bounded come-backs per checkpoint: a miss or a hover_max_s spent over it unreached is one
    # attempt; more than this many and the machine gives up (FAILED).
    checkpoint_attempts: int = 4
    # Passed: on the outgoing leg and this much farther from the checkpoint than its closest
    # evidence (and outside the circle): from there it is receding and will not enter.
    pass_hysteresis_m: float = 0.05

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            if not getattr(self, field.name) > 0.0:
                raise ValueError(
                    f"{field.name}: got {getattr(self, field.name)!r}, expected a positive number"
                )


class FinishGate:
    """When the flight ends after the competition counted the last checkpoint (issue 11).

    The competition counts the last checkpoint on the first measured sample inside its circle and
    the runner keeps that count; ending the mission on that very sample ended it with the true
    path at the rim (2 mm of mocap noise decide, and 10 of 92 evaluation flights ended 0.1-3.1 mm
    outside). The approach the route plans goes on to the checkpoint itself (the FSM holds it once
    DONE), so the mission ends only when the measured position is ``margin_m`` inside the circle,
    or its closest approach has passed (``hysteresis_m`` farther again: an approach off the centre
    by more than ``radius - margin`` cannot go deeper), or ``max_s`` after the count."""

    __slots__ = ("centre", "closest_m", "counted_s", "hysteresis_m", "inner_m", "max_s")

    def __init__(
        self,
        centre: Point,
        radius_m: float,
        margin_m: float,
        now: float,
        hysteresis_m: float = 0.01,
        max_s: float = 1.0,
    ) -> None:
        self.centre = centre
        self.inner_m = max(radius_m - margin_m, 0.0)
        self.hysteresis_m = hysteresis_m
        self.max_s = max_s
        self.counted_s = now
        self.closest_m = math.inf

    def expired(self, now: float) -> bool:
        """``max_s`` after the count: the mission ends, with or without a measured sample."""
        return now - self.counted_s >= self.max_s

    def observe(self, now: float, x_m: float, y_m: float) -> bool:
        """One measured sample (the count's own first); True: the mission ends here."""
        d = math.dist((x_m, y_m), self.centre)
        if d <= self.inner_m or d > self.closest_m + self.hysteresis_m or self.expired(now):
            return True
        self.closest_m = min(self.closest_m, d)
        return False


@dataclasses.dataclass(frozen=True)
class Reference:
    """What the FSM asks of the mid-level controller (world frame)."""

    state: FsmState
    dx_m: float  # position error command: reference point - position
    dy_m: float
    vx_mps: float  # speed command
    vy_mps: float
    along: Point | None  # unit along-track direction (None when hovering)
    ax_mps2: float  # acceleration feed-forward: planned along-track or centripetal (world)
    ay_mps2: float
    target_index: int  # checkpoint being chased (len(checkpoints) once done)
    segment_index: int
    done: bool


class TrajectoryFsm:
    """Fig. 10 over a :class:`Route` and its :class:`SpeedPlan`; ``step`` once per control tick."""

    def __init__(
        self,
        route: Route,
        plan: SpeedPlan,
        checkpoint_radius_m: float,
        params: FsmParams,
        drives: tuple[AxisDrive, AxisDrive] | None = None,
    ) -> None:
        if not checkpoint_radius_m > 0.0:
            raise ValueError(f"checkpoint_radius_m: got {checkpoint_radius_m!r}, expected > 0")
        self.route = route
        self.plan = plan
        self.radius_m = checkpoint_radius_m
        self.params = params
        self.drives = drives
        self.count_on_measured = False
        self._wind_body: Point = (0.0, 0.0)
        self._delay_s = 0.0
        self._yaw = 0.0
        self.reset()

    def set_conditions(self, wind_body: Point, delay_s: float, yaw_rad: float = 0.0) -> None:
        """What the plant faces now: the filter's wind (body axes, steady-speed units), the link
        delay the estimate is propagated over, and the heading (path directions are world)."""
        self._wind_body = wind_body
        self._delay_s = delay_s
        self._yaw = yaw_rad

    def speed_scale(self) -> float:
        """The planner's run-time slow-down for the current tracking error and link delay."""
        return slowdown_scale(self.plan.params, self._err_lp, self._delay_s)

    def _capped(self, v: float, u: Point) -> float:
        """``v`` scaled for error/delay and capped for the wind along world direction ``u``."""
        v *= self.speed_scale()
        if self.drives is not None and self._wind_body != (0.0, 0.0):
            c, s = math.cos(self._yaw), math.sin(self._yaw)
            ub = (c * u[0] + s * u[1], -s * u[0] + c * u[1])
            lim = self.plan.limits
            reach = (
                max(self.drives[0].speed_max_mps, lim.vx_max_mps),
                max(self.drives[1].speed_max_mps, lim.vy_max_mps),
            )
            cap = wind_speed_cap(ub, self._wind_body, reach, self.plan.params.wind_reserve)
            v = min(v, max(cap, self.plan.params.min_turn_speed_mps))
        return v

    def reset(self) -> None:
        self.state = FsmState.IDLE
        self.target_index = 1
        self.segment_index = 0
        self.hover_point: Point = self.route.checkpoints[0]
        self.events: list[tuple[float, FsmState, FsmEvent, FsmState]] = []
        self._now = 0.0
        self._vel = (0.0, 0.0)
        self._err_lp = 0.0
        self._last_step: float | None = None
        self._hover_since = 0.0
        self.hover_timeouts = 0
        # Checkpoint evidence (module docstring). ``count_on_measured`` is set by the runner when it
        # feeds the competition's samples; reset keeps it (it is how the machine is wired).
        self._evidence: Point | None = None  # the last sample counted on
        self._closest_m = math.inf  # closest evidence to the current target so far
        self._controlled_closest_m = math.inf  # closest controlled state to it so far
        # How deep the last counted checkpoint was entered: closest evidence / controlled state.
        self._depth_m = math.inf
        self._controlled_depth_m = math.inf
        self._counted_at = 0.0  # when the last checkpoint was counted (last step's time)
        self._controlled: Point | None = None  # the last state passed to step
        self._offset: Point = (0.0, 0.0)  # low-passed measured - controlled position
        self._aim: Point = (0.0, 0.0)  # the offset the current target's hover point is re-aimed by
        self.attempts = 0  # come-backs spent on the current target
        self._back_for: int | None = None  # the checkpoint flown back to (held until reached)
        self.failure: str | None = None  # why the machine gave up (FAILED)

    @property
    def done(self) -> bool:
        return self.state is FsmState.DONE

    def observe_measured(self, x_m: float, y_m: float) -> None:
        """One measured position: the sample the competition counts on (runner hook, called with
        every sample the competition's counter sees). Counts the current target exactly as the
        competition does; from then on ``step``'s (predicted) state no longer counts."""
        self.count_on_measured = True
        if self.state is FsmState.IDLE:
            return
        c = self._controlled
        if c is not None:  # the measurement's bias against the state being controlled
            a = 0.05  # ~20 samples: the mean offset, not the noise
            self._offset = (
                self._offset[0] + a * (x_m - c[0] - self._offset[0]),
                self._offset[1] + a * (y_m - c[1] - self._offset[1]),
            )
        self._count((x_m, y_m), self.radius_m)

    def _count(self, e: Point, radius: float) -> None:
        """The competition's rule on one evidence sample: one checkpoint per sample, inside ``radius``."""
        cps = self.route.checkpoints
        self._evidence = e
        if self.target_index >= len(cps):
            return
        if self.target_index >= 1:
            self._depth_m = min(self._depth_m, math.dist(e, cps[self.target_index - 1]))
        d = math.dist(e, cps[self.target_index])
        if d <= radius:
            self.target_index += 1
            self.attempts = 0
            self._depth_m, self._controlled_depth_m = min(d, self._closest_m), self._controlled_closest_m
            self._counted_at = self._now
            self._closest_m = math.inf
            self._controlled_closest_m = math.inf
            self._aim = (0.0, 0.0)
            self._back_for = None
        else:
            self._closest_m = min(self._closest_m, d)

    def _passed_target(self) -> bool:
        """The evidence is past the current target without having entered it: on its outgoing leg
        and receding (farther than its closest evidence by the hysteresis, outside the circle)."""
        t, e = self.target_index, self._evidence
        if e is None or t >= len(self.route.segments) or t < 1:
            return False
        d = math.dist(e, self.route.checkpoints[t])
        receding = d > max(self._closest_m + self.params.pass_hysteresis_m, self.radius_m)
        return receding and self.route.segments[t].project(e).s_m > 0.0

    def _anticipated(self, k: int, p: Point | None = None) -> bool:
        """Checkpoint ``k``, the current target, is not confirmed yet by the measurement, but the
        controlled state is inside its circle with the margin (``p`` now, else at its closest so
        far) and the evidence has not passed it: flying on may anticipate the measurement."""
        if not self.count_on_measured or self.target_index != k:
            return False
        inner = max(self.radius_m - self.params.checkpoint_margin_m, 0.5 * self.radius_m)
        d = self._controlled_closest_m if p is None else math.dist(p, self.route.checkpoints[k])
        return d <= inner and not self._passed_target()

    def _entered_deep(self, k: int) -> bool:
        """Checkpoint ``k`` was counted and entered with the margin by the measurement or by the
        controlled state (the true path then very likely entered it too)."""
        if self.target_index != k + 1:
            return self.target_index > k + 1
        inner = max(self.radius_m - self.params.checkpoint_margin_m, 0.5 * self.radius_m)
        return min(self._depth_m, self._controlled_depth_m) <= inner

    def _go_back(self, event: FsmEvent) -> None:
        """Hover over the first checkpoint not reached (resume its outgoing leg once reached)."""
        cps = self.route.checkpoints
        t = min(self.target_index, len(cps) - 1)
        self.attempts += 1
        self._back_for = t
        closest = "no sample" if not math.isfinite(self._closest_m) else f"closest {self._closest_m:.3f} m"
        _log.info(
            "checkpoint %d passed outside its %.2f m circle (%s): going back, attempt %d of %d",
            t, self.radius_m, closest, self.attempts, self.params.checkpoint_attempts,
        )
        self._hover_at(event, cps[t], min(t, len(self.route.segments) - 1))

    def start(self, now: float) -> None:
        self._now = now
        self.hover_point = self.route.checkpoints[0]
        self.segment_index = 0
        self._fire(FsmEvent.START)

    def _fire(self, event: FsmEvent) -> None:
        key = (self.state, event)
        if key not in TRANSITIONS:
            raise FsmError(f"event {event.value} is not allowed in state {self.state.value}")
        new = TRANSITIONS[key]
        self.events.append((self._now, self.state, event, new))
        if new is FsmState.HOVER and self.state is not FsmState.HOVER:
            self._hover_since = self._now
        self.state = new

    def _hover_at(self, event: FsmEvent, point: Point, resume_segment: int) -> None:
        self.hover_point = point
        self.segment_index = resume_segment
        self._fire(event)

    def step(self, now: float, x_m: float, y_m: float, vx_mps: float, vy_mps: float) -> Reference:
        """Advance the bookkeeping and the machine with the filtered state; return the references."""
        if self.state is FsmState.IDLE:
            self.start(now)
        dt = 0.0 if self._last_step is None else max(0.0, now - self._last_step)
        self._last_step = now
        self._now = now
        p = (x_m, y_m)
        self._controlled = p
        if self.target_index < len(self.route.checkpoints):
            d = math.dist(p, self.route.checkpoints[self.target_index])
            self._controlled_closest_m = min(self._controlled_closest_m, d)
        if self.target_index >= 1:
            d = math.dist(p, self.route.checkpoints[self.target_index - 1])
            self._controlled_depth_m = min(self._controlled_depth_m, d)
        self._track_error(p, dt)
        cps = self.route.checkpoints
        n = len(cps)
        if not self.count_on_measured:
            # No measurement fed: count on this state, less the margin (the competition's rule).
            inner = max(self.radius_m - self.params.checkpoint_margin_m, 0.5 * self.radius_m)
            if self.target_index == n - 1:
                inner = self.radius_m  # the last one: nothing to turn away early for
            self._count(p, inner)
        if self.state is FsmState.FAILED:
            return self._reference(p, math.hypot(vx_mps, vy_mps))
        if self.target_index >= n and self.state is not FsmState.DONE:
            self._fire(FsmEvent.LAST_REACHED)
            self.hover_point = cps[-1]
            self.segment_index = len(self.route.segments) - 1
        speed = math.hypot(vx_mps, vy_mps)
        self._vel = (vx_mps, vy_mps)
        # At most a couple of transitions per tick (e.g. SETTLED then an immediate TURN_ENTRY).
        for _ in range(3):
            if not self._transition(p, speed):
                break
        return self._reference(p, speed)

    def _transition(self, p: Point, speed: float) -> bool:
        """Fire at most one event for the current state; True when one fired."""
        prm, cps = self.params, self.route.checkpoints
        last_seg = len(self.route.segments) - 1
        if self.state is FsmState.HOVER:
            # Resume segment i only once its start checkpoint i has been reached; a checkpoint
            # flown back to (the last one has no leg after it) is held until reached.
            allowed = self.target_index > self.segment_index and self._back_for != self.target_index
            waited = self._now - self._hover_since
            if not allowed:
                return self._hover_for_target(waited)
            radius, vmax = prm.settle_radius_m, prm.settle_speed_mps
            if waited >= prm.settle_timeout_s:
                radius, vmax = max(radius, prm.relaxed_settle_radius_m), 2.0 * vmax
            settled = math.dist(p, self.hover_point) <= radius and speed <= vmax
            if allowed and (settled or waited >= prm.hover_max_s):
                if not settled or waited >= prm.settle_timeout_s:
                    self.hover_timeouts += 1
                self._fire(FsmEvent.SETTLED)
                return True
            return False
        flying = self.state in (FsmState.STRAIGHT, FsmState.TURN)
        if flying and self.segment_index >= self.target_index and self._passed_target():
            # Flew on before the measurement confirmed the last checkpoint, and it is past it: back.
            self._go_back(FsmEvent.MISSED)
            return True
        if self.state is FsmState.STRAIGHT:
            i = self.segment_index
            seg = self.route.segments[i]
            proj = seg.project(p)
            if abs(proj.cross_m) > prm.max_cross_track_m:
                self._hover_at(FsmEvent.OFF_TRACK, proj.nearest, i)
                return True
            if proj.s_m < -prm.max_behind_m:
                self._hover_at(FsmEvent.OFF_TRACK, seg.start, i)
                return True
            k = i + 1  # the corner / checkpoint at the end of this segment
            if self.target_index <= i and proj.s_m >= self.route.straight_end_m(i):
                # The whole leg flown and its start checkpoint still unconfirmed (no measurement
                # came, or none decided): go back now rather than wait at the next one for ever.
                self._go_back(FsmEvent.MISSED)
                return True
            if k <= last_seg and not self.plan.is_pivot(k) and self.route.corners[k] is not None:
                if proj.s_m >= self.plan.segments[i].s_end_m:
                    self._fire(FsmEvent.TURN_ENTRY)
                    return True
                return False
            # A pivot, a collinear checkpoint or the last one: fly through the checkpoint itself.
            # Turn away once it is counted and entered with the margin (by the measurement or the
            # controlled state; at the rim only, ``settle_timeout_s`` later), or anticipating the
            # lagging measurement once the controlled state is inside the margin (flown back to if
            # the measurement then passes outside).
            counted = self.target_index > k
            if k <= last_seg:
                rim_wait = counted and self._now - self._counted_at < prm.settle_timeout_s
                if (counted and (self._entered_deep(k) or not rim_wait)) or self._anticipated(k, p):
                    self.segment_index = k
                    self._fire(FsmEvent.PIVOT_DONE)
                    return True
            if proj.s_m > seg.length_m + prm.overshoot_m:
                if counted:  # counted at the rim, then overshot: hover over it, resume once settled
                    self._hover_at(FsmEvent.MISSED, cps[k], min(k, last_seg))
                else:
                    self._go_back(FsmEvent.MISSED)
                return True
            return False
        if self.state is FsmState.TURN:
            k = self.segment_index + 1
            corner = self.route.corners[k]
            assert corner is not None  # TURN is only entered at an arc corner
            arc = corner.locate(p)
            if abs(arc.radial_error_m) > prm.max_cross_track_m:
                self._hover_at(FsmEvent.OFF_TRACK, cps[k], k)
                return True
            out = self.route.segments[k].project(p)
            if arc.swept_rad >= corner.sweep_rad or out.s_m >= self.plan.segments[k].s_start_m:
                # Reached, or entered by the controlled state and still to be confirmed by a
                # measurement that has not passed it yet (it lags by the link delay).
                if self.target_index == k + 1 and not self._entered_deep(k):
                    # Counted (the competition's rule), but neither the measurement nor the
                    # controlled state came within the margin: the true path may have missed the
                    # circle. Hover over it once (allowed to resume as soon as settled).
                    self._hover_at(FsmEvent.MISSED, cps[k], k)
                elif self.target_index > k or self._anticipated(k):
                    self.segment_index = k
                    self._fire(FsmEvent.TURN_DONE)
                else:
                    self._go_back(FsmEvent.MISSED)
                return True
            return False
        return False

    def _hover_for_target(self, waited: float) -> bool:
        """HOVER while the leg to resume is not allowed: over the checkpoint not reached yet, for
        ``hover_max_s`` per attempt (re-aimed by the measured offset), then give up."""
        prm, cps = self.params, self.route.checkpoints
        t = min(self.target_index, len(cps) - 1)
        aim = (cps[t][0] - self._aim[0], cps[t][1] - self._aim[1])
        if self.hover_point != aim:
            # Held elsewhere (off track) with the leg's checkpoint unconfirmed: hold that checkpoint.
            self.hover_point = aim
            self.segment_index = min(t, len(self.route.segments) - 1)
        if waited < prm.hover_max_s:
            return False
        self.attempts += 1
        self.hover_timeouts += 1
        if self.attempts > prm.checkpoint_attempts:
            seen = f"closest {self._closest_m:.3f} m" if math.isfinite(self._closest_m) else "no sample"
            self.failure = (
                f"checkpoint {t} not reached after {prm.checkpoint_attempts} attempts "
                f"({seen}, circle {self.radius_m:g} m)"
            )
            _log.warning("%s: giving up", self.failure)
            self._fire(FsmEvent.GIVE_UP)
            return True
        # Aim where the measurement, not the controlled state, would sit on the checkpoint.
        ox, oy = self._offset
        norm = math.hypot(ox, oy)
        if norm > self.radius_m:
            ox, oy = ox * self.radius_m / norm, oy * self.radius_m / norm
        self._aim = (ox, oy)
        self.hover_point = (cps[t][0] - ox, cps[t][1] - oy)
        self.segment_index = min(t, len(self.route.segments) - 1)
        _log.info(
            "checkpoint %d not reached after %.0f s hovering: re-aimed by (%.3f, %.3f) m, attempt %d of %d",
            t, waited, -ox, -oy, self.attempts, prm.checkpoint_attempts,
        )
        self._fire(FsmEvent.RETRY)
        self._hover_since = self._now
        return True

    def _track_error(self, p: Point, dt: float) -> None:
        """Low-passed distance to the path being followed (0 while hovering)."""
        err = 0.0
        if self.state is FsmState.STRAIGHT:
            err = abs(self.route.segments[self.segment_index].project(p).cross_m)
        elif self.state is FsmState.TURN:
            corner = self.route.corners[self.segment_index + 1]
            if corner is not None:
                err = abs(corner.locate(p).radial_error_m)
        tau = self.plan.params.error_tau_s
        a = 1.0 if tau <= 0.0 or dt <= 0.0 else dt / (tau + dt)
        # Rises at once (a large error must slow the plan now), decays with tau.
        self._err_lp = err if err > self._err_lp else self._err_lp + a * (err - self._err_lp)

    def _approach_gain(self, seg_index: int, remaining_m: float, cross_m: float) -> float:
        """The factor on the cross-track position error on the approach to the last checkpoint
        (the end of straight ``seg_index``) before it is counted: 1 unless the error threatens to
        pass it outside its inner circle (the radius less ``finish_margin_m``), then growing
        linearly to ``1 + approach_error_gain`` at that inner radius."""
        k = seg_index + 1
        prm = self.params
        # The last checkpoint only: every true-path miss of the evaluation set was there (the
        # mission ends on it at the plan's full end speed); the pivots are flown slowly.
        if k != len(self.route.segments) or remaining_m > prm.approach_distance_m or self.target_index > k:
            return 1.0
        inner = max(self.radius_m - prm.finish_margin_m, 0.5 * self.radius_m)
        start = prm.approach_error_fraction * inner
        if cross_m <= start:
            return 1.0
        return 1.0 + prm.approach_error_gain * min(1.0, (cross_m - start) / (inner - start))

    def _reference(self, p: Point, speed: float) -> Reference:
        n = len(self.route.checkpoints)
        target = min(self.target_index, n)
        if self.state in (FsmState.HOVER, FsmState.DONE, FsmState.IDLE, FsmState.FAILED):
            h = self.hover_point
            return Reference(
                self.state,
                h[0] - p[0],
                h[1] - p[1],
                0.0,
                0.0,
                None,
                0.0,
                0.0,
                target,
                self.segment_index,
                self.done,
            )
        if self.state is FsmState.STRAIGHT:
            i = self.segment_index
            seg = self.route.segments[i]
            proj = seg.project(p)
            v_nominal = self.plan.planned_speed(i, proj.s_m)
            v = self._capped(v_nominal, seg.u)
            a = self.plan.planned_accel(i, proj.s_m, self._vel[0] * seg.u[0] + self._vel[1] * seg.u[1])
            if v_nominal > 0.0:
                a *= v / v_nominal
            if proj.s_m > seg.length_m:
                # Past the checkpoint: hold it with the whole position loop (hover semantics, no
                # along-track direction). Along the track only the plan's feed-forward acts, which is
                # zero here, so a following wind would otherwise hold the drone short of the overshoot
                # test, outside the circle, for ever (seen: 0.25 m past the last checkpoint).
                end = seg.end
                return Reference(
                    self.state, end[0] - p[0], end[1] - p[1], 0.0, 0.0, None, 0.0, 0.0, target, i, False
                )
            ref = proj.nearest
            # The last approach: the cross-track error is pressed harder as it threatens the
            # circle (braking instead was tried: on a plant with one slow axis braking itself
            # bends the path off the line, 0.56 m on the Fig. 6 plant).
            g = self._approach_gain(i, seg.length_m - proj.s_m, math.dist(ref, p))
            ex, ey = g * (ref[0] - p[0]), g * (ref[1] - p[1])
            return Reference(
                self.state,
                ex,
                ey,
                v * seg.u[0],
                v * seg.u[1],
                seg.u,
                a * seg.u[0],
                a * seg.u[1],
                target,
                i,
                False,
            )
        k = self.segment_index + 1
        corner = self.route.corners[k]
        assert corner is not None
        arc = corner.locate(p)
        v = self._capped(self.plan.turn_speed(k), arc.tangent)
        # Centripetal acceleration v^2/R towards the centre: the left normal of the tangent
        # for a left turn, the right normal for a right turn.
        a_c = v * v / corner.radius_m if corner.radius_m > 0.0 else 0.0
        nx, ny = -arc.tangent[1] * corner.turn_sign, arc.tangent[0] * corner.turn_sign
        return Reference(
            self.state,
            arc.nearest[0] - p[0],
            arc.nearest[1] - p[1],
            v * arc.tangent[0],
            v * arc.tangent[1],
            arc.tangent,
            a_c * nx,
            a_c * ny,
            target,
            self.segment_index,
            False,
        )
