"""``bench/run_all.py``: the RESULT-line contract is parsed, and the README table is written from
one run's results (fake ones here: nothing is timed), with growth figures withheld when a growth
flight did not complete and absent or failed scripts said so."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _load() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_run_all", ROOT / "bench" / "run_all.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_run_all"] = module  # dataclasses look their module up by name
    spec.loader.exec_module(module)
    return module


ra = _load()


def _rows(table: str) -> dict[str, list[str]]:
    rows = {}
    for line in table.splitlines():
        if line.startswith("| ") and not line.startswith("| figure"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            assert len(cells) == 5, line  # no stray "|" inside a cell
            rows[cells[0]] = cells[1:]
    return rows


def _machine(load: float) -> object:
    return ra.Machine(cpus=2, load_before=load, load_after=load + 0.5, started="2026-12-17 15:00 UTC")


def test_the_last_result_line_is_read() -> None:
    out = 'text\nRATIO a_vs_b 0.5 (x)\nRESULT {"flights_per_cpu_s": 1.25, "ok": true}\n'
    assert ra.parse_output(out) == ({"flights_per_cpu_s": 1.25, "ok": True}, "")


def test_ratio_lines_without_a_result_line() -> None:
    figures, note = ra.parse_output("x\nRATIO at_encode_pcmd_vs_node 1.020 (vs node + Buffer 1.1)\n")
    assert figures == {"at_encode_pcmd_vs_node": pytest.approx(1.02)}
    assert "RATIO" in note


@pytest.mark.parametrize(
    ("out", "words"),
    [("RESULT {nope\n", "not JSON"), ("RESULT [1, 2]\n", "not a JSON object"), ("nothing\n", "no RESULT")],
)
def test_bad_result_lines_are_noted(out: str, words: str) -> None:
    figures, note = ra.parse_output(out)
    assert figures == {} and words in note


def _fake_runs(x4_completed: bool) -> dict[str, object]:
    sr = ra.ScriptRun
    return {
        "bench_lockstep": sr(
            "bench_lockstep.py",
            "ok",
            result={
                "lockstep_rtf": 30.4,
                "x1_completed": True,
                "route_x2_completed": True,
                "route_x2_cpu_per_metre_vs_x1": 0.91,
                "route_x4_completed": x4_completed,
                # A script that breaks the contract and reports it anyway must still not be shown.
                "route_x4_cpu_per_metre_vs_x1": 0.5,
            },
        ),
        "bench_flight_cpu": sr(
            "bench_flight_cpu.py", "absent", "bench_flight_cpu.py is not in this checkout"
        ),
        "bench_tick": sr("bench_tick.py", "failed", "exit 1: boom"),
        "bench_emulator": sr(
            "bench_emulator.py",
            "ok",
            result={
                "navdata_period_quiet_server_send_p99_ms": 0.4,
                "navdata_period_loaded_server_send_p99_ms": 3.2,
                "navdata_period_loaded_server_rt_send_p99_ms": 0.12,
                "realtime_fifo_loaded": True,
                "navdata_period_quiet_server_rt_receive_p99_ms": 0.1,
                "realtime_fifo_quiet": False,  # refused: its figure is not the --realtime one
            },
        ),
        "bench_at": sr("bench_at.py", "ok", result={"at_encode_pcmd_vs_node": 1.02}),
        "bench_model_backend": sr(
            "bench_model_backend.py",
            "ok",
            result={"model_flights_per_cpu_s": None, "model_flights_per_cpu_s_why": "x"},
        ),
    }


def test_table_from_fake_results() -> None:
    table = ra.render_table(_fake_runs(x4_completed=False), _machine(1.8))
    rows = _rows(table)
    assert "**loaded**" in table and "1.80 before" in table
    assert rows["lockstep flight real-time factor (demo navdata)"][:1] == ["30x"]
    assert rows["route x2: CPU per metre / x1"] == ["0.91", "<= 1.1", "met", "bench_lockstep"]
    x4 = rows["route x4: CPU per metre / x1"]
    assert x4[0] == "–" and "route_x4_completed False" in x4[2]
    assert (
        "not measured (bench_flight_cpu.py absent)"
        in rows["benchmark flights per CPU-second, full protocol stack"][2]
    )
    assert "not reported (bench_tick failed)" in rows["tick p99, quiet (us)"][2]
    # The default policy's rows are context (emulate serves under SCHED_FIFO by default); the target
    # is judged on emulate's default.
    no_rt = "navdata 200 Hz period error p99, emulate --no-realtime (default policy), quiet, send (ms)"
    assert rows[no_rt][:2] == ["0.400", "–"]
    assert rows["same, loaded, send (ms)"][:2] == ["3.200", "–"]
    assert rows["same, emulate default, loaded, send (ms)"][:3] == ["0.120", "< 1", "met"]
    default_quiet = (
        "navdata 200 Hz period error p99, emulate (default: SCHED_FIFO where granted), quiet, receiver (ms)"
    )
    assert "realtime_fifo_quiet False" in rows[default_quiet][2]
    assert rows["AT PCMD build + encode / node-ar-drone"][:3] == ["1.02", "<= 1", "missed"]
    assert "not reported (x)" in rows["model-level backend flights per CPU-second"][2]
    assert "- bench_tick.py: failed (exit 1: boom)" in table


def test_growth_reported_when_every_flight_completed() -> None:
    rows = _rows(ra.render_table(_fake_runs(x4_completed=True), _machine(0.2)))
    assert rows["route x4: CPU per metre / x1"][:3] == ["0.50", "<= 1.1", "met"]


def test_quiet_machine_is_said_so() -> None:
    assert "**quiet**" in ra.render_table({}, _machine(0.3))


@pytest.mark.timeout(120)
def test_one_run_end_to_end_with_a_fake_bench(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    bench = tmp_path / "bench"
    bench.mkdir()
    (bench / "bench_lockstep.py").write_text(
        "import json\nprint('some text')\n"
        "print('RESULT ' + json.dumps({'lockstep_rtf': 25.0, 'x1_completed': True,"
        " 'route_x2_completed': False}))\n",
        encoding="utf-8",
    )
    (bench / "bench_at.py").write_text("import sys\nprint('RATIO at_encode_ref_vs_node 0.9')\nsys.exit(3)\n")
    monkeypatch.setattr(ra, "BENCH", bench)
    monkeypatch.setattr(
        ra,
        "SCRIPTS",
        (("bench_lockstep.py", (), ()), ("bench_at.py", (), ()), ("bench_flight_cpu.py", (), ())),
    )
    table_path, json_path = tmp_path / "perf.md", tmp_path / "perf.json"
    failed = ra.main(["--table", str(table_path), "--json", str(json_path)])
    assert failed == 1  # bench_at exited 3
    table = table_path.read_text(encoding="utf-8")
    rows = _rows(table)
    assert rows["lockstep flight real-time factor (demo navdata)"][0] == "25x"
    assert "route_x2_completed False" in rows["route x2: CPU per metre / x1"][2]
    assert "bench_at failed" in rows["AT REF build + encode / node-ar-drone"][2]
    assert "bench_flight_cpu.py absent" in rows["benchmark flights per CPU-second, full protocol stack"][2]
    assert table in capsys.readouterr().out  # the same table on stdout
    saved = json.loads(json_path.read_text(encoding="utf-8"))
    assert saved["runs"]["bench_lockstep"]["result"]["lockstep_rtf"] == 25.0
    # The saved run renders the same table again without running anything.
    again = tmp_path / "again.md"
    assert ra.main(["--from-json", str(json_path), "--table", str(again)]) == 0
    assert again.read_text(encoding="utf-8") == table
