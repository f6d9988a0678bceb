"""Pacing of the emulator's real-time loop, and optional real-time scheduling.

The loop's deadlines are absolute (the emulator's ``get_timer()`` is ``epoch + k * 5 ms``), so a
late wake-up delays one packet and never the ones after it. What remains is waking on time:

* epoll takes whole milliseconds and rounds a timeout up, so the selector waits only the whole
  milliseconds that end at least ``spin_s`` before the deadline (input still wakes it at once);
* then ``time.sleep`` (``clock_nanosleep``, microseconds) sleeps to ``spin_s`` before the deadline;
* then, under a real-time policy only, a short spin on the clock absorbs the sleep's own wake-up
  latency (timer slack, the scheduler's wake-up path): ~0.5 ms of CPU per 5 ms period, 10 % of
  one core. Under the default policy the spin is off: on a contended machine the spinning process
  uses up its fair share and is then woken later (measured: p50 0.05 ms without the spin, 0.7 ms
  with it, at a load average of 8 on 2 cores).

On a loaded machine none of that helps when the kernel does not run the process: under the
default policy a woken process may wait a whole scheduler slice (4-10 ms periods measured with a
lockstep benchmark beside it). :func:`enable_realtime` asks for ``SCHED_FIFO`` at a modest
priority (it preempts every normal process, and the kernel's RT throttling still keeps 5 % of
each second for them) and ``mlockall`` (no page fault in the loop); when refused (no root, no
``CAP_SYS_NICE``, a container without an RT budget) it logs one warning and the loop runs as before.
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

SPIN_S = 0.0005  # the part of every deadline wait spent spinning rather than sleeping
DEFAULT_PRIORITY = 10  # SCHED_FIFO 1..99: above normal processes, below the kernel's own RT threads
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


def running_realtime() -> bool:
    """Whether the calling thread runs under a real-time policy (SCHED_FIFO or SCHED_RR)."""
    get = getattr(os, "sched_getscheduler", None)
    if get is None:
        return False
    try:
        policy = get(0)
    except OSError:
        return False
    return policy in {getattr(os, "SCHED_FIFO", -1), getattr(os, "SCHED_RR", -1)}


def default_spin_s() -> float:
    """The spin for this thread: :data:`SPIN_S` under a real-time policy, else none (see above)."""
    return SPIN_S if running_realtime() else 0.0


@dataclass(frozen=True)
class RealtimeStatus:
    """What :func:`enable_realtime` obtained."""

    fifo: bool
    priority: int
    locked: bool
    refused: str = ""  # why something was refused (empty when all was granted)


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


def enable_realtime(
    priority: int = DEFAULT_PRIORITY,
    *,
    lock_memory: bool = True,
    setscheduler: Callable[[int, int, os.sched_param], None] | None = None,
    mlockall: Callable[[], str] | None = None,
) -> RealtimeStatus:
    """Run the calling thread under ``SCHED_FIFO`` at ``priority`` and lock memory, if allowed.

    Never raises for a refusal: logs one warning naming what was refused and carries on with the
    default policy (the loop is then as precise as the machine's load allows).
    ``setscheduler`` / ``mlockall`` are seams for tests (defaults: the real calls).
    """
    if not 1 <= priority <= 99:
        raise ValueError(f"priority: expected 1..99, got {priority}")
    refused: list[str] = []
    fifo = False
    policy = getattr(os, "SCHED_FIFO", None)
    set_sched = setscheduler if setscheduler is not None else getattr(os, "sched_setscheduler", None)
    if policy is None or set_sched is None:
        refused.append("SCHED_FIFO: not available on this platform")
    else:
        try:
            set_sched(0, policy, os.sched_param(priority))
            fifo = True
        except OSError as exc:
            refused.append(f"SCHED_FIFO priority {priority}: {exc.strerror or exc}")
    locked = False
    if lock_memory:
        reason = (mlockall if mlockall is not None else _mlockall)()
        if reason:
            refused.append(f"mlockall: {reason}")
        else:
            locked = True
    status = RealtimeStatus(
        fifo=fifo, priority=priority if fifo else 0, locked=locked, refused="; ".join(refused)
    )
    if refused:
        logger.warning("real-time scheduling refused (%s); running with the default policy", status.refused)
    else:
        logger.info("real-time: SCHED_FIFO priority %d, memory locked", priority)
    return status


def disable_realtime() -> None:
    """Back to the default policy and unlocked memory (the benchmark's runs side by side)."""
    other = getattr(os, "SCHED_OTHER", None)
    if other is not None and hasattr(os, "sched_setscheduler"):
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, other, os.sched_param(0))
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).munlockall()
