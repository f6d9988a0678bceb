"""``emulate``'s real-time scheduling: the option parses (default: asked for; ``--realtime``: with
memory locked and a warning when refused; ``--no-realtime``: never), and a refusal is one log line
and a normal run (never a timing assertion; except where a test says it uses the real kernel, the
kernel calls are replaced by refusing or recording fakes)."""

from __future__ import annotations

import logging
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import sim_backend.pacing as pacing
from groundstation.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[2]


def _refuse(pid: int, policy: int, param: os.sched_param) -> None:
    raise PermissionError(1, "Operation not permitted")


def test_realtime_option_parses() -> None:
    parser = build_parser()
    assert parser.parse_args(["emulate", "--realtime"]).realtime is True
    assert parser.parse_args(["emulate", "--no-realtime"]).realtime is False
    assert parser.parse_args(["emulate"]).realtime is None  # the default: asked for, quietly


def test_no_realtime_asks_for_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    asked: list[int] = []
    monkeypatch.setattr(pacing.os, "sched_setscheduler", lambda pid, policy, param: asked.append(policy))
    assert pacing.serving_realtime(False) is None
    assert asked == []


@pytest.mark.parametrize(
    ("choice", "level", "lock"), [(None, logging.INFO, False), (True, logging.WARNING, True)]
)
def test_default_refusal_is_info_and_explicit_is_a_warning(
    monkeypatch: pytest.MonkeyPatch,
    caplog: pytest.LogCaptureFixture,
    choice: bool | None,
    level: int,
    lock: bool,
) -> None:
    locks: list[bool] = []

    def fake_mlockall() -> str:
        locks.append(True)
        return "Operation not permitted"

    monkeypatch.setattr(pacing.os, "sched_setscheduler", _refuse)
    monkeypatch.setattr(pacing, "_mlockall", fake_mlockall)
    with caplog.at_level(logging.DEBUG, logger="sim_backend.pacing"):
        status = pacing.serving_realtime(choice)
    assert status is not None and not status.fifo and not status.watchdog
    lines = [r for r in caplog.records if "refused" in r.getMessage()]
    assert [r.levelno for r in lines] == [level]
    assert locks == ([True] if lock else [])  # memory is locked only on an explicit --realtime


def test_refused_is_one_warning_and_the_default_policy(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.INFO, logger="sim_backend.pacing"):
        status = pacing.enable_realtime(10, setscheduler=_refuse, mlockall=lambda: "Operation not permitted")
    assert (status.fifo, status.priority, status.locked, status.watchdog) == (False, 0, False, False)
    assert (
        status.refused == "SCHED_FIFO priority 10: Operation not permitted; mlockall: Operation not permitted"
    )
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "refused" in warnings[0].getMessage()


def test_granted_asks_for_fifo_at_the_priority(caplog: pytest.LogCaptureFixture) -> None:
    calls: list[tuple[int, int, int]] = []

    def record(pid: int, policy: int, param: os.sched_param) -> None:
        calls.append((pid, policy, param.sched_priority))

    with caplog.at_level(logging.INFO, logger="sim_backend.pacing"):
        status = pacing.enable_realtime(12, setscheduler=record, mlockall=lambda: "")
    assert calls == [(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, 12)]  # 0: this thread; children: default
    assert (status.fifo, status.priority, status.locked, status.refused) == (True, 12, True, "")
    assert not status.watchdog  # a fake scheduler: the real kernel's watchdog is not armed
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]


@pytest.mark.parametrize("priority", [0, 100])
def test_priority_out_of_range_is_a_value_error(priority: int) -> None:
    with pytest.raises(ValueError, match=r"priority: expected 1\.\.99"):
        pacing.enable_realtime(priority, setscheduler=_refuse, mlockall=lambda: "")


@pytest.mark.timeout(120)
def test_emulate_realtime_refused_still_serves(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(pacing.os, "sched_setscheduler", _refuse)
    monkeypatch.setattr(pacing, "_mlockall", lambda: "Operation not permitted")
    argv = ["emulate", "--realtime", "--no-video", "--no-ftp", "--duration", "0.3"]
    argv += ["--navdata-port", "0", "--at-port", "0", "--control-port", "0"]
    with caplog.at_level(logging.INFO):
        assert main(argv) == 0
    refused = [r for r in caplog.records if r.levelno == logging.WARNING and r.name == "sim_backend.pacing"]
    assert len(refused) == 1
    assert any("served" in r.getMessage() for r in caplog.records)  # it ran to its --duration
    caplog.clear()
    with caplog.at_level(logging.INFO):  # the default: the same refusal, at INFO only
        assert main([a for a in argv if a != "--realtime"]) == 0
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING and r.name == "sim_backend.pacing"]
    assert len([r for r in caplog.records if "refused" in r.getMessage()]) == 1
    assert any("served" in r.getMessage() for r in caplog.records)  # it ran to its --duration


@pytest.mark.timeout(120)
@pytest.mark.skipif(
    shutil.which("setpriv") is None or os.geteuid() != 0,
    reason="needs root and util-linux setpriv to drop CAP_SYS_NICE / CAP_IPC_LOCK for a real refusal",
)
def test_a_real_refusal_by_the_kernel_is_one_warning_and_exit_0() -> None:
    """The kernel itself refuses (the capabilities dropped from the bounding set): one warning."""
    argv = ["emulate", "--realtime", "--no-video", "--no-ftp", "--duration", "0.3"]
    argv += ["--navdata-port", "0", "--at-port", "0", "--control-port", "0"]
    drop = "-sys_nice,-ipc_lock"
    proc = subprocess.run(
        ["setpriv", "--bounding-set", drop, "--inh-caps", drop, sys.executable, "-m", "groundstation", *argv],
        cwd=ROOT, capture_output=True, text=True, timeout=100, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    refused = [line for line in proc.stderr.splitlines() if "real-time scheduling refused" in line]
    assert len(refused) == 1 and "SCHED_FIFO" in refused[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_fly_realtime_is_opt_in() -> None:
    """`fly` never asks for SCHED_FIFO unless told (tests and lockstep flights stay at the default)."""
    parser = build_parser()
    assert parser.parse_args(["fly", "cea2012"]).realtime is False
    assert parser.parse_args(["fly", "cea2012", "--realtime"]).realtime is True


@pytest.mark.parametrize(("inherit", "flag"), [(False, os.SCHED_RESET_ON_FORK), (True, 0)])
def test_only_several_drones_hand_the_policy_to_their_threads(
    monkeypatch: pytest.MonkeyPatch, inherit: bool, flag: int
) -> None:
    """One drone: SCHED_RESET_ON_FORK (nothing it starts inherits); --drones N: its serving threads do."""
    asked: list[int] = []
    monkeypatch.setattr(pacing.os, "sched_setscheduler", lambda pid, policy, param: asked.append(policy))
    status = pacing.serving_realtime(None, threads_inherit=inherit)
    try:
        assert status is not None and status.fifo and not status.locked  # the default locks nothing
        assert asked == [os.SCHED_FIFO | flag]
    finally:
        pacing.restore_realtime(status)  # the watchdog armed on this process is removed again
    assert not pacing._watchdog
