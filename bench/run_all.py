"""Every performance benchmark in one command, and the README's performance table from that one run.

Run: ``.venv/bin/python bench/run_all.py [--quick] [--only NAME ...] [--table PATH] [--json PATH]``
or re-render a saved run: ``bench/run_all.py --from-json PATH [--table PATH]``.

| script | figure | baseline |
|---|---|---|
| bench_navdata.py | navdata decode ns/call | node-ar-drone 0.3.3 parseNavdata on the same bytes |
| bench_at.py | AT encode / decode; PCMD, REF, CONFIG build + encode | naive f-string codec; node-ar-drone |
| bench_emulator.py | lockstep RTF; real-time jitter, quiet and loaded | bare physics; selector-only wait |
| bench_lockstep.py | flight RTF; full vs demo navdata; 2x / 4x routes if completed | bare physics loop; x1 |
| bench_tick.py | ground-station tick p50 / p99, quiet and loaded | the previous estimator; quiet |
| bench_console.py | control tick p99, console + WebSocket client | same flight, no client; no console |
| bench_fuzz.py | crashes / hangs / RSS, 20k fuzzed cases per decoder | the decoder on its seeds |
| bench_video.py | decode RTF; navdata jitter with camera; tick lateness | real time; grey stream; no video |

Each script runs in its own process, one after the other (they time themselves; running them in
parallel would measure each other). A script that is absent is skipped with a note (some come from
other branches); one that fails or times out has its figures marked "not reported". Exit status:
the number of scripts that failed.

**The contract every bench script follows** (so that this script can tabulate it):

* the script's **last stdout line** is ``RESULT {json}``: one flat JSON object, figure name ->
  number, bool, string or null (null = not measured; then a ``<name>_why`` string says why);
* names are snake_case ending in their unit (``_ms``, ``_us``, ``_s``, ``_per_cpu_s``) or, for a
  ratio against a baseline measured in the same run, in ``_vs_<baseline>``;
* a figure that needs a condition (a flight that completed) is simply left out when the condition
  fails, and the condition is reported as its own bool (``route_x2_completed``);
* a figure measured quiet and loaded (loaded = a lockstep benchmark running beside it) carries
  ``_quiet`` / ``_loaded`` in its name;
* the script accepts ``--quick`` (a shorter, noisier run) unless :data:`SCRIPTS` gives other
  quick arguments.

Scripts without a RESULT line yet are read from their ``RATIO name value`` lines (the older
convention), so their ratios still appear. The keys the README table reads are in :data:`FIGURES`;
every other figure is kept in the ``--json`` file.

The table says whether the machine was quiet or loaded: the 1-minute load average before the
first script and after the last, against the CPU count (quiet = under 0.5 per CPU before the run;
the benches' own "loaded" figures are loaded on purpose either way).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import os
import re
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

BENCH = Path(__file__).resolve().parent
QUIET_LOAD_PER_CPU = 0.5
DEFAULT_TIMEOUT_S = 3600.0

# (script, arguments, quick arguments)
SCRIPTS: tuple[tuple[str, tuple[str, ...], tuple[str, ...]], ...] = (
    ("bench_navdata.py", (), ("--n", "2000")),
    ("bench_at.py", (), ("5000",)),
    (
        "bench_emulator.py",
        (),
        ("--seconds", "5", "--realtime", "2", "--modes", "baseline,server,server_rt,gs,gs_rt"),
    ),
    ("bench_lockstep.py", (), ("--quick",)),
    ("bench_tick.py", (), ("--seconds", "40")),
    ("bench_flight_cpu.py", ("--flights", "5", "--against", "3e934b1"), ("--flights", "2", "--no-profile")),
    ("bench_model_backend.py", ("--flights", "6", "--repeat", "2"), ("--flights", "3")),
    ("bench_flightlog.py", (), ("--repeat", "2")),
    ("bench_console.py", (), ("--seconds", "10", "--rounds", "1")),
    ("bench_fuzz.py", (), ("--cases", "2000")),
    ("bench_video.py", (), ("--seconds", "4", "--frames", "150")),
)


@dataclass(frozen=True)
class Figure:
    """One row of the README table: ``key`` of ``script``'s RESULT, shown with ``fmt``."""

    label: str
    script: str
    key: str
    fmt: str = "{:.3g}"
    target: str = ""  # "<op> <value>", e.g. ">= 1" or "< 1.0"; empty: no target
    requires: tuple[str, ...] = ()  # keys of the same RESULT that must be true to report it


FIGURES: tuple[Figure, ...] = (
    Figure(
        "benchmark flights per CPU-second, full protocol stack",
        "bench_flight_cpu",
        "flights_per_cpu_s",
        "{:.2f}",
        ">= 1",
    ),
    Figure(
        "model-level backend flights per CPU-second",
        "bench_model_backend",
        "model_flights_per_cpu_s",
        "{:.1f}",
        ">= 10",
    ),
    Figure("lockstep flight real-time factor (demo navdata)", "bench_lockstep", "lockstep_rtf", "{:.0f}x"),
    Figure(
        "route x2: CPU per metre / x1",
        "bench_lockstep",
        "route_x2_cpu_per_metre_vs_x1",
        "{:.2f}",
        "<= 1.1",
        ("x1_completed", "route_x2_completed"),
    ),
    Figure(
        "route x4: CPU per metre / x1",
        "bench_lockstep",
        "route_x4_cpu_per_metre_vs_x1",
        "{:.2f}",
        "<= 1.1",
        ("x1_completed", "route_x4_completed"),
    ),
    Figure(
        "flight log cost (CPU with log / without)", "bench_flightlog", "log_cost_ratio", "{:.3f}", "<= 1.15"
    ),
    Figure("tick p50, quiet (us)", "bench_tick", "tick_p50_us_quiet", "{:.0f}"),
    Figure("tick p99, quiet (us)", "bench_tick", "tick_p99_us_quiet", "{:.0f}", "< 1000"),
    Figure("tick p50, loaded (us)", "bench_tick", "tick_p50_us_loaded", "{:.0f}"),
    Figure("tick p99, loaded (us)", "bench_tick", "tick_p99_us_loaded", "{:.0f}", "< 1000"),
    Figure(
        "navdata 200 Hz period error p99, emulate --no-realtime (default policy), quiet, send (ms)",
        "bench_emulator",
        "navdata_period_quiet_server_send_p99_ms",
        "{:.3f}",
        "–",
    ),
    Figure(
        "same, quiet, receiver (ms)",
        "bench_emulator",
        "navdata_period_quiet_server_receive_p99_ms",
        "{:.3f}",
        "–",
    ),
    Figure(
        "same, loaded, send (ms)",
        "bench_emulator",
        "navdata_period_loaded_server_send_p99_ms",
        "{:.3f}",
        "–",
    ),
    Figure(
        "same, loaded, receiver (ms)",
        "bench_emulator",
        "navdata_period_loaded_server_receive_p99_ms",
        "{:.3f}",
        "–",
    ),
    Figure(
        "navdata 200 Hz period error p99, emulate (default: SCHED_FIFO where granted), quiet, receiver (ms)",
        "bench_emulator",
        "navdata_period_quiet_server_rt_receive_p99_ms",
        "{:.3f}",
        "< 1",
        ("realtime_fifo_quiet",),
    ),
    Figure(
        "same, emulate default, loaded, send (ms)",
        "bench_emulator",
        "navdata_period_loaded_server_rt_send_p99_ms",
        "{:.3f}",
        "< 1",
        ("realtime_fifo_loaded",),
    ),
    Figure(
        "same, emulate default, loaded, receiver (ms)",
        "bench_emulator",
        "navdata_period_loaded_server_rt_receive_p99_ms",
        "{:.3f}",
        "< 1",
        ("realtime_fifo_loaded",),
    ),
    Figure(
        "same, received by the ground station's DroneBackend at the default policy, loaded (ms)",
        "bench_emulator",
        "navdata_period_loaded_gs_receive_p99_ms",
        "{:.3f}",
        "–",
    ),
    Figure(
        "same, the DroneBackend under fly --realtime, loaded (ms)",
        "bench_emulator",
        "navdata_period_loaded_gs_rt_receive_p99_ms",
        "{:.3f}",
        "–",
    ),
    Figure(
        "emulator lockstep RTF, full navdata 200 Hz",
        "bench_emulator",
        "lockstep_rtf_full",
        "{:.0f}x",
        ">= 100",
    ),
    Figure("AT PCMD build + encode / node-ar-drone", "bench_at", "at_encode_pcmd_vs_node", "{:.2f}", "<= 1"),
    Figure("AT REF build + encode / node-ar-drone", "bench_at", "at_encode_ref_vs_node", "{:.2f}", "<= 1"),
    Figure(
        "AT CONFIG build + encode / node-ar-drone", "bench_at", "at_encode_config_vs_node", "{:.2f}", "<= 1"
    ),
    Figure(
        "AT CONFIG first build (a key never sent before), encode_config (the link's path) / node-ar-drone",
        "bench_at",
        "at_encode_config_first_vs_node",
        "{:.2f}",
        "<= 1",
    ),
    Figure(
        "AT REF first build (new extra bits), encode_ref / node-ar-drone",
        "bench_at",
        "at_encode_ref_new_vs_node",
        "{:.2f}",
        "<= 1",
    ),
    Figure(
        "same CONFIG first build through the frozen Config object / node-ar-drone",
        "bench_at",
        "at_encode_config_first_obj_vs_node",
        "{:.2f}",
        "–",
    ),
    Figure(
        "same REF first build through the frozen Ref object / node-ar-drone",
        "bench_at",
        "at_encode_ref_new_obj_vs_node",
        "{:.2f}",
        "–",
    ),
    Figure(
        "navdata decode, 2120 B packet / node-ar-drone",
        "bench_navdata",
        "navdata_decode_full2120_gps_spliced_vs_node",
        "{:.2f}",
        "<= 0.3",
    ),
    Figure(
        "navdata decode, demo capture / node-ar-drone",
        "bench_navdata",
        "navdata_decode_demo500_vs_node",
        "{:.2f}",
    ),
)

_RATIO = re.compile(r"^RATIO\s+(\S+)\s+(-?[0-9.]+(?:e-?[0-9]+)?)")
_TARGET = re.compile(r"^(>=|<=|<|>)\s*(-?[0-9.]+)$")


@dataclass
class ScriptRun:
    """What one script gave: its status and its figures."""

    script: str
    status: str  # "ok", "absent", "failed", "timeout", "skipped"
    note: str = ""
    result: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0
    load_before: float = math.nan


@dataclass
class Machine:
    """The machine's state over the run (the table's header says quiet or loaded from it)."""

    cpus: int
    load_before: float
    load_after: float
    started: str

    @property
    def quiet(self) -> bool:
        return self.load_before < QUIET_LOAD_PER_CPU * self.cpus


def parse_output(stdout: str) -> tuple[dict[str, Any], str]:
    """The figures in a script's stdout: its last ``RESULT {json}`` line, else its RATIO lines.

    Returns (figures, note); the note says which convention was read or what was wrong.
    """
    lines = [line for line in stdout.splitlines() if line.strip()]
    for line in reversed(lines):
        if line.startswith("RESULT "):
            try:
                data = json.loads(line.removeprefix("RESULT "))
            except json.JSONDecodeError as exc:
                return {}, f"RESULT line is not JSON ({exc.msg})"
            if not isinstance(data, dict):
                return {}, "RESULT line is not a JSON object"
            return data, "" if line is lines[-1] else "RESULT was not the last line"
    ratios: dict[str, Any] = {}
    for line in lines:
        m = _RATIO.match(line)
        if m:
            ratios[m.group(1)] = float(m.group(2))
    return ratios, "no RESULT line: read its RATIO lines" if ratios else "no RESULT line"


def run_script(script: str, args: tuple[str, ...], timeout_s: float) -> ScriptRun:
    """Run one bench script (echoing its output) and collect its figures."""
    path = BENCH / script
    load = os.getloadavg()[0]
    if not path.is_file():
        return ScriptRun(script, "absent", f"{script} is not in this checkout", load_before=load)
    cmd = [sys.executable, str(path), *args]
    print(f"=== {script} {' '.join(args)}".rstrip(), flush=True)
    start = time.perf_counter()
    try:
        proc = subprocess.run(
            cmd, capture_output=True, text=True, check=False, cwd=BENCH.parent, timeout=timeout_s
        )
    except subprocess.TimeoutExpired:
        return ScriptRun(script, "timeout", f"killed after {timeout_s:.0f} s", {}, timeout_s, load)
    seconds = time.perf_counter() - start
    print(proc.stdout, end="" if proc.stdout.endswith("\n") else "\n", flush=True)
    result, note = parse_output(proc.stdout)
    if proc.returncode != 0:
        tail = " | ".join(proc.stderr.strip().splitlines()[-3:])
        return ScriptRun(script, "failed", f"exit {proc.returncode}: {tail}", result, seconds, load)
    return ScriptRun(script, "ok", note, result, seconds, load)


def _target_met(value: float, target: str) -> bool | None:
    m = _TARGET.match(target.strip())
    if not m:
        return None
    op, bound = m.group(1), float(m.group(2))
    return {">=": value >= bound, "<=": value <= bound, "<": value < bound, ">": value > bound}[op]


def figure_cell(fig: Figure, runs: dict[str, ScriptRun]) -> tuple[str, str]:
    """(value, status) cells of one figure: the value, or why it is not reported."""
    run = runs.get(fig.script)
    if run is None:
        return "–", "not run"
    if run.status == "skipped":
        return "–", f"not run ({run.note})"
    if run.status == "absent":
        return "–", f"not measured ({fig.script}.py absent)"
    if run.status in ("failed", "timeout"):
        return "–", f"not reported ({fig.script} {run.status})"
    unmet = [k for k in fig.requires if run.result.get(k) is not True]
    if unmet:
        said = (f"{k} {run.result[k]}" if k in run.result else f"no {k}" for k in unmet)
        return "–", f"not reported ({', '.join(said)})"
    value = run.result.get(fig.key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        why = run.result.get(f"{fig.key}_why")
        return "–", f"not reported ({why or 'no such figure in its RESULT'})"
    text = fig.fmt.format(value)
    if not fig.target:
        return text, ""
    met = _target_met(float(value), fig.target)
    return text, "" if met is None else ("met" if met else "missed")


def render_table(runs: dict[str, ScriptRun], machine: Machine) -> str:
    """The README's performance table (Markdown) from one run's results."""
    state = "quiet" if machine.quiet else "loaded"
    lines = [
        f"Measured {machine.started} on {machine.cpus} CPUs, one `bench/run_all.py` run; machine "
        f"**{state}** (1-min load average {machine.load_before:.2f} before the run, "
        f"{machine.load_after:.2f} after; quiet = under {QUIET_LOAD_PER_CPU} per CPU before). "
        '"Loaded" rows run a lockstep benchmark beside the measurement on purpose.',
        "",
        "| figure | value | target | status | script |",
        "|---|---|---|---|---|",
    ]
    for fig in FIGURES:
        value, status = figure_cell(fig, runs)
        lines.append(f"| {fig.label} | {value} | {fig.target or '–'} | {status or '–'} | {fig.script} |")
    notes = [
        f"- {r.script}: {r.status}{f' ({r.note})' if r.note else ''}"
        for r in runs.values()
        if r.status != "skipped" and (r.status != "ok" or r.note)
    ]
    if notes:
        lines += ["", "Notes:", *notes]
    return "\n".join(lines) + "\n"


def save(path: Path, runs: dict[str, ScriptRun], machine: Machine) -> None:
    data = {"machine": asdict(machine), "runs": {k: asdict(v) for k, v in runs.items()}}
    path.write_text(json.dumps(data, indent=1, default=str) + "\n", encoding="utf-8")


def load(path: Path) -> tuple[dict[str, ScriptRun], Machine]:
    data = json.loads(path.read_text(encoding="utf-8"))
    runs = {k: ScriptRun(**v) for k, v in data["runs"].items()}
    return runs, Machine(**data["machine"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs (noisier figures)")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run only these scripts (e.g. bench_tick)")
    ap.add_argument("--table", type=Path, help="also write the Markdown performance table here")
    ap.add_argument("--json", type=Path, help="write every script's figures and status here")
    ap.add_argument("--from-json", type=Path, help="render the table of a saved --json run (runs nothing)")
    ap.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, help="seconds per script")
    a = ap.parse_args(argv)
    for opt in ("table", "json"):
        target = getattr(a, opt)
        if target is not None and not target.parent.is_dir():
            ap.error(f"argument --{opt}: folder {target.parent} does not exist")
    if a.from_json is not None:
        try:
            runs, machine = load(a.from_json)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            ap.error(f"argument --from-json: cannot read a run_all result from {a.from_json}: {exc}")
        table = render_table(runs, machine)
        print(table, end="")
        if a.table is not None:
            a.table.write_text(table, encoding="utf-8")
        return 0
    cpus = os.cpu_count() or 1
    machine = Machine(
        cpus, os.getloadavg()[0], math.nan, dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    )
    runs: dict[str, ScriptRun] = {}
    for script, args, quick in SCRIPTS:
        name = script.removesuffix(".py")
        if a.only and name not in a.only and script not in a.only:
            runs[name] = ScriptRun(script, "skipped", "not in --only")
            continue
        run = run_script(script, quick if a.quick else args, a.timeout)
        runs[name] = run
        if run.status != "ok":
            print(f"--- {script}: {run.status} {run.note}", flush=True)
    machine.load_after = os.getloadavg()[0]
    print("=== summary")
    for run in runs.values():
        if run.status != "skipped":
            print(
                f"{run.script:24s} {run.status:8s} {run.seconds:7.1f} s"
                f"  load {run.load_before:.2f}  {run.note}"
            )
    table = render_table(runs, machine)
    print("=== performance table (README)")
    print(table, end="")
    if a.table is not None:
        a.table.write_text(table, encoding="utf-8")
    if a.json is not None:
        save(a.json, runs, machine)
    return sum(1 for r in runs.values() if r.status in ("failed", "timeout"))


if __name__ == "__main__":
    raise SystemExit(main())
