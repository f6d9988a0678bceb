"""Every bad option of every command: exit 2, one stderr line naming the option, before any work.

"Before any work" is shown by where the error comes from: argparse's ``argument --opt:`` (the
parser's type checks, :mod:`groundstation.commands._args`) or the first lines of ``run`` (nothing
flown, nothing written: the tests check the output folders stay empty). Also here: the lazy CLI
(``--help`` imports no heavy module), the emulator refusing UDP ports that are taken, and
``validate`` following the references a file makes.
"""

from __future__ import annotations

import socket
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml

from groundstation.cli import main
from groundstation.commands import _args
from groundstation.commands.fly import BACKEND_NAMES
from sim_backend.shipped import shipped_file

Argv = Callable[[Path], list[str]]
FLY = ["fly", "cea2012", "--backend", "lockstep", "--no-log", "--no-keys", "--quiet"]
EMULATE = ["emulate", "--no-video", "--no-ftp", "--duration", "1"]
BENCH = ["benchmark", "--quick", "--runs", "1", "--no-plots"]


def _data(tmp: Path) -> str:
    path = tmp / "data.txt"
    path.write_text("0 0 0 0 0 0 0\n", encoding="utf-8")
    return str(path)


def _existing_file(tmp: Path) -> str:
    path = tmp / "a_file"
    path.write_text("x", encoding="utf-8")
    return str(path)


# name -> (argv builder, words that must all be in the one line, case-insensitive)
CASES: dict[str, tuple[Argv, tuple[str, ...]]] = {
    # fly: output paths, address, numbers, ports
    "fly-report-proc": (lambda t: [*FLY, "--report", "/proc/x/r.json"], ("argument --report", "/proc/x")),
    "fly-report-missing-folder": (
        lambda t: [*FLY, "--report", str(t / "nope" / "r.json")],
        ("argument --report", "does not exist"),
    ),
    "fly-report-is-folder": (lambda t: [*FLY, "--report", str(t)], ("argument --report", "is a folder")),
    "fly-log-missing-folder": (
        lambda t: ["fly", "cea2012", "--backend", "lockstep", "--log", str(t / "nope" / "f.mcap")],
        ("argument --log", "does not exist"),
    ),
    "fly-drone-ip": (lambda t: ["fly", "cea2012", "--drone-ip", "notanip"], ("argument --drone-ip", "ipv4")),
    "fly-delay-inf": (lambda t: [*FLY, "--delay-ms", "inf"], ("argument --delay-ms", "finite")),
    "fly-delay-negative": (lambda t: [*FLY, "--delay-ms", "-1"], ("argument --delay-ms", ">= 0")),
    "fly-wind-nan": (lambda t: [*FLY, "--wind", "nan", "0"], ("argument --wind", "finite")),
    "fly-wind-huge": (lambda t: [*FLY, "--wind", "0", "1e9"], ("argument --wind", "<= 20")),
    "fly-mocap-noise-inf": (
        lambda t: [*FLY, "--mocap-noise-m", "inf"],
        ("argument --mocap-noise-m", "finite"),
    ),
    "fly-seed-negative": (lambda t: [*FLY, "--seed", "-1"], ("argument --seed", ">= 0")),
    "fly-seed-float": (lambda t: [*FLY, "--seed", "1.5"], ("argument --seed", "integer")),
    "fly-loss-one": (lambda t: [*FLY, "--loss", "1"], ("argument --loss", "< 1")),
    "fly-backend": (lambda t: [*FLY, "--backend", "nosuch"], ("argument --backend", "lockstep")),
    "fly-port-offset-range": (
        lambda t: [*FLY, "--port-offset", "70000"],
        ("argument --port-offset", "59976"),
    ),
    "fly-navdata-port-range": (lambda t: [*FLY, "--navdata-port", "65536"], ("argument --navdata-port",)),
    "fly-port-offset-not-drone": (
        lambda t: [*FLY, "--port-offset", "10"],
        ("--port-offset", "--backend drone"),
    ),
    # emulate
    "emulate-port-offset": (
        lambda t: [*EMULATE, "--port-offset", "70000"],
        ("argument --port-offset", "59976"),
    ),
    "emulate-port-negative": (
        lambda t: [*EMULATE, "--navdata-port", "-1"],
        ("argument --navdata-port", ">= 0"),
    ),
    "emulate-delay-inf": (lambda t: [*EMULATE, "--delay-ms", "inf"], ("argument --delay-ms", "finite")),
    "emulate-jitter-nan": (lambda t: [*EMULATE, "--jitter-ms", "nan"], ("argument --jitter-ms", "finite")),
    "emulate-loss": (lambda t: [*EMULATE, "--loss", "2"], ("argument --loss", "<= 1")),
    "emulate-corrupt": (lambda t: [*EMULATE, "--corrupt", "-0.5"], ("argument --corrupt", ">= 0")),
    "emulate-fps-zero": (lambda t: [*EMULATE, "--video-fps", "0"], ("argument --video-fps", "> 0")),
    "emulate-battery": (lambda t: [*EMULATE, "--battery", "101"], ("argument --battery", "<= 100")),
    "emulate-duration-nan": (lambda t: ["emulate", "--duration", "nan"], ("argument --duration", "finite")),
    "emulate-duration-zero": (lambda t: ["emulate", "--duration", "0"], ("argument --duration", "> 0")),
    "emulate-blackout-order": (lambda t: [*EMULATE, "--blackout", "5:1"], ("argument --blackout", "start")),
    "emulate-blackout-inf": (lambda t: [*EMULATE, "--blackout", "0:inf"], ("argument --blackout",)),
    "emulate-seed": (lambda t: [*EMULATE, "--seed", "-1"], ("argument --seed", ">= 0")),
    "emulate-bind": (lambda t: [*EMULATE, "--bind", "localhost:1"], ("argument --bind", "ipv4")),
    # benchmark
    "benchmark-out-is-file": (
        lambda t: [*BENCH, "--out", _existing_file(t)],
        ("argument --out", "not a folder"),
    ),
    "benchmark-out-proc": (lambda t: [*BENCH, "--out", "/proc/x/out"], ("argument --out", "/proc")),
    "benchmark-profiles": (
        lambda t: [*BENCH, "--out", str(t / "o"), "--robust-profiles", "high_speed,nosuch"],
        ("--robust-profiles", "nosuch", "high_precision"),
    ),
    "benchmark-profiles-empty": (
        lambda t: [*BENCH, "--out", str(t / "o"), "--robust-profiles", " , "],
        ("--robust-profiles", "at least one"),
    ),
    "benchmark-combinations": (
        lambda t: [*BENCH, "--combinations", "500"],
        ("argument --combinations", "128"),
    ),
    "benchmark-runs": (lambda t: [*BENCH, "--runs", "0"], ("argument --runs", ">= 1")),
    "benchmark-workers": (lambda t: [*BENCH, "--workers", "0"], ("argument --workers", ">= 1")),
    "benchmark-seed": (lambda t: [*BENCH, "--seed", "-5"], ("argument --seed", ">= 0")),
    "benchmark-mission": (lambda t: [*BENCH, "--out", str(t / "o"), "--mission", "nosuch"], ("nosuch",)),
    "benchmark-scheduler-local": (
        lambda t: [*BENCH, "--out", str(t / "o"), "--scheduler", "tcp://127.0.0.1:1"],
        ("--scheduler", "dask"),
    ),
    # identify
    "identify-out-missing-folder": (
        lambda t: ["identify", _data(t), "--out", str(t / "nope" / "m.yaml")],
        ("argument --out", "does not exist"),
    ),
    "identify-report-missing-folder": (
        lambda t: ["identify", _data(t), "--out", str(t / "m.yaml"), "--report", str(t / "no" / "r.json")],
        ("argument --report", "does not exist"),
    ),
    "identify-plot-missing-folder": (
        lambda t: ["identify", _data(t), "--out", str(t / "m.yaml"), "--plot", str(t / "no" / "p.png")],
        ("argument --plot", "does not exist"),
    ),
    "identify-data-missing": (
        lambda t: ["identify", str(t / "nope.txt"), "--out", str(t / "m.yaml")],
        ("nope.txt", "no such file"),
    ),
    "identify-data-device": (
        lambda t: ["identify", "/dev/zero", "--format", "cea", "--out", str(t / "m.yaml")],
        ("/dev/zero", "regular file"),
    ),
    "identify-data-folder": (
        lambda t: ["identify", str(t), "--format", "cea", "--out", str(t / "m.yaml")],
        ("is a folder", "expected a file"),
    ),
    "identify-fit-range": (
        lambda t: ["identify", _data(t), "--out", str(t / "m.yaml"), "--fit-range", "0.5:0.2"],
        ("--fit-range", "0 <= A < B"),
    ),
    "identify-min-run-nan": (
        lambda t: ["identify", _data(t), "--out", str(t / "m.yaml"), "--min-run-s", "nan"],
        ("argument --min-run-s", "finite"),
    ),
    "identify-folds": (
        lambda t: ["identify", _data(t), "--out", str(t / "m.yaml"), "--folds", "1"],
        ("argument --folds", ">= 2"),
    ),
    "identify-sample-time-inf": (
        lambda t: ["identify", _data(t), "--out", str(t / "m.yaml"), "--sample-time-s", "inf"],
        ("argument --sample-time-s", "finite"),
    ),
    # export, replay: a device is not a flight log
    "export-log-device": (
        lambda t: ["export", "/dev/null", "--csv", "--out", str(t / "csv")],
        ("/dev/null", "regular file"),
    ),
    "replay-log-device": (lambda t: ["replay", "/dev/null"], ("/dev/null", "regular file")),
    # export
    "export-out-is-file": (
        lambda t: ["export", _existing_file(t), "--csv", "--out", _existing_file(t)],
        ("argument --out", "not a folder"),
    ),
    "export-out-proc": (
        lambda t: ["export", _existing_file(t), "--csv", "--out", "/proc/x/csv"],
        ("argument --out", "/proc"),
    ),
}


def _one_line(capsys: pytest.CaptureFixture[str], code: int, words: tuple[str, ...]) -> str:
    out, err = capsys.readouterr()
    assert code == 2, (out, err)
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for word in words:
        assert word.lower() in lines[0].lower(), lines[0]
    return lines[0]


@pytest.mark.timeout(120)
@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_option_is_one_line_exit_2_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, name: str
) -> None:
    argv_of, words = CASES[name]
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)  # a fly that went ahead would write out/flights/... here
    line = _one_line(capsys, main(argv_of(tmp_path)), words)
    assert line.startswith(f"groundstation {argv_of(tmp_path)[0]}: error: ")
    assert list(work.iterdir()) == []
    assert not (tmp_path / "o").exists()  # the benchmark's --out was not created: nothing ran


def test_the_type_functions_bounds_and_messages() -> None:
    convert = _args.finite_float(0.0, 1.0, high_open=True)
    assert convert("0") == 0.0 and convert("0.5") == 0.5
    for bad in ("1", "-0.1", "nan", "inf", "-inf", "x", ""):
        with pytest.raises(Exception, match="expected a finite number >= 0 and < 1"):
            convert(bad)
    assert _args.int_range(1, 3)("3") == 3
    for bad in ("0", "4", "1.0", "0x2"):
        with pytest.raises(Exception, match="expected an integer"):
            _args.int_range(1, 3)(bad)
    assert _args.ipv4("127.0.0.1") == "127.0.0.1"
    for bad in ("notanip", "256.1.1.1", "::1", "1.2.3"):
        with pytest.raises(Exception, match="IPv4"):
            _args.ipv4(bad)
    assert _args.port("0") == 0 and _args.port("65535") == 65535


def test_the_port_offset_limit_is_the_emulators() -> None:
    from sim_backend.server import MAX_PORT_OFFSET

    assert MAX_PORT_OFFSET == _args.MAX_PORT_OFFSET
    assert _args.port_offset(str(MAX_PORT_OFFSET)) == MAX_PORT_OFFSET


def test_fly_backend_choices_are_the_registry() -> None:
    from groundstation.backends import BACKENDS

    assert tuple(sorted(BACKENDS)) == BACKEND_NAMES


# --- the emulator never shares a unicast port -----------------------------------------------------


@pytest.mark.timeout(60)
@pytest.mark.parametrize(
    ("option", "name", "kind"),
    [
        ("--navdata-port", "navdata", socket.SOCK_DGRAM),
        ("--at-port", "at", socket.SOCK_DGRAM),
        ("--control-port", "control", socket.SOCK_STREAM),
    ],
)
def test_emulate_refuses_a_taken_port(
    capsys: pytest.CaptureFixture[str], option: str, name: str, kind: int
) -> None:
    with socket.socket(socket.AF_INET, kind) as holder:
        holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # even a sharing-willing holder
        holder.bind(("127.0.0.1", 0))
        if kind == socket.SOCK_STREAM:
            holder.listen(1)
        port = holder.getsockname()[1]
        argv = ["emulate", "--navdata-port", "0", "--at-port", "0", "--control-port", "0", option, str(port)]
        code = main([*argv, "--no-video", "--no-ftp", "--duration", "5"])
    line = _one_line(capsys, code, (f"{name} port {port}", "in use", option))
    assert line.startswith("groundstation emulate: error: ")


# --- validate follows references -------------------------------------------------------------------

MISSION = shipped_file("missions", "square_short")


def _mission_with(tmp_path: Path, **changes: str) -> Path:
    data = yaml.safe_load(MISSION.read_text(encoding="utf-8"))
    data.update(changes)
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("changes", "key", "ref"),
    [
        ({"controller": "nosuch_profile"}, "controller", "nosuch_profile"),
        ({"design_model": "nosuch_model"}, "design_model", "nosuch_model"),
        ({"design_model": "missing/model.yaml"}, "design_model", "missing/model.yaml"),
    ],
)
def test_validate_names_the_file_and_key_of_a_broken_reference(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], changes: dict[str, str], key: str, ref: str
) -> None:
    path = _mission_with(tmp_path, **changes)
    line = _one_line(capsys, main(["validate", str(path)]), (str(path), f": {key}:", ref))
    assert line.startswith("groundstation validate: error: ")


def test_validate_follows_a_profile_to_its_design_model(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    profile = tmp_path / "p.yaml"
    profile.write_text(
        "version: 1\nkind: controller\nname: p\ndesign_model: nosuch_model\n", encoding="utf-8"
    )
    mission = _mission_with(tmp_path, controller=str(profile))
    line = _one_line(capsys, main(["validate", str(mission)]), (str(mission), "controller", "design_model"))
    assert "nosuch_model" in line
    _one_line(capsys, main(["validate", str(profile)]), (str(profile), "design_model", "nosuch_model"))


def test_validate_accepts_good_references(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _mission_with(
        tmp_path, controller="high_speed", design_model=str(shipped_file("models", "cea2013"))
    )
    assert main(["validate", str(path)]) == 0
    assert capsys.readouterr().out == f"{path}: ok\n"


# --- the lazy CLI ------------------------------------------------------------------------------------

HEAVY = ("scipy", "matplotlib", "filterpy", "cv2", "av", "mcap", "numpy", "yaml", "tqdm", "dask")
COMMANDS = ("benchmark", "configs", "decode", "emulate", "export", "fly", "identify", "validate")


@pytest.mark.timeout(300)
@pytest.mark.parametrize("argv", [["--help"], ["--version"], *([c, "--help"] for c in COMMANDS)], ids=str)
def test_help_and_version_import_no_heavy_module(argv: list[str]) -> None:
    code = (
        "import sys\nfrom groundstation.cli import main\n"
        f"code = main({argv!r})\n"
        f"heavy = [m for m in {HEAVY!r} if m in sys.modules]\n"
        "print('HEAVY', heavy, 'CODE', code, file=sys.stderr)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == "HEAVY [] CODE 0", proc.stderr
    assert proc.stdout.strip(), "the help or version text is printed"


def test_every_option_has_help_text() -> None:
    from groundstation.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    missing = [
        f"{name} {'/'.join(action.option_strings) or action.dest}"
        for name, command in sub.choices.items()  # type: ignore[attr-defined]
        for action in command._actions
        if not action.help and action.option_strings and action.dest != "help"
    ]
    assert missing == []
