"""Crash-only top of the flight runner: an unexpected exception in a tick never ends a flight silently.

When a stage of the tick raises (the estimator, the supervisor, the controller, the link, a log
sink, the backend), :func:`recover` takes over from the runner's loop (``docs/safety.md``, "A
defect in the ground station"):

1. the failure is recorded with its traceback: an ``/events`` record in the flight log (if the log
   sink is not the part that failed), the report's ``crash`` entry and a ``CRASH`` failsafe entry;
2. the link is driven to the safest action the drone's state allows: nothing if no take-off was
   ever sent, else hover (PCMD flag 0) with REF land, repeated until navdata shows landed (or the
   emergency bit), the landing timeout passes, or the link itself cannot send any more;
3. the operator's second press still cuts the motors;
4. the runner then writes its report as usual, and ``fly`` exits 1 (a failsafe ended the flight).

Only the runner's own plain objects are used here (the link, the backend, the clock): the stage
that failed is not called again.
"""

from __future__ import annotations

import logging
import traceback
from typing import TYPE_CHECKING, Any

from ardrone_proto.at import Pcmd
from ardrone_proto.constants import ArdroneState, CtrlState

if TYPE_CHECKING:
    from groundstation.runner import FlightRunner

logger = logging.getLogger(__name__)

# A traceback in the report and the log is for a developer: keep it, but bounded.
_MAX_TRACEBACK_CHARS = 8000
# Consecutive failures of the recovery loop itself (a link or backend that keeps raising) after
# which nothing more can be sent: the drone is left to its own watchdog (hover, then land).
_MAX_RECOVERY_FAILURES = 3


class SinkFailure(RuntimeError):
    """A log sink raised: named so the report can say that the sink, not the flight, failed."""


class GuardedSink:
    """The runner's view of its log sink: a failure is re-raised as :class:`SinkFailure`."""

    def __init__(self, sink: Any) -> None:
        self.sink = sink

    def log(self, channel: str, now: float, payload: Any) -> None:
        try:
            self.sink.log(channel, now, payload)
        except Exception as exc:
            raise SinkFailure(f"log sink {type(self.sink).__name__} failed: {exc!r}"[:300]) from exc


def describe(exc: BaseException) -> tuple[str, str]:
    """``("TypeName: message", traceback text)``, both bounded."""
    error = f"{type(exc).__name__}: {exc}"[:500]
    text = "".join(traceback.format_exception(exc))
    if len(text) > _MAX_TRACEBACK_CHARS:
        text = "...\n" + text[-_MAX_TRACEBACK_CHARS:]
    return error, text


def recover(runner: FlightRunner, now: float, exc: Exception, stage: str) -> None:
    """Record ``exc`` (raised in ``stage``) and fly the safest way out; returns when it is over."""
    from groundstation.runner import Phase

    if isinstance(exc, SinkFailure):
        stage = "log sink"
        runner.log = None  # the broken sink is not called again
    error, text = describe(exc)
    logger.error("flight runner: %s failed: %s\n%s", stage, error, text)
    runner.crash = {"time_s": round(now, 4), "stage": stage, "error": error, "traceback": text}
    runner.record_failsafe(now, "CRASH", [f"{stage}: {error}"])
    _safe_event(runner, now, "crash", stage, f"{error}\n{text}")

    link = runner.link
    takeoff_sent = runner.phase in (Phase.TAKEOFF, Phase.MISSION, Phase.LANDING)
    if link is None or not takeoff_sent:
        runner.phase = Phase.DONE
        _safe_event(runner, now, "crash", "done", "no take-off was sent: nothing to land")
        return
    try:
        link.set_pcmd(Pcmd.hover())
        link.land()
    except Exception as second:  # the link itself is broken: nothing more can be sent
        runner.phase = Phase.DONE
        _safe_event(runner, now, "crash", "unrecoverable", f"cannot command a landing: {describe(second)[0]}")
        return
    _safe_event(runner, now, "crash", "landing", "hover (PCMD flag 0) and REF land sent every AT tick")
    _landing_loop(runner, now)


def _landing_loop(runner: FlightRunner, start: float) -> None:
    from groundstation.runner import Phase

    link, backend = runner.link, runner.backend
    assert link is not None
    clock = backend.clock
    timeout = runner.options.landing_timeout_s
    requests_at_crash = runner.operator.requests
    failures = 0
    now = start
    while True:
        try:
            received = backend.wait(min(link.get_timer(), now + runner.profile.control_period_s))
            now = clock.now()
            for data, source in received.navdata:
                link.receive_navdata(data, source, now)
            if now >= link.get_timer():
                link.handle_timer(now)
            if runner.on_tick is not None:
                runner.on_tick(runner, now)
            # A press after the crash is a request to stop harder: cut the motors.
            if runner.operator.requests > max(requests_at_crash, 1) and not runner.emergency_sent:
                link.emergency_stop()
                runner.emergency_sent = True
                reason = "operator: motor cut during the crash landing"
                runner.record_failsafe(now, "EMERGENCY_STOP", [reason])
                _safe_event(runner, now, "crash", "EMERGENCY_STOP", "operator press: REF emergency sent")
            for channel, data in link.datagrams_to_send(now):
                backend.send(channel, data, now)
                if channel == "at":
                    runner.stats.at_datagrams += 1
            failures = 0
        except Exception as exc:
            failures += 1
            _safe_event(runner, now, "crash", "recovery_error", describe(exc)[0])
            if failures >= _MAX_RECOVERY_FAILURES:
                why = "the link cannot send: the drone is on its own watchdog"
                _safe_event(runner, now, "crash", "unrecoverable", why)
                break
            continue
        navdata = link.navdata
        fresh = link.last_navdata_time is not None and link.last_navdata_time > start
        if navdata is not None and fresh and _landed(navdata):
            _safe_event(runner, now, "crash", "landed", "navdata shows landed after the crash")
            break
        if now - start > timeout:
            _safe_event(runner, now, "crash", "timeout", "navdata did not confirm the landing")
            break
    runner.phase = Phase.DONE


def _landed(navdata: Any) -> bool:
    if navdata.has(ArdroneState.EMERGENCY) and not navdata.has(ArdroneState.FLY):
        return True
    demo = navdata.demo
    return not navdata.has(ArdroneState.FLY) and (demo is None or demo.flight_state == CtrlState.LANDED)


def _safe_event(runner: FlightRunner, now: float, source: str, kind: str, detail: str) -> None:
    """An event that reaches the report even when the log sink is the part that failed."""
    try:
        runner.event(now, source, kind, detail)
    except Exception:
        runner.log = None
        runner.events.append({"time_s": round(now, 4), "source": source, "kind": kind, "detail": detail})


def minimal_report(runner: FlightRunner, now: float, exc: Exception) -> dict[str, Any]:
    """The report when building the full one raised: what is known for sure, and why."""
    error, text = describe(exc)
    logger.error("flight runner: the report failed: %s\n%s", error, text)
    runner.record_failsafe(now, "CRASH", [f"report: {error}"])
    return {
        "mission": runner.mission.name,
        "backend": runner.backend.name,
        "completed": False,
        "failsafe": runner.failsafe,
        "failsafe_actions": runner.failsafe_actions,
        "crash": runner.crash
        or {"time_s": round(now, 4), "stage": "report", "error": error, "traceback": text},
        "duration_s": now,
        "events": runner.events,
    }
