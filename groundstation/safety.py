"""Failsafe supervisor: a pure, table-driven watchdog over link, mocap, battery, fence and operator.

``Supervisor(config).update(now, health) -> Decision`` is called once per control tick with a frozen
:class:`Health` snapshot. It reads no clock (``now`` is passed in, PX4's failsafe shape), so tests step
time explicitly. Actions are ordered CONTINUE < HOLD < LAND < EMERGENCY_STOP and latch upward; only a
HOLD caused by stale-but-recovered inputs returns to CONTINUE, and only before anything latched.

Conventions follow ``shared/reference/ground-station-practice.md`` §3: the ground station never relies on
the drone's own link-loss behaviour; it commands hover (PCMD flag 0) when inputs go stale, lands after a
timeout, and on reconnect waits for a fresh navdata state before changing the flight state.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from ardrone_proto.constants import ArdroneState


def _check_finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ValueError(f"{name}: must be a finite number, got {value!r}")


@dataclass(frozen=True)
class Geofence:
    """Axis-aligned box in the world (mocap) frame, z up, metres.

    References are clamped into the box; a *measured* position outside the box by more than
    ``margin_m`` is a breach (the margin absorbs overshoot and mocap noise).
    """

    x_min_m: float = -10.0
    x_max_m: float = 15.0
    y_min_m: float = -10.0
    y_max_m: float = 10.0
    z_min_m: float = 0.0
    z_max_m: float = 3.0
    margin_m: float = 0.5

    def __post_init__(self) -> None:
        for name in ("x_min_m", "x_max_m", "y_min_m", "y_max_m", "z_min_m", "z_max_m", "margin_m"):
            _check_finite(name, getattr(self, name))
        for axis in ("x", "y", "z"):
            low = getattr(self, f"{axis}_min_m")
            high = getattr(self, f"{axis}_max_m")
            if not low < high:
                raise ValueError(f"{axis}_max_m: must be greater than {axis}_min_m ({low}), got {high}")
        if self.margin_m < 0.0:
            raise ValueError(f"margin_m: must be >= 0, got {self.margin_m}")

    def contains(self, x: float, y: float, z: float, tolerance_m: float = 0.0) -> bool:
        """True when the point is inside the box grown by ``tolerance_m`` on every side."""
        return self.outside_by(x, y, z) <= tolerance_m

    def outside_by(self, x: float, y: float, z: float) -> float:
        """Largest per-axis distance outside the box (0 inside; +inf for NaN so it never passes)."""
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            return math.inf
        return max(
            0.0,
            self.x_min_m - x,
            x - self.x_max_m,
            self.y_min_m - y,
            y - self.y_max_m,
            self.z_min_m - z,
            z - self.z_max_m,
        )

    def clamp(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        """The nearest point of the box (references never leave the fence)."""
        for name, v in (("x", x), ("y", y), ("z", z)):
            _check_finite(name, v)
        return (
            min(max(x, self.x_min_m), self.x_max_m),
            min(max(y, self.y_min_m), self.y_max_m),
            min(max(z, self.z_min_m), self.z_max_m),
        )


@dataclass(frozen=True)
class SafetyConfig:
    """Failsafe thresholds (the ``safety:`` section of a mission YAML). Times in seconds."""

    navdata_stale_s: float = 0.25
    """No navdata for this long: HOLD (hover in place) until it comes back."""
    navdata_lost_s: float = 2.0
    """No navdata for this long: the link is lost; keep commanding hover, LAND once it returns."""
    mocap_stale_s: float = 0.1
    """No valid mocap for this long: CONTINUE, the estimator predicts only."""
    mocap_hold_s: float = 0.5
    """No valid mocap for this long: HOLD."""
    mocap_land_s: float = 2.0
    """No valid mocap for this long: LAND."""
    require_mocap: bool = True
    """Mocap rules (and the takeoff check) apply; False for missions that fly on navdata alone."""
    battery_land_percent: float = 15.0
    """Battery at or below this while airborne: LAND."""
    battery_takeoff_percent: float = 30.0
    """Takeoff is refused below this battery level."""
    max_speed_mps: float = 5.0
    """Speed gate: a mocap pose implying a faster motion than this since the last one is implausible."""
    max_tilt_rad: float = 1.0
    """Attitude gate: roll or pitch of a mocap pose beyond this is implausible."""
    max_jump_m: float = 0.5
    """Jump gate: a mocap pose farther than this from the current estimate is implausible."""
    fence_hold_s: float = 2.0
    """After a fence breach, HOLD for this long, then LAND."""
    geofence: Geofence = field(default_factory=Geofence)

    def __post_init__(self) -> None:
        positive = (
            "navdata_stale_s",
            "navdata_lost_s",
            "mocap_stale_s",
            "mocap_hold_s",
            "mocap_land_s",
            "max_speed_mps",
            "max_tilt_rad",
            "max_jump_m",
        )
        for name in positive:
            value = getattr(self, name)
            _check_finite(name, value)
            if value <= 0.0:
                raise ValueError(f"{name}: must be > 0, got {value}")
        for name in ("battery_land_percent", "battery_takeoff_percent", "fence_hold_s"):
            value = getattr(self, name)
            _check_finite(name, value)
            if value < 0.0:
                raise ValueError(f"{name}: must be >= 0, got {value}")
        for name in ("battery_land_percent", "battery_takeoff_percent"):
            if getattr(self, name) > 100.0:
                raise ValueError(f"{name}: must be <= 100, got {getattr(self, name)}")
        if not self.navdata_stale_s < self.navdata_lost_s:
            raise ValueError(
                f"navdata_lost_s: must be greater than navdata_stale_s ({self.navdata_stale_s}),"
                f" got {self.navdata_lost_s}"
            )
        if not self.mocap_stale_s < self.mocap_hold_s < self.mocap_land_s:
            raise ValueError(
                "mocap_hold_s: need mocap_stale_s < mocap_hold_s < mocap_land_s, got "
                f"{self.mocap_stale_s} / {self.mocap_hold_s} / {self.mocap_land_s}"
            )
        if self.battery_takeoff_percent < self.battery_land_percent:
            raise ValueError(
                f"battery_takeoff_percent: must be >= battery_land_percent ({self.battery_land_percent}),"
                f" got {self.battery_takeoff_percent}"
            )
        if not isinstance(self.geofence, Geofence):
            raise ValueError(f"geofence: expected a Geofence, got {self.geofence!r}")


# --- supervisor --------------------------------------------------------------------------------


class Action(enum.IntEnum):
    """What the supervisor asks for, in increasing severity (the order actions latch in)."""

    CONTINUE = 0
    HOLD = 1
    """Hover in place: PCMD with flag 0."""
    LAND = 2
    EMERGENCY_STOP = 3
    """Cut the motors (the link's state-aware emergency toggle)."""


class PoseLike(Protocol):
    """What the supervisor needs of a mocap pose (``groundstation.mocap.Pose`` has these)."""

    @property
    def t_rx(self) -> float: ...
    @property
    def x_m(self) -> float: ...
    @property
    def y_m(self) -> float: ...
    @property
    def z_m(self) -> float: ...
    @property
    def qx(self) -> float: ...
    @property
    def qy(self) -> float: ...
    @property
    def qz(self) -> float: ...
    @property
    def qw(self) -> float: ...
    @property
    def valid(self) -> bool: ...


@dataclass(frozen=True)
class PoseSample:
    """A plain mocap pose satisfying :class:`PoseLike` (world frame, z up, receive time ``t_rx``)."""

    t_rx: float
    x_m: float
    y_m: float
    z_m: float
    qx: float = 0.0
    qy: float = 0.0
    qz: float = 0.0
    qw: float = 1.0
    valid: bool = True
    source_time_s: float | None = None  # the sender's frame time (NatNet's timestamp)


def frame_time(pose: PoseLike) -> float:
    """When the pose was captured: the mocap frame's own timestamp when it carries one (NatNet
    does), else its receive time. Receive times bunch up (frames 10 ms apart arrive 2-6 ms apart),
    so motion gates divide by frame times; staleness uses the receive time."""
    t = getattr(pose, "source_time_s", None)
    return float(t) if t is not None and math.isfinite(t) else pose.t_rx


_NO_STATE = ArdroneState(0)


@dataclass(frozen=True)
class Health:
    """One tick's snapshot of everything the supervisor judges.

    ``navdata_time_s`` and ``state`` / ``battery_percent`` come from the last navdata received
    (``battery_percent`` None when unknown, e.g. bootstrap navdata without the demo option).
    ``mocap_pose`` is the last pose received (valid or not); its ``t_rx`` is its time.
    ``position_m`` is the estimator's position for ``now`` *before* this tick's mocap correction, so
    the jump gate compares a pose with the prediction. Operator requests are counted since the mission
    started (first request: land, second: emergency stop); ``operator_cut`` asks to cut at once.
    """

    navdata_time_s: float | None = None
    state: ArdroneState = _NO_STATE
    battery_percent: float | None = None
    mocap_pose: PoseLike | None = None
    position_m: tuple[float, float, float] | None = None
    operator_requests: int = 0
    operator_cut: bool = False


@dataclass(frozen=True)
class Decision:
    """The supervisor's verdict for one tick.

    ``predict_only``: mocap is not fresh (or its last pose was rejected), so the estimator must not
    correct with it. ``mission_over``: a latching failsafe fired; the mission never resumes.
    """

    action: Action
    reasons: tuple[str, ...] = ()
    predict_only: bool = False
    mission_over: bool = False


_ALL_CLEAR = Decision(Action.CONTINUE)


@dataclass(frozen=True)
class SafetyEvent:
    """A failsafe that fired (or a recoverable one that cleared), for the flight log."""

    time_s: float
    action: Action
    reason: str


def tilt_rad(qx: float, qy: float, qz: float, qw: float) -> float:
    """Angle between the body z axis and the world z axis of a (not necessarily unit) quaternion."""
    norm2 = qx * qx + qy * qy + qz * qz + qw * qw
    if not (math.isfinite(norm2) and norm2 > 0.0):
        return math.inf
    # z component of the rotated body z axis: 1 - 2(qx² + qy²) for a unit quaternion.
    cos_tilt = 1.0 - 2.0 * (qx * qx + qy * qy) / norm2
    return math.acos(min(1.0, max(-1.0, cos_tilt)))


def pose_problem(
    pose: PoseLike,
    previous: tuple[float, float, float, float] | None,
    position_m: tuple[float, float, float] | None,
    config: SafetyConfig,
) -> str | None:
    """Why a mocap pose is implausible (None when it passes the gates).

    ``previous`` is ``(frame time, x, y, z)`` of the last accepted pose (speed gate); ``position_m`` the
    predicted position (jump gate). Gates as in crazyswarm's object tracker: speed, attitude, jump.
    """
    isfinite = math.isfinite
    if not (
        isfinite(pose.t_rx)
        and isfinite(pose.x_m)
        and isfinite(pose.y_m)
        and isfinite(pose.z_m)
        and isfinite(pose.qx)
        and isfinite(pose.qy)
        and isfinite(pose.qz)
        and isfinite(pose.qw)
    ):
        return "mocap pose not finite"
    tilt = tilt_rad(pose.qx, pose.qy, pose.qz, pose.qw)
    if tilt > config.max_tilt_rad:
        return f"mocap attitude gate: tilt {tilt:.2f} rad > {config.max_tilt_rad:.2f}"
    if previous is not None:
        dt = frame_time(pose) - previous[0]
        dist = math.dist((pose.x_m, pose.y_m, pose.z_m), previous[1:])
        if dt > 0.0 and dist / dt > config.max_speed_mps:
            return f"mocap speed gate: {dist / dt:.1f} m/s > {config.max_speed_mps:.1f}"
    if (
        position_m is not None
        and isfinite(position_m[0])
        and isfinite(position_m[1])
        and isfinite(position_m[2])
    ):
        jump = math.dist((pose.x_m, pose.y_m, pose.z_m), position_m)
        if jump > config.max_jump_m:
            return f"mocap jump gate: {jump:.2f} m from the estimate > {config.max_jump_m:.2f}"
    return None


class _Tick:
    """Derived inputs of one update, shared by the rules (a plain slotted class: it is built every
    control tick, and a frozen dataclass costs several times as much to construct)."""

    __slots__ = ("health", "implausible", "mocap_age_s", "nav_age_s", "now", "position")

    def __init__(
        self,
        now: float,
        health: Health,
        nav_age_s: float,
        mocap_age_s: float,
        implausible: str | None,
        position: tuple[float, float, float] | None,
    ) -> None:
        self.now = now
        self.health = health
        self.nav_age_s = nav_age_s
        self.mocap_age_s = mocap_age_s
        self.implausible = implausible
        self.position = position


@dataclass(frozen=True)
class _Rule:
    name: str
    action: Action
    latching: bool
    check: Callable[[Supervisor, _Tick], str | None]


def _operator_cut(s: Supervisor, k: _Tick) -> str | None:
    if k.health.operator_cut:
        return "operator: cut motors"
    if k.health.operator_requests >= 2:
        return "operator: second stop request, cut motors"
    return None


# Flag tests on plain ints: ``flag in state`` on an IntFlag costs a microsecond each tick.
_EMERGENCY = int(ArdroneState.EMERGENCY)
_VBAT_LOW = int(ArdroneState.VBAT_LOW)


def _drone_emergency(s: Supervisor, k: _Tick) -> str | None:
    return "drone reports EMERGENCY" if int(k.health.state) & _EMERGENCY else None


def _operator_land(s: Supervisor, k: _Tick) -> str | None:
    return "operator: land" if k.health.operator_requests >= 1 else None


def _battery(s: Supervisor, k: _Tick) -> str | None:
    if int(k.health.state) & _VBAT_LOW:
        return "battery: drone reports VBAT_LOW"
    pct = k.health.battery_percent
    if pct is not None and not pct > s.config.battery_land_percent:  # NaN counts as low
        return f"battery: {pct:.0f}% <= {s.config.battery_land_percent:.0f}%"
    return None


def _link_returned(s: Supervisor, k: _Tick) -> str | None:
    if s._lost_after is None or not s._navdata_fresh_since_loss(k):
        return None
    return "navdata link returned after loss: landing"


def _mocap_lost_land(s: Supervisor, k: _Tick) -> str | None:
    if s.config.require_mocap and k.mocap_age_s > s.config.mocap_land_s:
        return f"mocap lost for more than {s.config.mocap_land_s:g} s"
    return None


def _fence_land(s: Supervisor, k: _Tick) -> str | None:
    if s._fence_breach_at is not None and k.now - s._fence_breach_at >= s.config.fence_hold_s:
        return f"geofence breached {s.config.fence_hold_s:g} s ago: landing"
    return None


def _navdata_lost(s: Supervisor, k: _Tick) -> str | None:
    if k.nav_age_s > s.config.navdata_lost_s:
        return f"navdata lost for more than {s.config.navdata_lost_s:g} s: hovering, land on return"
    return None


def _fence_breach(s: Supervisor, k: _Tick) -> str | None:
    if k.position is None:
        return None
    fence = s.config.geofence
    out = fence.outside_by(*k.position)
    if out > fence.margin_m:
        return f"geofence breached by {out:.2f} m (margin {fence.margin_m:g} m)"
    return None


def _mocap_lost_hold(s: Supervisor, k: _Tick) -> str | None:
    if s.config.require_mocap and k.mocap_age_s > s.config.mocap_hold_s:
        return f"mocap lost for more than {s.config.mocap_hold_s:g} s"
    return None


def _mocap_implausible(s: Supervisor, k: _Tick) -> str | None:
    return k.implausible if s.config.require_mocap else None


def _navdata_stale(s: Supervisor, k: _Tick) -> str | None:
    if k.nav_age_s > s.config.navdata_stale_s:
        return f"navdata stale (> {s.config.navdata_stale_s:g} s)"
    return None


def _mocap_stale(s: Supervisor, k: _Tick) -> str | None:
    if s.config.require_mocap and k.mocap_age_s > s.config.mocap_stale_s:
        return f"mocap stale (> {s.config.mocap_stale_s:g} s): predict only"
    return None


RULES: tuple[_Rule, ...] = (
    _Rule("operator_cut", Action.EMERGENCY_STOP, True, _operator_cut),
    _Rule("drone_emergency", Action.EMERGENCY_STOP, True, _drone_emergency),
    _Rule("operator_land", Action.LAND, True, _operator_land),
    _Rule("battery", Action.LAND, True, _battery),
    _Rule("link_returned", Action.LAND, True, _link_returned),
    _Rule("mocap_lost_land", Action.LAND, True, _mocap_lost_land),
    _Rule("fence_land", Action.LAND, True, _fence_land),
    _Rule("navdata_lost", Action.HOLD, True, _navdata_lost),
    _Rule("fence_breach", Action.HOLD, True, _fence_breach),
    _Rule("mocap_lost_hold", Action.HOLD, False, _mocap_lost_hold),
    _Rule("mocap_implausible", Action.HOLD, False, _mocap_implausible),
    _Rule("navdata_stale", Action.HOLD, False, _navdata_stale),
    _Rule("mocap_stale", Action.CONTINUE, False, _mocap_stale),
)
"""The failsafe table, most severe first. Latching rules end the mission when they fire."""


class Supervisor:
    """Pure failsafe supervisor: ``update(now, health)`` once per control tick.

    Latching: a latching rule raises ``latched`` to its action for good (the mission is over);
    non-latching rules (stale inputs, implausible poses) only hold while active. The output is the
    highest of the latched action and the active rules' actions, except that a LAND is held back
    as HOLD while the navdata link is down (lost, or not yet fresh since a loss): the drone's state
    must be known again before anything changes its flight state. EMERGENCY_STOP is never held back.
    """

    def __init__(self, config: SafetyConfig | None = None) -> None:
        self.config = config if config is not None else SafetyConfig()
        self.events: list[SafetyEvent] = []
        self.latched = Action.CONTINUE
        self._latch_reasons: dict[str, str] = {}  # rule name -> its first reason (one per cause)
        self._active: set[str] = set()
        self._last_now: float | None = None
        self._lost_after: float | None = None
        """navdata time at the last link loss (-inf if none had arrived): newer navdata is "back"."""
        self._fence_breach_at: float | None = None
        self._last_pose_t: float | None = None
        # (frame time, x, y, z) of the last pose that passed the gates: the speed gate divides by
        # the sender's frame times ...
        self._good_pose: tuple[float, float, float, float] | None = None
        # ... and its receive time (our clock) is what mocap's age counts from: the sender's clock
        # has its own origin (Motive's is its uptime), so ``now - frame time`` is no age at all.
        self._good_pose_rx: float | None = None
        self._implausible: str | None = None

    @property
    def mission_over(self) -> bool:
        return self.latched > Action.CONTINUE

    def clamp_to_fence(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        """Clamp a reference position into the geofence box."""
        return self.config.geofence.clamp(x, y, z)

    def _nav_age(self, now: float, health: Health) -> float:
        return math.inf if health.navdata_time_s is None else now - health.navdata_time_s

    def _navdata_fresh_since_loss(self, k: _Tick) -> bool:
        t = k.health.navdata_time_s
        return (
            self._lost_after is not None
            and t is not None
            and t > self._lost_after
            and k.nav_age_s <= self.config.navdata_stale_s
        )

    def _quiet(
        self,
        now: float,
        health: Health,
        nav_age: float,
        mocap_age: float,
        position: tuple[float, float, float] | None,
    ) -> bool:
        """True when no rule of :data:`RULES` fires and nothing is latched, pending or held for
        prediction: each test is the negation of a rule's condition (same comparisons), so the
        table's verdict would be the shared all-clear. Costs a fraction of walking the table, which
        builds a tick record and calls thirteen rules (issue 17: the control tick's cost)."""
        cfg = self.config
        if (
            self.latched is not Action.CONTINUE
            or self._lost_after is not None
            or self._fence_breach_at is not None
        ):
            return False
        if (
            health.operator_cut
            or health.operator_requests >= 1
            or int(health.state) & (_EMERGENCY | _VBAT_LOW)
        ):
            return False
        pct = health.battery_percent
        if pct is not None and not pct > cfg.battery_land_percent:
            return False
        if nav_age > cfg.navdata_stale_s:  # stale < lost: covers navdata_lost and the link-down hold
            return False
        # mocap_stale < hold < land: the stale test covers the three mocap age rules.
        if cfg.require_mocap and (mocap_age > cfg.mocap_stale_s or self._implausible is not None):
            return False
        if position is not None:
            fence = cfg.geofence
            if fence.outside_by(*position) > fence.margin_m:
                return False
        return True

    def _ingest_mocap(self, health: Health) -> None:
        pose = health.mocap_pose
        if pose is None or (self._last_pose_t is not None and not pose.t_rx > self._last_pose_t):
            return  # nothing new this tick
        self._last_pose_t = pose.t_rx
        if not pose.valid:
            return  # tracking loss: the pose just does not refresh mocap, which then ages out
        problem = pose_problem(pose, self._good_pose, health.position_m, self.config)
        if problem is None:
            self._good_pose = (frame_time(pose), pose.x_m, pose.y_m, pose.z_m)
            self._good_pose_rx = pose.t_rx
        # A rejection stays in force until a pose passes the gates again.
        self._implausible = problem

    def update(self, now: float, health: Health) -> Decision:
        if not math.isfinite(now):
            raise ValueError(f"now: not finite: {now!r}")
        if self._last_now is not None and now < self._last_now:
            raise ValueError(f"now: went back in time ({now} after {self._last_now})")
        self._last_now = now
        self._ingest_mocap(health)
        mocap_age = math.inf if self._good_pose_rx is None else now - self._good_pose_rx
        position = health.position_m
        if position is None and self._good_pose is not None:
            position = self._good_pose[1:]
        nav_age = self._nav_age(now, health)
        if not self._active and self._quiet(now, health, nav_age, mocap_age, position):
            return _ALL_CLEAR  # the usual tick, without walking the table
        tick = _Tick(
            now=now,
            health=health,
            nav_age_s=nav_age,
            mocap_age_s=mocap_age,
            implausible=self._implausible,
            position=position,
        )
        active: dict[str, tuple[_Rule, str]] = {}
        for rule in RULES:
            reason = rule.check(self, tick)
            if reason is not None:
                active[rule.name] = (rule, reason)
        for name, (rule, reason) in active.items():
            if name in self._active:
                continue
            self.events.append(SafetyEvent(now, rule.action, reason))
            if name == "navdata_lost":
                self._lost_after = -math.inf if health.navdata_time_s is None else health.navdata_time_s
            elif name == "fence_breach" and self._fence_breach_at is None:
                self._fence_breach_at = now
        if self._active:
            for rule in RULES:
                if rule.name in self._active and rule.name not in active and not rule.latching:
                    self.events.append(SafetyEvent(now, Action.CONTINUE, f"recovered: {rule.name}"))
        self._active = set(active)
        for rule, reason in active.values():
            if rule.latching and rule.action >= self.latched:
                if rule.action > self.latched:
                    self.latched = rule.action
                self._latch_reasons.setdefault(rule.name, reason)
        action = max([self.latched, *(rule.action for rule, _ in active.values())])
        reasons = [reason for _, reason in active.values()]
        latched_names = [n for n in self._latch_reasons if n not in active]
        reasons += [self._latch_reasons[n] for n in latched_names]
        link_down = tick.nav_age_s > self.config.navdata_lost_s or (
            self._lost_after is not None and not self._navdata_fresh_since_loss(tick)
        )
        if action == Action.LAND and link_down:
            action = Action.HOLD
            reasons.append("navdata link down: hovering until fresh navdata, then landing")
        predict_only = self.config.require_mocap and (
            mocap_age > self.config.mocap_stale_s or self._implausible is not None
        )
        if action is Action.CONTINUE and not reasons and not predict_only and not self.mission_over:
            return _ALL_CLEAR  # the usual tick: one shared (frozen) verdict
        return Decision(action, tuple(reasons), predict_only=predict_only, mission_over=self.mission_over)

    def takeoff_allowed(self, now: float, health: Health) -> tuple[bool, str]:
        """Whether a takeoff may be commanded now, with the reason when not (``"ok"`` when it may)."""
        cfg = self.config
        if self.mission_over:
            return False, f"mission over: {'; '.join(self._latch_reasons.values())}"
        if health.navdata_time_s is None or now - health.navdata_time_s > cfg.navdata_stale_s:
            return False, "navdata not fresh"
        if ArdroneState.EMERGENCY in health.state:
            return False, "drone in EMERGENCY"
        if ArdroneState.VBAT_LOW in health.state:
            return False, "battery: drone reports VBAT_LOW"
        pct = health.battery_percent
        if pct is None:
            return False, "battery level unknown"
        if not pct >= cfg.battery_takeoff_percent:
            return False, f"battery {pct:.0f}% below {cfg.battery_takeoff_percent:.0f}% for takeoff"
        pose = health.mocap_pose
        if cfg.require_mocap:
            if pose is None or not pose.valid:
                return False, "no valid mocap pose"
            if now - pose.t_rx > cfg.mocap_stale_s:
                return False, "mocap not fresh"
            problem = pose_problem(pose, None, health.position_m, cfg)
            if problem is not None:
                return False, problem
        position = health.position_m
        if position is None and pose is not None and pose.valid:
            position = (pose.x_m, pose.y_m, pose.z_m)
        if position is None:
            return False, "position unknown: cannot check the geofence"
        if not cfg.geofence.contains(*position):
            return False, f"outside the geofence by {cfg.geofence.outside_by(*position):.2f} m"
        return True, "ok"
