"""Benchmark of the AT codec: one REF+PCMD datagram per control tick, encode and decode.

Run: ``python bench/bench_at.py [iterations] [--node-prefix DIR]`` (DIR holds
``node_modules/ar-drone``, 0.3.3; default ``.peers/node``). Two baselines, timed in the same run with the same
iteration count, so the printed ratios (ours / baseline) are comparable across machines:

- a naive inline f-string + struct implementation of the same datagram;
- node-ar-drone 0.3.3's own encoder (``AtCommandCreator`` + ``AtCommand.serialize``, run by
  ``node_encode_at.js`` from ``.peers/node``), building and encoding one PCMD, REF or CONFIG per
  call as a client does per tick (REF and CONFIG are interned, so those rows are a command re-sent;
  CONFIG_NEW builds one never seen before). Both sides are timed in windows of ``WINDOW`` calls and the best
  window is kept, so time descheduled on a loaded machine is not counted; node is timed on its
  string (the stricter baseline) and, as its UdpControl sends it, on ``Buffer`` bytes too.

Nothing here is asserted.
"""

from __future__ import annotations

import json
import shutil
import struct
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

# The checkout this script lives in, not whichever copy the venv has installed.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from ardrone_proto.at import AtEncoder, Config, Pcmd, Ref, decode_datagram

ROLL, PITCH, GAZ, YAW = 0.1, -0.25, 0.0, 0.5
WINDOW = 500
ROUNDS = 3
NODE_PREFIX = Path(__file__).resolve().parent.parent / ".peers" / "node"
NODE_DRIVER = Path(__file__).resolve().parent / "node_encode_at.js"
CONFIG_VALUES = tuple(str(1000 + i) for i in range(1000))  # as node_encode_at.js's values


def _best_window_ns(fn: Callable[[int], object], iterations: int, window: int = WINDOW) -> float:
    """Best ns/call over windows of ``window`` calls, as node_encode_at.js measures node."""
    for i in range(min(iterations, 2000)):
        fn(i)
    best = float("inf")
    for done in range(0, iterations, window):
        start = time.perf_counter_ns()
        for i in range(done, done + window):
            fn(i)
        best = min(best, (time.perf_counter_ns() - start) / window)
    return best


def node_encode_ns(iterations: int, prefix: Path, window: int = WINDOW) -> dict[str, dict[str, object]]:
    """node-ar-drone's figures per case (PCMD, REF, CONFIG); empty when node or the module is absent."""
    module = prefix / "node_modules" / "ar-drone" / "lib" / "control" / "AtCommandCreator.js"
    if shutil.which("node") is None or not module.exists():
        print(f"node or {module} absent: skipping the node-ar-drone comparison", file=sys.stderr)
        return {}
    out = subprocess.run(
        ["node", str(NODE_DRIVER), str(prefix), str(iterations), str(window)],
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    rows = [json.loads(line) for line in out.stdout.splitlines() if line.strip()]
    return {str(r["case"]): r for r in rows}


def _best_ns_per_call(fn: Callable[[int], object], iterations: int, repeats: int = 5) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter_ns()
        for i in range(iterations):
            fn(i)
        best = min(best, (time.perf_counter_ns() - start) / iterations)
    return best


def _naive_f2i(x: float) -> int:
    value: int = struct.unpack("<i", struct.pack("<f", x))[0]
    return value


def naive_encode(seq: int) -> bytes:
    return (
        f"AT*REF={seq},290718208\r"
        f"AT*PCMD={seq + 1},1,{_naive_f2i(ROLL)},{_naive_f2i(PITCH)},{_naive_f2i(GAZ)},{_naive_f2i(YAW)}\r"
    ).encode("ascii")


def naive_decode(data: bytes) -> list[tuple[str, int, list[object]]]:
    out: list[tuple[str, int, list[object]]] = []
    for line in data.decode("ascii").split("\r"):
        if not line:
            continue
        name, _, rest = line[3:].partition("=")
        fields = rest.split(",")
        ints = [int(f) for f in fields[1:]]
        args: list[object] = list(ints)
        if name == "PCMD":
            args = [ints[0], *(struct.unpack("<f", struct.pack("<i", a))[0] for a in ints[1:])]
        out.append((name, int(fields[0]), args))
    return out


def main(argv: list[str]) -> int:
    prefix = NODE_PREFIX
    if "--node-prefix" in argv:
        at = argv.index("--node-prefix")
        if at + 1 >= len(argv):
            print("--node-prefix needs a directory", file=sys.stderr)
            return 2
        prefix = Path(argv[at + 1])
        argv = argv[:at] + argv[at + 2 :]
    iterations = int(argv[1]) if len(argv) > 1 else 20000
    iterations = max(WINDOW, iterations // WINDOW * WINDOW)
    encoder = AtEncoder()
    ref = Ref(takeoff=True)
    pcmd = Pcmd.progressive(ROLL, PITCH, GAZ, YAW)

    datagram = encoder.encode([ref, pcmd])[0]
    assert datagram == naive_encode(1), (datagram, naive_encode(1))  # same bytes, or the race is unfair
    decoded = decode_datagram(datagram)
    assert not decoded.errors and [sc.command for sc in decoded.commands] == [ref, pcmd]

    def ours_encode(_: int) -> object:
        return encoder.encode([ref, pcmd])

    def ours_encode_build(_: int) -> object:
        return encoder.encode([Ref(takeoff=True), Pcmd.progressive(ROLL, PITCH, GAZ, YAW)])

    def ours_decode(_: int) -> object:
        return decode_datagram(datagram)

    def base_encode(i: int) -> object:
        return naive_encode(i)

    def base_decode(_: int) -> object:
        return naive_decode(datagram)

    rows = [
        ("encode REF+PCMD (commands built once)", ours_encode, base_encode),
        ("encode REF+PCMD (commands built per call)", ours_encode_build, base_encode),
        ("decode REF+PCMD datagram", ours_decode, base_decode),
    ]
    print(f"AT codec benchmark, {iterations} calls x 5 repeats (best), datagram {len(datagram)} bytes")
    print(f"{'case':45s} {'ours ns/call':>13s} {'baseline ns/call':>17s} {'ratio':>7s}")
    for label, ours, base in rows:
        t_ours = _best_ns_per_call(ours, iterations)
        t_base = _best_ns_per_call(base, iterations)
        print(f"{label:45s} {t_ours:13.0f} {t_base:17.0f} {t_ours / t_base:7.2f}")
    _versus_node(iterations, prefix)
    return 0


def _versus_node(iterations: int, prefix: Path) -> None:
    encoder = AtEncoder()
    # Node's pcmd({right, back, up, clockwise}) gives the same four values on the wire.
    ours: dict[str, Callable[[int], object]] = {
        "PCMD": lambda _: encoder.encode([Pcmd.progressive(ROLL, PITCH, GAZ, YAW)]),
        "REF": lambda _: encoder.encode([Ref(takeoff=True)]),
        "CONFIG": lambda _: encoder.encode([Config("general:navdata_demo", "TRUE")]),
        # REF and CONFIG are interned: the rows above are what a re-sent command costs; this one
        # builds a CONFIG never seen before (1000 values, more than the intern cache holds).
        "CONFIG_NEW": lambda i: encoder.encode([Config("control:altitude_max", CONFIG_VALUES[i % 1000])]),
    }
    # Node and Python alternate, ROUNDS times, best of each: load on a shared machine comes and
    # goes, and both sides should see the same moments.
    node: dict[str, dict[str, float]] = {}
    t_ours: dict[str, float] = {}
    for _ in range(ROUNDS):
        rows = node_encode_ns(iterations, prefix)
        if not rows:
            return
        for name, row in rows.items():
            best = node.setdefault(name, {"str": float("inf"), "buf": float("inf")})
            best["str"] = min(best["str"], float(row["ns_per_call"]))
            best["buf"] = min(best["buf"], float(row["buffer_ns_per_call"]))
        for name, fn in ours.items():
            t_ours[name] = min(t_ours.get(name, float("inf")), _best_window_ns(fn, iterations))
    print(
        f"\nbuild + encode one command vs node-ar-drone 0.3.3, {iterations} calls, best window of {WINDOW},"
        f" best of {ROUNDS} alternating rounds"
    )
    header = f"{'command':8s} {'ours ns':>9s} {'node ns':>9s} {'node+Buffer':>12s} {'ours/node':>10s}"
    print(f"{header} {'ours/node+Buffer':>17s}")
    for name in ours:
        t, n_str, n_buf = t_ours[name], node[name]["str"], node[name]["buf"]
        print(f"{name:8s} {t:9.0f} {n_str:9.0f} {n_buf:12.0f} {t / n_str:10.2f} {t / n_buf:17.2f}")
    for name in ours:
        t, n_str, n_buf = t_ours[name], node[name]["str"], node[name]["buf"]
        print(f"RATIO at_encode_{name.lower()}_vs_node {t / n_str:.3f} (vs node + Buffer {t / n_buf:.3f})")


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
