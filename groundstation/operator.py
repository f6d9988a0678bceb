"""The operator's controls: the stop keys and signals of ``groundstation fly``, and the request
queue of the browser console (:class:`OperatorControl`, ``docs/console.md``).

* **Any key** (when stdin is a terminal): the first press lands at once, the second cuts the motors.
  :class:`KeyStop` puts the terminal in cbreak mode (no line buffering, no echo, Ctrl-C still a
  signal) for the flight and restores it on exit; :meth:`KeyStop.poll` reads what was typed without
  blocking (``select`` with a zero timeout) and is called by the runner's ``on_tick`` hook, i.e. at
  least once per control period. No thread is started.
* **Ctrl-C** (SIGINT): the same two steps, through :func:`operator_signals`.
* **SIGTERM / SIGHUP** (``kill``, the terminal closing): land, never more. The operator has lost
  their stop key (or asked the program to end), so the drone must not stay in the air.
* **Ctrl-Z** (SIGTSTP) is ignored while flying: a stopped ground station sends nothing, and the drone
  would hover on its own watchdog until the battery is low.

Console requests (:class:`OperatorRequest`: take off, land, hover, pause, resume, emergency, manual
with sticks) are submitted from the web thread into one bounded queue that the runner's tick drains
(``FlightRunner(control=...)``); nothing calls into the runner from another thread.

Every stop request goes through :meth:`groundstation.runner.OperatorInput.press`; the supervisor turns the
first into LAND and the second into EMERGENCY_STOP (``groundstation/safety.py``).
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import math
import os
import select
import signal
import sys
import termios
import threading
import tty
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType, TracebackType
from typing import IO, Any

from groundstation.control.controller import ControlOutput
from groundstation.control.fsm import FsmState
from groundstation.estimation import StateEstimate
from groundstation.mission import Mission
from groundstation.runner import OperatorInput

REPEAT_GUARD_S = 0.2
"""Bytes within this long of a counted press belong to it (an escape sequence, a bounce, a paste)."""

_TermAttrs = list[Any]


def describe_request(requests: int) -> str:
    """What the ``requests``-th operator request does, for the message shown to the operator."""
    # A request, not a claim: the runner says on the next lines what went out and whether the
    # link could deliver it (the link may be lost).
    return "landing requested" if requests <= 1 else "motor cut requested"


def _announce(out: IO[str] | None, source: str, requests: int) -> None:
    if out is not None:
        print(f"\noperator stop ({source}): {describe_request(requests)}", file=out, flush=True)


def request_land_only(operator: OperatorInput) -> bool:
    """Ask for a landing unless one was already asked; never escalates to a motor cut."""
    if operator.requests == 0:
        operator.press()
        return True
    return False


class KeyStop:
    """Any key lands, a second key cuts the motors. A context manager; inert when not a TTY.

    ``fd`` is the terminal to read (stdin by default). :attr:`active` says whether keys are being
    watched (False when ``fd`` is not a terminal, e.g. a pipe or a test runner's stdin).
    """

    def __init__(
        self,
        operator: OperatorInput,
        fd: int | None = None,
        *,
        out: IO[str] | None = None,
        repeat_guard_s: float = REPEAT_GUARD_S,
    ) -> None:
        if not repeat_guard_s >= 0.0:
            raise ValueError(f"repeat_guard_s: must be >= 0, got {repeat_guard_s!r}")
        self.operator = operator
        self.fd = fd
        self.out = out
        self.repeat_guard_s = repeat_guard_s
        self.active = False
        self.presses = 0
        self.hung_up = False
        self._saved: _TermAttrs | None = None
        self._last_press: float | None = None

    def _resolve_fd(self) -> int | None:
        if self.fd is not None:
            return self.fd
        try:
            return sys.stdin.fileno()
        except (OSError, ValueError):  # io.UnsupportedOperation (pytest's stdin), closed stdin
            return None

    def __enter__(self) -> KeyStop:
        fd = self._resolve_fd()
        if fd is None or not os.isatty(fd):
            return self
        try:
            self._saved = termios.tcgetattr(fd)
            tty.setcbreak(fd, termios.TCSANOW)
        except termios.error:
            self._saved = None
            return self
        self.fd = fd
        self.active = True
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.restore()

    def restore(self) -> None:
        """Give the terminal back as it was (idempotent; a vanished terminal is not an error)."""
        saved, self._saved = self._saved, None
        self.active = False
        if saved is not None and self.fd is not None:
            # A terminal that is gone (hang-up) has nothing left to restore.
            with contextlib.suppress(termios.error, OSError):
                termios.tcsetattr(self.fd, termios.TCSADRAIN, saved)

    def poll(self, now: float) -> int:
        """Read pending key presses without blocking; returns how many requests were made now."""
        if not self.active or self.fd is None:
            return 0
        got_bytes = False
        while True:
            try:
                ready, _, _ = select.select([self.fd], [], [], 0.0)
            except (OSError, ValueError):
                return self._hang_up()
            if not ready:
                break
            try:
                chunk = os.read(self.fd, 1024)
            except BlockingIOError:
                break
            except OSError:  # EIO: the terminal was closed under us
                return self._hang_up()
            if not chunk:
                return self._hang_up()
            got_bytes = True
        if not got_bytes:
            return 0
        if self._last_press is not None and now - self._last_press < self.repeat_guard_s:
            return 0
        self._last_press = now
        self.presses += 1
        self.operator.press()
        _announce(self.out, "key", self.operator.requests)
        return 1

    def _hang_up(self) -> int:
        # The stop key is gone: land (once), and stop watching a dead terminal.
        self.hung_up = True
        self.restore()
        if request_land_only(self.operator):
            _announce(self.out, "terminal closed", self.operator.requests)
            return 1
        return 0


@contextmanager
def operator_signals(operator: OperatorInput, out: IO[str] | None = None) -> Iterator[None]:
    """Ctrl-C lands, a second Ctrl-C cuts the motors; SIGTERM/SIGHUP land; Ctrl-Z is ignored.

    Signals can only be handled in the main thread; elsewhere this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_sigint(signum: int, frame: FrameType | None) -> None:
        operator.press()
        _announce(out, "Ctrl-C", operator.requests)

    def on_land_signal(signum: int, frame: FrameType | None) -> None:
        if request_land_only(operator):
            _announce(out, signal.Signals(signum).name, operator.requests)

    def on_tstp(signum: int, frame: FrameType | None) -> None:
        if out is not None:
            print("\nCtrl-Z ignored while flying (press a key or Ctrl-C to stop)", file=out, flush=True)

    handlers: dict[signal.Signals, Any] = {
        signal.SIGINT: on_sigint,
        signal.SIGTERM: on_land_signal,
        signal.SIGHUP: on_land_signal,
        signal.SIGTSTP: on_tstp,
    }
    previous = {sig: signal.signal(sig, handler) for sig, handler in handlers.items()}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


# --- operator requests from the console (or any other thread) ----------------------------------

ACTIONS: tuple[str, ...] = ("takeoff", "land", "hover", "pause", "resume", "emergency", "manual")
"""What an operator may ask for (``POST /api/command {"action": ...}``)."""

AXES: tuple[str, ...] = ("pitch", "roll", "gaz", "yaw")
"""Teleop axes of a ``manual`` request: AT*PCMD fractions in the SDK's senses (pitch < 0 = nose down =
forward, roll > 0 = right, gaz > 0 = up, yaw > 0 = clockwise), each in [-1, 1] of the drone limit the
mission configured (``control:euler_angle_max``, ``control_vz_max``, ``control_yaw``)."""

DEADMAN_S = 0.25
"""Manual control with no fresh teleop request for this long hovers (PCMD flag 0)."""

QUEUE_MAXLEN = 1024


class CommandError(ValueError):
    """A request that is not one of ours (HTTP 400): nothing was changed."""


@dataclasses.dataclass(frozen=True)
class OperatorRequest:
    """One timestamped operator request. ``time_s`` is the submitter's monotonic clock (for the log);
    the tick judges freshness by when it drained the request, on the runner's own clock."""

    action: str
    time_s: float
    client: str = "api"
    pitch: float = 0.0
    roll: float = 0.0
    gaz: float = 0.0
    yaw: float = 0.0
    source: str = "console"

    def __post_init__(self) -> None:
        if self.action not in ACTIONS:
            raise CommandError(f"action: got {self.action!r}, expected one of {', '.join(ACTIONS)}")
        for axis in AXES:
            value = getattr(self, axis)
            if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
                raise CommandError(f"{axis}: got {value!r}, expected a number in [-1, 1]")
            if not -1.0 <= value <= 1.0:
                raise CommandError(f"{axis}: got {value!r}, expected a number in [-1, 1]")

    @property
    def sticks(self) -> tuple[float, float, float, float]:
        return (float(self.pitch), float(self.roll), float(self.gaz), float(self.yaw))


_COMMAND_KEYS = frozenset((*AXES, "action", "client", "token"))


def parse_command(payload: object, *, client: str, time_s: float) -> OperatorRequest:
    """A request from a decoded JSON body; :class:`CommandError` names what is wrong."""
    if not isinstance(payload, dict):
        raise CommandError(f"body: got {type(payload).__name__}, expected a JSON object")
    unknown = sorted(set(payload) - _COMMAND_KEYS)
    if unknown:
        raise CommandError(f"{unknown[0]}: unknown key, expected only {', '.join(sorted(_COMMAND_KEYS))}")
    action = payload.get("action")
    if not isinstance(action, str):
        raise CommandError(f"action: got {action!r}, expected one of {', '.join(ACTIONS)}")
    axes = {axis: payload[axis] for axis in AXES if axis in payload}
    if axes and action != "manual":
        raise CommandError(f"{next(iter(axes))}: teleop axes only go with action 'manual'")
    return OperatorRequest(action=action, time_s=time_s, client=client, **axes)


def refusal(action: str, phase: str, mode: str, waiting_for_takeoff: bool) -> str | None:
    """Why ``action`` cannot be done in ``phase`` / ``mode`` (None: it can). One rule table for the
    console's up-front check (HTTP 409) and the tick's own check when it drains the request."""
    if action == "emergency":
        if phase in ("connect", "preflight", "done"):
            return f"nothing to cut: the motors are not running (phase {phase}); Land stops before take-off"
        return None
    if action == "land":
        return f"already {phase}" if phase in ("landing", "done") else None
    if action == "takeoff":
        if phase not in ("connect", "preflight") or not waiting_for_takeoff:
            return f"take-off is not waiting for the operator (phase {phase})"
        return None
    if phase != "mission":
        return f"{action} needs the drone airborne in the mission phase (phase {phase})"
    if action == "resume" and mode == "mission":
        return "the mission is not paused"
    return None


class OperatorControl:
    """The operator's requests as one queue the tick drains, and the tick-side state they build.

    :meth:`submit` is the only method for other threads (the console's web thread): it appends to a
    bounded, locked deque. Everything else runs in the tick: :meth:`drain` empties the queue and
    :meth:`apply` turns one request into a mode change (mission / paused / manual), a take-off
    permission or a stop. The supervisor keeps the last word: the runner flies the operator's sticks
    only while its decision is CONTINUE.
    """

    def __init__(self, *, wait_for_takeoff: bool = False, deadman_s: float = DEADMAN_S) -> None:
        if not deadman_s > 0.0:
            raise ValueError(f"deadman_s: must be > 0, got {deadman_s!r}")
        self.deadman_s = deadman_s
        self.wait_for_takeoff = wait_for_takeoff
        self.takeoff_requested = False
        self.mode = "mission"  # "mission" | "paused" | "manual"
        self.land_requested = False
        self.cut_requested = False
        self.sticks = (0.0, 0.0, 0.0, 0.0)
        self.last_teleop_s: float | None = None
        self.holder: str | None = None
        self.dropped = 0
        self._queue: collections.deque[OperatorRequest] = collections.deque()
        self._lock = threading.Lock()

    # --- any thread -----------------------------------------------------------------------------

    def submit(self, request: OperatorRequest) -> None:
        with self._lock:
            if len(self._queue) >= QUEUE_MAXLEN:
                self._queue.popleft()
                self.dropped += 1
            self._queue.append(request)

    # --- the tick -------------------------------------------------------------------------------

    def drain(self) -> list[OperatorRequest]:
        with self._lock:
            requests = list(self._queue)
            self._queue.clear()
        return requests

    @property
    def overrides_mission(self) -> bool:
        return self.mode != "mission"

    def holds_on_ground(self) -> bool:
        """Whether the runner must wait in PREFLIGHT for the operator's take-off."""
        return self.wait_for_takeoff and not self.takeoff_requested

    def apply(self, request: OperatorRequest, now: float, phase: str) -> tuple[bool, str]:
        """Apply one request in ``phase`` (a :class:`~groundstation.runner.Phase` value).

        Returns (accepted, what happened); a refused request changes nothing.
        """
        action = request.action
        why_not = refusal(action, phase, self.mode, self.holds_on_ground())
        if why_not is not None:
            return False, why_not
        if action == "emergency":
            self.cut_requested = True
            return True, "cut the motors"
        if action == "land":
            self.land_requested = True
            return True, "land now" if phase in ("takeoff", "mission") else "stop before take-off"
        if action == "takeoff":
            self.takeoff_requested = True
            return True, "take off once the take-off gate passes"
        if action in ("pause", "hover"):
            if action == "hover" and self.mode == "manual":
                self._teleop(now, (0.0, 0.0, 0.0, 0.0))
                return True, "manual: sticks centred, hover"
            self.mode = "paused"
            self.holder = request.client
            return True, "mission paused, hover"
        if action == "resume":
            self.mode = "mission"
            self.sticks = (0.0, 0.0, 0.0, 0.0)
            self.last_teleop_s = None
            return True, "mission resumed"
        # manual
        entering = self.mode != "manual"
        self.mode = "manual"
        self.holder = request.client
        self._teleop(now, request.sticks)
        return True, "manual control taken, mission paused" if entering else "teleop"

    def _teleop(self, now: float, sticks: tuple[float, float, float, float]) -> None:
        self.sticks = sticks
        self.last_teleop_s = now

    def deadman(self, now: float) -> bool:
        """Manual control whose last teleop request is older than :attr:`deadman_s`."""
        return self.mode == "manual" and (
            self.last_teleop_s is None or now - self.last_teleop_s > self.deadman_s
        )

    def command(
        self,
        now: float,
        altitude_m: float,
        mission: Mission,
        estimate: StateEstimate | None = None,
        yaw_rad: float = 0.0,
    ) -> tuple[float, float, float, float] | None:
        """The sticks to fly now (SDK senses), or None for hover (paused, dead-man, sticks centred).

        Clamped to the mission's drone limits: each axis to [-1, 1] (the fraction of the configured
        ``control:euler_angle_max`` / ``control_vz_max`` / ``control_yaw``); no climb at or above
        ``altitude_max_m``; and a workspace limit (crazyswarm's teleop limits): when the drone's
        braking point is outside the geofence, sticks that push further out give hover instead, so
        the drone brakes before the supervisor's breach margin. Sticks pointing back in still fly.
        """
        if self.mode != "manual" or self.deadman(now):
            return None
        pitch, roll, gaz, yaw = (max(-1.0, min(1.0, v)) for v in self.sticks)
        if altitude_m >= mission.drone.altitude_max_m or altitude_m >= mission.geofence.z_max_m:
            gaz = min(gaz, 0.0)
        if pitch == roll == gaz == yaw == 0.0:
            return None
        if estimate is not None and _pushes_out(pitch, roll, estimate, yaw_rad, mission):
            return None
        return (pitch, roll, gaz, yaw)

    def status(self, now: float) -> dict[str, Any]:
        """Compact JSON-able state for the console (published on ``/operator``)."""
        return {
            "mode": self.mode,
            "holder": self.holder,
            "sticks": list(self.sticks),
            "deadman": self.deadman(now),
            "waiting_for_takeoff": self.holds_on_ground(),
            "land_requested": self.land_requested,
            "cut_requested": self.cut_requested,
            "dropped": self.dropped,
        }


BRAKE_FRACTION = 0.15
"""Braking deceleration assumed for the workspace limit, as a fraction of g * tan(euler_angle_max).
The drone's own hover (PCMD flag 0) brakes gently: the emulated line_short drone slowed from
0.94 to 0.26 m/s in 1.8 s (0.38 m/s^2, 0.18 g tan 12 deg); 0.15 keeps a margin below that."""


def _pushes_out(pitch: float, roll: float, est: StateEstimate, yaw_rad: float, mission: Mission) -> bool:
    """Whether the braking point is outside the fence and the sticks accelerate further out."""
    brake = BRAKE_FRACTION * 9.81 * math.tan(mission.drone.euler_angle_max_rad)
    reach = math.hypot(est.vx_mps, est.vy_mps) / (2.0 * brake)  # v^2 / (2 a), per unit of velocity
    px, py = est.x_m + est.vx_mps * reach, est.y_m + est.vy_mps * reach
    # Body acceleration (x forward, y left) from the SDK-sense sticks, turned into the world.
    ax_b, ay_b = -pitch, -roll
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    ax, ay = c * ax_b - s * ay_b, s * ax_b + c * ay_b
    fence = mission.geofence
    return (
        (px > fence.x_max_m and ax > 0.0)
        or (px < fence.x_min_m and ax < 0.0)
        or (py > fence.y_max_m and ay > 0.0)
        or (py < fence.y_min_m and ay < 0.0)
    )


class ManualController:
    """The MISSION phase of a manual flight (``groundstation console``): hover until the operator flies.

    It is never done, so the flight lasts until the operator lands (or a failsafe does).
    """

    @property
    def done(self) -> bool:
        return False

    def reset(self, now: float) -> None:
        return None

    def step(self, now: float, estimate: StateEstimate, yaw_rad: float = 0.0) -> ControlOutput:
        return ControlOutput(
            pitch=0.0,
            roll=0.0,
            fsm_state=FsmState.HOVER,
            dx_ref=0.0,
            dy_ref=0.0,
            vx_ref=0.0,
            vy_ref=0.0,
            target_index=0,
            done=False,
            hover=True,
        )



def key_poller(operator: OperatorInput) -> tuple[KeyStop, Any]:
    """The terminal's stop keys and the runner's ``on_tick`` hook that polls them."""
    keys = KeyStop(operator, out=sys.stderr)

    def poll_keys(runner: Any, now: float) -> None:
        keys.poll(now)

    return keys, poll_keys


def run_with_stop_keys(
    runner: Any, operator: OperatorInput, keys: KeyStop | None, progress: IO[str] | None, *, hint: bool = True
) -> dict[str, Any]:
    """Run ``runner`` (a :class:`~groundstation.runner.FlightRunner`) with Ctrl-C / SIGTERM and, when
    ``keys`` is given, the terminal's stop keys feeding ``operator``: how ``fly`` and ``console`` fly."""
    with operator_signals(operator, sys.stderr):
        if keys is None:
            report: dict[str, Any] = runner.run()
            return report
        with keys:
            if hint and keys.active and progress is not None:
                print("press any key to land, a second key to cut the motors", file=progress)
            report = runner.run()
        return report
