"""The flight runner: the one loop that owns a clock and a backend, and flies a mission.

One control tick, as data (``shared/design/architecture.md``)::

    navdata datagram -> DroneLink.receive_navdata -> Navdata (SI) --+
    mocap datagram  -> MocapReceiver            -> Pose (world)  --+-> Estimator.step (KF + wind)
                                   Supervisor.update(now, health) -> continue / hold / land / cut
                                   TrajectoryController.step      -> pitch, roll in [-1, 1]
    DroneLink.set_pcmd(Pcmd) -> DroneLink.datagrams_to_send(now) -> backend -> drone / emulator

Phases: CONNECT (navdata flows, every CONFIG acknowledged) -> PREFLIGHT (the supervisor's take-off
gate) -> TAKEOFF (REF bit 9 until navdata shows flying) -> MISSION (the FSM flies the route; the
competition's bookkeeping advances the target when the measured position enters the checkpoint
radius) -> LANDING (REF bit 9 cleared until navdata shows landed) -> DONE. Any failsafe decision
overrides: HOLD sends PCMD flag 0 (hover in place), LAND lands, EMERGENCY_STOP cuts the motors
through the state-aware emergency of the link.

Frames: the wire speaks the SDK's senses (roll > 0 tilts right, navdata vy > 0 is to the right,
psi clockwise); the world and the design model use x forward, y left, z up, counter-clockwise
yaw. This module converts at the boundary: roll, vy and psi change sign.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Protocol, TextIO

from ardrone_proto.at import Pcmd
from ardrone_proto.constants import ArdroneState, CtrlState
from ardrone_proto.link import (
    BadNavdata,
    CommandTimeout,
    ConfigFailed,
    DroneLink,
    DroppedNavdata,
    LinkConfig,
    LinkEvent,
    NavdataReceived,
)
from ardrone_proto.navdata import Navdata
from groundstation.backends import Backend
from groundstation.control.controller import ControllerProfile, ControlOutput, TrajectoryController
from groundstation.control.fsm import FinishGate, FsmState
from groundstation.crashonly import GuardedSink, minimal_report, recover
from groundstation.estimation import Estimator, StateEstimate
from groundstation.flightlog import (
    estimate_record,
    link_record,
    navdata_record,
    pose_record,
    references_record,
    tick_record,
    truth_record,
)
from groundstation.metrics import RouteIndexAccumulator
from groundstation.mission import Mission
from groundstation.mocap import Pose
from groundstation.observers import RecordSink
from groundstation.safety import Action, Decision, Health, Supervisor
from sim_backend.models.simplified import SimplifiedParams

if TYPE_CHECKING:
    from groundstation.operator import OperatorControl

# Failsafe entries that record an outcome, not a command sent to the drone.
_NOTHING_SENT = ("LINK_LOST_END", "LANDING_UNCONFIRMED", "CRASH")
# A mocap frame this much later than the fastest delivery seen means the sender's clock went back
# (no frame that old is worth fusing as a lagged fix: the filter's history holds ~2 s).
MOCAP_CLOCK_JUMP_S = 0.5


class Phase(enum.Enum):
    CONNECT = "connect"
    PREFLIGHT = "preflight"
    TAKEOFF = "takeoff"
    MISSION = "mission"
    LANDING = "landing"
    DONE = "done"


@dataclasses.dataclass(frozen=True)
class RunnerOptions:
    connect_timeout_s: float = 15.0
    preflight_timeout_s: float = 10.0
    takeoff_timeout_s: float = 15.0
    landing_timeout_s: float = 20.0
    mission_timeout_s: float | None = None  # None: the mission's (Mission.mission_timeout_s)
    # With navdata lost this long and the landing not confirmed, the flight ends (exit 1): the
    # drone is on its own watchdog and nothing sent reaches it (docs/safety.md).
    link_lost_end_s: float = 30.0
    altitude_kp_per_s: float = 1.2  # climb-rate command per metre of altitude error
    progress_period_s: float = 1.0
    navdata_mode: Literal["demo", "full"] = "demo"  # 15 Hz demo, or 200 Hz full (options below)
    navdata_options: int | None = None  # None: the link's default mask for the mode
    # One-way link delays (AT, navdata) the estimate is propagated over (issue 11): configured, or
    # what the link is known to have (the sim's fault settings).
    link_delay_s: tuple[float, float] = (0.0, 0.0)


@dataclasses.dataclass
class _Stats:
    navdata_packets: int = 0
    mocap_poses: int = 0
    mocap_invalid: int = 0
    control_ticks: int = 0
    at_datagrams: int = 0
    fsm_transitions: int = 0
    hold_ticks: int = 0


class OperatorInput:
    """Operator requests: the first lands at once, the second cuts the motors."""

    def __init__(self) -> None:
        self.requests = 0

    def press(self) -> None:
        self.requests += 1


class MissionController(Protocol):
    """What flies the MISSION phase: the paper's FSM, or a step experiment's open-loop schedule."""

    @property
    def done(self) -> bool: ...

    def reset(self, now: float) -> None: ...

    def step(self, now: float, estimate: StateEstimate, yaw_rad: float = 0.0) -> ControlOutput: ...


class FlightRunner:
    """Fly ``mission`` through ``backend``; :meth:`run` returns the JSON-able report.

    ``controller`` replaces the trajectory controller (a step experiment), and ``targets`` the
    mission's checkpoints; with no targets the mission ends when the controller is done.
    """

    def __init__(
        self,
        mission: Mission,
        profile: ControllerProfile,
        design_model: SimplifiedParams,
        backend: Backend,
        *,
        log: RecordSink | None = None,
        options: RunnerOptions | None = None,
        progress: TextIO | None = None,
        operator: OperatorInput | None = None,
        on_tick: Callable[[FlightRunner, float], None] | None = None,
        controller: MissionController | None = None,
        targets: Sequence[tuple[float, float]] | None = None,
        control: OperatorControl | None = None,
    ) -> None:
        self.mission = mission
        self.profile = profile
        self.design_model = design_model
        self.backend = backend
        # Crash-only (groundstation/crashonly.py): a failing sink is named as such in the report.
        self.log: RecordSink | None = GuardedSink(log) if log is not None else None
        self.options = options if options is not None else RunnerOptions()
        self.progress = progress
        self.operator = operator if operator is not None else OperatorInput()
        self.on_tick = on_tick
        self.phase = Phase.CONNECT
        self.phase_since = 0.0
        self.link: DroneLink | None = None
        self.supervisor = Supervisor(mission.safety)
        self.estimator: Estimator | None = None
        self._controller_override = controller
        self.controller: MissionController | None = None
        self.targets = tuple(mission.checkpoints[1:] if targets is None else targets)
        # The competition's indices need a route; a step experiment has none to measure against.
        route = self.targets or mission.checkpoints[1:]
        self.indices = RouteIndexAccumulator(route, start=mission.start)
        self.truth_indices = RouteIndexAccumulator(route, start=mission.start)
        self.target_index = 0
        self.mission_start_s: float | None = None
        self.mission_end_s: float | None = None
        self.failsafe: dict[str, Any] | None = None
        self.failsafe_actions: list[dict[str, Any]] = []  # every failsafe action, in order
        self.crash: dict[str, Any] | None = None  # set when a stage of the tick raised
        self._stage = "start"  # the stage of the tick running now, named if it raises
        self.events: list[dict[str, Any]] = []
        self.stats = _Stats()
        self._pose: Pose | None = None
        self._pose_fresh = False
        self._velocity_fresh = False
        self._estimate: StateEstimate | None = None
        self._last_output: ControlOutput | None = None
        # (pitch, roll) of the PCMD in force, world senses: what the filter predicts with. Hover
        # (flag 0) is (0, 0): the drone's own hover, whatever the controller's last output was.
        self._flown: tuple[float, float] = (0.0, 0.0)
        self._last_action = Action.CONTINUE
        self._fsm_state: FsmState | None = None
        self._next_progress = 0.0
        self._operator_seen = 0
        self.emergency_sent = False
        self._config_failures: list[str] = []
        self._logged_pcmd: Pcmd | None = None
        self.control = control  # console / API requests, drained by the tick
        self._next_operator_status = 0.0
        self._navdata_raw: bytes | None = None
        self._mocap_clock_offset: float | None = None  # min(receive - frame time): the fastest delivery
        # Per checkpoint: did the true path enter its circle (watched from its approach until the
        # next one is counted, as the measured count may come a sample before the truth's entry).
        self._true_closest_m = [math.inf] * len(self.targets)  # entered: closest <= the radius
        self._finish: FinishGate | None = None  # the last one counted: when the mission ends
        # The route starts when the drone leaves the start hover (the kit's drone starts at rest on
        # the start point; ours first has to get back there from wherever take-off put it).
        self.route_start_s: float | None = None
        self.start_hover_max_m = 0.0

    # --- set-up ---------------------------------------------------------------------------------

    def _link_config(self) -> LinkConfig:
        backend = self.backend
        return LinkConfig(
            drone_ip=backend.drone_ip,
            navdata_port=backend.navdata_port,
            at_port=backend.at_port,
            navdata_mode=self.options.navdata_mode,
            navdata_options=self.options.navdata_options,
            # A reordered CONFIG datagram is overtaken by the next tick and dropped by the drone's
            # sequence rule; on a poor link a key needs more than the default 3 retries.
            config_retries=6,
        )

    def _queue_mission_config(self, link: DroneLink) -> None:
        limits = self.mission.drone
        # control:outdoor first: it selects which indoor/outdoor variant the limits are stored in.
        link.configure("control:outdoor", False)
        link.configure("control:flight_without_shell", False)
        link.configure("control:euler_angle_max", limits.euler_angle_max_rad)
        link.configure("control:control_vz_max", limits.control_vz_max_mps * 1000.0)
        link.configure("control:control_yaw", limits.control_yaw_radps)
        link.configure("control:altitude_max", round(limits.altitude_max_m * 1000.0))

    # --- the loop -------------------------------------------------------------------------------

    def run(self) -> dict[str, Any]:
        backend = self.backend
        backend.open()
        try:
            return self._run()
        finally:
            backend.close()

    def _run(self) -> dict[str, Any]:
        backend = self.backend
        clock = backend.clock
        now = clock.now()
        # The model backend's encoder also hands the commands to its plant (backends_model.py).
        link = self.link = DroneLink(self._link_config(), encoder=getattr(backend, "at_encoder", None))
        self._queue_mission_config(link)
        self.phase_since = now
        period = self.profile.control_period_s
        next_control = now
        while self.phase is not Phase.DONE:
            try:
                next_control = self._tick(now, next_control, period)
                now = clock.now()
            except Exception as exc:  # crash-only: any defect lands the drone and is reported
                recover(self, clock.now(), exc, self._stage)
                break
        try:
            return self.report(clock.now())
        except Exception as exc:  # the report itself must not be what is lost
            return minimal_report(self, clock.now(), exc)

    def _tick(self, now: float, next_control: float, period: float) -> float:
        backend, link = self.backend, self.link
        assert link is not None
        self._stage = "backend"
        received = backend.wait(min(link.get_timer(), next_control))
        now = backend.clock.now()
        for data, source in received.navdata:
            self._stage = "link"
            self._navdata_raw = data  # logged with the decoded packet: replay feeds it back
            self._on_events(link.receive_navdata(data, source, now), now)
        self._stage = "mocap"
        for pose in received.poses:
            self._on_pose(pose, now)
        if now >= link.get_timer():
            self._stage = "link"
            self._on_events(link.handle_timer(now), now)
        if now >= next_control:
            self._stage = "control tick"
            self._control_tick(now)
            next_control += period
            if next_control <= now:  # fell behind (a slow machine): no burst of ticks
                next_control = now + period
        self._stage = "link"
        # Most wakes are a mocap frame with nothing due on the link (get_timer covers every timer).
        due = link.datagrams_to_send(now) if now >= link.get_timer() else ()
        for channel, data in due:
            self._stage = "backend"
            backend.send(channel, data, now)
            if channel == "at":
                self.stats.at_datagrams += 1
                if self.log is not None:
                    self.log.log("/commands", now, {"raw": data.decode("ascii", "replace")})
        if self.on_tick is not None:
            self._stage = "operator input"
            self.on_tick(self, now)
        return next_control

    # --- inputs ---------------------------------------------------------------------------------

    def _on_events(self, events: list[LinkEvent], now: float) -> None:
        for event in events:
            if isinstance(event, NavdataReceived):
                self._on_navdata(event.navdata, now)
                continue
            if isinstance(event, BadNavdata | DroppedNavdata):
                continue  # counted by the link; not worth an event line each
            if isinstance(event, ConfigFailed):
                self._config_failures.append(event.key)
            self._event(now, "link", type(event).__name__, _describe(event))

    def _on_navdata(self, navdata: Navdata, now: float) -> None:
        self.stats.navdata_packets += 1
        if navdata.demo is not None:
            self._velocity_fresh = True
        if self.log is not None:
            self.log.log("/navdata", now, navdata_record(now, navdata, self._navdata_raw))

    def _on_pose(self, pose: Pose, now: float) -> None:
        self.stats.mocap_poses += 1
        if not pose.valid:
            self.stats.mocap_invalid += 1
        self._pose = pose
        self._pose_fresh = True
        if self.log is not None:
            self.log.log("/mocap", now, pose_record(now, pose))
        if self.phase is Phase.MISSION and pose.valid and math.isfinite(pose.x_m) and math.isfinite(pose.y_m):
            self._competition_sample(now, pose.x_m, pose.y_m)

    def _competition_sample(self, now: float, x: float, y: float) -> None:
        """The benchmark's bookkeeping on the measured position (the organisers' mocap)."""
        if self.route_start_s is None:
            truth = self.backend.truth()
            if truth is not None:  # how far take-off put it (reported, not scored)
                off = math.dist((truth.x_m, truth.y_m), self.mission.start)
                self.start_hover_max_m = max(self.start_hover_max_m, off)
            return
        index, targets = self.target_index, self.targets
        if index >= len(targets):
            if self._finish is not None and self.mission_end_s is None:
                self._finish_sample(now, x, y)
            return
        self.indices.add(now, x, y, index)
        truth = self.backend.truth()
        radius = self.mission.checkpoint_radius_m
        if truth is not None:
            tx, ty = truth.x_m, truth.y_m
            self.truth_indices.add(now, tx, ty, index)
            for k in (index - 1, index):
                if k >= 0:
                    d = math.hypot(tx - targets[k][0], ty - targets[k][1])
                    if d < self._true_closest_m[k]:
                        self._true_closest_m[k] = d
        fsm = getattr(self.controller, "fsm", None)
        if fsm is not None and fsm.count_on_measured:
            fsm.observe_measured(x, y)  # the very samples counted below, so the two never disagree
        target = targets[index]
        if math.hypot(x - target[0], y - target[1]) <= radius:
            self._event(now, "mission", "waypoint", f"checkpoint {self.target_index + 1} reached")
            self.target_index += 1
            if self.target_index == len(self.targets):
                # Counted (the competition's rule); the mission ends once the measurement is the
                # profile's margin inside (control/fsm.py FinishGate), so the truth is inside too.
                margin = self.profile.fsm.finish_margin_m if self.controller is not None else 0.0
                self._finish = FinishGate(target, radius, margin, now)
                self._finish_sample(now, x, y, counted=True)

    def _finish_sample(self, now: float, x: float, y: float, counted: bool = False) -> None:
        """A sample between the last count and the mission's end: part of the route (its indices,
        the truth's closest approach), as the route time runs to the end."""
        assert self._finish is not None
        k = len(self.targets) - 1
        truth = self.backend.truth()
        if not counted:  # the count's own sample is accounted already
            self.indices.add(now, x, y, k)
            if truth is not None:
                self.truth_indices.add(now, truth.x_m, truth.y_m, k)
        if truth is not None:
            d = math.hypot(truth.x_m - self.targets[k][0], truth.y_m - self.targets[k][1])
            self._true_closest_m[k] = min(self._true_closest_m[k], d)
        if self._finish.observe(now, x, y):
            self._complete(now)

    def _complete(self, now: float) -> None:
        self.mission_end_s = now
        self._event(now, "mission", "complete", "every checkpoint reached")

    # --- the control tick -------------------------------------------------------------------------

    def _health(self, now: float) -> Health:
        link = self.link
        assert link is not None
        navdata = link.navdata
        demo = navdata.demo if navdata is not None else None
        position = None
        if self._estimate is not None:
            position = (self._estimate.x_m, self._estimate.y_m, self._altitude())
        health: Health = object.__new__(Health)  # Health(...) without the frozen __init__ (per tick)
        health.__dict__.update(
            navdata_time_s=link.last_navdata_time,
            state=navdata.state if navdata is not None else ArdroneState(0),
            battery_percent=float(demo.battery_percent) if demo is not None else None,
            mocap_pose=self._pose,
            position_m=position,
            operator_requests=self.operator.requests,
            operator_cut=self.control is not None and self.control.cut_requested,
        )
        return health

    def _altitude(self) -> float:
        pose = self._pose
        if pose is not None and pose.valid:
            return pose.z_m
        link = self.link
        demo = link.navdata.demo if link is not None and link.navdata is not None else None
        return demo.altitude_m if demo is not None else 0.0

    def _yaw(self) -> float:
        link = self.link
        demo = link.navdata.demo if link is not None and link.navdata is not None else None
        return -demo.psi_rad if demo is not None else 0.0  # SDK psi is clockwise

    def _set_phase(self, phase: Phase, now: float, why: str) -> None:
        if phase is self.phase:
            return
        self._event(now, "phase", phase.value, why)
        self.phase = phase
        self.phase_since = now

    def _control_tick(self, now: float) -> None:
        link = self.link
        assert link is not None
        self.stats.control_ticks += 1
        if self.log is not None:
            # The tick's time (replay ticks at it) and the emulated drone's truth (3D views).
            self.log.log("/tick", now, tick_record(now, self.phase.value))
            truth = self.backend.truth()
            if truth is not None:
                self.log.log("/truth", now, truth_record(truth))
        if self.control is not None:
            self._stage = "operator"
            self._drain_operator_requests(now)
        navdata = link.navdata
        flying = navdata is not None and navdata.has(ArdroneState.FLY)
        elapsed = now - self.phase_since
        opts = self.options

        if self.phase is Phase.CONNECT:
            if link.ready:
                self._set_phase(Phase.PREFLIGHT, now, "navdata flows and the configuration is acknowledged")
            elif elapsed > opts.connect_timeout_s:
                self._abort(now, "connect", "no navdata / configuration not acknowledged in time")
            self._progress(now)
            return

        # The supervisor judges this tick's mocap pose against the estimate before it is corrected
        # by that pose (the jump gate), and says whether mocap may correct the filter at all.
        health = self._health(now)

        if self.phase is Phase.PREFLIGHT:
            if self.operator.requests:
                self._abort(now, "operator", "operator stop before take-off")
                return
            self._stage = "supervisor"
            allowed, reason = self.supervisor.takeoff_allowed(now, health)
            if self.control is not None and self.control.holds_on_ground():
                self.phase_since = now  # a manual flight waits for the operator's take-off
            elif allowed:
                link.ftrim()
                link.takeoff()
                self._set_phase(Phase.TAKEOFF, now, "take-off gate passed")
            elif elapsed > opts.preflight_timeout_s:
                self._abort(now, "preflight", f"take-off refused: {reason}")
            self._progress(now)
            return

        if self.phase is Phase.DONE:
            return
        if self._link_lost_too_long(now):
            return

        self._stage = "supervisor"
        decision = self.supervisor.update(now, health)
        # Every fresh valid pose goes to the filter, even one the supervisor found implausible: the
        # filter's own innovation gate rejects outliers and re-acquires after a run of rejections.
        # Withholding poses here would deadlock once the estimate has drifted (the supervisor's
        # jump gate compares poses with that very estimate, so it would never clear).
        self._update_estimate(now)
        self._apply_decision(now, decision)
        self._answer_operator(now, decision)

        if self.phase is Phase.TAKEOFF:
            self._set_pcmd(now, Pcmd.hover())
            at_height = self._altitude() >= 0.7 * self.mission.altitude_m
            state = navdata.demo.flight_state if navdata is not None and navdata.demo else None
            if flying and state in (CtrlState.HOVERING, CtrlState.FLYING) and at_height:
                self._start_mission(now)
            elif elapsed > opts.takeoff_timeout_s:
                self._abort(now, "takeoff", "navdata did not confirm the take-off in time", land=True)
        elif self.phase is Phase.MISSION:
            self._fly(now, decision)
        elif self.phase is Phase.LANDING:
            self._set_pcmd(now, Pcmd.hover())
            if navdata is not None and navdata.has(ArdroneState.EMERGENCY) and not flying:
                self._set_phase(Phase.DONE, now, "motors cut (emergency)")
            elif (
                navdata is not None
                and not flying
                and (navdata.demo is None or navdata.demo.flight_state == CtrlState.LANDED)
            ):
                self._set_phase(Phase.DONE, now, "navdata shows landed")
            elif elapsed > opts.landing_timeout_s:
                self._event(now, "landing", "timeout", "navdata did not confirm the landing")
                last = link.last_navdata_time
                if last is None or now - last > self.mission.safety.navdata_lost_s:
                    why = f"landing not confirmed, navdata lost for {now - (last or now):.1f} s"
                    self.record_failsafe(now, "LANDING_UNCONFIRMED", [why])
                self._set_phase(Phase.DONE, now, "landing not confirmed")
        self._progress(now)

    def _answer_operator(self, now: float, decision: Decision) -> None:
        """Say, once per press, what the press actually did on the wire (issue 18: "landing now"
        was printed while nothing could reach the drone)."""
        requests = self.operator.requests
        if requests <= self._operator_seen:
            return
        self._operator_seen = requests
        asked = "LAND" if requests == 1 else "EMERGENCY_STOP"
        link = self.link
        last = link.last_navdata_time if link is not None else None
        lost = last is None or now - last > self.mission.safety.navdata_lost_s
        if decision.action.name == asked and not lost:
            detail = f"{asked} sent"
        elif decision.action.name == asked:
            detail = f"{asked} sent, but the link is lost: the drone may not receive it"
        else:
            detail = (
                f"{asked} not sent: the link is lost, holding (hover) until navdata returns"
                if lost
                else f"{asked} not sent: {decision.action.name} in force"
            )
        self._event(now, "operator", f"request {requests}", detail)

    def _link_lost_too_long(self, now: float) -> bool:
        """End the flight once navdata has been lost ``link_lost_end_s`` with the landing
        unconfirmed: what is sent no longer reaches the drone, which is on its own watchdog."""
        link = self.link
        last = link.last_navdata_time if link is not None else None
        if last is None or now - last <= self.options.link_lost_end_s:
            return False
        why = (
            f"navdata lost for {now - last:.1f} s (> {self.options.link_lost_end_s:g} s), landing not "
            "confirmed: the drone is on its own watchdog (hover, then land on a low battery)"
        )
        self.record_failsafe(now, "LINK_LOST_END", [why])
        self._event(now, "safety", "LINK_LOST_END", why)
        self._set_phase(Phase.DONE, now, "link lost, landing unconfirmed")
        return True

    def _update_estimate(self, now: float) -> None:
        estimator = self.estimator
        if estimator is None:
            return
        pose = self._pose
        fresh = self._pose_fresh and pose is not None and pose.valid
        mocap_xy = (pose.x_m, pose.y_m) if fresh and pose is not None else None
        velocity = None
        link = self.link
        if self._velocity_fresh and link is not None and link.navdata is not None and link.navdata.demo:
            demo = link.navdata.demo
            velocity = (demo.vx_mps, -demo.vy_mps)  # SDK vy is to the right
        self._pose_fresh = self._velocity_fresh = False
        mocap_age = self._mocap_age(pose, now) if mocap_xy is not None and pose is not None else 0.0
        out = self._last_output
        # The command sent at the previous tick, as sent: after the mission's end (the landing), a
        # hold or take-off it is a hover, never the controller's last output (predicting with a
        # stale full-tilt command made the filter diverge during every landing).
        pitch, roll = self._flown
        self._stage = "estimator"
        gain = getattr(self.controller, "plant_gain", None)  # the identified plant (issue 11)
        if gain is not None:
            estimator.input_gain = gain
        lag = getattr(self.controller, "plant_lag_scale", None)  # ... and its lag: the filter's model
        if lag is not None:
            estimator.lag_scale = lag
        self._estimate = est = estimator.step(now, pitch, roll, mocap_xy, velocity, self._yaw(), mocap_age)
        observe = getattr(self.controller, "observe", None)  # online plant identification (issue 11)
        if observe is not None:
            flown = self.phase is Phase.MISSION and self.mission_end_s is None
            flown = flown and out is not None and not out.hover
            observe(now, est, pitch, roll, flown and self._last_action is Action.CONTINUE)
        if self.log is not None:
            # State, covariance and innovations: enough to replay or audit the filter offline.
            self.log.log("/estimate", now, estimate_record(est, estimator))

    def _mocap_age(self, pose: Pose, now: float) -> float:
        """How old the pose's frame is, from its own timestamp: the sender's clock is offset by
        the fastest delivery seen (so the age is the latency beyond the fastest one)."""
        if pose.source_time_s is None:
            return max(0.0, now - pose.t_rx)
        offset = pose.t_rx - pose.source_time_s
        if self._mocap_clock_offset is None or offset < self._mocap_clock_offset:
            self._mocap_clock_offset = offset
        elif offset - self._mocap_clock_offset > MOCAP_CLOCK_JUMP_S:
            # The sender's clock went back (Motive restarted, a new take): every later frame would
            # look seconds old to the filter. Count from this frame on.
            back = offset - self._mocap_clock_offset
            self._event(now, "mocap", "clock_jump", f"frame times went back {back:.3f} s")
            self._mocap_clock_offset = offset
        return max(0.0, now - (pose.source_time_s + self._mocap_clock_offset))

    def _start_mission(self, now: float) -> None:
        x0, y0 = self.mission.start
        pose = self._pose
        if pose is not None and pose.valid:
            x0, y0 = pose.x_m, pose.y_m
        self.estimator = Estimator(
            self.design_model, self.profile.estimator, self.profile.control_period_s, x0, y0
        )
        self.estimator.set_delays(*self.options.link_delay_s)
        self.controller = self._controller_override or TrajectoryController(
            self.mission, self.profile, self.design_model
        )
        if isinstance(self.controller, TrajectoryController):
            self.controller.link_delay_s = sum(self.options.link_delay_s)
            self.controller.at_delay_s = self.options.link_delay_s[0]
        self.controller.reset(now)
        fsm = getattr(self.controller, "fsm", None)  # issue 11: the FSM counts on the competition's samples
        if fsm is not None and self.targets == tuple(self.mission.checkpoints[1:]):
            fsm.count_on_measured = True
        self.mission_start_s = now
        self._set_phase(Phase.MISSION, now, "airborne")
        self._update_estimate(now)

    def _fly(self, now: float, decision: Decision) -> None:
        link, controller, est = self.link, self.controller, self._estimate
        assert link is not None and controller is not None and est is not None
        finish = self._finish  # counted: its time bound holds even if no mocap sample comes
        if self.mission_end_s is None and finish is not None and finish.expired(now):
            self._complete(now)
        if self.mission_end_s is not None:
            self._set_pcmd(now, Pcmd.hover())
            link.land()
            self._set_phase(Phase.LANDING, now, "mission complete")
            return
        timeout = self.options.mission_timeout_s
        if timeout is None:
            timeout = self.mission.mission_timeout_s
        if now - (self.mission_start_s or now) > timeout:
            self._abort(now, "mission", "mission timeout", land=True)
            return
        if self.control is not None and self.control.overrides_mission:
            self._stage = "operator"
            self._fly_operator(now, decision)
            return
        self._stage = "controller"
        # The command acts after the AT delay: control the state predicted to then.
        ahead = self.estimator.ahead(self._yaw()) if self.estimator is not None else est
        out = controller.step(now, ahead, self._yaw())
        self._last_output = out
        failure = getattr(getattr(controller, "fsm", None), "failure", None)  # bounded come-backs spent
        if failure:
            self._abort(now, "mission", failure, land=True)
            return
        if self.route_start_s is None and (out.fsm_state is not FsmState.HOVER or not self.targets):
            self.route_start_s = now
            self._event(now, "mission", "route_start", "left the start hover")
        if not self.targets and controller.done:
            self.mission_end_s = now
            self._event(now, "mission", "complete", "the controller finished its schedule")
        if out.fsm_state is not self._fsm_state:
            if self._fsm_state is not None:
                self.stats.fsm_transitions += 1
            if self.log is not None:
                self.log.log(
                    "/fsm",
                    now,
                    {"from": self._fsm_state.value if self._fsm_state else None, "to": out.fsm_state.value},
                )
            self._fsm_state = out.fsm_state
        if self.log is not None:
            self.log.log("/references", now, references_record(out))
        if decision.action is Action.CONTINUE and out.hover:
            self._set_pcmd(now, Pcmd.hover())
        elif decision.action is Action.CONTINUE:
            gaz = self._gaz()
            self._set_pcmd(now, Pcmd.progressive(roll=-out.roll, pitch=out.pitch, gaz=gaz, yaw=0.0))
        else:
            self.stats.hold_ticks += 1
            self._set_pcmd(now, Pcmd.hover())

    def _drain_operator_requests(self, now: float) -> None:
        """Apply the operator's queued requests (console, API) here in the tick; log each as an event,
        and publish the operator's state on ``/operator`` at 25 Hz."""
        control = self.control
        assert control is not None
        for request in control.drain():
            accepted, detail = control.apply(request, now, self.phase.value)
            if accepted and detail == "teleop":
                continue  # a stick refresh is not an event; the commands it gives are logged
            kind = request.action if accepted else f"{request.action} refused"
            self._event(now, "operator", kind, f"{detail} (by {request.client}, {request.source})")
            if accepted and request.action == "land" and self.operator.requests == 0:
                self.operator.press()  # the supervisor lands, as for the stop key
        if self.log is not None and now >= self._next_operator_status:
            self._next_operator_status = now + 0.04
            status = control.status(now)
            truth = self.backend.truth()
            status.update(
                phase=self.phase.value,
                fsm_state=self._fsm_state.value if self._fsm_state is not None else None,
                target_index=self.target_index,
                truth=[truth.x_m, truth.y_m, truth.z_m] if truth is not None else None,
            )
            self.log.log("/operator", now, status)

    def _fly_operator(self, now: float, decision: Decision) -> None:
        """Paused or manual: hover, or the operator's clamped sticks while the supervisor allows."""
        control = self.control
        assert control is not None
        sticks = control.command(now, self._altitude(), self.mission, self._estimate, self._yaw())
        if decision.action is not Action.CONTINUE:
            self.stats.hold_ticks += 1
            sticks = None
        if sticks is None:
            self._set_pcmd(now, Pcmd.hover())
            pitch = roll = 0.0
        else:
            pitch, wire_roll, gaz, yaw = sticks
            self._set_pcmd(now, Pcmd.progressive(roll=wire_roll, pitch=pitch, gaz=gaz, yaw=yaw))
            roll = -wire_roll
        # The filter predicts with what is flown (world senses: roll > 0 towards +y).
        self._last_output = ControlOutput(
            pitch=pitch,
            roll=roll,
            fsm_state=self._fsm_state or FsmState.HOVER,
            dx_ref=0.0,
            dy_ref=0.0,
            vx_ref=0.0,
            vy_ref=0.0,
            target_index=self.target_index,
            done=False,
            hover=sticks is None,
        )

    def _set_pcmd(self, now: float, pcmd: Pcmd) -> None:
        """Set the command repeated every AT tick; log it when it changes, in the world's senses
        (roll > 0 towards +y) beside the raw AT datagrams, so ``identify`` can read it back."""
        link = self.link
        assert link is not None
        link.set_pcmd(pcmd)
        self._flown = (pcmd.pitch, -pcmd.roll) if pcmd.flag & 1 else (0.0, 0.0)
        if self.log is not None and pcmd != self._logged_pcmd:
            self._logged_pcmd = pcmd
            self.log.log(
                "/commands",
                now,
                {
                    "flag": pcmd.flag,
                    "pitch": pcmd.pitch,
                    "roll": -pcmd.roll,
                    "gaz": pcmd.gaz,
                    "yaw": -pcmd.yaw,
                },
            )

    def _gaz(self) -> float:
        error = self.mission.altitude_m - self._altitude()
        vz = self.options.altitude_kp_per_s * error
        return max(-1.0, min(1.0, vz / self.mission.drone.control_vz_max_mps))

    def _apply_decision(self, now: float, decision: Decision) -> None:
        link = self.link
        assert link is not None
        action = decision.action
        if action is not self._last_action:
            self._event(now, "safety", action.name, "; ".join(decision.reasons) or "recovered")
            if action > Action.HOLD:
                self.record_failsafe(now, action.name, list(decision.reasons))
            self._last_action = action
        if action is Action.HOLD:
            self._set_pcmd(now, Pcmd.hover())
        elif action is Action.LAND:
            self._set_pcmd(now, Pcmd.hover())
            if self.phase is not Phase.LANDING:
                link.land()
                self._set_phase(Phase.LANDING, now, "failsafe: " + "; ".join(decision.reasons))
        elif action is Action.EMERGENCY_STOP:
            if not self.emergency_sent:
                link.emergency_stop()
                self.emergency_sent = True
            if self.phase is not Phase.LANDING:
                self._set_phase(Phase.LANDING, now, "emergency stop: " + "; ".join(decision.reasons))

    def _abort(self, now: float, where: str, reason: str, *, land: bool = False) -> None:
        self.record_failsafe(now, "ABORT", [f"{where}: {reason}"])
        self._event(now, where, "abort", reason)
        link = self.link
        if land and link is not None:
            self._set_pcmd(now, Pcmd.hover())
            link.land()
            self._set_phase(Phase.LANDING, now, f"abort: {reason}")
        else:
            self._set_phase(Phase.DONE, now, f"abort: {reason}")

    # --- output -----------------------------------------------------------------------------------

    def record_failsafe(self, now: float, action: str, reasons: list[str]) -> None:
        """Append to ``failsafe_actions``; ``failsafe`` keeps the first (the report's old key)."""
        entry: dict[str, Any] = {"time_s": now, "action": action, "reasons": reasons}
        link = self.link
        last = link.last_navdata_time if link is not None else None
        entry["link_up"] = last is not None and now - last <= self.mission.safety.navdata_lost_s
        if not entry["link_up"] and last is not None and action not in _NOTHING_SENT:
            # Say what the wire can and cannot do: queued and sent, but nothing confirms it.
            ago = "never" if last is None else f"{now - last:.1f} s ago"
            self._event(
                now, "safety", "unconfirmed", f"{action} sent with the link lost (last navdata {ago}): "
                "the drone may not receive it"
            )
        self.failsafe_actions.append(entry)
        if self.failsafe is None:
            self.failsafe = entry

    def event(self, now: float, source: str, kind: str, detail: str) -> None:
        self._event(now, source, kind, detail)

    def _event(self, now: float, source: str, kind: str, detail: str) -> None:
        record = {"time_s": round(now, 4), "source": source, "kind": kind, "detail": detail}
        self.events.append(record)
        if self.log is not None:
            self.log.log("/events", now, record)
        if self.progress is not None and source in (
            "safety",
            "crash",
            "operator",
            "phase",
            "mission",
            "link",
            "connect",
            "preflight",
            "operator",
        ):
            print(f"[{now:7.2f} s] {source}: {kind} - {detail}", file=self.progress)

    def _progress(self, now: float) -> None:
        if now < self._next_progress:
            return
        self._next_progress = now + self.options.progress_period_s
        if self.log is not None and self.link is not None:
            self.log.log("/link", now, link_record(self.link.counters))
        if self.progress is None:
            return
        est = self._estimate
        where = (
            f"x {est.x_m:6.2f} y {est.y_m:6.2f} v {math.hypot(est.vx_mps, est.vy_mps):4.2f}" if est else ""
        )
        link = self.link
        demo = link.navdata.demo if link is not None and link.navdata is not None else None
        battery = f"bat {demo.battery_percent}%" if demo is not None else ""
        print(
            f"[{now:7.2f} s] {self.phase.value:9s} target {self.target_index}/{len(self.targets)}"
            f" {where} {battery}",
            file=self.progress,
        )

    def report(self, now: float) -> dict[str, Any]:
        link = self.link
        counters = link.counters if link is not None else None
        completed = self.mission_end_s is not None
        indices = self.indices.result() if self.indices.samples else None
        report: dict[str, Any] = {
            "mission": self.mission.name,
            "backend": self.backend.name,
            "completed": completed,
            "waypoints_reached": self.target_index,
            "waypoints_total": len(self.targets),
            "route_time_s": (
                (self.mission_end_s - self.route_start_s)
                if completed and self.mission_end_s is not None and self.route_start_s is not None
                else None
            ),
            "route_start_s": self.route_start_s,
            "path_length_m": self.mission.path_length_m,
            "v_mean_mps": indices.v_mean_mps if indices and completed else None,
            "d_mean_m": indices.d_mean_m if indices else None,
            "d_max_m": indices.d_max_m if indices else None,
            "gpp": indices.gpp if indices and completed else None,
            "failsafe": self.failsafe,
            "failsafe_actions": self.failsafe_actions,
            "crash": self.crash,
            "link": {
                "navdata_received": counters.navdata_received if counters else 0,
                "navdata_dropped": (
                    counters.navdata_dropped_out_of_order + counters.navdata_dropped_foreign
                    if counters
                    else 0
                ),
                "navdata_bad": counters.navdata_bad if counters else 0,
                "at_datagrams_sent": self.stats.at_datagrams,
                "config_failed": self._config_failures,
            },
            "mocap": {"poses": self.stats.mocap_poses, "invalid": self.stats.mocap_invalid},
            "control_ticks": self.stats.control_ticks,
            "hold_ticks": self.stats.hold_ticks,
            "fsm_transitions": self.stats.fsm_transitions,
            "duration_s": now,
            "events": self.events,
        }
        if self.truth_indices.samples:
            truth = self.truth_indices.result()
            radius = self.mission.checkpoint_radius_m
            closest = self._true_closest_m[: self.target_index]
            report["truth"] = {
                "d_mean_m": truth.d_mean_m,
                "d_max_m": truth.d_max_m,
                # Checkpoints counted on the measured position; did the true path enter each?
                "checkpoints_entered": [d <= radius for d in closest],
                "checkpoints_closest_m": [round(d, 4) for d in closest],
                # Before the route starts: the farthest the drone was from the start point.
                "start_hover_max_m": self.start_hover_max_m,
            }
        if indices is not None:
            report["zones"] = list(indices.zones)
        return report


def _describe(event: LinkEvent) -> str:
    fields = dataclasses.asdict(event) if dataclasses.is_dataclass(event) else {}
    if isinstance(event, CommandTimeout | ConfigFailed):
        return ", ".join(f"{k}={v}" for k, v in fields.items())
    return ", ".join(f"{k}={v}" for k, v in fields.items() if k != "navdata")


def write_report(report: dict[str, Any], path: Path) -> None:
    import json

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=2, default=str) + "\n", encoding="utf-8")


def default_progress() -> TextIO:
    return sys.stderr
