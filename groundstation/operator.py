"""The operator's stop controls for ``groundstation fly``: any key, Ctrl-C, and the signals.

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

Every request goes through :meth:`groundstation.runner.OperatorInput.press`; the supervisor turns the
first into LAND and the second into EMERGENCY_STOP (``groundstation/safety.py``).
"""

from __future__ import annotations

import contextlib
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
