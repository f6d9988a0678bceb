"""Benchmark of the AT codec: one REF+PCMD datagram per control tick, encode and decode.

Run: ``python bench/bench_at.py [iterations]``. The baseline is a naive inline f-string + struct
implementation of the same datagram, timed in the same run with the same iteration count, so the
printed ratio (ours / baseline) is comparable across machines. Nothing here is asserted.
"""

from __future__ import annotations

import struct
import sys
import time
from collections.abc import Callable
from pathlib import Path

try:
    from ardrone_proto.at import AtEncoder, Pcmd, Ref, decode_datagram
except ImportError:  # run from a checkout without installing the package
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from ardrone_proto.at import AtEncoder, Pcmd, Ref, decode_datagram

ROLL, PITCH, GAZ, YAW = 0.1, -0.25, 0.0, 0.5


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
    iterations = int(argv[1]) if len(argv) > 1 else 20000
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
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
