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

import math
from dataclasses import dataclass, field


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
