"""``groundstation console`` and ``fly --console`` options: bad values exit 2 with one line, no socket."""

from __future__ import annotations

import pytest

from ardrone_proto.constants import AT_PORT, NAVDATA_PORT
from groundstation.backends import DroneBackend
from groundstation.cli import build_parser, main
from groundstation.commands.console import console_backend
from groundstation.mission import load_mission
from sim_backend.shipped import shipped_file


def test_port_offset_moves_the_drone_ports() -> None:
    args = build_parser().parse_args(["console", "--drone-ip", "127.0.0.1", "--port-offset", "7"])
    backend = console_backend(args, load_mission(shipped_file("missions", "cea2012")))
    assert isinstance(backend, DroneBackend)  # built, not opened: no socket yet
    assert (backend.navdata_port, backend.at_port) == (NAVDATA_PORT + 7, AT_PORT + 7)
    mission_mocap = load_mission(shipped_file("missions", "cea2012")).mocap
    assert backend.mocap_config.command_port == mission_mocap.command_port + 7
    assert backend.mocap_config.data_port == mission_mocap.data_port + 7
    assert backend.drone_ip == "127.0.0.1"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["console", "--port-offset", "-1", "--no-log"], "--port-offset: got '-1', expected an integer >= 0"),
        (
            ["console", "--backend", "sim", "--port-offset", "3", "--no-log"],
            "--port-offset: only for --backend drone",
        ),
        (["console", "--backend", "moon", "--no-log"], "invalid choice: 'moon'"),
        (["console", "--mission", "no_such_mission", "--no-log"], "no_such_mission"),
        (
            ["console", "--backend", "sim", "--console-port", "70000", "--no-log"],
            "--console-port: got '70000', expected an integer >= 0 and <= 65535",
        ),
        (
            ["fly", "line_short", "--backend", "lockstep", "--console", "--console-port", "-5", "--no-log"],
            "--console-port: got '-5', expected an integer >= 0 and <= 65535",
        ),
    ],
)
def test_bad_console_options_exit_2_with_one_line(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert "Traceback" not in err
