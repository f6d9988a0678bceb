"""Navdata decode speed: this project's decoder versus node-ar-drone 0.3.3's parseNavdata.

Both decoders get the same bytes in the same run: the real demo-mode capture (500 B) and a full
packet (all tags 0..27) rebuilt with tag 27 as the 216-byte GPS block, because node-ar-drone 0.3.3
throws on the 12-byte zimmu_3000 block of the SDK 2.0 capture. Installs ``ar-drone@0.3.3`` from the
npm registry into ``.peers/node`` when absent. Prints ns/call for each and the ratio. Not a test.

    .venv/bin/python bench/bench_navdata.py [--n 20000]
"""

from __future__ import annotations

import argparse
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


def python_ns_per_call(data: bytes, n: int) -> float:
    decode_navdata(data)
    best = min(timeit.repeat(lambda: decode_navdata(data), number=n, repeat=5))
    return best / n * 1e9


def node_ns_per_call(files: list[Path], n: int) -> dict[str, dict[str, object]]:
    if shutil.which("node") is None or not ensure_node_ar_drone():
        return {}
    out = subprocess.run(
        ["node", str(NODE_DRIVER), str(NODE_PREFIX), str(n), *map(str, files)],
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
    args = parser.parse_args()
    if not VECTORS.is_dir():
        print(f"{VECTORS} is absent: the benchmark needs the real captures", file=sys.stderr)
        return 2
    demo = (VECTORS / "navdata_demo_flying.bin").read_bytes()
    full_gps = full_packet_with_gps((VECTORS / "navdata_full_sdk20.bin").read_bytes())
    assert "gps" in decode_navdata(full_gps).options and navdata_to_json(decode_navdata(full_gps))
    with tempfile.TemporaryDirectory() as tmp:
        cases = {"demo (500 B)": demo, f"full + GPS ({len(full_gps)} B)": full_gps}
        files = []
        for i, data in enumerate(cases.values()):
            path = Path(tmp) / f"case{i}.bin"
            path.write_bytes(data)
            files.append(path)
        node = node_ns_per_call(files, args.n)
        node_sdk20 = node_ns_per_call([VECTORS / "navdata_full_sdk20.bin"], 10)
        print(f"{'packet':<22} {'python ns/call':>15} {'node ns/call':>13} {'python/node':>12}")
        for (label, data), path in zip(cases.items(), files, strict=True):
            py = python_ns_per_call(data, args.n)
            res = node.get(str(path), {})
            ns = res.get("ns_per_call")
            if isinstance(ns, (int, float)):
                print(f"{label:<22} {py:>15.0f} {ns:>13.0f} {py / ns:>12.2f}")
            else:
                print(f"{label:<22} {py:>15.0f} {'n/a':>13} {res.get('error', ''):>12}")
    for result in node_sdk20.values():
        if "error" in result:
            print(f"node-ar-drone on navdata_full_sdk20.bin (12-byte tag 27): throws {result['error']!r}")
    py_sdk20 = python_ns_per_call((VECTORS / "navdata_full_sdk20.bin").read_bytes(), args.n)
    print(f"python on navdata_full_sdk20.bin (12-byte tag 27): {py_sdk20:.0f} ns/call")
    return 0


if __name__ == "__main__":
    sys.exit(main())
