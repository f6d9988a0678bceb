"""The drone's live video on the ground station: TCP 5555, PaVE, H.264 (``docs/video.md``).

:class:`VideoClient` runs on a thread of its own: it connects to the drone's (or the emulator's)
TCP 5555, cuts the byte stream into frames with :class:`ardrone_proto.pave.PaveReassembler`, checks
them (:class:`StreamChecker`: H.264 only, known frame types, frame numbers increasing; after a gap
the P frames are skipped until the next IDR, since their references are lost), then hands each
access unit to

* an :class:`Mp4Recorder` (a remux: the drone's H.264 bytes go into the MP4 unchanged, no re-encode),
* any number of sinks (``add_sink``: a callable taking a :class:`VideoAccessUnit`), e.g.
  :class:`LogVideoSink`, which publishes it on ``/video`` of a :class:`~groundstation.observers.RecordSink`
  in the ``foxglove.CompressedVideo`` shape (``timestamp_ns``, ``frame_id``, ``format`` "h264",
  ``data_b64``),
* a PyAV (FFmpeg) decoder; :meth:`VideoClient.latest_jpeg` returns the newest decoded picture as JPEG.

It reconnects when the stream stops (EOF, error, or ``silence_timeout_s`` without a byte, as
node-ar-drone does), and measures what it received (:class:`VideoStats`: frame rate, dropped frames
from the frame numbers, decode latency). The front/bottom camera is chosen with
``video:video_channel`` on the drone's config channel: :func:`switch_camera` runs a short
:class:`~ardrone_proto.link.DroneLink` session for it (the queued, acknowledged ``AT*CONFIG``).
"""

from __future__ import annotations

import base64
import contextlib
import logging
import math
import selectors
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any, TextIO

from ardrone_proto.constants import AT_PORT, NAVDATA_PORT, VIDEO_PORT
from ardrone_proto.link import ConfigAcked, ConfigFailed, DroneLink, LinkConfig
from ardrone_proto.pave import PaveCodec, PaveFrame, PaveFrameType, PaveReassembler
from groundstation.errors import UserError
from groundstation.observers import RecordSink

__all__ = [
    "CAMERAS",
    "FlightVideo",
    "LogVideoSink",
    "Mp4Recorder",
    "SerializedSink",
    "StreamChecker",
    "VideoAccessUnit",
    "VideoClient",
    "VideoClientConfig",
    "VideoStats",
    "check_video_path",
    "switch_camera",
    "video_payload",
]

logger = logging.getLogger(__name__)

CAMERAS: Mapping[str, int] = {"front": 0, "bottom": 1}  # video:video_channel on the AR.Drone 2.0
VIDEO_CHANNEL = "/video"
_MS = Fraction(1, 1000)


def _require_av() -> Any:
    try:
        import av
    except ImportError:  # pragma: no cover - av is a declared dependency
        raise UserError("video: needs PyAV (pip install av)") from None
    return av


# --- frames and checks ----------------------------------------------------------------------------


@dataclass(frozen=True)
class VideoAccessUnit:
    """One checked H.264 access unit (Annex-B bytes; an IDR carries its SPS and PPS)."""

    received_s: float  # the client's clock when its last byte arrived
    frame_number: int
    timestamp_ms: int  # the drone's PaVE timestamp
    frame_type: int  # PaVE frame type (1 IDR, 2 I, 3 P)
    data: bytes
    width: int
    height: int

    @property
    def keyframe(self) -> bool:
        return self.frame_type in (PaveFrameType.IDR_FRAME, PaveFrameType.I_FRAME)


@dataclass
class VideoStats:
    """What the client saw; ``dropped`` comes from gaps in the drone's frame numbers."""

    connects: int = 0
    reconnects: int = 0
    bytes: int = 0
    frames: int = 0  # PaVE frames reassembled
    accepted: int = 0  # access units passed on (recorded, published, decoded)
    idr_frames: int = 0
    dropped: int = 0  # frame numbers never seen
    skipped_until_idr: int = 0  # frames received but useless (their references were lost)
    out_of_order: int = 0  # a frame number not above the last one (dropped)
    bad_frames: int = 0  # not H.264, unknown frame type, empty payload
    resyncs: int = 0  # garbage between frames (from the reassembler)
    decoded: int = 0
    decode_errors: int = 0
    first_frame_number: int | None = None
    last_frame_number: int | None = None
    decode_latency_s: deque[float] = field(default_factory=lambda: deque(maxlen=1000))
    arrival_s: deque[float] = field(default_factory=lambda: deque(maxlen=300))

    @property
    def fps(self) -> float:
        """Frames per second over the last (up to) 300 accepted frames' arrival times."""
        t = self.arrival_s
        if len(t) < 2 or t[-1] <= t[0]:
            return 0.0
        return (len(t) - 1) / (t[-1] - t[0])

    def latency_percentile_ms(self, q: float) -> float:
        values = sorted(self.decode_latency_s)
        if not values:
            return math.nan
        return 1000.0 * values[min(len(values) - 1, int(q / 100.0 * len(values)))]

    def _latency(self, q: float) -> float | None:
        """Rounded ms, or None (JSON null) before anything was decoded."""
        return round(self.latency_percentile_ms(q), 3) if self.decode_latency_s else None

    def summary(self) -> dict[str, Any]:
        return {
            "connects": self.connects,
            "reconnects": self.reconnects,
            "bytes": self.bytes,
            "frames": self.frames,
            "accepted": self.accepted,
            "idr_frames": self.idr_frames,
            "dropped": self.dropped,
            "skipped_until_idr": self.skipped_until_idr,
            "out_of_order": self.out_of_order,
            "bad_frames": self.bad_frames,
            "resyncs": self.resyncs,
            "decoded": self.decoded,
            "decode_errors": self.decode_errors,
            "first_frame_number": self.first_frame_number,
            "last_frame_number": self.last_frame_number,
            "fps": round(self.fps, 2),
            "decode_latency_ms_p50": self._latency(50),
            "decode_latency_ms_p99": self._latency(99),
        }


_KNOWN_TYPES = (PaveFrameType.IDR_FRAME, PaveFrameType.I_FRAME, PaveFrameType.P_FRAME)


class StreamChecker:
    """Frame-type and frame-number checks, sans I/O: which PaVE frames a decoder may be given.

    The first frame used is an IDR (the stream may start mid-GOP); a frame number that is not
    above the last one is dropped; a gap counts its missing frames as dropped, and the P frames
    after it are skipped until the next IDR (or I) frame, whose picture needs no reference.
    """

    def __init__(self, stats: VideoStats) -> None:
        self.stats = stats
        self._last: int | None = None
        self._need_idr = True

    def reset(self) -> None:
        """A new connection: wait for an IDR again; frame numbers continue (the drone's counter)."""
        self._need_idr = True

    def check(self, frame: PaveFrame) -> bool:
        st, h = self.stats, frame.header
        st.frames += 1
        if h.video_codec != PaveCodec.MPEG4_AVC or h.frame_type not in _KNOWN_TYPES or not frame.payload:
            st.bad_frames += 1
            return False
        n = h.frame_number
        if self._last is not None:
            if n <= self._last:
                st.out_of_order += 1
                return False
            if n > self._last + 1:
                st.dropped += n - self._last - 1
                self._need_idr = True  # the references of what follows are gone
        self._last = n
        if st.first_frame_number is None:
            st.first_frame_number = n
        st.last_frame_number = n
        if self._need_idr:
            if h.frame_type == PaveFrameType.P_FRAME:
                st.skipped_until_idr += 1
                return False
            self._need_idr = False
        if h.frame_type == PaveFrameType.IDR_FRAME:
            st.idr_frames += 1
        return True


# --- recording ------------------------------------------------------------------------------------


class Mp4Recorder:
    """Remux access units into an MP4 file (H.264 as received; timestamps from PaVE, in ms).

    The first unit written must be a keyframe with SPS/PPS (the MP4 muxer builds its ``avcC``
    from it); :meth:`write` ignores anything before one.
    """

    def __init__(self, path: str | Path, fps_hint: float = 30.0) -> None:
        av = _require_av()
        self.path = Path(path)
        try:
            self._container = av.open(str(self.path), "w", format="mp4")
        except (OSError, av.error.FFmpegError) as exc:
            raise UserError(f"--record: cannot write {self.path} ({exc})") from None
        self._stream: Any = None
        self._fps_hint = fps_hint
        self._t0_ms: int | None = None
        self._last_pts = -1
        self.frames = 0
        self.closed = False

    def write(self, unit: VideoAccessUnit) -> bool:
        if self.closed:
            return False
        av = _require_av()
        if self._stream is None:
            if unit.frame_type != PaveFrameType.IDR_FRAME:
                return False
            stream = self._container.add_stream("h264", rate=Fraction(self._fps_hint).limit_denominator(1001))
            stream.width, stream.height = unit.width, unit.height
            stream.pix_fmt = "yuv420p"
            stream.time_base = _MS
            self._stream = stream
            self._t0_ms = unit.timestamp_ms
        assert self._t0_ms is not None
        # PaVE timestamps are the drone's ms (32-bit); keep the MP4's strictly increasing.
        pts = max((unit.timestamp_ms - self._t0_ms) & 0xFFFFFFFF, self._last_pts + 1)
        packet = av.Packet(unit.data)
        packet.stream = self._stream
        packet.time_base = _MS
        packet.pts = packet.dts = pts
        packet.is_keyframe = unit.keyframe
        self._container.mux(packet)
        self._last_pts = pts
        self.frames += 1
        return True

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self._stream is None:  # nothing came: no MP4 (an empty one would not reopen)
            with contextlib.suppress(Exception):
                self._container.close()
            with contextlib.suppress(OSError):
                self.path.unlink()
            return
        self._container.close()


# --- publishing on the flight log's record stream ---------------------------------------------------


def video_payload(unit: VideoAccessUnit, frame_id: str) -> dict[str, Any]:
    """The ``/video`` record: foxglove.CompressedVideo's fields plus the PaVE header's (docs/video.md)."""
    return {
        "timestamp_ns": round(unit.received_s * 1e9),
        "frame_id": frame_id,
        "format": "h264",
        "data_b64": base64.b64encode(unit.data).decode("ascii"),
        "keyframe": unit.keyframe,
        "frame_number": unit.frame_number,
        "frame_type": unit.frame_type,
        "pave_timestamp_ms": unit.timestamp_ms,
        "width": unit.width,
        "height": unit.height,
    }


class SerializedSink:
    """A sink whose ``log`` may be called from several threads (the tick and the video thread)."""

    def __init__(self, target: RecordSink) -> None:
        self.target = target
        self._lock = threading.Lock()

    def log(self, channel: str, now: float, payload: Mapping[str, Any]) -> None:
        with self._lock:
            self.target.log(channel, now, payload)

    def close(self) -> None:
        close = getattr(self.target, "close", None)
        if close is not None:
            with self._lock:
                close()


class LogVideoSink:
    """Publish every access unit on ``/video`` of ``sink`` (from the video thread).

    A sink that refuses the channel (a flight log without the video schema) is logged once and
    no longer fed; the recording and the decoder go on.
    """

    def __init__(self, sink: RecordSink, frame_id: str = "front", channel: str = VIDEO_CHANNEL) -> None:
        self.sink = sink
        self.frame_id = frame_id
        self.channel = channel
        self.published = 0
        self.failed: str | None = None

    def __call__(self, unit: VideoAccessUnit) -> None:
        if self.failed is not None:
            return
        try:
            self.sink.log(self.channel, unit.received_s, video_payload(unit, self.frame_id))
        except Exception as exc:  # the video must never take the flight down
            self.failed = repr(exc)
            logger.warning(
                "video: the record sink does not take %s records (%s); not publishing them", self.channel, exc
            )
            return
        self.published += 1


# --- the client -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class VideoClientConfig:
    host: str
    port: int = VIDEO_PORT
    connect_timeout_s: float = 2.0
    silence_timeout_s: float = 1.0  # node-ar-drone's: a drone streams continuously
    reconnect_delay_s: float = 0.5
    decode: bool = True
    jpeg_quality: int = 80

    def __post_init__(self) -> None:
        if not isinstance(self.host, str) or not self.host:
            raise ValueError("host: expected an address")
        if isinstance(self.port, bool) or not isinstance(self.port, int) or not 1 <= self.port <= 65535:
            raise ValueError(f"port: expected 1..65535, got {self.port!r}")
        for name in ("connect_timeout_s", "silence_timeout_s", "reconnect_delay_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: expected a number of seconds > 0, got {value!r}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality: expected 1..100, got {self.jpeg_quality}")


Sink = Callable[[VideoAccessUnit], None]


class VideoClient:
    """See the module docstring. ``start()`` opens the thread; ``close()`` stops and joins it."""

    def __init__(
        self,
        config: VideoClientConfig,
        *,
        record: str | Path | None = None,
        clock: Callable[[], float] = time.monotonic,
        address: Callable[[], tuple[str, int] | None] | None = None,
    ) -> None:
        self.config = config
        # Where to connect, asked at each attempt (None: not known yet, try again later).
        self._address = address if address is not None else (lambda: (config.host, config.port))
        self.clock = clock
        self.stats = VideoStats()
        self._checker = StreamChecker(self.stats)
        self._reassembler = PaveReassembler()
        self._sinks: list[Sink] = []
        self.recorder = Mp4Recorder(record) if record is not None else None
        self._decoder: Any = None
        self._latest: Any = None  # the newest decoded av.VideoFrame
        self._latest_number: int | None = None
        self._jpeg: tuple[int, bytes] | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._frame_cond = threading.Condition(self._lock)
        self.errors: list[str] = []
        self.decode_cpu_s: deque[float] = deque(maxlen=1000)  # the decoder's own time per unit

    # --- hooks ---------------------------------------------------------------------------------

    def add_sink(self, sink: Sink) -> None:
        """Call ``sink(unit)`` on the video thread for every accepted access unit (keep it quick)."""
        self._sinks.append(sink)

    # --- lifecycle -------------------------------------------------------------------------------

    def start(self) -> VideoClient:
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="video-client", daemon=True)
            self._thread.start()
        return self

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the thread and finish the MP4 file. Idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        if self.recorder is not None:
            self.recorder.close()

    def __enter__(self) -> VideoClient:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- what the console asks --------------------------------------------------------------------

    def latest_frame(self) -> Any:
        """The newest decoded picture (an ``av.VideoFrame``), or None."""
        with self._lock:
            return self._latest

    def latest_jpeg(self) -> bytes | None:
        """The newest decoded picture as JPEG bytes (encoded once per picture), or None."""
        with self._lock:
            frame, number, cached = self._latest, self._latest_number, self._jpeg
        if frame is None or number is None:
            return None
        if cached is not None and cached[0] == number:
            return cached[1]
        import cv2

        ok, buf = cv2.imencode(
            ".jpg", frame.to_ndarray(format="bgr24"), [cv2.IMWRITE_JPEG_QUALITY, self.config.jpeg_quality]
        )
        if not ok:
            return None
        data = bytes(buf)
        with self._lock:
            self._jpeg = (number, data)
        return data

    def wait_for_frames(self, decoded: int, timeout_s: float) -> bool:
        """Block until ``decoded`` pictures have been decoded in all (tests, the CLI)."""
        deadline = time.monotonic() + timeout_s
        with self._frame_cond:
            while self.stats.decoded < decoded:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._frame_cond.wait(min(left, 0.1))
        return True

    # --- the thread ---------------------------------------------------------------------------------

    def _run(self) -> None:
        cfg = self.config
        first = True
        while not self._stop.is_set():
            if not first and self._stop.wait(cfg.reconnect_delay_s):
                break
            first = False
            where = self._address()
            if where is None:
                continue
            try:
                sock = socket.create_connection(where, timeout=cfg.connect_timeout_s)
            except OSError as exc:
                self._note(f"connect to {where[0]}:{where[1]}: {exc}")
                continue
            if self.stats.connects:
                self.stats.reconnects += 1
            self.stats.connects += 1
            self._reassembler.reset()
            self._checker.reset()
            try:
                self._read(sock)
            finally:
                sock.close()

    def _note(self, error: str) -> None:
        if len(self.errors) < 100:
            self.errors.append(error)
        logger.info("video: %s", error)

    def _read(self, sock: socket.socket) -> None:
        cfg = self.config
        sock.settimeout(None)
        sock.setblocking(False)
        with selectors.DefaultSelector() as sel:
            sel.register(sock, selectors.EVENT_READ)
            last_rx = time.monotonic()
            while not self._stop.is_set():
                if not sel.select(0.1):
                    if time.monotonic() - last_rx > cfg.silence_timeout_s:
                        self._note(f"no video for {cfg.silence_timeout_s} s; reconnecting")
                        return
                    continue
                try:
                    chunk = sock.recv(1 << 16)
                except (BlockingIOError, InterruptedError):
                    continue
                except OSError as exc:
                    self._note(f"video connection: {exc}")
                    return
                if not chunk:
                    self._note("the drone closed the video connection")
                    return
                last_rx = time.monotonic()
                self.stats.bytes += len(chunk)
                frames = self._reassembler.feed(chunk)
                self.stats.resyncs = self._reassembler.resyncs
                now = self.clock()
                for frame in frames:
                    if self._checker.check(frame):
                        self._deliver(frame, now)

    def _deliver(self, frame: PaveFrame, now: float) -> None:
        h = frame.header
        unit = VideoAccessUnit(
            now, h.frame_number, h.timestamp, h.frame_type, frame.payload, h.display_width, h.display_height
        )
        self.stats.accepted += 1
        self.stats.arrival_s.append(now)
        if self.recorder is not None:
            try:
                self.recorder.write(unit)
            except Exception as exc:  # a full disk stops the recording, not the video
                self._note(f"recording stopped: {exc}")
                self.recorder.closed = True
        for sink in list(self._sinks):
            try:
                sink(unit)
            except Exception:
                logger.exception("video sink %r failed; detached", sink)
                self._sinks.remove(sink)
        if self.config.decode:
            self._decode(unit)

    def _decode(self, unit: VideoAccessUnit) -> None:
        av = _require_av()
        if self._decoder is None:
            self._decoder = av.CodecContext.create("h264", "r")
        t_in = time.monotonic()
        try:
            pictures = self._decoder.decode(av.Packet(unit.data))
        except av.error.FFmpegError as exc:
            self.stats.decode_errors += 1
            self._note(f"decode of frame {unit.frame_number}: {exc}")
            return
        if not pictures:
            return
        self.decode_cpu_s.append(time.monotonic() - t_in)
        with self._frame_cond:
            self._latest = pictures[-1]
            self._latest_number = unit.frame_number
            self.stats.decoded += len(pictures)
            # From the access unit's arrival (its last chunk) to its picture.
            self.stats.decode_latency_s.append(self.clock() - unit.received_s)
            self._frame_cond.notify_all()


# --- camera switch over the config channel ---------------------------------------------------------


def switch_camera(
    drone_ip: str,
    camera: str,
    *,
    navdata_port: int = NAVDATA_PORT,
    at_port: int = AT_PORT,
    timeout_s: float = 5.0,
) -> bool:
    """Set ``video:video_channel`` (front 0, bottom 1) through a short DroneLink session.

    The link does what it does for a flight's configuration: navdata trigger, the start-up
    CONFIGs, then this one, sent alone with its CONFIG_IDS and acknowledged by navdata bit 6.
    Returns whether the drone acknowledged it within ``timeout_s``.
    """
    if camera not in CAMERAS:
        raise UserError(f"--camera: expected one of {', '.join(CAMERAS)}, got {camera!r}")
    link = DroneLink(LinkConfig(drone_ip=drone_ip, navdata_port=navdata_port, at_port=at_port))
    link.configure("video:video_channel", CAMERAS[camera])
    bind_ip = "127.0.0.1" if drone_ip.startswith("127.") else "0.0.0.0"
    nav = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    at = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        nav.bind((bind_ip, 0))
        at.bind((bind_ip, 0))
        nav.setblocking(False)
        deadline = time.monotonic() + timeout_s
        with selectors.DefaultSelector() as sel:
            sel.register(nav, selectors.EVENT_READ)
            while True:
                now = time.monotonic()
                if now >= deadline:
                    return False
                for channel, data in link.datagrams_to_send(now):
                    sock, port = (nav, navdata_port) if channel == "navdata" else (at, at_port)
                    with contextlib.suppress(OSError):
                        sock.sendto(data, (drone_ip, port))
                events = link.handle_timer(now)
                wait = max(0.0, min(link.get_timer(), deadline) - time.monotonic())
                if sel.select(wait):
                    while True:
                        try:
                            data, source = nav.recvfrom(65535)
                        except (BlockingIOError, InterruptedError, OSError):
                            break
                        events += link.receive_navdata(data, (source[0], source[1]), time.monotonic())
                for event in events:
                    if isinstance(event, ConfigAcked) and event.key == "video:video_channel":
                        return True
                    if isinstance(event, ConfigFailed) and event.key == "video:video_channel":
                        return False
    finally:
        nav.close()
        at.close()


# --- a flight's video (groundstation fly --video FILE.mp4) ---------------------------------------------


def check_video_path(path: Path, option: str = "--video") -> None:
    """A user's MP4 path: a .mp4 name in a folder that exists (exit 2 otherwise, before any work)."""
    if path.suffix.lower() != ".mp4":
        raise UserError(f"{option}: expected a .mp4 file, got {str(path)!r}")
    if not path.parent.exists():
        raise UserError(f"{option}: the folder {str(path.parent)!r} does not exist")


class FlightVideo:
    """Record (and publish on ``/video``) the video of the flight's backend on its own thread.

    The backend's video address is read at each connection attempt (the ``sim`` backend binds its
    port when the runner opens it). :attr:`log_sink` is the flight log made safe for the two
    threads that write it (the tick and the video); give it to the runner instead of the log.
    """

    def __init__(
        self,
        path: Path,
        backend: Any,
        log: RecordSink | None,
        frame_id: str = "front",
        out: TextIO | None = None,
    ) -> None:
        check_video_path(path)
        self.path = path
        self.out = out  # where close() reports the stream's figures (None: logging only)
        if getattr(backend, "name", "") == "lockstep" or not hasattr(backend, "video_port"):
            raise UserError("--video: needs a backend with a video stream (sim or drone), not lockstep")
        self.backend = backend
        self.log_sink: RecordSink | None = SerializedSink(log) if log is not None else None

        def address() -> tuple[str, int] | None:
            port = getattr(backend, "video_port", None)
            return (backend.drone_ip, port) if port else None

        self.client = VideoClient(
            VideoClientConfig(host=str(backend.drone_ip)),
            record=path,
            clock=backend.clock.now,
            address=address,
        )
        self.publisher: LogVideoSink | None = None
        if self.log_sink is not None:
            self.publisher = LogVideoSink(self.log_sink, frame_id)
            self.client.add_sink(self.publisher)
        self.client.start()

    def feed_console(self, feed: Any, max_rate_hz: float = 10.0) -> None:
        """Hand the newest decoded picture to the operator console's video panel (``VideoFeed``),
        at most ``max_rate_hz`` JPEGs a second, on the video thread."""
        period = 1.0 / max_rate_hz
        last = [-math.inf]

        def to_console(unit: VideoAccessUnit) -> None:
            now = time.monotonic()
            if now - last[0] < period:
                return
            jpeg = self.client.latest_jpeg()
            if jpeg is not None:
                last[0] = now
                feed.publish(jpeg)

        self.client.add_sink(to_console)

    def close(self) -> dict[str, Any]:
        """Stop the client, finish the MP4; returns (and reports) the stream's figures."""
        self.client.close()
        summary = self.client.stats.summary()
        summary["recorded_frames"] = self.client.recorder.frames if self.client.recorder is not None else 0
        line = (
            f"video: {summary['recorded_frames']} frames recorded to {self.path}, {summary['fps']} fps, "
            f"{summary['dropped']} dropped, decode latency p50 {summary['decode_latency_ms_p50']} ms "
            f"p99 {summary['decode_latency_ms_p99']} ms"
        )
        logger.info("%s", line)
        if self.out is not None:
            print(line, file=self.out)
        return summary
