"""System identification of the simplified model from flight data (seed paper section 3.2).

The paper's two-step method, per horizontal axis (x: RefPitch -> vx, y: RefRoll -> vy):

1. **Steady-state map.** The record is split into piecewise-constant command runs; every run of at
   least ``min_run_s`` with the other axis' command at zero gives a pair (command, mean speed of its
   last ``window_s``). The pairs, averaged per command level and made monotone (isotonic
   regression), are the knots of the piecewise-linear interpolant the simulation uses. A piecewise
   sine regressor ``v = A sin(w u)`` per sign of ``u`` (saturated where ``w|u| = pi/2``) is fitted
   to the same pairs: its inverse is what the controller uses to cancel the friction non-linearity
   (:class:`groundstation.control.midlevel.SineMap`). The saturation speeds and a decoupling check
   (the other axis' steady speed during pure steps) are reported.
2. **LTI block.** The command is mapped through step 1 to the LTI input; the record is divided into
   step experiments (each non-zero command stretch with a short lead and a decay tail, so long
   zero-input stretches are cut); each experiment's initial output and input offsets are removed;
   ``K, xi, wn`` and, where it improves the fit, the zero ``wz`` of
   ``G(s) = K (s/wz + 1) / ((s/wn)^2 + (2 xi/wn) s + 1)`` are fitted by output-error least squares,
   simulating exactly as :func:`sim_backend.models.simplified.simulate_open_loop` does (it is the
   simulator used) at the data's own sample times.

3. **Position refinement (ours, not the paper's).** The competition scored the *open-loop position*
   error over the whole record, which accumulates any speed bias. Starting from step 2, the map
   knots' speeds (kept monotone) and ``xi, wn, wz`` are refined by least squares on the open-loop
   position error (plus a small weight on the speed error so the dynamics stay those of the data).
   Both models are scored and the better one (by GPP) is shipped.

Scoring (cea-benchmark.md 1.4): the model driven open loop by the recorded commands over the whole
record from the first measured position; ``dx = |x_meas - x_model|``, ``dy`` likewise; indices
``dx_mean_m, dy_mean_m, dx_max_m, dy_max_m`` and their GPP with
:data:`groundstation.metrics.IDENTIFICATION_PREFERENCES`. With a test fraction ``F`` the fit uses
the first ``1 - F`` of the record only and the held-out end is scored on its own (open loop from the
measured position and speed at its first sample).

Inputs: the competition's 7-column text (``t x vx y vy RefPitch RefRoll``, :func:`read_cea_text`)
and the project's MCAP flight logs (:func:`read_flight_log_record`). Step-experiment missions that a
user flies to identify their own drone: :class:`StepExperiment` (``configs/missions/*.yaml`` with
``kind: step_experiment``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import scipy.optimize

from groundstation.control.midlevel import SineMap
from groundstation.errors import UserError
from groundstation.metrics import IDENTIFICATION_PREFERENCES, gpp_detail
from sim_backend.configfile import config_from_mapping, read_yaml
from sim_backend.models.simplified import AxisParams, SimplifiedParams, simulate_open_loop
from sim_backend.safeio import InputFileError, read_capped

__all__ = [
    "CEA_COLUMNS",
    "AxisIdentification",
    "DecouplingCheck",
    "ExperimentStep",
    "FlightRecord",
    "IdentificationIndices",
    "IdentificationOptions",
    "IdentificationResult",
    "LtiFit",
    "RoomBox",
    "SteadyPair",
    "StepExperiment",
    "command_runs",
    "decoupling_check",
    "fit_lti",
    "fit_sine_map",
    "identification_indices",
    "identify",
    "interpolant_knots",
    "load_step_experiment",
    "lti_experiments",
    "parse_cea_text",
    "read_cea_text",
    "read_flight_log_record",
    "read_record",
    "refine_axis",
    "saturation_speeds",
    "sine_speed",
    "steady_state_pairs",
]

FloatArray = npt.NDArray[np.float64]
Axis = Literal["x", "y"]
CEA_COLUMNS = ("t", "x", "vx", "y", "vy", "RefPitch", "RefRoll")
MCAP_MAGIC = b"\x89MCAP0\r\n"

# --- records -------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class FlightRecord:
    """A planar flight record on one time base: positions, speeds and the two tilt commands.

    World frame with the drone's heading along +x (the CEA data's frame). ``pitch`` / ``roll`` are
    the PCMD fractions in [-1, 1], held from each sample to the next.
    """

    t_s: FloatArray
    x_m: FloatArray
    vx_mps: FloatArray
    y_m: FloatArray
    vy_mps: FloatArray
    pitch: FloatArray
    roll: FloatArray
    source: str = ""

    def __post_init__(self) -> None:
        n = self.t_s.shape
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                if value.shape != n or value.ndim != 1:
                    raise ValueError(f"{f.name}: shape {value.shape}, expected {n}")
                value.setflags(write=False)  # a frozen record must not change under its users
        if n[0] < 2:
            raise ValueError(f"t_s: {n[0]} samples, need at least 2")
        if np.any(np.diff(self.t_s) <= 0.0):
            raise ValueError("t_s: must be strictly increasing")

    def __len__(self) -> int:
        return int(self.t_s.size)

    @property
    def sample_time_s(self) -> float:
        """The median sample period (0.06 s in the CEA data)."""
        return float(np.median(np.diff(self.t_s)))

    def slice(self, start: int, stop: int) -> FlightRecord:
        cols = {name: np.array(getattr(self, name)[start:stop], dtype=float) for name in _ARRAYS}
        return FlightRecord(
            **cols,
            source=f"{self.source}[{start}:{stop}]",
        )

    def speed(self, axis: Axis) -> FloatArray:
        return self.vx_mps if axis == "x" else self.vy_mps

    def position(self, axis: Axis) -> FloatArray:
        return self.x_m if axis == "x" else self.y_m

    def command(self, axis: Axis) -> FloatArray:
        return self.pitch if axis == "x" else self.roll

    def other_command(self, axis: Axis) -> FloatArray:
        return self.roll if axis == "x" else self.pitch


_ARRAYS = ("t_s", "x_m", "vx_mps", "y_m", "vy_mps", "pitch", "roll")


def parse_cea_text(text: str, name: str = "<text>") -> FlightRecord:
    """Parse the competition's whitespace-separated 7-column text (blank lines are skipped).

    Any malformed line is a :class:`UserError` naming the line number and what was expected.
    """
    rows: list[tuple[float, ...]] = []
    prev_t: float | None = None
    for lineno, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != len(CEA_COLUMNS):
            raise UserError(
                f"{name}: line {lineno}: got {len(fields)} columns, expected {len(CEA_COLUMNS)} "
                f"numbers ({' '.join(CEA_COLUMNS)})"
            )
        values: list[float] = []
        for col, (field_text, col_name) in enumerate(zip(fields, CEA_COLUMNS, strict=True), start=1):
            try:
                v = float(field_text)
            except ValueError:
                raise UserError(
                    f"{name}: line {lineno}: column {col} ({col_name}) is {field_text[:20]!r}, "
                    "expected a number"
                ) from None
            if not math.isfinite(v):
                raise UserError(f"{name}: line {lineno}: column {col} ({col_name}) is {v}, expected finite")
            values.append(v)
        if prev_t is not None and values[0] <= prev_t:
            raise UserError(
                f"{name}: line {lineno}: time {values[0]:g} s is not after the previous line's "
                f"{prev_t:g} s, expected strictly increasing time"
            )
        for col in (5, 6):
            if not -1.0 <= values[col] <= 1.0:
                raise UserError(
                    f"{name}: line {lineno}: column {col + 1} ({CEA_COLUMNS[col]}) is {values[col]:g}, "
                    "expected a command within [-1, 1]"
                )
        prev_t = values[0]
        rows.append(tuple(values))
    if len(rows) < 2:
        raise UserError(f"{name}: {len(rows)} data lines, expected at least 2 ({' '.join(CEA_COLUMNS)})")
    data = np.array(rows, dtype=float)
    cols = {field: np.ascontiguousarray(data[:, i]) for i, field in enumerate(_ARRAYS)}
    return FlightRecord(**cols, source=name)


CEA_TEXT_LIMIT_BYTES = 256 << 20
"""A competition text file is ~1 MB per 17 min of flight; 256 MB is hours of it, /dev/zero is refused."""


def read_cea_text(path: str | Path) -> FlightRecord:
    """Read a competition data file (:func:`parse_cea_text`); unreadable files are UserErrors."""
    try:
        raw = read_capped(path, CEA_TEXT_LIMIT_BYTES)
    except InputFileError as exc:
        raise UserError(f"{path}: {exc}") from None
    if raw.startswith(MCAP_MAGIC):
        raise UserError(f"{path}: is an MCAP flight log, expected the 7-column text (use --format flightlog)")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise UserError(f"{path}: byte {exc.start} is not text, expected the 7-column text format") from None
    return parse_cea_text(text, str(path))


def _yaw_from_quaternion(qx: float, qy: float, qz: float, qw: float) -> float:
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def read_flight_log_record(path: str | Path, sample_time_s: float = 0.06) -> FlightRecord:
    """A flight log (MCAP, :mod:`groundstation.flightlog`) resampled on a uniform grid.

    Channels used: ``/mocap`` (``x_m, y_m`` and the quaternion, samples with ``valid`` false are
    dropped), ``/navdata`` (``vx_mps, vy_mps``: the drone's body-frame speed estimate) and
    ``/commands`` (``pitch, roll``; ``flag`` 0, the drone's own hover, counts as a zero command).
    The model is planar with a fixed heading, so positions are rotated into the mean mocap heading
    (x along the nose) and the body-frame speeds are used as they are. Positions and speeds are
    interpolated linearly on the grid, commands held (the last command sent at or before each time).
    """
    from groundstation.flightlog import read_flight_log  # the MCAP reader only when needed

    if not (math.isfinite(sample_time_s) and sample_time_s > 0.0):
        raise UserError(f"sample time: got {sample_time_s!r}, expected a positive number of seconds")
    mocap: list[tuple[float, float, float, float]] = []
    nav: list[tuple[float, float, float]] = []
    cmd: list[tuple[float, float, float]] = []
    for channel, t, payload in read_flight_log(path):
        try:
            if channel == "/mocap" or channel.startswith("/mocap/"):
                if payload.get("valid", True):
                    yaw = _yaw_from_quaternion(
                        float(payload.get("qx", 0.0)),
                        float(payload.get("qy", 0.0)),
                        float(payload.get("qz", 0.0)),
                        float(payload.get("qw", 1.0)),
                    )
                    mocap.append((t, float(payload["x_m"]), float(payload["y_m"]), yaw))
            elif channel == "/navdata":
                # Bootstrap / option-less packets carry no velocity (logged as null): skipped.
                # Navdata is logged in the SDK's senses (vy > 0 to the right); the model's y is left.
                if payload.get("vx_mps") is not None and payload.get("vy_mps") is not None:
                    nav.append((t, float(payload["vx_mps"]), -float(payload["vy_mps"])))
            elif channel == "/commands":
                if "pitch" not in payload:
                    continue  # a raw AT datagram; the command records carry the values
                hover = int(payload.get("flag", 1)) == 0
                pitch = 0.0 if hover else float(payload.get("pitch", 0.0))
                roll = 0.0 if hover else float(payload.get("roll", 0.0))
                cmd.append((t, pitch, roll))
        except (KeyError, TypeError, ValueError) as exc:
            raise UserError(f"{path}: {channel} at {t:.3f} s: bad payload ({exc})") from None
    for name, rows in (("/mocap", mocap), ("/navdata", nav), ("/commands", cmd)):
        if len(rows) < 2:
            raise UserError(f"{path}: {len(rows)} usable {name} messages, expected at least 2")
    m = np.array(mocap)
    n = np.array(nav)
    c = np.array(cmd)
    t0 = max(m[0, 0], n[0, 0], c[0, 0])
    t1 = min(m[-1, 0], n[-1, 0])
    if t1 - t0 < 2.0 * sample_time_s:
        raise UserError(f"{path}: the channels overlap for {max(t1 - t0, 0.0):.3f} s only")
    grid = t0 + sample_time_s * np.arange(math.floor((t1 - t0) / sample_time_s) + 1)
    yaw = math.atan2(float(np.mean(np.sin(m[:, 3]))), float(np.mean(np.cos(m[:, 3]))))
    cw, sw = math.cos(yaw), math.sin(yaw)
    xw = np.interp(grid, m[:, 0], m[:, 1])
    yw = np.interp(grid, m[:, 0], m[:, 2])
    # Commands: index of the last one sent at or before each grid time (ZOH).
    idx = np.searchsorted(c[:, 0], grid, side="right") - 1
    idx = np.clip(idx, 0, len(c) - 1)
    return FlightRecord(
        t_s=grid - grid[0],
        x_m=cw * xw + sw * yw,
        vx_mps=np.interp(grid, n[:, 0], n[:, 1]),
        y_m=-sw * xw + cw * yw,
        vy_mps=np.interp(grid, n[:, 0], n[:, 2]),
        pitch=np.clip(c[idx, 1], -1.0, 1.0),
        roll=np.clip(c[idx, 2], -1.0, 1.0),
        source=str(path),
    )


def read_record(
    path: str | Path, fmt: Literal["auto", "cea", "flightlog"] = "auto", sample_time_s: float = 0.06
) -> FlightRecord:
    """Read a record in the given format (``auto``: MCAP magic -> flight log, else CEA text)."""
    if fmt == "auto":
        try:
            with open(path, "rb") as fh:
                head = fh.read(len(MCAP_MAGIC))
        except OSError as exc:
            raise UserError(f"{path}: cannot read ({exc.strerror or exc})") from None
        fmt = "flightlog" if head == MCAP_MAGIC else "cea"
    if fmt == "flightlog":
        return read_flight_log_record(path, sample_time_s)
    return read_cea_text(path)


# --- step 1: steady-state map ---------------------------------------------------------------------


def command_runs(u: FloatArray) -> list[tuple[int, int, float]]:
    """Maximal runs of an exactly constant command: ``(start, stop, value)``, stop exclusive."""
    if u.size == 0:
        return []
    change = np.flatnonzero(np.diff(u) != 0.0) + 1
    starts = np.concatenate(([0], change))
    stops = np.concatenate((change, [u.size]))
    return [(int(a), int(b), float(u[a])) for a, b in zip(starts, stops, strict=True)]


@dataclass(frozen=True)
class SteadyPair:
    """One steady-state sample: a constant command and the mean speeds of its last window."""

    command: float
    speed_mps: float
    cross_speed_mps: float  # the other axis' mean speed over the same window (decoupling check)
    t_start_s: float
    duration_s: float
    std_mps: float


def steady_state_pairs(
    record: FlightRecord,
    axis: Axis,
    *,
    min_run_s: float = 4.0,
    window_s: float = 1.5,
    stop: int | None = None,
) -> tuple[SteadyPair, ...]:
    """Pairs from runs of at least ``min_run_s`` with the other axis' command at zero.

    Zero-command runs (the hover pauses) count too: they give the map's value at 0. Only samples
    before ``stop`` are used (the training part).
    """
    end = len(record) if stop is None else stop
    t = record.t_s[:end]
    u = record.command(axis)[:end]
    other = record.other_command(axis)[:end]
    v = record.speed(axis)[:end]
    w = record.speed("y" if axis == "x" else "x")[:end]
    dt = record.sample_time_s
    pairs: list[SteadyPair] = []
    for a, b, value in command_runs(u):
        duration = t[b - 1] - t[a] + dt  # each sample's command is held for one period
        if duration < min_run_s - 1e-9 or np.any(other[a:b] != 0.0):
            continue
        window = (t >= t[b - 1] - window_s + dt / 2) & (np.arange(t.size) >= a) & (np.arange(t.size) < b)
        pairs.append(
            SteadyPair(
                command=value,
                speed_mps=float(np.mean(v[window])),
                cross_speed_mps=float(np.mean(w[window])),
                t_start_s=float(t[a]),
                duration_s=float(duration),
                std_mps=float(np.std(v[window])),
            )
        )
    return tuple(pairs)


def _isotonic(values: Sequence[float], weights: Sequence[float], increasing: bool) -> list[float]:
    """Weighted pool-adjacent-violators: the closest monotone sequence in least squares."""
    sign = 1.0 if increasing else -1.0
    blocks: list[list[float]] = []  # [mean, weight, count]
    for v, wt in zip(values, weights, strict=True):
        blocks.append([sign * v, wt, 1.0])
        while len(blocks) > 1 and blocks[-2][0] > blocks[-1][0]:
            m2, w2, c2 = blocks.pop()
            m1, w1, c1 = blocks.pop()
            blocks.append([(m1 * w1 + m2 * w2) / (w1 + w2), w1 + w2, c1 + c2])
    out: list[float] = []
    for mean, _, count in blocks:
        out.extend([sign * mean] * int(count))
    return out


def map_direction(pairs: Sequence[SteadyPair]) -> bool:
    """True when speed increases with the command (y axis), False when it decreases (x axis)."""
    if len(pairs) < 2:
        raise UserError(f"{len(pairs)} steady-state pairs: need at least 2 to fit a static map")
    u = np.array([p.command for p in pairs])
    v = np.array([p.speed_mps for p in pairs])
    return float(np.sum((u - u.mean()) * (v - v.mean()))) >= 0.0


def interpolant_knots(
    pairs: Sequence[SteadyPair], *, zero_at_rest: bool = True
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Knots of the piecewise-linear map: pairs averaged per command level, then made monotone.

    With ``zero_at_rest`` the map gives 0 at command 0 (a level drone in still air does not move;
    the speed the drone reports while hovering is its estimate's bias, which would otherwise be
    integrated into metres of open-loop drift).
    """
    increasing = map_direction(pairs)
    levels: dict[float, list[float]] = {}
    for p in pairs:
        levels.setdefault(round(p.command, 9), []).append(p.speed_mps)
    if zero_at_rest and min(levels) < 0.0 < max(levels):
        levels[0.0] = [0.0]
    if len(levels) < 2:
        raise UserError(f"steady-state pairs at {len(levels)} command level(s): need at least 2")
    commands = sorted(levels)
    means = [float(np.mean(levels[c])) for c in commands]
    counts = [float(len(levels[c])) for c in commands]
    return tuple(commands), tuple(_isotonic(means, counts, increasing))


def sine_speed(sine: SineMap, command: npt.ArrayLike) -> FloatArray:
    """The piecewise sine regressor at ``command`` (saturated beyond ``w|u| = pi/2``)."""
    u = np.asarray(command, dtype=float)
    pos = sine.amplitude_pos_mps * np.sin(np.minimum(sine.freq_pos_per_unit * u, math.pi / 2))
    neg = sine.amplitude_neg_mps * np.sin(np.maximum(sine.freq_neg_per_unit * u, -math.pi / 2))
    out: FloatArray = np.where(u >= 0.0, pos, neg)
    return out


def _fit_sine_side(u: FloatArray, v: FloatArray) -> tuple[float, float]:
    """Fit ``v = A sin(w min(|u|, pi/2w))`` to one side's |u| and signed-to-|u| speeds v."""
    a0 = float(np.max(np.abs(v))) if v.size else 1.0
    small = u > 0
    slope = float(np.max(np.abs(v[small]) / u[small])) if np.any(small) else 1.0
    w0 = max(slope / max(a0, 1e-6), 0.3)

    def residual(theta: FloatArray) -> FloatArray:
        amp, freq = theta
        r: FloatArray = amp * np.sin(np.minimum(freq * u, math.pi / 2)) - v
        return r

    best = None
    for w_init in (w0, 0.5 * w0, 2.0 * w0):
        sol = scipy.optimize.least_squares(
            residual, x0=[a0, w_init], bounds=([1e-3, 1e-2], [50.0, 100.0]), method="trf"
        )
        if best is None or sol.cost < best.cost:
            best = sol
    assert best is not None
    return float(best.x[0]), float(best.x[1])


def fit_sine_map(pairs: Sequence[SteadyPair]) -> SineMap:
    """The paper's piecewise sine regressor, one ``(A, w)`` per sign of the command."""
    increasing = map_direction(pairs)
    sign = 1.0 if increasing else -1.0
    u = np.array([p.command for p in pairs])
    v = np.array([p.speed_mps for p in pairs])
    sides: list[tuple[float, float]] = []
    for side in (1.0, -1.0):
        mask = (u * side) >= 0.0
        if not np.any(mask & (u != 0.0)):
            raise UserError(f"no steady-state pair with a {'positive' if side > 0 else 'negative'} command")
        # Fold the side onto u >= 0 and the speed onto the map's rising direction.
        sides.append(_fit_sine_side(np.abs(u[mask]), v[mask] * sign * side))
    (a_pos, w_pos), (a_neg, w_neg) = sides
    return SineMap(
        amplitude_pos_mps=sign * a_pos,
        freq_pos_per_unit=w_pos,
        amplitude_neg_mps=sign * a_neg,
        freq_neg_per_unit=w_neg,
    )


def saturation_speeds(pairs: Sequence[SteadyPair], sine: SineMap) -> dict[str, float]:
    """Top steady speed per command sign: the largest measured |speed| and the sine's amplitude."""
    out: dict[str, float] = {}
    for side, name in ((1.0, "positive_command"), (-1.0, "negative_command")):
        speeds = [abs(p.speed_mps) for p in pairs if p.command * side > 0.0]
        out[f"{name}_measured_mps"] = max(speeds) if speeds else 0.0
    out["positive_command_sine_mps"] = abs(sine.amplitude_pos_mps)
    out["negative_command_sine_mps"] = abs(sine.amplitude_neg_mps)
    return out


@dataclass(frozen=True)
class DecouplingCheck:
    """Does the other axis move during this axis' pure steps? (paper Fig. 8: it should not)."""

    axis: Axis
    cross_slope_mps_per_unit: float  # least-squares slope of the other axis' speed on the command
    cross_span_mps: float  # max - min of the other axis' steady speed over the pure steps
    main_span_mps: float  # the same for this axis' own speed
    ratio: float  # cross_span / main_span
    decoupled: bool  # ratio below 10 %


def decoupling_check(axis: Axis, pairs: Sequence[SteadyPair], threshold: float = 0.1) -> DecouplingCheck:
    steps = [p for p in pairs if p.command != 0.0]
    if len(steps) < 2:
        raise UserError(f"axis {axis}: fewer than 2 pure steps, cannot check the decoupling")
    u = np.array([p.command for p in steps])
    cross = np.array([p.cross_speed_mps for p in steps])
    main = np.array([p.speed_mps for p in steps])
    slope = float(np.polyfit(u, cross, 1)[0])
    cross_span = float(np.ptp(cross))
    main_span = float(np.ptp(main))
    ratio = cross_span / main_span if main_span > 0.0 else math.inf
    return DecouplingCheck(axis, slope, cross_span, main_span, ratio, ratio < threshold)


# --- step 2: LTI block ----------------------------------------------------------------------------

# Search box of G(s): a quadrotor's tilt -> speed response (wn 0.5-2 rad/s in every identified model
# of cea-benchmark.md) well inside it; the bounds keep the position refinement from trading the
# dynamics for pole-zero near-cancellations.
_XI_MIN, _XI_MAX = 0.2, 3.0
_WN_MIN, _WN_MAX = 0.3, 15.0
_WZ_MIN, _WZ_MAX = 0.3, 200.0
_PAD_S = 40.0  # zero-input gap between concatenated experiments: the response decays to ~1e-7
_SCALE = 10.0  # LTI inputs (m/s) are passed to the simulator as commands u/_SCALE within [-1, 1]


def lti_experiments(
    record: FlightRecord,
    axis: Axis,
    *,
    lead_s: float = 1.0,
    tail_s: float = 4.5,
    stop: int | None = None,
) -> list[tuple[int, int]]:
    """Step experiments ``(start, stop)``: each non-zero command stretch with ``lead_s`` before it
    and ``tail_s`` of decay after it; stretches closer than ``lead_s + tail_s`` are merged, so the
    long zero-input stretches between experiments are cut."""
    end = len(record) if stop is None else stop
    u = record.command(axis)[:end]
    t = record.t_s[:end]
    active = np.flatnonzero(u != 0.0)
    if active.size == 0:
        return []
    stretches: list[list[int]] = []
    for k in active:
        if stretches and t[k] - t[stretches[-1][1]] <= lead_s + tail_s:
            stretches[-1][1] = int(k)
        else:
            stretches.append([int(k), int(k)])
    out: list[tuple[int, int]] = []
    for a, b in stretches:
        start = int(np.searchsorted(t, t[a] - lead_s - 1e-9))
        stop_i = int(np.searchsorted(t, t[b] + tail_s + 1e-9, side="right"))
        out.append((start, min(stop_i, end)))
    return out


def _lti_params(axis: Axis, k: float, xi: float, wn: float, wz: float | None) -> SimplifiedParams:
    """A model whose map on ``axis`` is the identity scaled by _SCALE (LTI input = _SCALE * command)."""
    lti = AxisParams((-1.0, 1.0), (-_SCALE, _SCALE), k, xi, wn, wz)
    idle = AxisParams((-1.0, 1.0), (0.0, 0.0), 1.0, 1.0, 1.0, None)
    return SimplifiedParams(source="lti", x=lti if axis == "x" else idle, y=lti if axis == "y" else idle)


def simulate_lti(
    axis: Axis, k: float, xi: float, wn: float, wz: float | None, t: FloatArray, u_lti: FloatArray
) -> FloatArray:
    """Speed response of G(s) to the LTI input (held per sample), through the model's simulator."""
    params = _lti_params(axis, k, xi, wn, wz)
    cmd = np.clip(u_lti / _SCALE, -1.0, 1.0)
    zero = np.zeros_like(cmd)
    vx, vy, _, _ = simulate_open_loop(params, t, cmd if axis == "x" else zero, zero if axis == "x" else cmd)
    return vx if axis == "x" else vy


@dataclass(frozen=True)
class LtiFit:
    K: float
    xi: float
    wn_radps: float
    wz_radps: float | None
    rms_mps: float  # speed residual of the chosen fit over the experiments
    rms_no_zero_mps: float  # the best fit without a zero (equal to rms_mps when no zero is kept)
    experiments: int
    samples: int


def _experiment_data(
    record: FlightRecord,
    axis: Axis,
    knots: tuple[tuple[float, ...], tuple[float, ...]],
    experiments: Sequence[tuple[int, int]],
    lead_s: float,
    delay_samples: int = 0,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Concatenated experiments on one time base with zero-input pads: (t, u_lti, v_meas, mask)."""
    dt = record.sample_time_s
    pad = math.ceil(_PAD_S / dt)
    us: list[FloatArray] = []
    vs: list[FloatArray] = []
    masks: list[FloatArray] = []
    for a, b in experiments:
        cmd = record.command(axis)[a:b]
        u = np.interp(cmd, knots[0], knots[1])
        if delay_samples > 0:  # the input reaches G(s) delay_samples later (held at its first value)
            u = np.concatenate((np.full(delay_samples, u[0]), u[:-delay_samples]))[: u.size]
        v = record.speed(axis)[a:b]
        # The offsets are those before the experiment's first command change.
        changes = np.flatnonzero(cmd != cmd[0])
        first_change = int(changes[0]) if changes.size else cmd.size
        lead = np.arange(cmd.size) < max(first_change, 1)
        us.extend([u - float(np.mean(u[lead])), np.zeros(pad)])
        vs.extend([v - float(np.mean(v[lead])), np.zeros(pad)])
        masks.extend([np.ones(b - a), np.zeros(pad)])
    u_all: FloatArray = np.concatenate(us)
    t_all: FloatArray = dt * np.arange(u_all.size, dtype=float)
    v_all: FloatArray = np.concatenate(vs)
    m_all: FloatArray = np.concatenate(masks)
    return t_all, u_all, v_all, m_all


def fit_lti(
    record: FlightRecord | Sequence[FlightRecord],
    axis: Axis,
    knots: tuple[tuple[float, ...], tuple[float, ...]],
    *,
    allow_zero: bool = True,
    zero_gain: float = 0.02,
    lead_s: float = 1.0,
    tail_s: float = 4.5,
    stop: int | None = None,
    delay_samples: int = 0,
    start: LtiFit | None = None,
) -> LtiFit:
    """Output-error fit of ``K, xi, wn`` (and ``wz`` when it lowers the cost by ``zero_gain``).

    ``record`` may be several records (the contiguous segments of a cross-validation fold): their
    experiments are pooled. ``delay_samples`` delays the LTI input by whole samples (an input
    delay candidate). ``start``: one search from that fit's parameters and structure (zero or
    not) instead of the multi-start search (a cheap re-fit, e.g. over candidate delays)."""
    records = [record] if isinstance(record, FlightRecord) else list(record)
    parts: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray]] = []
    n_experiments = 0
    for rec in records:
        experiments = lti_experiments(
            rec, axis, lead_s=lead_s, tail_s=tail_s, stop=stop if len(records) == 1 else None
        )
        if experiments:
            n_experiments += len(experiments)
            parts.append(_experiment_data(rec, axis, knots, experiments, lead_s, delay_samples))
    if not parts:
        raise UserError(f"axis {axis}: no non-zero command in the data, nothing to identify")
    u = np.concatenate([p[1] for p in parts])
    v = np.concatenate([p[2] for p in parts])
    mask = np.concatenate([p[3] for p in parts])
    t = records[0].sample_time_s * np.arange(u.size, dtype=float)
    keep = mask > 0.0
    n = int(np.count_nonzero(keep))

    def residual(theta: FloatArray, with_zero: bool) -> FloatArray:
        wz = float(theta[3]) if with_zero else None
        sim = simulate_lti(axis, float(theta[0]), float(theta[1]), float(theta[2]), wz, t, u)
        r: FloatArray = (sim - v)[keep]
        return r

    lo = [0.2, _XI_MIN, _WN_MIN, _WZ_MIN]
    hi = [5.0, _XI_MAX, _WN_MAX, _WZ_MAX]
    if start is not None:
        with_zero = start.wz_radps is not None
        x0 = [start.K, start.xi, start.wn_radps] + ([start.wz_radps] if start.wz_radps is not None else [])
        x0 = [min(max(v_, l_ * 1.0001), h_ * 0.9999) for v_, l_, h_ in zip(x0, lo, hi, strict=False)]
        m = len(x0)
        sol = scipy.optimize.least_squares(
            residual, x0=x0, bounds=(lo[:m], hi[:m]), args=(with_zero,), x_scale="jac"
        )
        rms1 = math.sqrt(2.0 * sol.cost / n)
        wz1 = float(sol.x[3]) if with_zero else None
        return LtiFit(float(sol.x[0]), float(sol.x[1]), float(sol.x[2]), wz1, rms1, rms1, n_experiments, n)
    best_nz = None
    for xi0, wn0 in ((0.8, 2.0), (1.5, 1.0), (0.5, 4.0)):
        sol = scipy.optimize.least_squares(
            residual, x0=[1.0, xi0, wn0], bounds=(lo[:3], hi[:3]), args=(False,), x_scale="jac"
        )
        if best_nz is None or sol.cost < best_nz.cost:
            best_nz = sol
    assert best_nz is not None
    rms_nz = math.sqrt(2.0 * best_nz.cost / n)
    k, xi, wn = (float(v_) for v_ in best_nz.x)
    chosen: tuple[float, float, float, float | None] = (k, xi, wn, None)
    rms = rms_nz
    if allow_zero:
        best_z = None
        for wz0 in (0.5, 2.0, 8.0):
            sol = scipy.optimize.least_squares(
                residual,
                x0=[k, xi, max(wn, 0.11), wz0],
                bounds=(lo, hi),
                args=(True,),
                x_scale="jac",
            )
            if best_z is None or sol.cost < best_z.cost:
                best_z = sol
        assert best_z is not None
        rms_z = math.sqrt(2.0 * best_z.cost / n)
        at_bound = best_z.x[3] > 0.99 * hi[3]
        if rms_z * rms_z < (1.0 - zero_gain) * rms_nz * rms_nz and not at_bound:
            chosen = (float(best_z.x[0]), float(best_z.x[1]), float(best_z.x[2]), float(best_z.x[3]))
            rms = rms_z
    return LtiFit(chosen[0], chosen[1], chosen[2], chosen[3], rms, rms_nz, n_experiments, n)


# --- scoring --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class IdentificationIndices:
    """The kit's open-loop position indices (m) and their GPP."""

    dx_mean_m: float
    dy_mean_m: float
    dx_max_m: float
    dy_max_m: float
    gpp: float
    zones: tuple[str, ...]
    vx_rms_mps: float
    vy_rms_mps: float
    start_s: float
    stop_s: float


def delayed(u: FloatArray, delay: int) -> FloatArray:
    """``u`` delayed by ``delay`` samples (held at its first value before)."""
    if delay <= 0:
        return u
    out: FloatArray = np.concatenate((np.full(delay, u[0]), u[:-delay]))
    return out


def identification_indices(
    params: SimplifiedParams,
    record: FlightRecord,
    start: int = 0,
    stop: int | None = None,
    delay_samples: int = 0,
) -> IdentificationIndices:
    """Drive ``params`` open loop by the recorded commands over ``[start, stop)`` and score it.

    The simulation starts at the measured position (and, past the record's start, in equilibrium at
    the measured speed), as the kit's comparator starts the model with the experiment;
    ``delay_samples`` delays the commands (an identified input delay).
    """
    end = len(record) if stop is None else stop
    if end - start < 2:
        raise ValueError(f"indices: need at least 2 samples, got [{start}, {end})")
    sl = slice(start, end)
    moving = start > 0
    vx, vy, x, y = simulate_open_loop(
        params,
        record.t_s[sl],
        delayed(np.asarray(record.pitch[sl]), delay_samples),
        delayed(np.asarray(record.roll[sl]), delay_samples),
        x0_m=float(record.x_m[start]),
        y0_m=float(record.y_m[start]),
        vx0_mps=float(record.vx_mps[start]) if moving else 0.0,
        vy0_mps=float(record.vy_mps[start]) if moving else 0.0,
    )
    ex = np.abs(record.x_m[sl] - x)
    ey = np.abs(record.y_m[sl] - y)
    values = (float(ex.mean()), float(ey.mean()), float(ex.max()), float(ey.max()))
    score = gpp_detail(values, IDENTIFICATION_PREFERENCES)
    return IdentificationIndices(
        *values,
        gpp=score.total,
        zones=score.zones,
        vx_rms_mps=float(np.sqrt(np.mean((record.vx_mps[sl] - vx) ** 2))),
        vy_rms_mps=float(np.sqrt(np.mean((record.vy_mps[sl] - vy) ** 2))),
        start_s=float(record.t_s[start]),
        stop_s=float(record.t_s[end - 1]),
    )


# --- step 3: position refinement (ours) ------------------------------------------------------------


def _tilt_scale(pitch: FloatArray, roll: FloatArray) -> FloatArray:
    """The model's 2D tilt saturation factor (sim_backend's ``_lti_inputs``): 1 inside the disc."""
    p = np.clip(pitch, -1.0, 1.0)
    r = np.clip(roll, -1.0, 1.0)
    norm = np.sqrt(p * p + r * r)
    out: FloatArray = np.where(norm > 1.0, 1.0 / np.maximum(norm, 1.0), 1.0)
    return out


def _knot_weights(command: FloatArray, knots: Sequence[float]) -> FloatArray:
    """Hat-basis weights ``W`` (samples x knots): ``np.interp(u, knots, v) == W @ v``."""
    eye = np.eye(len(knots))
    return np.column_stack([np.interp(command, knots, eye[k]) for k in range(len(knots))])


def _basis_responses(
    axis: Axis, xi: float, wn: float, wz: float | None, t: FloatArray, weights: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Speed and position responses (from rest at 0) of G(s) with K = 1 to each weight column.

    The columns are simulated in one call of the model's simulator, concatenated with zero-input
    pads long enough for the response to die out, so position stays put between them.
    """
    n, m = weights.shape
    steps = np.diff(t)
    dt = float(np.mean(steps))
    uniform = float(np.ptp(steps)) <= 1e-9 * dt
    speeds = np.empty((n, m))
    positions = np.empty((n, m))
    if not uniform:  # rare (hand-made records): one exact simulation per column
        for k in range(m):
            speeds[:, k] = simulate_lti(axis, 1.0, xi, wn, wz, t, weights[:, k])
            params = _lti_params(axis, 1.0, xi, wn, wz)
            cmd = np.clip(weights[:, k] / _SCALE, -1.0, 1.0)
            zero = np.zeros(n)
            _, _, px, py = simulate_open_loop(params, t, *((cmd, zero) if axis == "x" else (zero, cmd)))
            positions[:, k] = px if axis == "x" else py
        return speeds, positions
    pad = math.ceil(_PAD_S / dt)
    block = n + pad
    u = np.zeros(block * m)
    for k in range(m):
        u[k * block : k * block + n] = weights[:, k]
    tt = dt * np.arange(u.size)
    params = _lti_params(axis, 1.0, xi, wn, wz)
    cmd = u / _SCALE
    zero = np.zeros_like(cmd)
    vx, vy, px, py = simulate_open_loop(params, tt, *((cmd, zero) if axis == "x" else (zero, cmd)))
    v_all, p_all = (vx, px) if axis == "x" else (vy, py)
    for k in range(m):
        seg = slice(k * block, k * block + n)
        speeds[:, k] = v_all[seg]
        positions[:, k] = p_all[seg] - p_all[k * block]
    return speeds, positions


@dataclass(frozen=True)
class RefineResult:
    axis: AxisParams
    cost: float
    evaluations: int


def refine_axis(
    params: SimplifiedParams,
    record: FlightRecord,
    axis: Axis,
    *,
    stop: int | None = None,
    speed_weight_s: float = 0.3,
    allow_zero: bool = True,
    monotone: bool = True,
    max_nfev: int = 40,
) -> RefineResult:
    """Refine one axis' knot speeds and ``xi, wn, wz`` on the open-loop position error.

    The position is linear in the knot speeds for a given G(s), so they are solved exactly (bounded
    linear least squares, monotone through non-negative increments) inside an outer least-squares
    search over ``xi, wn, wz`` (variable projection). ``K`` stays at its step-2 value: it only
    rescales the map, which is free here. The residual is the position error over ``[0, stop)``
    plus ``speed_weight_s`` times the speed error, so the fit keeps the dynamics of the data.
    """
    end = len(record) if stop is None else stop
    a = params.x if axis == "x" else params.y
    sl = slice(0, end)
    t = record.t_s[sl]
    scale = _tilt_scale(record.pitch[sl], record.roll[sl])
    command = np.clip(record.command(axis)[sl], -1.0, 1.0) * scale
    weights = _knot_weights(command, a.map_command)
    pos = record.position(axis)[sl] - float(record.position(axis)[0])
    spd = record.speed(axis)[sl]
    b = np.concatenate((pos, speed_weight_s * spd))
    nk = len(a.map_command)
    increasing = a.map_speed_mps[-1] >= a.map_speed_mps[0]
    # v = M z: z = (v_0, increments) with increments >= 0 along the map's direction.
    if monotone:
        m_mat = np.tril(np.ones((nk, nk))) * (1.0 if increasing else -1.0)
        m_mat[:, 0] = 1.0
        lo_z = np.concatenate(([-np.inf], np.zeros(nk - 1)))
    else:
        m_mat = np.eye(nk)
        lo_z = np.full(nk, -np.inf)
    hi_z = np.full(nk, np.inf)
    use_zero = allow_zero and a.wz_radps is not None
    state: dict[str, Any] = {"z": None, "n": 0}

    z0 = np.linalg.solve(m_mat, np.array(a.map_speed_mps))
    # A faint pull towards the step-2 knots: knots no sample touches keep their values.
    ridge = 1e-3 * np.eye(nk)
    b_all = np.concatenate((b, ridge @ z0))

    def solve(theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        wz = float(theta[2]) if use_zero else None
        v_basis, p_basis = _basis_responses(axis, float(theta[0]), float(theta[1]), wz, t, weights)
        mat = np.vstack((np.vstack((p_basis, speed_weight_s * v_basis)) * a.K @ m_mat, ridge))
        # The bounded problem on the normal equations' Cholesky factor (knots x knots, fast): the
        # same minimiser as on the tall matrix.
        gram = mat.T @ mat
        chol = np.linalg.cholesky(gram + 1e-12 * np.trace(gram) * np.eye(nk))
        rhs = np.linalg.solve(chol, mat.T @ b_all)
        sol = scipy.optimize.lsq_linear(chol.T, rhs, bounds=(lo_z, hi_z), method="bvls")
        state["n"] += 1
        z: FloatArray = sol.x
        r: FloatArray = mat @ z - b_all
        return z, r

    def residual(theta: FloatArray) -> FloatArray:
        return solve(theta)[1]

    theta0 = [a.xi, a.wn_radps] + ([a.wz_radps] if use_zero and a.wz_radps is not None else [])
    lo = [_XI_MIN, _WN_MIN] + ([_WZ_MIN] if use_zero else [])
    hi = [_XI_MAX, _WN_MAX] + ([_WZ_MAX] if use_zero else [])
    theta0 = [min(max(float(v), l_ * 1.0001), h_ * 0.9999) for v, l_, h_ in zip(theta0, lo, hi, strict=True)]
    sol = scipy.optimize.least_squares(residual, x0=theta0, bounds=(lo, hi), x_scale="jac", max_nfev=max_nfev)
    z, r = solve(sol.x)
    knots = tuple(float(v) for v in m_mat @ z)
    refined = AxisParams(
        a.map_command, knots, a.K, float(sol.x[0]), float(sol.x[1]), float(sol.x[2]) if use_zero else None
    )
    return RefineResult(refined, float(0.5 * np.dot(r, r)), int(state["n"]))


# --- the whole method -----------------------------------------------------------------------------


@dataclass(frozen=True)
class IdentificationOptions:
    min_run_s: float = 4.0  # steady-state runs at least this long ...
    window_s: float = 1.5  # ... averaged over their last window
    lead_s: float = 1.0  # LTI experiments: rest before each step
    tail_s: float = 4.5  # LTI experiments: decay kept after each step
    zero_x: bool = True  # may the x axis' G(s) have a zero?
    zero_y: bool = True
    zero_gain: float = 0.02  # a zero must cut the LTI fit's squared error by this fraction
    refine: bool = True  # step 3 (ours): refine on the open-loop position error
    speed_weight_s: float = 0.3
    # Only the monotone refinement (else both: the free map, whose knot speeds may dip past the
    # speed peak as the data do, is simulation-only; the controller inverts the sine regressor).
    refine_monotone: bool = False
    refine_max_nfev: int = 40
    test_fraction: float = 0.0  # held-out final fraction of the record (0: fit on everything)

    def __post_init__(self) -> None:
        for name in ("min_run_s", "window_s", "lead_s", "tail_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name}: got {getattr(self, name)!r}, expected a positive number")
        if self.window_s > self.min_run_s:
            raise ValueError(f"window_s: {self.window_s} is longer than min_run_s {self.min_run_s}")
        if not 0.0 <= self.test_fraction < 0.9:
            raise ValueError(f"test_fraction: got {self.test_fraction!r}, expected within [0, 0.9)")
        if self.speed_weight_s < 0.0:
            raise ValueError(f"speed_weight_s: got {self.speed_weight_s!r}, expected >= 0")
        if self.refine_max_nfev < 1:
            raise ValueError(f"refine_max_nfev: got {self.refine_max_nfev!r}, expected >= 1")


@dataclass(frozen=True)
class AxisIdentification:
    """Steps 1 and 2 for one axis."""

    axis: Axis
    pairs: tuple[SteadyPair, ...]
    knots_command: tuple[float, ...]
    knots_speed_mps: tuple[float, ...]
    sine: SineMap
    saturation: dict[str, float]
    decoupling: DecouplingCheck
    lti: LtiFit

    def axis_params(self) -> AxisParams:
        return AxisParams(
            self.knots_command,
            self.knots_speed_mps,
            self.lti.K,
            self.lti.xi,
            self.lti.wn_radps,
            self.lti.wz_radps,
        )


@dataclass(frozen=True)
class IdentificationResult:
    x: AxisIdentification
    y: AxisIdentification
    paper_method: SimplifiedParams  # steps 1 + 2
    models: dict[str, SimplifiedParams]  # paper_method, refined_monotone, refined (+ references)
    shipped: SimplifiedParams  # the identified model with the best GPP on the training part
    shipped_name: str
    fit_stop: int  # samples [0, fit_stop) were used for fitting
    train: dict[str, IdentificationIndices]  # model name -> indices on the training part
    full: dict[str, IdentificationIndices]  # model name -> indices on the whole record
    test: dict[str, IdentificationIndices]  # model name -> indices on the held-out part (if any)


def _identify_axis(
    record: FlightRecord, axis: Axis, options: IdentificationOptions, stop: int
) -> AxisIdentification:
    pairs = steady_state_pairs(
        record, axis, min_run_s=options.min_run_s, window_s=options.window_s, stop=stop
    )
    if len(pairs) < 3:
        raise UserError(
            f"axis {axis}: {len(pairs)} steady-state runs (constant command >= {options.min_run_s:g} s with "
            "the other axis at zero), expected at least 3: is this step-experiment data?"
        )
    return axis_from_pairs(record, axis, pairs, options, stop=stop)


def axis_from_pairs(
    data: FlightRecord | Sequence[FlightRecord],
    axis: Axis,
    pairs: tuple[SteadyPair, ...],
    options: IdentificationOptions,
    *,
    stop: int | None = None,
) -> AxisIdentification:
    """Steps 1 + 2 once the steady-state pairs are known: map knots, sine map, LTI fit on ``data``."""
    commands, speeds = interpolant_knots(pairs)
    sine = fit_sine_map(pairs)
    lti = fit_lti(
        data,
        axis,
        (commands, speeds),
        allow_zero=options.zero_x if axis == "x" else options.zero_y,
        zero_gain=options.zero_gain,
        lead_s=options.lead_s,
        tail_s=options.tail_s,
        stop=stop,
    )
    return AxisIdentification(
        axis=axis,
        pairs=pairs,
        knots_command=commands,
        knots_speed_mps=speeds,
        sine=sine,
        saturation=saturation_speeds(pairs, sine),
        decoupling=decoupling_check(axis, pairs),
        lti=lti,
    )


def identify(
    record: FlightRecord,
    options: IdentificationOptions | None = None,
    *,
    base: SimplifiedParams | None = None,
    source: str = "",
    reference_models: dict[str, SimplifiedParams] | None = None,
) -> IdentificationResult:
    """Run steps 1-3 on ``record`` and score every model (plus ``reference_models``).

    The non-planar parts of the parameter file (vertical and yaw loops, hover gain, noise, battery)
    are copied from ``base`` (the schema's defaults when None).
    """
    opts = options if options is not None else IdentificationOptions()
    n = len(record)
    stop = n if opts.test_fraction == 0.0 else round(n * (1.0 - opts.test_fraction))
    if stop < 10 or (stop < n and n - stop < 10):
        raise UserError(f"test fraction {opts.test_fraction}: leaves {stop} fit and {n - stop} test samples")
    ix = _identify_axis(record, "x", opts, stop)
    iy = _identify_axis(record, "y", opts, stop)
    template = (
        base if base is not None else SimplifiedParams(source="", x=ix.axis_params(), y=iy.axis_params())
    )
    paper = dataclasses.replace(
        template, source=f"{source} (paper two-step method)".strip(), x=ix.axis_params(), y=iy.axis_params()
    )
    models: dict[str, SimplifiedParams] = {"paper_method": paper}
    if opts.refine:
        common: dict[str, Any] = {
            "stop": stop,
            "speed_weight_s": opts.speed_weight_s,
            "max_nfev": opts.refine_max_nfev,
        }
        for name, monotone in (("refined_monotone", True), ("refined", False)):
            if not monotone and opts.refine_monotone:
                continue
            rx = refine_axis(paper, record, "x", allow_zero=opts.zero_x, monotone=monotone, **common).axis
            ry = refine_axis(paper, record, "y", allow_zero=opts.zero_y, monotone=monotone, **common).axis
            kind = "monotone map" if monotone else "free map"
            models[name] = dataclasses.replace(
                paper,
                source=f"{source} (paper two-step method + position refinement, {kind})".strip(),
                x=rx,
                y=ry,
            )
    for name, model in (reference_models or {}).items():
        models.setdefault(name, model)
    train = {name: identification_indices(m, record, 0, stop) for name, m in models.items()}
    full = {name: identification_indices(m, record) for name, m in models.items()}
    test = (
        {name: identification_indices(m, record, stop, n) for name, m in models.items()} if stop < n else {}
    )
    candidates = [name for name in ("paper_method", "refined_monotone", "refined") if name in models]
    shipped_name = min(candidates, key=lambda name: train[name].gpp)
    return IdentificationResult(
        x=ix,
        y=iy,
        paper_method=paper,
        models=models,
        shipped=models[shipped_name],
        shipped_name=shipped_name,
        fit_stop=stop,
        train=train,
        full=full,
        test=test,
    )


# --- step-experiment missions ---------------------------------------------------------------------


@dataclass(frozen=True)
class ExperimentStep:
    """One piecewise-constant command held for ``duration_s``, then a pause of ``pause_s``.

    ``pause: zero`` sends a zero tilt command during the pause (what the CEA data contain: the drone
    decelerates on its own drag, which the identification needs to see); ``pause: hover`` lets the
    drone's own hover mode (PCMD flag 0) brake it actively (recorded as a zero command).
    """

    pitch: float = 0.0
    roll: float = 0.0
    duration_s: float = 6.0
    pause_s: float = 6.0
    pause: Literal["zero", "hover"] = "zero"

    def __post_init__(self) -> None:
        for name in ("pitch", "roll"):
            v = getattr(self, name)
            if not -1.0 <= v <= 1.0:
                raise ValueError(f"{name}: got {v!r}, expected a command fraction within [-1, 1]")
        if self.pitch * self.pitch + self.roll * self.roll > 1.0 + 1e-12:
            raise ValueError(f"roll: pitch^2 + roll^2 = {self.pitch**2 + self.roll**2:.3f}, expected <= 1")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise ValueError(f"duration_s: got {self.duration_s!r}, expected a positive number")
        if not (math.isfinite(self.pause_s) and self.pause_s >= 0.0):
            raise ValueError(f"pause_s: got {self.pause_s!r}, expected >= 0")


@dataclass(frozen=True)
class RoomBox:
    """The free flying space (world frame, metres), for the pre-flight excursion check."""

    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float

    def __post_init__(self) -> None:
        if not self.x_min_m < self.x_max_m:
            raise ValueError(f"x_max_m: {self.x_max_m} is not above x_min_m {self.x_min_m}")
        if not self.y_min_m < self.y_max_m:
            raise ValueError(f"y_max_m: {self.y_max_m} is not above y_min_m {self.y_min_m}")


@dataclass(frozen=True)
class StepExperiment:
    """A step-experiment mission: hover, then the steps in order, then land (schema in the YAML)."""

    name: str
    steps: tuple[ExperimentStep, ...]
    altitude_m: float = 1.0
    settle_s: float = 5.0  # hover at altitude before the first step
    sample_period_s: float = 0.06  # command and log period of the experiment (the CEA data's)
    min_step_s: float = 4.0  # every non-zero step must last this long (steady-state window)
    room: RoomBox | None = None
    design_model: str = "paper_fig6"  # predicts the excursion for the room check
    kind: Literal["step_experiment"] = "step_experiment"

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("name: got '', expected a non-empty string")
        if not self.steps:
            raise ValueError("steps: got an empty list, expected at least one step")
        if not (math.isfinite(self.altitude_m) and 0.3 <= self.altitude_m <= 5.0):
            raise ValueError(f"altitude_m: got {self.altitude_m!r}, expected 0.3 ... 5 m")
        if not self.settle_s >= 0.0:
            raise ValueError(f"settle_s: got {self.settle_s!r}, expected >= 0")
        if not 0.005 <= self.sample_period_s <= 0.5:
            raise ValueError(f"sample_period_s: got {self.sample_period_s!r}, expected 0.005 ... 0.5 s")
        if not self.min_step_s > 0.0:
            raise ValueError(f"min_step_s: got {self.min_step_s!r}, expected a positive number")
        for i, step in enumerate(self.steps):
            if (step.pitch != 0.0 or step.roll != 0.0) and step.duration_s < self.min_step_s:
                raise ValueError(
                    f"steps[{i}].duration_s: {step.duration_s} s is shorter than min_step_s "
                    f"{self.min_step_s} s (no steady state to measure)"
                )
        for axis, attr in (("pitch", "pitch"), ("roll", "roll")):
            pure = {s.pitch if attr == "pitch" else s.roll for s in self.steps if _is_pure(s, attr)}
            if len(pure - {0.0}) < 2:
                raise ValueError(f"steps: fewer than 2 distinct pure {axis} steps, the {axis} map needs more")

    @property
    def duration_s(self) -> float:
        return self.settle_s + math.fsum(s.duration_s + s.pause_s for s in self.steps)

    def schedule(self) -> tuple[FloatArray, FloatArray, FloatArray, npt.NDArray[np.bool_]]:
        """The experiment on its sample grid: ``(t, pitch, roll, hover)`` from the first step's
        start (time 0 = end of the settle hover); each row holds until the next."""
        rows_p: list[float] = []
        rows_r: list[float] = []
        rows_h: list[bool] = []
        dt = self.sample_period_s
        for step in self.steps:
            k_on = round(step.duration_s / dt)
            k_off = round(step.pause_s / dt)
            rows_p += [step.pitch] * k_on + [0.0] * k_off
            rows_r += [step.roll] * k_on + [0.0] * k_off
            rows_h += [False] * k_on + [step.pause == "hover"] * k_off
        t: FloatArray = dt * np.arange(len(rows_p), dtype=float)
        hover: npt.NDArray[np.bool_] = np.array(rows_h, dtype=bool)
        return t, np.array(rows_p, dtype=float), np.array(rows_r, dtype=float), hover

    def command_at(self, t_since_start_s: float) -> tuple[float, float, bool]:
        """``(pitch, roll, hover)`` at a time after the settle hover (hover after the last step)."""
        t = t_since_start_s
        if t < 0.0:
            return 0.0, 0.0, True
        for step in self.steps:
            if t < step.duration_s:
                return step.pitch, step.roll, False
            t -= step.duration_s
            if t < step.pause_s:
                return 0.0, 0.0, step.pause == "hover"
            t -= step.pause_s
        return 0.0, 0.0, True

    def predicted_path(self, params: SimplifiedParams) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(t, x, y)`` the model predicts from the start point (hover pauses as zero commands)."""
        t, pitch, roll, _ = self.schedule()
        _, _, x, y = simulate_open_loop(params, t, pitch, roll)
        return t, x, y

    def check_room(self, params: SimplifiedParams, start_xy_m: tuple[float, float] = (0.0, 0.0)) -> None:
        """Raise ValueError when the predicted path leaves ``room`` (no room: no check)."""
        if self.room is None:
            return
        _, x, y = self.predicted_path(params)
        x = x + start_xy_m[0]
        y = y + start_xy_m[1]
        r = self.room
        if x.min() < r.x_min_m or x.max() > r.x_max_m or y.min() < r.y_min_m or y.max() > r.y_max_m:
            raise ValueError(
                f"room: the predicted path spans x [{x.min():.1f}, {x.max():.1f}] m, "
                f"y [{y.min():.1f}, {y.max():.1f}] m, outside the room "
                f"x [{r.x_min_m}, {r.x_max_m}], y [{r.y_min_m}, {r.y_max_m}]"
            )


def _is_pure(step: ExperimentStep, attr: str) -> bool:
    other = step.roll if attr == "pitch" else step.pitch
    return other == 0.0


def load_step_experiment(path: str | Path) -> StepExperiment:
    """Load a ``kind: step_experiment`` mission; errors are ``ConfigFileError`` with key paths."""
    return config_from_mapping(read_yaml(path), StepExperiment, file=str(path), versions=(1,))


# --- report helpers -------------------------------------------------------------------------------


def to_plain(value: Any) -> Any:
    """Dataclasses, tuples and numpy scalars as JSON-able plain data."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): to_plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
