"""Benchmark of the AT codec: one REF+PCMD datagram per control tick, encode and decode.

Run: ``python bench/bench_at.py [iterations] [--node-prefix DIR]`` (DIR holds
``node_modules/ar-drone``, 0.3.3; default ``.peers/node``). Two baselines, timed in the same run with the same
iteration count, so the printed ratios (ours / baseline) are comparable across machines:

- a naive inline f-string + struct implementation of the same datagram;
- node-ar-drone 0.3.3's own encoder, run by ``node_encode_at.js``, building and encoding one PCMD,
  REF or CONFIG per call as a client does per tick, two ways (see :data:`ROWS`):
  *serialize* (``creator.ref({fly: true}).serialize(seq)`` then ``Buffer.from``, against our
  ``encode_command(Ref(takeoff=True), seq)``: the same work, bytes out) and *sequencer* (node's
  ``UdpControl`` ``ref(); flush()`` with a socket stub, against our ``encoder.encode([...])``).
  REF and CONFIG are interned, so those rows are a command re-sent; the first builds are
  CONFIG_NEW (one key, a value never seen before), CONFIG_FIRST (a distinct key/value pair per
  call, every registry key with values in its own format: a ground station's start-up),
  PCMD_NEW (new values per call) and REF_NEW (other_bits never seen before; node builds every REF
  afresh, so its side is its REF). Node is given the same CONFIG pairs and PCMD values (a JSON
  file) and the bytes of both sides are compared before timing. Both sides run the statement
  inline in the timed loop (``timeit``'s way; node's JIT inlines its closure), in windows of
  ``WINDOW`` calls with the best window of a round kept (time descheduled on a loaded machine is
  not counted); node and Python alternate ``ROUNDS`` times and the medians over the rounds are
  printed, ratios taken within a round.

The last line is ``RESULT {json}`` (``at_encode_<cmd>_vs_node`` is the serialize ratio against
node's Buffer: the like-for-like figure). Nothing here is asserted.
"""

from __future__ import annotations

import json
import math
import shutil
import statistics
import struct
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

# The checkout this script lives in, not whichever copy the venv has installed.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from ardrone_proto.at import (
    AtEncoder,
    Config,
    Pcmd,
    Ref,
    decode_datagram,
    encode_command,
    encode_config,
    encode_ref,
)
from ardrone_proto.config import CONFIG_KEYS, format_value

ROLL, PITCH, GAZ, YAW = 0.1, -0.25, 0.0, 0.5
WINDOW = 500
ROUNDS = 5
NODE_PREFIX = Path(__file__).resolve().parent.parent / ".peers" / "node"
NODE_DRIVER = Path(__file__).resolve().parent / "node_encode_at.js"
CONFIG_VALUES = tuple(str(1000 + i) for i in range(1000))  # as node_encode_at.js's values


def _config_pairs(per_key: int = 8) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Distinct (key, value) pairs a ground station could send: every registry key, ``per_key``
    values each in the key's own text format (ints, TRUE/FALSE, ``%.7e`` floats, ``{ a b c }``
    vectors, ids and names), interleaved so that consecutive calls differ in key. More pairs
    than the intern cache holds, so in the timed loop every CONFIG is a first build."""
    seen: set[tuple[str, str]] = set()
    keys: list[str] = []
    values: list[str] = []
    for j in range(per_key):
        for key, spec in CONFIG_KEYS.items():
            d = spec.default
            if spec.type == "bool":
                value = "TRUE" if j % 2 else "FALSE"
            elif spec.type == "int":
                value = format_value(key, int(d) + 7 * j)  # type: ignore[arg-type]
            elif spec.type == "float":
                value = format_value(key, float(d) + 0.013 * j)  # type: ignore[arg-type]
            elif spec.type == "vector":
                value = format_value(key, tuple(float(x) + 0.5 * j for x in d))  # type: ignore[union-attr]
            elif key.endswith("_id"):
                value = f"{0x3A9E1F00 + 977 * j:08x}"  # multiconfig ids: 8 hex digits
            else:
                value = f"{d} {j}" if d else f"ground station {j}"
            if (key, value) not in seen:
                seen.add((key, value))
                keys.append(key)
                values.append(value)
    return tuple(keys), tuple(values)


CONFIG_FIRST_KEYS, CONFIG_FIRST_VALUES = _config_pairs()
# PCMD_NEW: 1000 distinct quadruples in [-1, 1] (no zeros: node prints no flag for an empty pcmd).
PCMD_NEW_VALUES = tuple(
    tuple(
        round(((i * m + o) % 1999 - 999) / 1000.0, 3) or 0.001
        for m, o in ((37, 11), (53, 7), (71, 3), (89, 5))
    )
    for i in range(1000)
)
PR, PP, PG, PY = (tuple(v[k] for v in PCMD_NEW_VALUES) for k in range(4))
# REF_NEW: 1024 distinct other_bits (bits 0-7 and 10-11: none of the fields' or the base's).
REF_OTHER = tuple((i % 256) | ((i // 256) % 4) << 10 for i in range(1024))


def _tables_file() -> Path:
    """The inputs node_encode_at.js reads, so that both sides encode the same commands."""
    import tempfile

    tables = {
        "config_keys": CONFIG_FIRST_KEYS,
        "config_values": CONFIG_FIRST_VALUES,
        "pcmd_roll": PR,
        "pcmd_pitch": PP,
        "pcmd_gaz": PG,
        "pcmd_yaw": PY,
    }
    fd, name = tempfile.mkstemp(prefix="bench_at_", suffix=".json")
    with open(fd, "w", encoding="utf-8") as f:
        json.dump(tables, f)
    return Path(name)


def node_encode_ns(iterations: int, prefix: Path, window: int = WINDOW) -> dict[str, dict[str, object]]:
    """node-ar-drone's figures per case (PCMD, REF, CONFIG); empty when node or the module is absent."""
    module = prefix / "node_modules" / "ar-drone" / "lib" / "control" / "AtCommandCreator.js"
    if shutil.which("node") is None or not module.exists():
        print(f"node or {module} absent: skipping the node-ar-drone comparison", file=sys.stderr)
        return {}
    tables = _tables_file()
    try:
        out = subprocess.run(
            ["node", str(NODE_DRIVER), str(prefix), str(iterations), str(window), str(tables)],
            capture_output=True,
            text=True,
            timeout=600,
            check=True,
        )
    finally:
        tables.unlink()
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
    figures = _versus_node(iterations, prefix)
    print("RESULT " + json.dumps({k: round(v, 4) for k, v in figures.items()}))
    return 0


def _inline_loop(stmt: str, env: dict[str, object]) -> Callable[[int, int], None]:
    """``stmt`` compiled into a loop over ``i`` (as ``timeit`` does): no Python call per command
    but the ones the statement makes. Node's closure is inlined by its JIT, so on both sides the
    timed loop holds the statement's own work only."""
    src = f"def _loop(_start, _n):\n    for i in range(_start, _start + _n):\n        {stmt}\n"
    scope: dict[str, object] = dict(env)
    exec(compile(src, f"<bench {stmt}>", "exec"), scope)
    loop = scope["_loop"]
    assert callable(loop)
    return loop  # type: ignore[return-value]


def _best_window_loop_ns(loop: Callable[[int, int], None], iterations: int, window: int = WINDOW) -> float:
    """Best ns/call over windows of ``window`` calls of an inline loop (node_encode_at.js's way)."""
    loop(0, min(iterations, 2000))
    best = float("inf")
    for done in range(0, iterations, window):
        start = time.perf_counter_ns()
        loop(done, window)
        best = min(best, (time.perf_counter_ns() - start) / window)
    return best


# What a user writes to build and encode one command, ours beside node-ar-drone's (bench/node_encode_at.js):
# - serialize: build the command, encode it with the sequence number given, get the bytes;
#   node: ``creator.ref({fly: true}).serialize(seq)`` then ``Buffer.from`` (what UdpControl sends);
#   ours: the path the ground station sends that command with.
# - sequencer: build, number and pack into a datagram; node: ``control.ref({fly: true});
#   control.flush()`` (UdpControl, with a socket stub); ours: the link's ``AtEncoder`` call.
#   Node has no such figure for CONFIG (UdpControl waits for the drone's ack after one).
# - TICK is a control tick: REF then PCMD, one datagram (node: both serialized, concatenated).
# Each row: (node's case, our serialize statement, our sequencer statement).
# - PCMD, REF, TICK: the command objects (the runner builds a Pcmd per tick; the link's REF is one
#   of the eight shared Ref instances; both go to the link's encoder as objects, which the model
#   backend's tap needs).
# - CONFIG rows: encode_config / AtEncoder.encode_config from the key and value, no Config built:
#   what DroneLink sends every CONFIG with (and check_config what configure() validates with).
# - REF_NEW: encode_ref (the link never sends extra bits; a client that does can use it). Its
#   sequencer has no direct path: encoder.encode of the object.
# - *_OBJ rows: the same commands through the frozen objects, ``encode_command(Config(k, v), seq)``
#   (interned: CONFIG_OBJ is a re-sent one; the _NEW / _FIRST ones are first builds).
ROWS: dict[str, tuple[str, str, str]] = {
    # Node's pcmd({right, back, up, clockwise}) gives the same four values on the wire.
    "PCMD": (
        "PCMD",
        "encode_command(Pcmd.progressive(ROLL, PITCH, GAZ, YAW), i)",
        "encoder.encode([Pcmd.progressive(ROLL, PITCH, GAZ, YAW)])",
    ),
    "REF": ("REF", "encode_command(Ref(takeoff=True), i)", "encoder.encode([Ref(takeoff=True)])"),
    # A CONFIG re-sent (the same pair every call).
    "CONFIG": (
        "CONFIG",
        'encode_config("general:navdata_demo", "TRUE", i)',
        'encoder.encode_config("general:navdata_demo", "TRUE")',
    ),
    # A CONFIG of one key with a value never sent before (1000 values).
    "CONFIG_NEW": (
        "CONFIG_NEW",
        'encode_config("control:altitude_max", CONFIG_VALUES[i % 1000], i)',
        'encoder.encode_config("control:altitude_max", CONFIG_VALUES[i % 1000])',
    ),
    # A CONFIG never sent before, the key changing too: a distinct pair per call, every registry
    # key with values in its own format; node: creator.config(key, value).serialize(seq), same pairs.
    "CONFIG_FIRST": (
        "CONFIG_FIRST",
        "encode_config(CK[i % NP], CV[i % NP], i)",
        "encoder.encode_config(CK[i % NP], CV[i % NP])",
    ),
    # A PCMD with new values per call (1000 quadruples; node's pcmd on the same values).
    "PCMD_NEW": (
        "PCMD_NEW",
        "encode_command(Pcmd.progressive(PR[i % 1000], PP[i % 1000], PG[i % 1000], PY[i % 1000]), i)",
        "encoder.encode([Pcmd.progressive(PR[i % 1000], PP[i % 1000], PG[i % 1000], PY[i % 1000])])",
    ),
    # A REF with extra bits never sent before (1024 distinct other_bits); node has no such bits
    # and builds every REF afresh, so its side is its REF row.
    "REF_NEW": (
        "REF_NEW",
        "encode_ref(i, takeoff=True, other_bits=REF_OTHER[i % 1024])",
        "encoder.encode([Ref(takeoff=True, other_bits=REF_OTHER[i % 1024])])",
    ),
    "TICK": (
        "TICK",
        "encode_command(Ref(takeoff=True), i)"
        " + encode_command(Pcmd.progressive(ROLL, PITCH, GAZ, YAW), i + 1)",
        "encoder.encode([Ref(takeoff=True), Pcmd.progressive(ROLL, PITCH, GAZ, YAW)])",
    ),
    # The frozen-object API on the same inputs (more distinct inputs than the intern cache holds,
    # so every call of the _NEW / _FIRST rows is a first build).
    "CONFIG_OBJ": (
        "CONFIG",
        'encode_command(Config("general:navdata_demo", "TRUE"), i)',
        'encoder.encode([Config("general:navdata_demo", "TRUE")])',
    ),
    "CONFIG_NEW_OBJ": (
        "CONFIG_NEW",
        'encode_command(Config("control:altitude_max", CONFIG_VALUES[i % 1000]), i)',
        'encoder.encode([Config("control:altitude_max", CONFIG_VALUES[i % 1000])])',
    ),
    "CONFIG_FIRST_OBJ": (
        "CONFIG_FIRST",
        "encode_command(Config(CK[i % NP], CV[i % NP]), i)",
        "encoder.encode([Config(CK[i % NP], CV[i % NP])])",
    ),
    "REF_NEW_OBJ": (
        "REF_NEW",
        "encode_command(Ref(takeoff=True, other_bits=REF_OTHER[i % 1024]), i)",
        "encoder.encode([Ref(takeoff=True, other_bits=REF_OTHER[i % 1024])])",
    ),
}
# Rows whose bytes must equal node's (its wire at seq 1): PCMD and CONFIG. Node-ar-drone 0.3.3's
# REF word carries only bits 8 and 9 (``AT*REF=1,512``), not the base 0x11540000 the SDK sets, so
# the REF rows (and TICK) differ by the base's digits: the same work, nine more bytes on our side.
NODE_BYTES = tuple(name for name, (case, _, _) in ROWS.items() if "REF" not in case and case != "TICK")


def _check_bytes(env: dict[str, object], calls: int = 1024) -> list[str]:
    """Every direct row against its object row on every input: the same bytes (node is compared
    per round); the mismatches, empty when all agree."""
    bad: list[str] = []
    for name, (_, stmt, _) in ROWS.items():
        if not name.endswith("_OBJ"):
            continue
        direct = name[: -len("_OBJ")]
        outs: list[list[bytes]] = []
        for s in (ROWS[direct][1], stmt):
            got: list[bytes] = []
            _inline_loop(f"out.append({s})", {**env, "out": got})(0, calls)
            outs.append(got)
        if outs[0] != outs[1]:
            i = next(k for k, (a, b) in enumerate(zip(*outs, strict=True)) if a != b)
            bad.append(f"{direct} vs {name} at call {i}: {outs[0][i]!r} != {outs[1][i]!r}")
    return bad


def _median(values: list[float]) -> float:
    return statistics.median(values) if values else math.nan


def _versus_node(iterations: int, prefix: Path) -> dict[str, float]:
    env: dict[str, object] = {
        "encode_command": encode_command,
        "encode_config": encode_config,
        "encode_ref": encode_ref,
        "encoder": AtEncoder(),
        "Pcmd": Pcmd,
        "Ref": Ref,
        "Config": Config,
        "ROLL": ROLL,
        "PITCH": PITCH,
        "GAZ": GAZ,
        "YAW": YAW,
        "CONFIG_VALUES": CONFIG_VALUES,
        "CK": CONFIG_FIRST_KEYS,
        "CV": CONFIG_FIRST_VALUES,
        "NP": len(CONFIG_FIRST_KEYS),
        "PR": PR,
        "PP": PP,
        "PG": PG,
        "PY": PY,
        "REF_OTHER": REF_OTHER,
    }
    bad = _check_bytes(env)
    if bad:
        print("\n".join(["direct and object paths differ:", *bad]), file=sys.stderr)
        raise SystemExit(1)
    ser = {name: _inline_loop(stmt, env) for name, (_, stmt, _) in ROWS.items()}
    seqr = {name: _inline_loop(stmt, env) for name, (_, _, stmt) in ROWS.items()}
    # Node and Python alternate, ROUNDS times; each round keeps each side's best window (time
    # descheduled on a loaded machine is not counted) and the figures are the medians over the
    # rounds, ratios taken within a round (both sides saw the same moments of the load).
    per: dict[str, dict[str, list[float]]] = {}
    for _ in range(ROUNDS):
        rows = node_encode_ns(iterations, prefix)
        if not rows:
            return {}
        for name in NODE_BYTES:
            # The same bytes on both sides, or the race is unfair (node's wire: its seq 1).
            ours = _inline_loop(f"out.append({ROWS[name][1]})", {**env, "out": (got := [])})
            ours(1, 1)
            if got[0].decode("ascii") != rows[ROWS[name][0]]["wire"]:
                print(f"{name}: ours {got[0]!r} != node {rows[ROWS[name][0]]['wire']!r}", file=sys.stderr)
                raise SystemExit(1)
        for name, (case, _, _) in ROWS.items():
            r = per.setdefault(name, {})
            row = rows[case]
            t_ser = _best_window_loop_ns(ser[name], iterations)
            t_seq = _best_window_loop_ns(seqr[name], iterations)
            n_str, n_buf = float(row["ns_per_call"]), float(row["buffer_ns_per_call"])  # type: ignore[arg-type]
            figures = {
                "ser": t_ser,
                "seq": t_seq,
                "str": n_str,
                "buf": n_buf,
                "ser/buf": t_ser / n_buf,
                "ser/str": t_ser / n_str,
                "seq/buf": t_seq / n_buf,
            }
            if "udpcontrol_ns_per_call" in row:
                n_udp = float(row["udpcontrol_ns_per_call"])  # type: ignore[arg-type]
                figures.update({"udp": n_udp, "seq/udp": t_seq / n_udp})
            for key, value in figures.items():
                r.setdefault(key, []).append(value)
    med = {name: {key: _median(v) for key, v in r.items()} for name, r in per.items()}
    print(
        f"\nbuild + encode one command vs node-ar-drone 0.3.3, {iterations} calls per round, best window of"
        f" {WINDOW} per round, medians of {ROUNDS} alternating rounds (ratios within a round)"
    )
    print("  ser: ours encode_command(Ref(takeoff=True), seq) | node creator.ref({fly: true}).serialize(seq)")
    print("       (CONFIG: encode_config(key, value, seq); REF_NEW: encode_ref(seq, ...); *_OBJ: objects)")
    print("  seq: ours encoder.encode([Ref(takeoff=True)])     | node UdpControl ref({fly: true}); flush()")
    print("       (CONFIG: encoder.encode_config(key, value), what the link sends a CONFIG with)")
    columns = ("ours ser", "ours seq", "node str", "node+Buf", "node udp")
    ratios = ("ser/node+Buf", "seq/node udp", "seq/node+Buf", "ser/node str")
    print(
        f"{'command':16s} "
        + " ".join(f"{c:>9s}" for c in columns)
        + " "
        + " ".join(f"{c:>13s}" for c in ratios)
    )
    for name, m in med.items():
        udp, seq_udp = m.get("udp", math.nan), m.get("seq/udp", math.nan)
        print(
            f"{name:16s} {m['ser']:9.0f} {m['seq']:9.0f} {m['str']:9.0f} {m['buf']:9.0f} {udp:9.0f}"
            f" {m['ser/buf']:13.2f} {seq_udp:13.2f} {m['seq/buf']:13.2f} {m['ser/str']:13.2f}"
        )
    out: dict[str, float] = {}
    for name, m in med.items():
        key = name.lower()
        # The like-for-like figure: the same work on both sides, bytes out (node's Buffer).
        out[f"at_encode_{key}_vs_node"] = m["ser/buf"]
        out[f"at_encode_{key}_vs_node_string"] = m["ser/str"]
        out[f"at_sequencer_{key}_vs_node_serialize"] = m["seq/buf"]
        if "seq/udp" in m:
            out[f"at_sequencer_{key}_vs_node_udpcontrol"] = m["seq/udp"]
        out[f"at_encode_{key}_ns"] = m["ser"]
        out[f"at_sequencer_{key}_ns"] = m["seq"]
        out[f"node_serialize_buffer_{key}_ns"] = m["buf"]
    for name, value in out.items():
        if "_vs_" in name:
            print(f"RATIO {name} {value:.3f}")
    return out


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
