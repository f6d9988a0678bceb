"""Pacing of the emulator's real-time loop, and real-time scheduling of its serving thread.

The loop's deadlines are absolute (the emulator's ``get_timer()`` is ``epoch + k * 5 ms``), so a
late wake-up delays one packet and never the ones after it. What remains is waking on time:

* epoll takes whole milliseconds and rounds a timeout up, so the selector waits only the whole
  milliseconds that end at least ``spin_s`` before the deadline (input still wakes it at once);
* then ``time.sleep`` (``clock_nanosleep``, microseconds) sleeps to ``spin_s`` before the deadline;
* then an optional spin on the clock, bounded by time (``spin_s`` at most). The default is no spin
  under any policy: under SCHED_OTHER the spinning process used up its fair share and was woken
  later; under SCHED_FIFO (timer slack 0, the woken thread preempts normal processes) the plain
  sleep measured 0.08 / 0.09 ms p99 loaded at send / receive against 0.07 / 0.07 with a 0.5 ms
  spin, which is not worth 10 % of a core spent busy in a real-time thread.

On a loaded machine none of that helps when the kernel does not run the process: under the
default policy a woken process may wait a whole scheduler slice (4-10 ms periods measured with a
lockstep benchmark beside it). :func:`enable_realtime` asks for ``SCHED_FIFO`` at a modest
priority for the calling thread (threads and processes it starts later get the default policy:
``SCHED_RESET_ON_FORK``). Safety: a real-time thread that stopped sleeping would starve the
machine's normal processes (the kernel's RT throttling leaves them 5 %), so the kernel's
``RLIMIT_RTTIME`` watchdog is armed first: a real-time thread of this process that runs
:data:`WATCHDOG_S` of CPU without one blocking call gets SIGXCPU, and every thread of the process
goes back to the default policy (logged as an error); after :data:`WATCHDOG_HARD_S` the kernel
kills it. When refused (no root, no ``CAP_SYS_NICE``, a container without an RT budget) it logs
one line and the loop runs as before.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import logging
import math
import os
from collections.abc import Callable
from dataclasses import dataclass

Clock = Callable[[], float]
Sleep = Callable[[float], None]

SPIN_S = 0.0005  # a spin that absorbs sleep latency, when asked for (EmulatorServer(spin_s=...))
REALTIME_SPIN_S = 0.0  # the default spin under a real-time policy: none needed (module docstring)
DEFAULT_PRIORITY = 10  # SCHED_FIFO 1..99: above normal processes, below the kernel's own RT threads
WATCHDOG_S = 0.1  # RLIMIT_RTTIME soft: CPU without one blocking call before demotion (20 periods)
WATCHDOG_HARD_S = 5.0  # RLIMIT_RTTIME hard: SIGKILL (the demotion could not run)
_MCL_CURRENT, _MCL_FUTURE = 1, 2  # <sys/mman.h>

logger = logging.getLogger(__name__)


def select_timeout(wait_s: float, spin_s: float) -> float:
    """The selector's timeout for a wait of ``wait_s`` that must end with ``spin_s`` of spinning:
    the whole milliseconds that do not reach into the spin (epoll would round any fraction up)."""
    usable = wait_s - spin_s
    if usable <= 0.0:
        return 0.0
    return math.floor(usable * 1000.0 + 1e-6) / 1000.0  # + 1 ns: 5 ms minus float noise is 5 ms


def finish_wait(deadline: float, clock: Clock, sleep: Sleep, spin_s: float = SPIN_S) -> float:
    """Sleep until ``spin_s`` before ``deadline``, then spin to it; returns the clock at the end.

    The spin is bounded by time, not by iterations: the clock must advance (any real one does).
    """
    now = clock()
    rest = deadline - spin_s - now
    if rest > 0.0:
        sleep(rest)
        now = clock()
    while now < deadline:
        now = clock()
    return now


def _base_policy(policy: int) -> int:
    """The policy without the SCHED_RESET_ON_FORK flag (sched_getscheduler reports it or'ed in)."""
    return policy & ~getattr(os, "SCHED_RESET_ON_FORK", 0)


def running_realtime() -> bool:
    """Whether the calling thread runs under a real-time policy (SCHED_FIFO or SCHED_RR)."""
    get = getattr(os, "sched_getscheduler", None)
    if get is None:
        return False
    try:
        policy = _base_policy(get(0))
    except OSError:
        return False
    return policy in {getattr(os, "SCHED_FIFO", -1), getattr(os, "SCHED_RR", -1)}


def default_spin_s() -> float:
    """The spin for this thread: :data:`REALTIME_SPIN_S` under a real-time policy, else none."""
    return REALTIME_SPIN_S if running_realtime() else 0.0


# --- the watchdog: a real-time thread that stops sleeping is demoted, never left to starve the machine


_watchdog: dict[str, object] = {}  # what install_watchdog replaced (restored by remove_watchdog)
_trips = [0]  # how many times the watchdog demoted the process's threads


def watchdog_trips() -> int:
    """How many times the watchdog has demoted this process's real-time threads."""
    return _trips[0]


def demote_all_threads() -> int:
    """Every thread of this process back to the default policy; returns how many were changed."""
    other = getattr(os, "SCHED_OTHER", 0)
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:  # no procfs: at least the calling thread
        tids = [0]
    changed = 0
    for tid in tids:
        with contextlib.suppress(OSError):
            if _base_policy(os.sched_getscheduler(tid)) != other:
                os.sched_setscheduler(tid, other, os.sched_param(0))
                changed += 1
    return changed


def _on_sigxcpu(signum: int, frame: object) -> None:
    """SIGXCPU from RLIMIT_RTTIME: a real-time thread ran ``WATCHDOG_S`` without blocking once."""
    del signum, frame
    _trips[0] += 1
    changed = demote_all_threads()
    logger.error(
        "a real-time thread ran %.0f ms without sleeping: %d thread(s) back to the default policy",
        float(_watchdog.get("soft_s", WATCHDOG_S)) * 1000.0,  # type: ignore[arg-type]
        changed,
    )


def _can_raise_limits() -> bool:
    """Whether this process holds CAP_SYS_RESOURCE (it may raise a hard rlimit again)."""
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("CapEff:"):
                    return bool(int(line.split()[1], 16) >> 24 & 1)  # CAP_SYS_RESOURCE = 24
    except (OSError, ValueError, IndexError):
        pass
    return False


def install_watchdog(soft_s: float | None = None, hard_s: float | None = None) -> str:
    """Arm the kernel's RLIMIT_RTTIME: a real-time thread of this process that runs ``soft_s`` of
    CPU without one blocking call gets SIGXCPU, whose handler demotes every thread to the default
    policy (the kernel repeats the signal every second while it goes on); ``hard_s`` without
    blocking is SIGKILL (a thread stuck in C code, where no Python handler runs), set only with
    CAP_SYS_RESOURCE (without it a lowered hard limit cannot be raised back; the kernel's RT
    throttling, 5 % of each second for normal processes, is then the last resort).
    Returns an empty string, or why it cannot be armed (then do not go real-time).
    A healthy serving loop blocks every period (the selector, the sleep, or a wait for the GIL),
    so it never comes near ``soft_s``."""
    soft_s = WATCHDOG_S if soft_s is None else soft_s  # read at call time: a test may shorten them
    hard_s = WATCHDOG_HARD_S if hard_s is None else hard_s
    if not 0.0 < soft_s <= hard_s:
        raise ValueError(f"watchdog: expected 0 < soft_s <= hard_s, got {soft_s}, {hard_s}")
    import signal
    import threading

    try:
        import resource
    except ImportError:
        return "no resource module (not POSIX)"
    limit = getattr(resource, "RLIMIT_RTTIME", None)
    xcpu = getattr(signal, "SIGXCPU", None)
    if limit is None or xcpu is None:
        return "no RLIMIT_RTTIME on this platform"
    if threading.current_thread() is not threading.main_thread():
        return "its SIGXCPU handler can only be installed from the main thread"
    try:
        previous_limit = resource.getrlimit(limit)
        hard_us = previous_limit[1]
        if _can_raise_limits():  # else a lowered hard limit could never be put back (restore)
            hard_us = (
                round(hard_s * 1e6)
                if hard_us == resource.RLIM_INFINITY
                else min(hard_us, round(hard_s * 1e6))
            )
        soft_us = (
            round(soft_s * 1e6) if hard_us == resource.RLIM_INFINITY else min(round(soft_s * 1e6), hard_us)
        )
        previous_handler = signal.signal(xcpu, _on_sigxcpu)
        try:
            resource.setrlimit(limit, (soft_us, hard_us))
        except (OSError, ValueError):
            signal.signal(xcpu, previous_handler)
            raise
    except (OSError, ValueError) as exc:
        return f"RLIMIT_RTTIME: {exc}"
    if not _watchdog:  # nested arming keeps the first saved state
        _watchdog.update(limit=previous_limit, handler=previous_handler)
    _watchdog["soft_s"] = soft_us / 1e6
    return ""


def remove_watchdog() -> None:
    """Undo :func:`install_watchdog` (the previous limit and SIGXCPU handler)."""
    if not _watchdog:
        return
    import resource
    import signal

    with contextlib.suppress(OSError, ValueError):  # a lowered hard limit may not rise again
        resource.setrlimit(resource.RLIMIT_RTTIME, _watchdog["limit"])  # type: ignore[arg-type]
    with contextlib.suppress(OSError, ValueError, TypeError):  # not the main thread
        signal.signal(signal.SIGXCPU, _watchdog["handler"])  # type: ignore[arg-type]
    _watchdog.clear()


# --- real-time scheduling of the serving thread


@dataclass(frozen=True)
class RealtimeStatus:
    """What :func:`enable_realtime` obtained, and what :func:`restore_realtime` puts back."""

    fifo: bool
    priority: int
    locked: bool
    refused: str = ""  # why something was refused (empty when all was granted)
    watchdog: bool = False  # RLIMIT_RTTIME armed (always, when fifo)
    previous: tuple[int, int] | None = None  # the thread's (policy, priority) before


def _mlockall() -> str:
    """Lock the process's pages in memory; an empty string, or the reason it was refused.

    Future pages too only when RLIMIT_MEMLOCK is unlimited: under a finite limit, MCL_FUTURE would
    turn a later allocation past the limit into a MemoryError instead of a page fault.
    """
    flags = _MCL_CURRENT
    try:
        import resource

        if resource.getrlimit(resource.RLIMIT_MEMLOCK)[0] == resource.RLIM_INFINITY:
            flags |= _MCL_FUTURE
    except (ImportError, OSError, AttributeError):
        pass
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(flags) == 0:
            return ""
        return os.strerror(ctypes.get_errno() or errno.EPERM)
    except (OSError, AttributeError) as exc:  # no libc symbol (not Linux)
        return str(exc)


def _current_policy() -> tuple[int, int] | None:
    try:
        return _base_policy(os.sched_getscheduler(0)), os.sched_getparam(0).sched_priority
    except (OSError, AttributeError):
        return None


def enable_realtime(
    priority: int = DEFAULT_PRIORITY,
    *,
    lock_memory: bool = True,
    reset_on_fork: bool = True,
    watchdog: bool = True,
    refusal_level: int = logging.WARNING,
    setscheduler: Callable[[int, int, os.sched_param], None] | None = None,
    mlockall: Callable[[], str] | None = None,
) -> RealtimeStatus:
    """Run the calling thread under ``SCHED_FIFO`` at ``priority`` (and lock memory), if allowed.

    ``reset_on_fork``: threads and processes this thread starts afterwards get the default policy
    (the camera worker, a Foxglove thread); off when the thread must hand the policy to serving
    threads it starts (several drones). ``watchdog``: arm :func:`install_watchdog` right after the
    switch, and go back to the previous policy where it cannot be armed (not the main thread).
    Never raises for a refusal: logs one line at
    ``refusal_level`` naming what was refused and carries on with the default policy (the loop is
    then as precise as the machine's load allows). ``setscheduler`` / ``mlockall`` are seams for
    tests (defaults: the real calls; a fake ``setscheduler`` also skips the watchdog).
    """
    if not 1 <= priority <= 99:
        raise ValueError(f"priority: expected 1..99, got {priority}")
    refused: list[str] = []
    fifo = armed = False
    previous = _current_policy()
    policy = getattr(os, "SCHED_FIFO", None)
    set_sched = setscheduler if setscheduler is not None else getattr(os, "sched_setscheduler", None)
    if policy is None or set_sched is None:
        refused.append("SCHED_FIFO: not available on this platform")
    else:
        if reset_on_fork:
            policy |= getattr(os, "SCHED_RESET_ON_FORK", 0)
        try:
            set_sched(0, policy, os.sched_param(priority))
            fifo = True
        except OSError as exc:  # refused: no limit or handler was touched
            refused.append(f"SCHED_FIFO priority {priority}: {exc.strerror or exc}")
        # Armed right after the switch (microseconds of Python between them); undone if it cannot be.
        why = install_watchdog() if fifo and watchdog and setscheduler is None else ""
        if why:
            fifo = False
            refused.append(f"SCHED_FIFO: no watchdog ({why})")
            back, prio = previous if previous is not None else (getattr(os, "SCHED_OTHER", 0), 0)
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, back, os.sched_param(prio))
        armed = fifo and watchdog and setscheduler is None
    locked = False
    if lock_memory:
        reason = (mlockall if mlockall is not None else _mlockall)()
        if reason:
            refused.append(f"mlockall: {reason}")
        else:
            locked = True
    status = RealtimeStatus(
        fifo=fifo,
        priority=priority if fifo else 0,
        locked=locked,
        refused="; ".join(refused),
        watchdog=armed,
        previous=previous,
    )
    if refused:
        logger.log(
            refusal_level,
            "real-time scheduling refused (%s); running with the default policy",
            status.refused,
        )
    else:
        logger.info("real-time: SCHED_FIFO priority %d%s", priority, ", memory locked" if locked else "")
    return status


def restore_realtime(status: RealtimeStatus | None) -> None:
    """Undo :func:`enable_realtime` for the calling thread: its previous policy, the watchdog, and
    the memory lock (an in-process ``emulate`` must not leave its caller real-time)."""
    if status is None:
        return
    if status.fifo:
        policy, prio = status.previous if status.previous is not None else (getattr(os, "SCHED_OTHER", 0), 0)
        with contextlib.suppress(OSError, AttributeError):
            os.sched_setscheduler(0, policy, os.sched_param(prio))
    if status.watchdog:
        remove_watchdog()
    if status.locked:
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).munlockall()


def disable_realtime() -> None:
    """Back to the default policy, unlocked memory, no watchdog (the benchmark's runs side by side)."""
    other = getattr(os, "SCHED_OTHER", None)
    if other is not None and hasattr(os, "sched_setscheduler"):
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, other, os.sched_param(0))
    remove_watchdog()
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).munlockall()


def serving_realtime(choice: bool | None, *, threads_inherit: bool = False) -> RealtimeStatus | None:
    """The real-time policy of a serving thread, as ``groundstation emulate`` asks for it.

    ``None`` (the default): SCHED_FIFO without memory locking where the OS grants it, a refusal
    logged at INFO (a normal user's machine refuses it: nothing to warn about); ``True``
    (``--realtime``): memory locked too, a refusal is a warning; ``False`` (``--no-realtime``):
    the default policy. ``threads_inherit``: the serving threads this thread starts get the policy
    (several drones); otherwise nothing started from this thread inherits it. Pass the result to
    :func:`restore_realtime` when serving ends.
    """
    if choice is False:
        logger.debug("real-time scheduling off (--no-realtime)")
        return None
    return enable_realtime(
        DEFAULT_PRIORITY,
        lock_memory=choice is True,
        reset_on_fork=not threads_inherit,
        refusal_level=logging.WARNING if choice else logging.INFO,
    )
