"""Navdata decode speed: this project's decoder versus node-ar-drone 0.3.3's parseNavdata.

Both decoders get the same bytes in the same run:

- ``demo 500 B``: the real demo-mode capture ``navdata_demo_flying.bin``;
- ``full 1916 B``: the real full-mode SDK 2.0 capture ``navdata_full_sdk20.bin`` (tags 0..27, tag 27
  the 12-byte zimmu_3000 block). node-ar-drone 0.3.3 throws on it (it reads tag 27 as the fw 2.4.8
  GPS block), so only our figure is printed;
- ``full+GPS 2120 B``: the same real capture with its tag 27 replaced, byte for byte, by a 216-byte
  block laid out as fw 2.4.8's ``navdata_gps_t`` (Parrot's later ``navdata_common.h``, as packaged in
  AutonomyLab/ardronelib; ``../shared/reference/ardrone-protocol.md`` section 3.5), and the
  checksum recomputed. Every other byte is the capture's. It is NOT a fw 2.4.8 capture:
  ``../shared`` holds none, and the GPS values are ours (a plugged receiver with an 8-satellite
  fix). A real 2.4.8 full packet would also carry pwm 92 B and tags 28/29.

Our decoder checks header, option framing and checksum, and builds option objects only when read
(``NavdataOptions``); so three Python figures per packet: decode only, decode + read ``demo`` (what
the link does per packet), decode + read every option (node's parser always builds everything).

Both sides time the same number of calls the same way: in windows of ``--window`` calls, keeping the
best window (timeit's rule), so that time spent descheduled on a shared machine is not counted; the
median window is printed too. Python is timed with the garbage collector on, as node's GC is.
Installs ``ar-drone@0.3.3`` from the npm registry into ``.peers/node`` when absent. Not a test.

    python bench/bench_navdata.py [--n 20000] [--window 100]
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import timeit
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ardrone_proto.navdata import Gps, checksum_of, decode_navdata, navdata_to_json  # noqa: E402

VECTORS = ROOT.parent / "shared" / "vectors" / "ardrone"
NODE_PREFIX = ROOT / ".peers" / "node"
NODE_DRIVER = Path(__file__).resolve().parent / "node_parse_navdata.js"

# fw 2.4.8 navdata_gps_t, packed little-endian, option header included (216 bytes): latitude,
# longitude, elevation, hdop (f64); data_available (u32); zero_validated, wpt_validated (SDK bool_t,
# 4 bytes); lat0, long0, lat_fused, long_fused (f64); gps_state (u32); X_traj, X_ref, Y_traj,
# Y_ref, theta_p, phi_p, theta_i, phi_i, theta_d, phi_d (f32); vdop, pdop (f64); speed (f32);
# lastFrameTimestamp (u32); degree, degree_magnetic, ehpe, ehve, c_n0 (f32); nbsat (u32);
# 12 x (u8 sat, u8 c_n0); is_gps_plugged (bool_t); ephemerisStatus (u32); vx_traj, vy_traj (f32);
# firmwareStatus (u32).
GPS_248 = struct.Struct("<HH4dI2I4dI10f2dfI5fI24BII2fI")
GPS_TAG = 27
SATELLITES = ((3, 41), (6, 38), (9, 44), (12, 35), (17, 40), (19, 33), (22, 39), (28, 36))


def gps_248_block() -> tuple[bytes, Gps]:
    """The 216-byte tag 27 block and the values it carries (what our decoder must read back)."""
    channels = (*SATELLITES, *((0, 0),) * (12 - len(SATELLITES)))
    gps = Gps(
        latitude=40.4167,
        longitude=-3.7033,
        elevation=650.0,
        hdop=0.9,
        data_available=1,
        zero_validated=1,
        wpt_validated=0,
        lat0=40.4167,
        long0=-3.7033,
        lat_fused=40.41671,
        long_fused=-3.70331,
        gps_state=1,
        vdop=1.25,
        pdop=1.5,
        speed=0.25,
        lastFrameTimestamp=123456,
        degree=87.5,
        degree_magnetic=86.25,
        ehpe=1.5,
        ehve=2.5,
        c_n0=40.0,
        nbsat=len(SATELLITES),
        channels=channels,
        is_gps_plugged=1,
        ephemerisStatus=0,
        vx_traj=0.0,
        vy_traj=0.0,
        firmwareStatus=1,
    )
    block = GPS_248.pack(
        GPS_TAG,
        GPS_248.size,
        gps.latitude,
        gps.longitude,
        gps.elevation,
        gps.hdop,
        gps.data_available,
        gps.zero_validated,
        gps.wpt_validated,
        gps.lat0,
        gps.long0,
        gps.lat_fused,
        gps.long_fused,
        gps.gps_state,
        *(0.0,) * 10,  # X_traj .. phi_d: the GPS flight controller is idle
        gps.vdop,
        gps.pdop,
        gps.speed,
        gps.lastFrameTimestamp,
        gps.degree,
        gps.degree_magnetic,
        gps.ehpe,
        gps.ehve,
        gps.c_n0,
        gps.nbsat,
        *(value for channel in channels for value in channel),
        gps.is_gps_plugged,
        gps.ephemerisStatus,
        gps.vx_traj,
        gps.vy_traj,
        gps.firmwareStatus,
    )
    return block, gps


def splice_gps_248(capture: bytes) -> bytes:
    """``capture`` with its tag 27 option replaced by :func:`gps_248_block`, checksum recomputed."""
    pos = 16
    while pos + 4 <= len(capture):
        tag, size = struct.unpack_from("<HH", capture, pos)
        if size < 4:
            break
        if tag == GPS_TAG:
            body = capture[:pos] + gps_248_block()[0] + capture[pos + size : -8]
            if capture[-8:-4] != b"\xff\xff\x08\x00":
                raise ValueError("the capture does not end with its checksum option")
            return body + struct.pack("<HHI", 0xFFFF, 8, checksum_of(body))
        pos += size
    raise ValueError("the capture has no tag 27 option")


def ensure_node_ar_drone() -> bool:
    if (NODE_PREFIX / "node_modules" / "ar-drone" / "lib" / "navdata" / "parseNavdata.js").exists():
        return True
    if shutil.which("npm") is None:
        print("npm not found: skipping node-ar-drone", file=sys.stderr)
        return False
    NODE_PREFIX.mkdir(parents=True, exist_ok=True)
    result = subprocess.run(
        ["npm", "install", "--prefix", str(NODE_PREFIX), "ar-drone@0.3.3"],
        capture_output=True,
        text=True,
        check=False,
    )
    if result.returncode != 0:
        print(f"npm install failed: {result.stderr.strip()[-500:]}", file=sys.stderr)
        return False
    return True


def python_ns_per_call(fn: Callable[[], object], n: int, window: int) -> tuple[float, float]:
    """(best, median) ns per call of ``fn`` over ``n`` calls in windows of ``window``."""
    for _ in range(min(n, 2000)):  # as the node driver warms its JIT up
        fn()
    timer = timeit.Timer(fn, setup=gc.enable)
    windows = sorted(timer.repeat(number=window, repeat=max(1, n // window)))
    return windows[0] / window * 1e9, windows[len(windows) // 2] / window * 1e9


def node_ns_per_call(files: list[Path], n: int, window: int) -> dict[str, dict[str, object]]:
    if shutil.which("node") is None or not ensure_node_ar_drone():
        return {}
    out = subprocess.run(
        ["node", str(NODE_DRIVER), str(NODE_PREFIX), str(n), str(window), *map(str, files)],
        capture_output=True,
        text=True,
        check=True,
        timeout=600,
    )
    results = [json.loads(line) for line in out.stdout.splitlines() if line.strip()]
    return {str(r["file"]): r for r in results}


def _read_demo(data: bytes) -> Callable[[], object]:
    return lambda: decode_navdata(data).demo


def _read_all(data: bytes) -> Callable[[], object]:
    return lambda: list(decode_navdata(data).options.values())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20000, help="calls per timing (default 20000)")
    parser.add_argument("--window", type=int, default=100, help="calls per timed window (default 100)")
    args = parser.parse_args()
    if args.n < 1 or args.window < 1:
        print("--n and --window must be positive", file=sys.stderr)
        return 2
    if not VECTORS.is_dir():
        print(f"{VECTORS} is absent: the benchmark needs the real captures", file=sys.stderr)
        return 2
    demo = (VECTORS / "navdata_demo_flying.bin").read_bytes()
    full = (VECTORS / "navdata_full_sdk20.bin").read_bytes()
    full_gps = splice_gps_248(full)
    decoded = decode_navdata(full_gps)
    # The block we packed by the published layout is what our decoder reads back.
    assert decoded.options["gps"] == gps_248_block()[1] and navdata_to_json(decoded)
    cases = {
        "demo 500 B (capture)": demo,
        "full 1916 B (capture)": full,
        f"full+GPS {len(full_gps)} B (spliced)": full_gps,
    }
    keys = {"demo 500 B (capture)": "demo500", "full 1916 B (capture)": "full1916"}
    with tempfile.TemporaryDirectory() as tmp:
        files = []
        for i, data in enumerate(cases.values()):
            path = Path(tmp) / f"case{i}.bin"
            path.write_bytes(data)
            files.append(path)
        node = node_ns_per_call(files, args.n, args.window)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"{args.n} calls in windows of {args.window}: best window (median window), ns/call;"
        f" load average {load:.2f} on {os.cpu_count()} CPUs"
    )
    head = f"{'packet':<28} {'decode':>14} {'+ read demo':>14} {'+ read all':>14} {'node':>16}"
    print(f"{head} {'decode/node':>12} {'all/node':>9}")
    ratios: list[str] = []
    for (label, data), path in zip(cases.items(), files, strict=True):
        py, py_med = python_ns_per_call(lambda data=data: decode_navdata(data), args.n, args.window)
        py_demo, _ = python_ns_per_call(_read_demo(data), args.n, args.window)
        py_all, _ = python_ns_per_call(_read_all(data), args.n, args.window)
        res = node.get(str(path), {})
        ns, ns_med = res.get("ns_per_call"), res.get("median_ns_per_call")
        cells = f"{label:<28} {f'{py:.0f} ({py_med:.0f})':>14} {py_demo:>14.0f} {py_all:>14.0f}"
        key = keys.get(label, f"full{len(data)}_gps_spliced")
        if isinstance(ns, (int, float)) and isinstance(ns_med, (int, float)):
            print(f"{cells} {f'{ns:.0f} ({ns_med:.0f})':>16} {py / ns:>12.2f} {py_all / ns:>9.2f}")
            ratios.append(
                f"RATIO navdata_decode_{key}_vs_node {py / ns:.3f} (reading every option {py_all / ns:.3f})"
            )
        else:
            error = str(res.get("error", "node absent"))
            print(f"{cells} {'throws' if 'error' in res else 'n/a':>16}")
            if "error" in res:
                print(f"    node-ar-drone on {label}: throws {error!r}")
    print("\n".join(ratios))
    return 0


if __name__ == "__main__":
    sys.exit(main())
