"""Mission files: a versioned YAML route (checkpoints), limits, fence and the controller to fly it.

A mission file looks like the shipped ``cea2012`` (``groundstation/configs/missions/cea2012.yaml``)::

    version: 1
    kind: mission            # optional; lets ``groundstation validate`` tell file kinds apart
    name: cea2012
    checkpoints: [[0, 0], [12, 0], ...]   # world frame, metres; the first one is the start
    checkpoint_radius_m: 0.1
    altitude_m: 1.0
    limits: {vx_max_mps: 3.3, vy_max_mps: 2.2, ax_max_mps2: 2.0, ay_max_mps2: 0.9}
    controller: high_precision            # a shipped profile's name, or a path
    design_model: paper_fig6              # a shipped model's name, or a path
    drone: {euler_angle_max_rad: 0.21, ...}
    mocap: {...}                           # groundstation.mocap.MocapConfig
    safety: {..., geofence: {x_min_m: ..., margin_m: 0.5}}   # groundstation.safety.SafetyConfig
    timeout_s: 300                         # optional; default: from the route (mission_timeout_s)

A bare name (``high_precision``, ``cea2013``) is a shipped file, read as package data; a relative
path is resolved against the mission file's directory first, then the working directory
(:func:`sim_backend.shipped.resolve_config`).

The geofence is the ``safety.geofence`` box (one fence, read by the supervisor and checked here).
Cross-field checks happen at load time: at least two checkpoints, no two consecutive identical ones,
every checkpoint inside the fence, the altitude inside the fence and under ``drone.altitude_max_m``.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from groundstation.filememo import load_memoised
from groundstation.mocap import MocapConfig
from groundstation.safety import Geofence, SafetyConfig
from sim_backend.configfile import ConfigFileError, config_from_mapping, load_config, read_yaml
from sim_backend.models.common import VehicleLimits
from sim_backend.shipped import resolve_config, shipped_names

if TYPE_CHECKING:
    from groundstation.control.controller import ControllerProfile

DEFAULT_DESIGN_MODEL = "paper_fig6"

Point = tuple[float, float]

_STOP_S = 2.0  # what one checkpoint may cost on top of the cruise (brake, settle, turn)
_MIN_TIMEOUT_S = 240.0


def _positive(name: str, value: float) -> None:
    if not value > 0.0:
        raise ValueError(f"{name}: got {value!r}, expected a positive number")


@dataclasses.dataclass(frozen=True)
class KinematicLimits:
    """Per-axis (world x/y) box limits of the vehicle that the planner must respect.

    Defaults are the paper's values (Sect. 5): 3.3 / 2.2 m/s and 2.0 / 0.9 m/s².
    """

    vx_max_mps: float = 3.3
    vy_max_mps: float = 2.2
    ax_max_mps2: float = 2.0
    ay_max_mps2: float = 0.9

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            _positive(field.name, getattr(self, field.name))


@dataclasses.dataclass(frozen=True)
class Mission:
    """A validated mission. ``checkpoints[0]`` is the start; the targets are ``checkpoints[1:]``."""

    name: str
    checkpoints: tuple[Point, ...]
    altitude_m: float = 1.0
    checkpoint_radius_m: float = 0.1
    limits: KinematicLimits = dataclasses.field(default_factory=KinematicLimits)
    controller: str = "high_precision"
    design_model: str = DEFAULT_DESIGN_MODEL
    drone: VehicleLimits = dataclasses.field(default_factory=VehicleLimits)
    safety: SafetyConfig = dataclasses.field(default_factory=SafetyConfig)
    mocap: MocapConfig = dataclasses.field(default_factory=MocapConfig)
    # Seconds the MISSION phase may last before the runner lands; None: derived from the route
    # (``mission_timeout_s``).
    timeout_s: float | None = None
    kind: Literal["mission"] = "mission"
    # Where the file was read from (for resolving relative paths); not a YAML key.
    source: Path | None = dataclasses.field(default=None, compare=False, init=False)

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("name: got '', expected a non-empty string")
        _positive("checkpoint_radius_m", self.checkpoint_radius_m)
        if self.timeout_s is not None and not (math.isfinite(self.timeout_s) and self.timeout_s > 0.0):
            raise ValueError(f"timeout_s: got {self.timeout_s!r}, expected a positive number of seconds")
        _positive("altitude_m", self.altitude_m)
        if len(self.checkpoints) < 2:
            raise ValueError(
                f"checkpoints: got {len(self.checkpoints)} point(s), expected at least 2 (start and a target)"
            )
        for i in range(1, len(self.checkpoints)):
            a, b = self.checkpoints[i - 1], self.checkpoints[i]
            if math.dist(a, b) < 1e-9:
                raise ValueError(
                    f"checkpoints: points {i - 1} and {i} are both {list(b)}, expected consecutive "
                    "checkpoints to differ"
                )
        fence = self.geofence
        for i, (x, y) in enumerate(self.checkpoints):
            if not (fence.x_min_m <= x <= fence.x_max_m and fence.y_min_m <= y <= fence.y_max_m):
                raise ValueError(
                    f"checkpoints: point {i} = {[x, y]} is outside the geofence "
                    f"x [{fence.x_min_m}, {fence.x_max_m}], y [{fence.y_min_m}, {fence.y_max_m}] "
                    "(safety.geofence); expected every checkpoint inside it"
                )
        if not fence.z_min_m < self.altitude_m < fence.z_max_m:
            raise ValueError(
                f"altitude_m: got {self.altitude_m!r}, expected inside the geofence z "
                f"({fence.z_min_m}, {fence.z_max_m}) (safety.geofence)"
            )
        if self.altitude_m > self.drone.altitude_max_m:
            raise ValueError(
                f"altitude_m: got {self.altitude_m!r}, expected at most drone.altitude_max_m "
                f"= {self.drone.altitude_max_m}"
            )

    @property
    def geofence(self) -> Geofence:
        """The fence lives in the safety section, the one place the supervisor reads it from."""
        return self.safety.geofence

    @property
    def start(self) -> Point:
        return self.checkpoints[0]

    @property
    def path_length_m(self) -> float:
        return sum(math.dist(a, b) for a, b in zip(self.checkpoints, self.checkpoints[1:], strict=False))

    @property
    def mission_timeout_s(self) -> float:
        """``timeout_s``, or the route at a slow planned speed with a margin.

        The planned speed is the slower of the two box limits (the route's lowest cruise), each
        checkpoint costs a stop (``_STOP_S``), and the total is tripled for headroom (gusts,
        holds, re-tries of a checkpoint); never below the old fixed 240 s.
        """
        if self.timeout_s is not None:
            return self.timeout_s
        speed = min(self.limits.vx_max_mps, self.limits.vy_max_mps)
        nominal = self.path_length_m / speed + _STOP_S * (len(self.checkpoints) - 1)
        return max(_MIN_TIMEOUT_S, 3.0 * nominal + 30.0)

    def controller_path(self) -> Path:
        return resolve_controller_path(self.controller, base=self._base())

    def design_model_path(self) -> Path:
        return resolve_config("models", self.design_model, base=self._base())

    def _base(self) -> Path | None:
        return self.source.parent if self.source is not None else None


def resolve_controller_path(path_or_name: str | Path, base: Path | None = None) -> Path:
    """A bare name is the shipped ``controllers/<name>.yaml``; else a path (:mod:`sim_backend.shipped`)."""
    return resolve_config("controllers", path_or_name, base=base)


def resolve_mission_path(path_or_name: str | Path) -> Path:
    """A bare name is the shipped ``missions/<name>.yaml`` (``cea2012``); else a path."""
    return resolve_config("missions", path_or_name)


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file; raises :class:`ConfigFileError` naming file and key path."""
    path = resolve_mission_path(path)

    def load() -> Mission:
        data = read_yaml(path)
        mission = config_from_mapping(data, Mission, file=str(path))
        object.__setattr__(mission, "source", Path(path).resolve())
        return mission

    return load_memoised(path, "mission", load)


def load_controller_profile(path_or_name: str | Path) -> ControllerProfile:
    """Load ``configs/controllers/<name>.yaml`` (or a path) into a validated profile."""
    # Imported here: the control package imports this module, not the other way round.
    from groundstation.control.controller import ControllerProfile

    path = resolve_controller_path(path_or_name)
    if not path.exists():
        available = shipped_names("controllers")
        raise ConfigFileError(str(path), "", f"no such controller profile; shipped: {available}")
    return load_config(path, ControllerProfile)
