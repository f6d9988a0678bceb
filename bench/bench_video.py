"""Video speed and timing: decode speed, the emulator's camera alongside 200 Hz navdata, the tick.

Run: ``.venv/bin/python bench/bench_video.py [--seconds 10] [--frames 300]``.

1. **Decode**: the camera's own 640x360 30 fps stream (rendered along a path, encoded by the
   camera's libx264 settings) decoded by PyAV on one thread; real-time factor = stream seconds /
   decode seconds. Target >= 4x on one core.
2. **Camera vs navdata**: the emulator serving 200 Hz full navdata to a client for ``--seconds``,
   first with the grey stream (baseline: no encoder), then with the synthetic camera and a video
   client reading it; the navdata period jitter |period - 5 ms| (p50 / p99) of both, and the camera's
   delivered frame rate. Targets: camera >= 29 fps (real time at 30), jitter p99 < 2 ms.
3. **Control tick while decoding**: a 30 ms periodic loop (the runner's AT tick) in this process,
   its lateness p99 without and with a :class:`~groundstation.video.VideoClient` decoding the
   camera's stream on its own thread. Target: p99 unchanged (ratio close to 1).

Ratios are against baselines measured in the same run. The machine is shared (2 cores): read the
numbers as of this run's load, printed at the top.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import os
import socket
import threading
import time
from collections.abc import Iterator

from groundstation.video import VideoClient, VideoClientConfig
from sim_backend.camera import CameraPose, CameraRenderer, CameraSource, H264Encoder
from sim_backend.emulator import Emulator, EmulatorConfig
from sim_backend.server import EmulatorServer

FULL = [
    b'AT*CONFIG=1,"general:navdata_demo","FALSE"\r',
    b'AT*CONFIG=2,"general:navdata_options","268435455"\r',
]


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))] if s else float("nan")


def bench_decode(frames: int) -> tuple[float, float]:
    import av

    renderer, enc = CameraRenderer(), H264Encoder()
    units = [enc.encode(renderer.render(CameraPose(0.03 * i, 0.01 * i, 1.0, 0.0, 0.0, 0.01 * i))).data
             for i in range(frames)]  # fmt: skip
    dec = av.CodecContext.create("h264", "r")
    dec.thread_count = 1  # one core
    dec.thread_type = "NONE"
    t0 = time.perf_counter()
    n = 0
    for data in units:
        for picture in dec.decode(av.Packet(data)):
            picture.to_ndarray(format="bgr24")  # what the console gets (then JPEG)
            n += 1
    elapsed = time.perf_counter() - t0
    assert n == frames
    return (frames / 30.0) / elapsed, elapsed / frames * 1000.0


@contextlib.contextmanager
def navdata_client(ports_navdata: int, ports_at: int) -> Iterator[None]:
    stop = threading.Event()

    def run() -> None:
        nav = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        at = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        nav.bind(("127.0.0.1", 0))
        nav.settimeout(0.01)
        nav.sendto(b"\x01\x00\x00\x00", ("127.0.0.1", ports_navdata))
        for data in FULL:
            at.sendto(data, ("127.0.0.1", ports_at))
        seq = 3
        while not stop.is_set():
            at.sendto(b"AT*COMWDG=%d\r" % seq, ("127.0.0.1", ports_at))
            seq += 1
            end = time.monotonic() + 0.1
            while time.monotonic() < end:
                with contextlib.suppress(TimeoutError):
                    nav.recvfrom(65535)
        nav.close()
        at.close()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(timeout=2)


def bench_navdata(seconds: float, camera: bool) -> tuple[float, float, float, int]:
    """(jitter p50 ms, jitter p99 ms, camera fps delivered to a client, camera frames skipped)."""
    emu = Emulator(EmulatorConfig(model="simplified"))
    server = EmulatorServer(
        emu, navdata_port=0, at_port=0, control_port=0, video_port=0, video_camera=camera,
        record_navdata_times=True,
    )  # fmt: skip
    ports = server.open()
    source = server.video_source
    if isinstance(source, CameraSource):
        source.wait_ready(60)
    assert ports.video is not None
    stop = threading.Event()
    thread = threading.Thread(target=server.serve_forever, kwargs={"stop_event": stop}, daemon=True)
    thread.start()
    client = VideoClient(VideoClientConfig("127.0.0.1", ports.video, decode=False))
    try:
        with navdata_client(ports.navdata, ports.at):
            client.start()
            time.sleep(1.0)  # start-up
            frames0, t0 = client.stats.accepted, time.monotonic()
            skipped0 = source.stats.skipped if isinstance(source, CameraSource) else 0
            n0 = len(server.navdata_send_times)
            time.sleep(seconds)
            frames1, t1 = client.stats.accepted, time.monotonic()
            times = server.navdata_send_times[n0:]
            skipped = (source.stats.skipped if isinstance(source, CameraSource) else 0) - skipped0
    finally:
        client.close()
        stop.set()
        thread.join(timeout=5)
        server.close()
    jitter = [abs((b - a) * 1000 - 5.0) for a, b in itertools.pairwise(times)]
    return pct(jitter, 0.5), pct(jitter, 0.99), (frames1 - frames0) / (t1 - t0), skipped


def tick_lateness(seconds: float, port: int | None) -> list[float]:
    """Lateness (ms) of a 30 ms periodic loop; with a decoding VideoClient when ``port`` is given."""
    client = VideoClient(VideoClientConfig("127.0.0.1", port)) if port is not None else None
    if client is not None:
        client.start()
        client.wait_for_frames(15, 30)
    late: list[float] = []
    period = 0.030
    nxt = time.monotonic() + period
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            delay = nxt - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            late.append(max(0.0, time.monotonic() - nxt) * 1000.0)
            sum(i * i for i in range(2000))  # a tick's own work (estimator, controller), ~0.1 ms
            nxt += period
    finally:
        if client is not None:
            client.close()
    return late


def bench_tick(seconds: float) -> tuple[float, float, int]:
    # The camera served from another process (as from a real drone): only the decoder is here.
    import subprocess
    import sys

    code = (
        "import sys,time;from sim_backend.emulator import Emulator,EmulatorConfig;"
        "from sim_backend.server import EmulatorServer;"
        "s=EmulatorServer(Emulator(EmulatorConfig(model='simplified')),navdata_port=0,at_port=0,"
        "control_port=0,video_port=0);p=s.open();s.video_source.wait_ready(60);"
        "print(p.video,flush=True);s.serve_forever(deadline=time.monotonic()+float(sys.argv[1]))"
    )
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = {**os.environ, "PYTHONPATH": root}
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(3 * seconds + 60)], stdout=subprocess.PIPE, env=env
    )
    try:
        assert proc.stdout is not None
        port = int(proc.stdout.readline())
        base = tick_lateness(seconds, None)
        with_video = tick_lateness(seconds, port)
    finally:
        proc.kill()
        proc.wait(5)
    return pct(base, 0.99), pct(with_video, 0.99), len(with_video)


def _ok(good: bool) -> str:
    return "ok" if good else "MISSED"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0, help="seconds per timed run")
    ap.add_argument("--frames", type=int, default=300, help="frames decoded in the decode benchmark")
    ap.add_argument("--only", choices=("decode", "navdata", "tick"), help="run one part")
    a = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    if a.only in (None, "decode"):
        rtf, ms = bench_decode(a.frames)
        print(f"decode 640x360 (camera stream, 1 thread): {ms:.2f} ms/frame, {rtf:.1f}x real time")
        print(f"  target >= 4x: {_ok(rtf >= 4)}")
    if a.only in (None, "navdata"):
        g50, g99, _, _ = bench_navdata(a.seconds, camera=False)
        c50, c99, fps, skipped = bench_navdata(a.seconds, camera=True)
        ratio = c99 / g99 if g99 else float("nan")
        print(f"navdata 200 Hz |period - 5 ms|: grey stream p50 {g50:.3f} p99 {g99:.3f} ms")
        print(f"  with the camera p50 {c50:.3f} p99 {c99:.3f} ms (p99 ratio {ratio:.2f})")
        print(f"  target p99 < 2 ms: {_ok(c99 < 2)}")
        print(f"  camera delivered {fps:.1f} fps ({skipped} frame times skipped)")
        print(f"  target >= 29 fps: {_ok(fps >= 29)}")
    if a.only in (None, "tick"):
        b99, v99, n = bench_tick(a.seconds)
        ratio = v99 / b99 if b99 else float("nan")
        print(f"30 ms tick lateness p99: {b99:.3f} ms alone, {v99:.3f} ms while decoding video")
        print(f"  ratio {ratio:.2f} over {n} ticks; target: unchanged (about 1)")


if __name__ == "__main__":
    main()
