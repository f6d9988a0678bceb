"""Navdata decode speed: this project's decoder versus node-ar-drone 0.3.3's parseNavdata.

Both decoders get the same bytes in the same run: the real demo-mode capture (500 B) and a full
packet (all tags 0..27) rebuilt with tag 27 as the 216-byte GPS block, because node-ar-drone 0.3.3
throws on the 12-byte zimmu_3000 block of the SDK 2.0 capture. That full packet (2120 B) is
rebuilt, not captured: ``../shared/vectors`` holds no firmware 2.4.8 capture, so its label says
so (only tag 27 has fw 2.4.8's size; pwm 92 B and tags 28/29 of fw >= 2.4.8 are absent).
Installs ``ar-drone@0.3.3`` from the npm registry into ``.peers/node`` when absent. Prints ns/call
for each and the ratio. Not a test.

Both sides time the same number of calls the same way: in windows of ``--window`` calls, keeping the
best window (timeit's rule), so that time spent descheduled on a shared machine is not counted; the
median window is printed too. Python is timed with the garbage collector on, as node's GC is.

    .venv/bin/python bench/bench_navdata.py [--n 20000] [--window 100]
"""

from __future__ import annotations

import argparse
import gc
import json
import shutil
import subprocess
import sys
import tempfile
import timeit
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ardrone_proto.navdata import Gps, decode_navdata, encode_navdata, navdata_to_json  # noqa: E402

VECTORS = ROOT.parent / "shared" / "vectors" / "ardrone"
NODE_PREFIX = ROOT / ".peers" / "node"
NODE_DRIVER = Path(__file__).resolve().parent / "node_parse_navdata.js"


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


def full_packet_with_gps(full_sdk20: bytes) -> bytes:
    nav = decode_navdata(full_sdk20)
    options = [option for name, option in nav.options.items() if name != "zimmu_3000"]
    gps = Gps(latitude=40.4167, longitude=-3.7033, elevation=650.0, nbsat=8, channels=((3, 41),) * 12)
    return encode_navdata(nav.state, nav.sequence, [*options, gps], nav.vision_flag)  # type: ignore[list-item]


def python_ns_per_call(data: bytes, n: int, window: int) -> tuple[float, float]:
    """(best, median) ns per call of ``decode_navdata(data)`` over ``n`` calls in windows."""
    for _ in range(min(n, 2000)):  # as the node driver warms its JIT up
        decode_navdata(data)
    timer = timeit.Timer(lambda: decode_navdata(data), setup=gc.enable)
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20000, help="calls per timing (default 20000)")
    parser.add_argument("--window", type=int, default=100, help="calls per timed window (default 100)")
    args = parser.parse_args()
    if not VECTORS.is_dir():
        print(f"{VECTORS} is absent: the benchmark needs the real captures", file=sys.stderr)
        return 2
    demo = (VECTORS / "navdata_demo_flying.bin").read_bytes()
    full_gps = full_packet_with_gps((VECTORS / "navdata_full_sdk20.bin").read_bytes())
    assert "gps" in decode_navdata(full_gps).options and navdata_to_json(decode_navdata(full_gps))
    with tempfile.TemporaryDirectory() as tmp:
        cases = {"demo (500 B, capture)": demo, f"full+GPS ({len(full_gps)} B, rebuilt)": full_gps}
        files = []
        for i, data in enumerate(cases.values()):
            path = Path(tmp) / f"case{i}.bin"
            path.write_bytes(data)
            files.append(path)
        node = node_ns_per_call(files, args.n, args.window)
        node_sdk20 = node_ns_per_call([VECTORS / "navdata_full_sdk20.bin"], 10, args.window)
        print(f"{args.n} calls in windows of {args.window}: best window (median window)")
        print(f"{'packet':<26} {'python ns/call':>18} {'node ns/call':>18} {'python/node':>12}")
        for (label, data), path in zip(cases.items(), files, strict=True):
            py, py_median = python_ns_per_call(data, args.n, args.window)
            res = node.get(str(path), {})
            ns, ns_median = res.get("ns_per_call"), res.get("median_ns_per_call")
            py_text = f"{py:.0f} ({py_median:.0f})"
            if isinstance(ns, (int, float)) and isinstance(ns_median, (int, float)):
                node_text = f"{ns:.0f} ({ns_median:.0f})"
                print(f"{label:<26} {py_text:>18} {node_text:>18} {py / ns:>12.2f}")
            else:
                print(f"{label:<26} {py_text:>18} {'n/a':>18} {res.get('error', ''):>12}")
    for result in node_sdk20.values():
        if "error" in result:
            print(f"node-ar-drone on navdata_full_sdk20.bin (12-byte tag 27): throws {result['error']!r}")
    py_sdk20, _ = python_ns_per_call((VECTORS / "navdata_full_sdk20.bin").read_bytes(), args.n, args.window)
    print(f"python on navdata_full_sdk20.bin (12-byte tag 27): {py_sdk20:.0f} ns/call")
    return 0


if __name__ == "__main__":
    sys.exit(main())
