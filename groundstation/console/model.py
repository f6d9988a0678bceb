"""The console's picture of the flight, built from the runner's records (a :class:`RecordSink`).

It runs on a :class:`~groundstation.observers.QueuedSink`'s thread, never in the tick; the web
thread reads :meth:`ConsoleModel.snapshot` (a copy, under a lock) 25 times a second.
"""

from __future__ import annotations

import collections
import math
import threading
from collections.abc import Mapping
from typing import Any

from ardrone_proto.constants import ArdroneState, CtrlState

RATE_WINDOW_S = 1.0
EVENTS_KEPT = 200
SAFETY_BANNER = ("HOLD", "LAND", "EMERGENCY_STOP")


def _plain(value: Any) -> Any:
    """Enums (``FsmState``) as their values, so a snapshot is plain JSON."""
    return getattr(value, "value", value)


def state_bits(state: int) -> list[str]:
    """Names of the set bits of a navdata state word (``ArdroneState``)."""
    return [flag.name for flag in ArdroneState if flag.name is not None and state & flag.value]


def flight_state_name(flight_state: int | None) -> str | None:
    if flight_state is None:
        return None
    try:
        return CtrlState(flight_state).name
    except ValueError:
        return f"UNKNOWN({flight_state})"


class _Rate:
    """Messages per second over the last :data:`RATE_WINDOW_S` of record time."""

    def __init__(self) -> None:
        self.times: collections.deque[float] = collections.deque()
        self.last: float | None = None

    def add(self, now: float) -> None:
        self.times.append(now)
        self.last = now

    def hz(self, now: float) -> float:
        while self.times and self.times[0] < now - RATE_WINDOW_S:
            self.times.popleft()
        return len(self.times) / RATE_WINDOW_S


class ConsoleModel:
    """Latest values per topic, rates, and the event list; :meth:`log` is the RecordSink method."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._now = 0.0
        self._navdata: dict[str, Any] = {}
        self._pose: dict[str, Any] | None = None
        self._estimate: dict[str, Any] | None = None
        self._reference: dict[str, Any] | None = None
        self._operator: dict[str, Any] = {}
        self._link: dict[str, Any] = {}
        self._pcmd: dict[str, Any] | None = None
        self._phase = "connect"
        self._fsm_state: str | None = None
        self._safety_action = "CONTINUE"
        self._failsafe: dict[str, Any] | None = None
        self._events: collections.deque[dict[str, Any]] = collections.deque(maxlen=EVENTS_KEPT)
        self._event_seq = 0
        self._rates = {name: _Rate() for name in ("navdata", "mocap", "at")}
        self._waypoints_reached = 0
        self.ended = False

    # --- the sink (QueuedSink thread) ------------------------------------------------------------

    def log(self, channel: str, now: float, payload: Mapping[str, Any]) -> None:
        with self._lock:
            self._now = max(self._now, now)
            if channel == "/navdata":
                self._rates["navdata"].add(now)
                self._navdata = dict(payload)
            elif channel.startswith("/mocap"):
                self._rates["mocap"].add(now)
                self._pose = dict(payload)
            elif channel == "/estimate":
                self._estimate = {k: v for k, v in payload.items() if k != "filter"}
            elif channel == "/references":
                self._reference = {k: _plain(v) for k, v in payload.items()}
            elif channel == "/operator":
                self._operator = dict(payload)
                self._phase = str(payload.get("phase", self._phase))
                self._fsm_state = payload.get("fsm_state", self._fsm_state)
            elif channel == "/fsm":
                self._fsm_state = _plain(payload.get("to"))
            elif channel == "/link":
                self._link = dict(payload)
            elif channel == "/commands":
                if "raw" in payload:
                    self._rates["at"].add(now)
                else:
                    self._pcmd = dict(payload)
            elif channel == "/events":
                self._on_event(dict(payload))

    def _on_event(self, event: dict[str, Any]) -> None:
        self._event_seq += 1
        event["seq"] = self._event_seq
        self._events.append(event)
        source, kind = event.get("source"), str(event.get("kind"))
        if source == "phase":
            self._phase = kind
        elif source == "safety":
            self._safety_action = kind
            if kind in ("LAND", "EMERGENCY_STOP") and self._failsafe is None:
                self._failsafe = {
                    "time_s": event.get("time_s"),
                    "action": kind,
                    "reasons": [event.get("detail")],
                }
        elif source == "mission" and kind == "waypoint":
            self._waypoints_reached += 1

    def close(self) -> None:
        with self._lock:
            self.ended = True

    # --- the web thread -----------------------------------------------------------------------------

    def snapshot(self, events_after: int = 0) -> dict[str, Any]:
        """The flight now, as plain JSON (the ``/api/state`` body and each WebSocket frame)."""
        with self._lock:
            now = self._now
            nav = self._navdata
            pose = self._pose
            est = self._estimate
            ref = self._reference
            position = None
            mocap_valid = False
            if pose is not None:
                position = [pose.get("x_m"), pose.get("y_m"), pose.get("z_m")]
                mocap_valid = bool(pose.get("valid"))
            estimate = None
            speed = None
            if est is not None:
                estimate = {k: est.get(k) for k in ("x_m", "y_m", "vx_mps", "vy_mps", "yaw_rad")}
                if est.get("vx_mps") is not None and est.get("vy_mps") is not None:
                    speed = math.hypot(est["vx_mps"], est["vy_mps"])
            if speed is None and nav.get("vx_mps") is not None:
                speed = math.hypot(nav["vx_mps"], nav.get("vy_mps") or 0.0)
            reference = plan = None
            segment = planned_speed = None
            if ref is not None and est is not None and self._phase == "mission":
                reference = [est["x_m"] + ref.get("dx_ref", 0.0), est["y_m"] + ref.get("dy_ref", 0.0)]
                plan = [ref.get("vx_plan", 0.0), ref.get("vy_plan", 0.0)]
                segment = ref.get("segment_index")
                planned_speed = math.hypot(*plan)
            state = int(nav.get("state", 0) or 0)
            mocap_rate = self._rates["mocap"]
            link = self._link
            counters = link.get("counters", link)
            dropped = sum(
                int(v) for k, v in counters.items() if k.startswith("navdata_dropped") and isinstance(v, int)
            )
            operator = dict(self._operator)
            return {
                "time_s": now,
                "phase": self._phase,
                "fsm_state": self._fsm_state,
                "position_m": position,
                "mocap_valid": mocap_valid,
                "estimate": estimate,
                "truth_m": operator.pop("truth", None),
                "reference_m": reference,
                "plan_velocity_mps": plan,
                "segment_index": segment,
                "planned_speed_mps": planned_speed,
                "target_index": operator.get("target_index", self._waypoints_reached),
                "altitude_m": nav.get("altitude_m"),
                "attitude_deg": {
                    axis: math.degrees(nav[key]) if nav.get(key) is not None else None
                    for axis, key in (("pitch", "theta_rad"), ("roll", "phi_rad"), ("yaw", "psi_rad"))
                },
                "speed_mps": speed,
                "battery_percent": nav.get("battery_percent"),
                "flight_state": flight_state_name(nav.get("flight_state")),
                "state_bits": state_bits(state),
                "navdata_hz": self._rates["navdata"].hz(now),
                "mocap_hz": mocap_rate.hz(now),
                "mocap_age_s": (now - mocap_rate.last) if mocap_rate.last is not None else None,
                "at_hz": self._rates["at"].hz(now),
                "navdata_dropped": dropped,
                "navdata_bad": counters.get("navdata_bad", 0),
                "pcmd": self._pcmd,
                "safety_action": self._safety_action,
                "banner": self._safety_action if self._safety_action in SAFETY_BANNER else None,
                "failsafe": self._failsafe,
                "operator": operator,
                "events": [e for e in self._events if e["seq"] > events_after],
                "ended": self.ended,
            }
