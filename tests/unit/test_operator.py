"""The operator's stop keys on a pseudo-terminal, and the stop signals. No sleeps, no real clock."""

from __future__ import annotations

import contextlib
import io
import os
import signal
import termios
from collections.abc import Iterator

import pytest

from groundstation.operator import KeyStop, describe_request, operator_signals, request_land_only
from groundstation.runner import OperatorInput

pytestmark = pytest.mark.timeout(10)


@pytest.fixture
def pty() -> Iterator[tuple[int, int]]:
    master, slave = os.openpty()
    try:
        yield master, slave
    finally:
        for fd in (master, slave):
            with contextlib.suppress(OSError):  # closed by the test (hang-up case)
                os.close(fd)


def test_not_a_terminal_is_inert() -> None:
    read_end, write_end = os.pipe()
    try:
        operator = OperatorInput()
        with KeyStop(operator, read_end) as keys:
            assert not keys.active
            os.write(write_end, b"x")
            assert keys.poll(1.0) == 0
        assert operator.requests == 0
    finally:
        os.close(read_end)
        os.close(write_end)


def test_stdin_without_a_file_descriptor_is_inert(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("sys.stdin", io.StringIO(""))  # fileno() raises UnsupportedOperation
    with KeyStop(OperatorInput()) as keys:
        assert not keys.active
        assert keys.poll(0.0) == 0


def test_cbreak_while_flying_and_the_terminal_restored(pty: tuple[int, int]) -> None:
    _, slave = pty
    before = termios.tcgetattr(slave)
    assert before[3] & termios.ICANON and before[3] & termios.ECHO
    with KeyStop(OperatorInput(), slave) as keys:
        assert keys.active
        during = termios.tcgetattr(slave)
        assert not during[3] & termios.ICANON  # a key arrives without Enter
        assert not during[3] & termios.ECHO
        assert during[3] & termios.ISIG  # Ctrl-C is still a signal
    assert termios.tcgetattr(slave) == before
    assert not keys.active


def test_terminal_restored_when_the_flight_raises(pty: tuple[int, int]) -> None:
    _, slave = pty
    before = termios.tcgetattr(slave)
    with pytest.raises(RuntimeError), KeyStop(OperatorInput(), slave):
        raise RuntimeError("crash in the loop")
    assert termios.tcgetattr(slave) == before


def test_no_key_no_request_and_poll_does_not_block(pty: tuple[int, int]) -> None:
    _, slave = pty
    operator = OperatorInput()
    with KeyStop(operator, slave) as keys:
        for i in range(100):
            assert keys.poll(i * 0.03) == 0
    assert operator.requests == 0


def test_first_key_lands_second_key_cuts(pty: tuple[int, int]) -> None:
    master, slave = pty
    operator = OperatorInput()
    out = io.StringIO()
    with KeyStop(operator, slave, out=out) as keys:
        os.write(master, b"q")
        assert keys.poll(10.0) == 1
        assert operator.requests == 1
        assert keys.poll(10.03) == 0  # the byte was consumed: one key, one request
        os.write(master, b"\n")
        assert keys.poll(11.0) == 1
        assert operator.requests == 2
    assert "landing requested" in out.getvalue()
    assert "motor cut requested" in out.getvalue()


def test_an_escape_sequence_is_one_press(pty: tuple[int, int]) -> None:
    master, slave = pty
    operator = OperatorInput()
    with KeyStop(operator, slave) as keys:
        os.write(master, b"\x1b[A")  # arrow up: three bytes, one key
        assert keys.poll(5.0) == 1
    assert operator.requests == 1


def test_bytes_within_the_repeat_guard_belong_to_the_first_press(pty: tuple[int, int]) -> None:
    master, slave = pty
    operator = OperatorInput()
    with KeyStop(operator, slave, repeat_guard_s=0.2) as keys:
        os.write(master, b"a")
        assert keys.poll(5.0) == 1
        os.write(master, b"a")  # a bounce 0.1 s later does not cut the motors
        assert keys.poll(5.1) == 0
        assert operator.requests == 1
        os.write(master, b"a")  # a deliberate second press does
        assert keys.poll(5.25) == 1
    assert operator.requests == 2
    assert keys.presses == 2


def test_terminal_hang_up_lands_once_and_stops_watching(pty: tuple[int, int]) -> None:
    master, slave = pty
    operator = OperatorInput()
    out = io.StringIO()
    with KeyStop(operator, slave, out=out) as keys:
        os.close(master)
        assert keys.poll(1.0) == 1
        assert keys.hung_up and not keys.active
        assert keys.poll(2.0) == 0
    assert operator.requests == 1  # land, never a motor cut
    assert "terminal closed" in out.getvalue()


def test_hang_up_after_a_press_does_not_escalate(pty: tuple[int, int]) -> None:
    master, slave = pty
    operator = OperatorInput()
    with KeyStop(operator, slave) as keys:
        os.write(master, b"x")
        assert keys.poll(1.0) == 1
        os.close(master)
        assert keys.poll(2.0) == 0
    assert operator.requests == 1


def test_bad_repeat_guard_is_rejected() -> None:
    with pytest.raises(ValueError, match="repeat_guard_s"):
        KeyStop(OperatorInput(), repeat_guard_s=-1.0)


def test_request_land_only_and_the_messages() -> None:
    operator = OperatorInput()
    assert request_land_only(operator)
    assert not request_land_only(operator)
    assert operator.requests == 1
    assert describe_request(1) == "landing requested"
    assert describe_request(2) == "motor cut requested"


def test_signals_ctrl_c_escalates_term_and_hup_only_land() -> None:
    operator = OperatorInput()
    out = io.StringIO()
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGTSTP)}
    with operator_signals(operator, out):
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGHUP)
        assert operator.requests == 1  # handlers run in the main thread before the next bytecode
        os.kill(os.getpid(), signal.SIGTSTP)  # ignored while flying: the process is not stopped
        assert operator.requests == 1
        os.kill(os.getpid(), signal.SIGINT)
        assert operator.requests == 2
    assert {s: signal.getsignal(s) for s in before} == before
    text = out.getvalue()
    assert "SIGTERM" in text and "Ctrl-C" in text and "Ctrl-Z ignored" in text
