"""Navdata codec of the AR.Drone 2.0 (UDP 5554): bytes in, typed values out, and back.

Layouts and sizes from Parrot ARDroneLib ``Soft/Common/navdata_common.h`` (SDK 2.0.1, plus the
fw 2.4.8 additions of its ``gps`` branch), as summarised in ``shared/reference/ardrone-protocol.md``
section 3. Everything on the wire is packed little-endian with no alignment.

Packet: 16-byte header (magic, ardrone_state, sequence, vision_defined), then options
``u16 tag | u16 size | payload`` where ``size`` counts the 4-byte option header, ending with the
checksum option (tag 0xFFFF, size 8, u32 = sum of every byte before it).

Robustness rules (section 3.4 and the client bugs of section 9): every option is advanced by its own
size field, so grown options (pwm 92, magneto 83, wind_speed 64, GPS 216/480) decode from their
known prefix and the growth is ignored; unknown tags (and options shorter than their known layout)
are kept as raw bytes; a size below 4 or an option running past the end is a ``NavdataError``; the
walker always advances by at least 4 bytes, so it cannot loop.

Laziness: :func:`decode_navdata` checks the header, every option's framing and the checksum (so a
malformed datagram is refused there, never later), records where each option's payload starts,
and builds an option's dataclass only when it is read (:class:`NavdataOptions`, cached per
datagram). A ground station reads ``demo`` and seldom anything else.

Speed: a drone repeats one option layout, so from its second sighting a layout gets a checker
generated for it (one struct reading only the option headers and the checksum, compared with the
layout's), and its options get generated decoders (one unpack, plain attribute stores).

Option dataclasses keep the wire values and the SDK field names (``alim3V3``, ``est_bias_PWM``...
hence the ``noqa: N815``). Only ``Demo`` converts to SI at this boundary (mdeg -> rad, mm -> m,
mm/s -> m/s).
"""

from __future__ import annotations

import math
import operator
import struct
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field, fields
from typing import Any, TypeVar
from zlib import adler32 as _adler32

from ardrone_proto.constants import (
    NAVDATA_CKS_SIZE,
    NAVDATA_CKS_TAG,
    NAVDATA_HEADER,
    NAVDATA_HEADER_DIFFERENTIAL,
    NAVDATA_HEADER_SIZE,
    ArdroneState,
    NavdataTag,
)
from ardrone_proto.errors import ChecksumError, NavdataError

__all__ = [
    "MAX_NAVDATA_BYTES",
    "AdcDataFrame",
    "Altitude",
    "CameraSettings",
    "Demo",
    "EulerAngles",
    "Games",
    "Gps",
    "GyrosOffsets",
    "HdvideoStream",
    "Host",
    "KalmanPressure",
    "Magneto",
    "Navdata",
    "NavdataOption",
    "NavdataOptions",
    "PhysMeasures",
    "PressureRaw",
    "Pwm",
    "RawMeasures",
    "RawOption",
    "RcReferences",
    "References",
    "Time",
    "TrackersSend",
    "Trims",
    "VideoStream",
    "Vision",
    "VisionDetect",
    "VisionOf",
    "VisionPerf",
    "VisionRaw",
    "Watchdog",
    "Wifi",
    "WindSpeed",
    "Zimmu3000",
    "checksum_of",
    "decode_navdata",
    "encode_bootstrap",
    "encode_demo_packet",
    "encode_navdata",
    "encode_option",
    "navdata_to_json",
    "option_name",
]

MAX_NAVDATA_BYTES = 65536
"""Inputs longer than this are rejected before parsing (a UDP datagram cannot be longer)."""

_HEADER = struct.Struct("<IIII")
_OPTION_HEADER = struct.Struct("<HH")
_U32 = struct.Struct("<I")
_F32 = struct.Struct("<f")
_CKS = struct.Struct("<HHI")
_MAGICS = (NAVDATA_HEADER, NAVDATA_HEADER_DIFFERENTIAL)

_MDEG_TO_RAD = math.pi / 180000.0
_RAD_TO_MDEG = 180000.0 / math.pi

# adler32's first half is (1 + sum of bytes) mod 65521; started at 0 and fed at most 256 bytes
# (256 * 255 = 65280 < 65521) it is the exact byte sum, computed in C. Summing those per 256-byte
# chunk is about 5x faster than sum() over the bytes (the navdata checksum is a plain byte sum).
_CKS_CHUNK = 256


def checksum_of(data: bytes | bytearray | memoryview, end: int | None = None) -> int:
    """The navdata checksum: the unsigned sum of ``data[:end]`` (u32, as the SDK computes it)."""
    view = memoryview(data)[: len(data) if end is None else end]
    total = sum([_adler32(view[i : i + _CKS_CHUNK], 0) & 0xFFFF for i in range(0, len(view), _CKS_CHUNK)])
    return total & 0xFFFFFFFF


def _f32(x: float) -> float:
    """Round a float to the nearest float32, as it will be read back from the wire."""
    return float(_F32.unpack(_F32.pack(x))[0])


_new = object.__new__

_IDENTITY33 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
_ZERO9 = (0.0,) * 9
_ZERO3 = (0.0,) * 3

# ---------------------------------------------------------------------------------------------
# Option dataclasses (navdata_common.h). Arrays are tuples; matrix33_t is 9 floats row-major,
# vector31_t 3 floats, screen_point_t (x, y).
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Demo:
    """``navdata_demo_t`` (tag 0, 148 bytes) in SI units.

    Build it for the emulator with the SI values as keywords; the rest defaults to what a real
    drone sends in demo mode (detection camera type 3 = none, deprecated camera fields zero /
    identity). ``ctrl_state`` is the raw wire word ``(flight_state << 16) | minor_state``.
    """

    flight_state: int
    minor_state: int = 0
    battery_percent: int = 100
    theta_rad: float = 0.0
    phi_rad: float = 0.0
    psi_rad: float = 0.0
    altitude_m: float = 0.0
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    vz_mps: float = 0.0
    num_frames: int = 0
    detection_camera_rot: tuple[float, ...] = _ZERO9
    detection_camera_trans: tuple[float, ...] = _ZERO3
    detection_tag_index: int = 0
    detection_camera_type: int = 3
    drone_camera_rot: tuple[float, ...] = _IDENTITY33
    drone_camera_trans: tuple[float, ...] = _ZERO3

    def __post_init__(self) -> None:
        for name in ("flight_state", "minor_state"):
            if not 0 <= getattr(self, name) <= 0xFFFF:
                raise ValueError(f"{name}: {getattr(self, name)} is outside 0..65535")
        for name in ("battery_percent", "num_frames", "detection_tag_index", "detection_camera_type"):
            if not 0 <= getattr(self, name) <= 0xFFFFFFFF:
                raise ValueError(f"{name}: {getattr(self, name)} is outside the u32 range")
        for name, n in (
            ("detection_camera_rot", 9),
            ("detection_camera_trans", 3),
            ("drone_camera_rot", 9),
            ("drone_camera_trans", 3),
        ):
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name}: expected {n} values")
        if not math.isfinite(self.altitude_m) or not -2147483.648 <= self.altitude_m <= 2147483.647:
            raise ValueError(f"altitude_m: {self.altitude_m} cannot be sent as i32 millimetres")

    @classmethod
    def from_si(
        cls,
        flight_state: int,
        minor_state: int,
        battery_percent: int,
        theta_rad: float,
        phi_rad: float,
        psi_rad: float,
        altitude_m: float,
        vx_mps: float,
        vy_mps: float,
        vz_mps: float,
    ) -> Demo:
        """The emulator's constructor: the values it models, everything else as a real drone."""
        return cls(
            flight_state=flight_state,
            minor_state=minor_state,
            battery_percent=battery_percent,
            theta_rad=theta_rad,
            phi_rad=phi_rad,
            psi_rad=psi_rad,
            altitude_m=altitude_m,
            vx_mps=vx_mps,
            vy_mps=vy_mps,
            vz_mps=vz_mps,
        )

    @property
    def ctrl_state(self) -> int:
        return (self.flight_state << 16) | self.minor_state


@dataclass(frozen=True)
class Time:
    """``navdata_time_t`` (tag 1, 8 bytes): u32 with 11 bits of seconds, 21 of microseconds."""

    seconds: int = 0
    microseconds: int = 0

    @property
    def time(self) -> int:
        """The raw SDK word."""
        return ((self.seconds & 0x7FF) << 21) | (self.microseconds & 0x1FFFFF)

    @property
    def time_s(self) -> float:
        return self.seconds + self.microseconds * 1e-6


@dataclass(frozen=True)
class RawMeasures:
    """``navdata_raw_measures_t`` (tag 2, 52 bytes)."""

    raw_accs: tuple[int, ...] = (0, 0, 0)
    raw_gyros: tuple[int, ...] = (0, 0, 0)
    raw_gyros_110: tuple[int, ...] = (0, 0)
    vbat_raw: int = 0
    us_debut_echo: int = 0
    us_fin_echo: int = 0
    us_association_echo: int = 0
    us_distance_echo: int = 0
    us_courbe_temps: int = 0
    us_courbe_valeur: int = 0
    us_courbe_ref: int = 0
    flag_echo_ini: int = 0
    nb_echo: int = 0
    sum_echo: int = 0
    alt_temp_raw: int = 0
    gradient: int = 0


@dataclass(frozen=True)
class PhysMeasures:
    """``navdata_phys_measures_t`` (tag 3, 46 bytes; the u16 at @8 leaves later floats unaligned)."""

    accs_temp: float = 0.0
    gyro_temp: int = 0
    phys_accs: tuple[float, ...] = _ZERO3
    phys_gyros: tuple[float, ...] = _ZERO3
    alim3V3: int = 0  # noqa: N815
    vrefEpson: int = 0  # noqa: N815
    vrefIDG: int = 0  # noqa: N815


@dataclass(frozen=True)
class GyrosOffsets:
    """``navdata_gyros_offsets_t`` (tag 4, 16 bytes)."""

    offset_g: tuple[float, ...] = _ZERO3


@dataclass(frozen=True)
class EulerAngles:
    """``navdata_euler_angles_t`` (tag 5, 12 bytes): accelerometer angles in mdeg."""

    theta_a: float = 0.0
    phi_a: float = 0.0


@dataclass(frozen=True)
class References:
    """``navdata_references_t`` (tag 6, 88 bytes)."""

    ref_theta: int = 0
    ref_phi: int = 0
    ref_theta_I: int = 0  # noqa: N815
    ref_phi_I: int = 0  # noqa: N815
    ref_pitch: int = 0
    ref_roll: int = 0
    ref_yaw: int = 0
    ref_psi: int = 0
    vx_ref: float = 0.0
    vy_ref: float = 0.0
    theta_mod: float = 0.0
    phi_mod: float = 0.0
    k_v_x: float = 0.0
    k_v_y: float = 0.0
    k_mode: int = 0
    ui_time: float = 0.0
    ui_theta: float = 0.0
    ui_phi: float = 0.0
    ui_psi: float = 0.0
    ui_psi_accuracy: float = 0.0
    ui_seq: int = 0


@dataclass(frozen=True)
class Trims:
    """``navdata_trims_t`` (tag 7, 16 bytes)."""

    angular_rates_trim_r: float = 0.0
    euler_angles_trim_theta: float = 0.0
    euler_angles_trim_phi: float = 0.0


@dataclass(frozen=True)
class RcReferences:
    """``navdata_rc_references_t`` (tag 8, 24 bytes)."""

    rc_ref_pitch: int = 0
    rc_ref_roll: int = 0
    rc_ref_yaw: int = 0
    rc_ref_gaz: int = 0
    rc_ref_ag: int = 0


@dataclass(frozen=True)
class Pwm:
    """``navdata_pwm_t`` (tag 9, 76 bytes in SDK 2.0; fw 2.4.8 appends 4 u32 motor status = 92)."""

    motor1: int = 0
    motor2: int = 0
    motor3: int = 0
    motor4: int = 0
    sat_motor1: int = 0
    sat_motor2: int = 0
    sat_motor3: int = 0
    sat_motor4: int = 0
    gaz_feed_forward: float = 0.0
    gaz_altitude: float = 0.0
    altitude_integral: float = 0.0
    vz_ref: float = 0.0
    u_pitch: int = 0
    u_roll: int = 0
    u_yaw: int = 0
    yaw_u_I: float = 0.0  # noqa: N815
    u_pitch_planif: int = 0
    u_roll_planif: int = 0
    u_yaw_planif: int = 0
    u_gaz_planif: float = 0.0
    current_motor1: int = 0
    current_motor2: int = 0
    current_motor3: int = 0
    current_motor4: int = 0
    altitude_prop: float = 0.0
    altitude_der: float = 0.0


@dataclass(frozen=True)
class Altitude:
    """``navdata_altitude_t`` (tag 10, 56 bytes)."""

    altitude_vision: int = 0
    altitude_vz: float = 0.0
    altitude_ref: int = 0
    altitude_raw: int = 0
    obs_accZ: float = 0.0  # noqa: N815
    obs_alt: float = 0.0
    obs_x: tuple[float, ...] = _ZERO3
    obs_state: int = 0
    est_vb: tuple[float, ...] = (0.0, 0.0)
    est_state: int = 0


@dataclass(frozen=True)
class VisionRaw:
    """``navdata_vision_raw_t`` (tag 11, 16 bytes)."""

    vision_tx_raw: float = 0.0
    vision_ty_raw: float = 0.0
    vision_tz_raw: float = 0.0


@dataclass(frozen=True)
class VisionOf:
    """``navdata_vision_of_t`` (tag 12, 44 bytes)."""

    of_dx: tuple[float, ...] = (0.0,) * 5
    of_dy: tuple[float, ...] = (0.0,) * 5


@dataclass(frozen=True)
class Vision:
    """``navdata_vision_t`` (tag 13, 92 bytes)."""

    vision_state: int = 0
    vision_misc: int = 0
    vision_phi_trim: float = 0.0
    vision_phi_ref_prop: float = 0.0
    vision_theta_trim: float = 0.0
    vision_theta_ref_prop: float = 0.0
    new_raw_picture: int = 0
    theta_capture: float = 0.0
    phi_capture: float = 0.0
    psi_capture: float = 0.0
    altitude_capture: int = 0
    time_capture: int = 0
    body_v: tuple[float, ...] = _ZERO3
    delta_phi: float = 0.0
    delta_theta: float = 0.0
    delta_psi: float = 0.0
    gold_defined: int = 0
    gold_reset: int = 0
    gold_x: float = 0.0
    gold_y: float = 0.0


@dataclass(frozen=True)
class VisionPerf:
    """``navdata_vision_perf_t`` (tag 14, 108 bytes)."""

    time_szo: float = 0.0
    time_corners: float = 0.0
    time_compute: float = 0.0
    time_tracking: float = 0.0
    time_trans: float = 0.0
    time_update: float = 0.0
    time_custom: tuple[float, ...] = (0.0,) * 20


@dataclass(frozen=True)
class TrackersSend:
    """``navdata_trackers_send_t`` (tag 15, 364 bytes): 30 lock flags and 30 (x, y) points."""

    locked: tuple[int, ...] = (0,) * 30
    point: tuple[tuple[int, ...], ...] = ((0, 0),) * 30


@dataclass(frozen=True)
class VisionDetect:
    """``navdata_vision_detect_t`` (tag 16, 328 bytes): up to 4 detections."""

    nb_detected: int = 0
    type: tuple[int, ...] = (0,) * 4
    xc: tuple[int, ...] = (0,) * 4
    yc: tuple[int, ...] = (0,) * 4
    width: tuple[int, ...] = (0,) * 4
    height: tuple[int, ...] = (0,) * 4
    dist: tuple[int, ...] = (0,) * 4
    orientation_angle: tuple[float, ...] = (0.0,) * 4
    rotation: tuple[tuple[float, ...], ...] = (_ZERO9,) * 4
    translation: tuple[tuple[float, ...], ...] = (_ZERO3,) * 4
    camera_source: tuple[int, ...] = (0,) * 4


@dataclass(frozen=True)
class Watchdog:
    """``navdata_watchdog_t`` (tag 17, 8 bytes)."""

    watchdog: int = 0


@dataclass(frozen=True)
class AdcDataFrame:
    """``navdata_adc_data_frame_t`` (tag 18, 40 bytes)."""

    version: int = 0
    data_frame: tuple[int, ...] = (0,) * 32


@dataclass(frozen=True)
class VideoStream:
    """``navdata_video_stream_t`` (tag 19, 65 bytes)."""

    quant: int = 0
    frame_size: int = 0
    frame_number: int = 0
    atcmd_ref_seq: int = 0
    atcmd_mean_ref_gap: int = 0
    atcmd_var_ref_gap: float = 0.0
    atcmd_ref_quality: int = 0
    out_bitrate: int = 0
    desired_bitrate: int = 0
    data1: int = 0
    data2: int = 0
    data3: int = 0
    data4: int = 0
    data5: int = 0
    tcp_queue_level: int = 0
    fifo_queue_level: int = 0


@dataclass(frozen=True)
class Games:
    """``navdata_games_t`` (tag 20, 12 bytes)."""

    double_tap_counter: int = 0
    finish_line_counter: int = 0


@dataclass(frozen=True)
class PressureRaw:
    """``navdata_pressure_raw_t`` (tag 21, 18 bytes): temperature in 0.1 °C, pressure in Pa."""

    up: int = 0
    ut: int = 0
    Temperature_meas: int = 0
    Pression_meas: int = 0


@dataclass(frozen=True)
class Magneto:
    """``navdata_magneto_t`` (tag 22, 75 bytes; fw 2.4.8 appends 2 f32 = 83)."""

    mx: int = 0
    my: int = 0
    mz: int = 0
    magneto_raw: tuple[float, ...] = _ZERO3
    magneto_rectified: tuple[float, ...] = _ZERO3
    magneto_offset: tuple[float, ...] = _ZERO3
    heading_unwrapped: float = 0.0
    heading_gyro_unwrapped: float = 0.0
    heading_fusion_unwrapped: float = 0.0
    magneto_calibration_ok: int = 0
    magneto_state: int = 0
    magneto_radius: float = 0.0
    error_mean: float = 0.0
    error_var: float = 0.0


@dataclass(frozen=True)
class WindSpeed:
    """``navdata_wind_speed_t`` (tag 23, 56 bytes; fw 2.4.8 appends state_x7, state_x8 = 64)."""

    wind_speed: float = 0.0
    wind_angle: float = 0.0
    wind_compensation_theta: float = 0.0
    wind_compensation_phi: float = 0.0
    state_x1: float = 0.0
    state_x2: float = 0.0
    state_x3: float = 0.0
    state_x4: float = 0.0
    state_x5: float = 0.0
    state_x6: float = 0.0
    magneto_debug1: float = 0.0
    magneto_debug2: float = 0.0
    magneto_debug3: float = 0.0


@dataclass(frozen=True)
class KalmanPressure:
    """``navdata_kalman_pressure_t`` (tag 24, 72 bytes); the SDK ``bool_t`` fields are 4-byte ints."""

    offset_pressure: float = 0.0
    est_z: float = 0.0
    est_zdot: float = 0.0
    est_bias_PWM: float = 0.0  # noqa: N815
    est_biais_pression: float = 0.0
    offset_US: float = 0.0  # noqa: N815
    prediction_US: float = 0.0  # noqa: N815
    cov_alt: float = 0.0
    cov_PWM: float = 0.0  # noqa: N815
    cov_vitesse: float = 0.0
    bool_effet_sol: int = 0
    somme_inno: float = 0.0
    flag_rejet_US: int = 0  # noqa: N815
    u_multisinus: float = 0.0
    gaz_altitude: float = 0.0
    Flag_multisinus: int = 0
    Flag_multisinus_debut: int = 0


@dataclass(frozen=True)
class HdvideoStream:
    """``navdata_hdvideo_stream_t`` (tag 25, 32 bytes)."""

    hdvideo_state: int = 0
    storage_fifo_nb_packets: int = 0
    storage_fifo_size: int = 0
    usbkey_size: int = 0
    usbkey_freespace: int = 0
    frame_number: int = 0
    usbkey_remaining_time: int = 0


@dataclass(frozen=True)
class Wifi:
    """``navdata_wifi_t`` (tag 26, 8 bytes)."""

    link_quality: int = 0


@dataclass(frozen=True)
class Zimmu3000:
    """``navdata_zimmu_3000_t`` (tag 27 in SDK 2.0, 12 bytes)."""

    vzimmuLSB: int = 0  # noqa: N815
    vzfind: float = 0.0


@dataclass(frozen=True)
class Gps:
    """``navdata_gps_t`` (tag 27 on fw 2.4.8, 216 bytes); ``channels`` is 12 x (sat, c_n0)."""

    latitude: float = 0.0
    longitude: float = 0.0
    elevation: float = 0.0
    hdop: float = 0.0
    data_available: int = 0
    zero_validated: int = 0
    wpt_validated: int = 0
    lat0: float = 0.0
    long0: float = 0.0
    lat_fused: float = 0.0
    long_fused: float = 0.0
    gps_state: int = 0
    X_traj: float = 0.0
    X_ref: float = 0.0
    Y_traj: float = 0.0
    Y_ref: float = 0.0
    theta_p: float = 0.0
    phi_p: float = 0.0
    theta_i: float = 0.0
    phi_i: float = 0.0
    theta_d: float = 0.0
    phi_d: float = 0.0
    vdop: float = 0.0
    pdop: float = 0.0
    speed: float = 0.0
    lastFrameTimestamp: int = 0  # noqa: N815
    degree: float = 0.0
    degree_magnetic: float = 0.0
    ehpe: float = 0.0
    ehve: float = 0.0
    c_n0: float = 0.0
    nbsat: int = 0
    channels: tuple[tuple[int, ...], ...] = ((0, 0),) * 12
    is_gps_plugged: int = 0
    ephemerisStatus: int = 0  # noqa: N815
    vx_traj: float = 0.0
    vy_traj: float = 0.0
    firmwareStatus: int = 0  # noqa: N815


@dataclass(frozen=True)
class CameraSettings:
    """Tag 28 (fw >= 2.4.8, 6 bytes): an i16 temperature."""

    temperature: int = 0


@dataclass(frozen=True)
class Host:
    """``navdata_host_t`` (tag 29, fw >= 2.4.8, 32 bytes): echo of the host's last command."""

    host_flag: int = 0
    host_gaz: float = 0.0
    host_yaw: float = 0.0
    host_phi: float = 0.0
    host_theta: float = 0.0
    host_magneto_psi: float = 0.0
    host_magneto_psi_accuracy: float = 0.0


@dataclass(frozen=True)
class RawOption:
    """An option kept as bytes: an unknown tag, or a known tag too short for its layout.

    Also lets the encoder put any tag/payload on the wire (tests of grown or foreign options).
    """

    tag: int
    payload: bytes = b""

    def __post_init__(self) -> None:
        if not 0 <= self.tag <= 0xFFFF or self.tag == NAVDATA_CKS_TAG:
            raise ValueError(f"tag: {self.tag} is not a usable option tag")
        if len(self.payload) > 0xFFFF - 4:
            raise ValueError("payload: too long for the u16 size field")


NavdataOption = (
    Demo
    | Time
    | RawMeasures
    | PhysMeasures
    | GyrosOffsets
    | EulerAngles
    | References
    | Trims
    | RcReferences
    | Pwm
    | Altitude
    | VisionRaw
    | VisionOf
    | Vision
    | VisionPerf
    | TrackersSend
    | VisionDetect
    | Watchdog
    | AdcDataFrame
    | VideoStream
    | Games
    | PressureRaw
    | Magneto
    | WindSpeed
    | KalmanPressure
    | HdvideoStream
    | Wifi
    | Zimmu3000
    | Gps
    | CameraSettings
    | Host
    | RawOption
)

# ---------------------------------------------------------------------------------------------
# Table-driven layouts: one precompiled struct per option, fields in wire order.
# Spec items are "name:fmt" with fmt "H" (scalar), "3H" (array) or "4x9f" (array of arrays).
# ---------------------------------------------------------------------------------------------


_Buffer = bytes | bytearray | memoryview
_Decoder = Callable[[_Buffer, int], Any]


def _make_decoder(
    cls: type[Any],
    names: tuple[str, ...],
    layout: struct.Struct,
    getter: Callable[[tuple[Any, ...]], Any] | None,
    nested: tuple[tuple[int, Callable[[tuple[Any, ...]], tuple[Any, ...]]], ...],
) -> _Decoder:
    """A decoder closure for one option: everything it needs is a local (the hot path)."""
    unpack_from = layout.unpack_from
    new = _new

    # The wire values are valid by construction, so the frozen __init__ (one object.__setattr__
    # per field) is skipped and the instance dict filled in one call: half the decode time.
    if getter is None:

        def decode_flat(data: bytes | bytearray | memoryview, offset: int) -> Any:
            obj = new(cls)
            obj.__dict__.update(zip(names, unpack_from(data, offset), strict=False))
            return obj

        return decode_flat
    if not nested:

        def decode_arrays(data: bytes | bytearray | memoryview, offset: int) -> Any:
            obj = new(cls)
            obj.__dict__.update(zip(names, getter(unpack_from(data, offset)), strict=False))
            return obj

        return decode_arrays

    def decode_nested(data: bytes | bytearray | memoryview, offset: int) -> Any:
        values = unpack_from(data, offset)
        parts = list(getter(values))
        for index, rows in nested:
            parts[index] = rows(values)
        obj = new(cls)
        obj.__dict__.update(zip(names, parts, strict=False))
        return obj

    return decode_nested


def _single_getter(key: int | slice) -> Callable[[tuple[Any, ...]], tuple[Any, ...]]:
    return lambda values: (values[key],)


class _Layout:
    """How one option dataclass maps to its bytes; built once at import."""

    __slots__ = (
        "cls",
        "decode",
        "getter",
        "name",
        "names",
        "nested",
        "plan",
        "size",
        "struct",
        "tag",
        "unpack_from",
    )

    def __init__(self, tag: int, name: str, cls: type[Any], spec: str, size: int) -> None:
        self.tag = tag
        self.name = name
        self.cls = cls
        fmt = ["<"]
        plan: list[tuple[str, int, int, int]] = []  # (name, start, outer count or 0, inner count)
        index = 0
        for item in spec.split():
            fname, code = item.split(":")
            kind = code[-1]
            dims = code[:-1]
            if not dims:
                plan.append((fname, index, 0, 0))
                fmt.append(kind)
                index += 1
            elif "x" in dims:
                outer, inner = (int(d) for d in dims.split("x"))
                plan.append((fname, index, outer, inner))
                fmt.append(f"{outer * inner}{kind}")
                index += outer * inner
            else:
                plan.append((fname, index, int(dims), 0))
                fmt.append(f"{dims}{kind}")
                index += int(dims)
        self.struct = struct.Struct("".join(fmt))
        self.names = tuple(p[0] for p in plan)
        self.plan = tuple(plan)
        self.unpack_from = self.struct.unpack_from
        # One C-level itemgetter picks every field (an index or a slice) out of the flat tuple;
        # arrays of arrays get their own itemgetter of row slices.
        keys: list[int | slice] = []
        nested: list[tuple[int, Callable[[tuple[Any, ...]], tuple[Any, ...]]]] = []
        for i, (_fname, start, outer, inner) in enumerate(plan):
            if outer == 0:
                keys.append(start)
            elif inner == 0:
                keys.append(slice(start, start + outer))
            else:
                keys.append(slice(start, start + outer * inner))
                rows = [slice(start + r * inner, start + (r + 1) * inner) for r in range(outer)]
                nested.append((i, operator.itemgetter(*rows)))
        flat = all(p[2] == 0 for p in plan)
        self.getter: Callable[[tuple[Any, ...]], Any] | None = None
        if not flat:
            # itemgetter of a single key returns the item itself, not a 1-tuple.
            self.getter = operator.itemgetter(*keys) if len(keys) > 1 else _single_getter(keys[0])
        self.nested = tuple(nested)
        self.decode = _make_decoder(cls, self.names, self.struct, self.getter, self.nested)
        self.size = 4 + self.struct.size
        declared = tuple(f.name for f in fields(cls))
        # A typo in a spec would silently shift every later field: refuse to import instead.
        if declared != self.names or self.size != size:
            raise TypeError(f"navdata layout of {cls.__name__} disagrees with its dataclass or SDK size")

    def flatten(self, option: object) -> list[Any]:
        flat: list[Any] = []
        for fname, _start, outer, inner in self.plan:
            value = getattr(option, fname)
            if outer == 0:
                flat.append(value)
                continue
            if len(value) != outer:
                raise ValueError(f"{self.cls.__name__}.{fname}: expected {outer} values, got {len(value)}")
            if inner == 0:
                flat.extend(value)
                continue
            for row in value:
                if len(row) != inner:
                    raise ValueError(f"{self.cls.__name__}.{fname}: expected rows of {inner} values")
                flat.extend(row)
        return flat

    def encode(self, option: object) -> bytes:
        try:
            body = self.struct.pack(*self.flatten(option))
        except struct.error as exc:
            raise ValueError(f"{self.cls.__name__}: a value does not fit its wire type ({exc})") from exc
        return _OPTION_HEADER.pack(self.tag, self.size) + body


_T = NavdataTag
_LAYOUT_LIST = (
    _Layout(
        _T.RAW_MEASURES,
        "raw_measures",
        RawMeasures,
        "raw_accs:3H raw_gyros:3h raw_gyros_110:2h vbat_raw:I us_debut_echo:H us_fin_echo:H "
        "us_association_echo:H us_distance_echo:H us_courbe_temps:H us_courbe_valeur:H us_courbe_ref:H "
        "flag_echo_ini:H nb_echo:H sum_echo:I alt_temp_raw:i gradient:h",
        52,
    ),
    _Layout(
        _T.PHYS_MEASURES,
        "phys_measures",
        PhysMeasures,
        "accs_temp:f gyro_temp:H phys_accs:3f phys_gyros:3f alim3V3:I vrefEpson:I vrefIDG:I",
        46,
    ),
    _Layout(_T.GYROS_OFFSETS, "gyros_offsets", GyrosOffsets, "offset_g:3f", 16),
    _Layout(_T.EULER_ANGLES, "euler_angles", EulerAngles, "theta_a:f phi_a:f", 12),
    _Layout(
        _T.REFERENCES,
        "references",
        References,
        "ref_theta:i ref_phi:i ref_theta_I:i ref_phi_I:i ref_pitch:i ref_roll:i ref_yaw:i ref_psi:i "
        "vx_ref:f vy_ref:f theta_mod:f phi_mod:f k_v_x:f k_v_y:f k_mode:I ui_time:f ui_theta:f ui_phi:f "
        "ui_psi:f ui_psi_accuracy:f ui_seq:i",
        88,
    ),
    _Layout(
        _T.TRIMS,
        "trims",
        Trims,
        "angular_rates_trim_r:f euler_angles_trim_theta:f euler_angles_trim_phi:f",
        16,
    ),
    _Layout(
        _T.RC_REFERENCES,
        "rc_references",
        RcReferences,
        "rc_ref_pitch:i rc_ref_roll:i rc_ref_yaw:i rc_ref_gaz:i rc_ref_ag:i",
        24,
    ),
    _Layout(
        _T.PWM,
        "pwm",
        Pwm,
        "motor1:B motor2:B motor3:B motor4:B sat_motor1:B sat_motor2:B sat_motor3:B sat_motor4:B "
        "gaz_feed_forward:f gaz_altitude:f altitude_integral:f vz_ref:f u_pitch:i u_roll:i u_yaw:i "
        "yaw_u_I:f u_pitch_planif:i u_roll_planif:i u_yaw_planif:i u_gaz_planif:f current_motor1:H "
        "current_motor2:H current_motor3:H current_motor4:H altitude_prop:f altitude_der:f",
        76,
    ),
    _Layout(
        _T.ALTITUDE,
        "altitude",
        Altitude,
        "altitude_vision:i altitude_vz:f altitude_ref:i altitude_raw:i obs_accZ:f obs_alt:f obs_x:3f "
        "obs_state:I est_vb:2f est_state:I",
        56,
    ),
    _Layout(_T.VISION_RAW, "vision_raw", VisionRaw, "vision_tx_raw:f vision_ty_raw:f vision_tz_raw:f", 16),
    _Layout(_T.VISION_OF, "vision_of", VisionOf, "of_dx:5f of_dy:5f", 44),
    _Layout(
        _T.VISION,
        "vision",
        Vision,
        "vision_state:I vision_misc:i vision_phi_trim:f vision_phi_ref_prop:f vision_theta_trim:f "
        "vision_theta_ref_prop:f new_raw_picture:i theta_capture:f phi_capture:f psi_capture:f "
        "altitude_capture:i time_capture:I body_v:3f delta_phi:f delta_theta:f delta_psi:f "
        "gold_defined:I gold_reset:I gold_x:f gold_y:f",
        92,
    ),
    _Layout(
        _T.VISION_PERF,
        "vision_perf",
        VisionPerf,
        "time_szo:f time_corners:f time_compute:f time_tracking:f time_trans:f time_update:f time_custom:20f",
        108,
    ),
    _Layout(_T.TRACKERS_SEND, "trackers_send", TrackersSend, "locked:30i point:30x2i", 364),
    _Layout(
        _T.VISION_DETECT,
        "vision_detect",
        VisionDetect,
        "nb_detected:I type:4I xc:4I yc:4I width:4I height:4I dist:4I orientation_angle:4f "
        "rotation:4x9f translation:4x3f camera_source:4I",
        328,
    ),
    _Layout(_T.WATCHDOG, "watchdog", Watchdog, "watchdog:i", 8),
    _Layout(_T.ADC_DATA_FRAME, "adc_data_frame", AdcDataFrame, "version:I data_frame:32B", 40),
    _Layout(
        _T.VIDEO_STREAM,
        "video_stream",
        VideoStream,
        "quant:B frame_size:I frame_number:I atcmd_ref_seq:I atcmd_mean_ref_gap:I atcmd_var_ref_gap:f "
        "atcmd_ref_quality:I out_bitrate:I desired_bitrate:I data1:i data2:i data3:i data4:i data5:i "
        "tcp_queue_level:I fifo_queue_level:I",
        65,
    ),
    _Layout(_T.GAMES, "games", Games, "double_tap_counter:I finish_line_counter:I", 12),
    _Layout(
        _T.PRESSURE_RAW,
        "pressure_raw",
        PressureRaw,
        "up:i ut:h Temperature_meas:i Pression_meas:i",
        18,
    ),
    _Layout(
        _T.MAGNETO,
        "magneto",
        Magneto,
        "mx:h my:h mz:h magneto_raw:3f magneto_rectified:3f magneto_offset:3f heading_unwrapped:f "
        "heading_gyro_unwrapped:f heading_fusion_unwrapped:f magneto_calibration_ok:B magneto_state:I "
        "magneto_radius:f error_mean:f error_var:f",
        75,
    ),
    _Layout(
        _T.WIND_SPEED,
        "wind_speed",
        WindSpeed,
        "wind_speed:f wind_angle:f wind_compensation_theta:f wind_compensation_phi:f state_x1:f "
        "state_x2:f state_x3:f state_x4:f state_x5:f state_x6:f magneto_debug1:f magneto_debug2:f "
        "magneto_debug3:f",
        56,
    ),
    _Layout(
        _T.KALMAN_PRESSURE,
        "kalman_pressure",
        KalmanPressure,
        "offset_pressure:f est_z:f est_zdot:f est_bias_PWM:f est_biais_pression:f offset_US:f "
        "prediction_US:f cov_alt:f cov_PWM:f cov_vitesse:f bool_effet_sol:I somme_inno:f "
        "flag_rejet_US:I u_multisinus:f gaz_altitude:f Flag_multisinus:I Flag_multisinus_debut:I",
        72,
    ),
    _Layout(
        _T.HDVIDEO_STREAM,
        "hdvideo_stream",
        HdvideoStream,
        "hdvideo_state:I storage_fifo_nb_packets:I storage_fifo_size:I usbkey_size:I "
        "usbkey_freespace:I frame_number:I usbkey_remaining_time:I",
        32,
    ),
    _Layout(_T.WIFI, "wifi", Wifi, "link_quality:I", 8),
    _Layout(_T.ZIMMU_3000, "zimmu_3000", Zimmu3000, "vzimmuLSB:i vzfind:f", 12),
    _Layout(
        _T.ZIMMU_3000,
        "gps",
        Gps,
        "latitude:d longitude:d elevation:d hdop:d data_available:I zero_validated:I wpt_validated:I "
        "lat0:d long0:d lat_fused:d long_fused:d gps_state:I X_traj:f X_ref:f Y_traj:f Y_ref:f "
        "theta_p:f phi_p:f theta_i:f phi_i:f theta_d:f phi_d:f vdop:d pdop:d speed:f "
        "lastFrameTimestamp:I degree:f degree_magnetic:f ehpe:f ehve:f c_n0:f nbsat:I channels:12x2B "
        "is_gps_plugged:I ephemerisStatus:I vx_traj:f vy_traj:f firmwareStatus:I",
        216,
    ),
    _Layout(_T.CAMERA_SETTINGS, "camera_settings", CameraSettings, "temperature:h", 6),
    _Layout(
        _T.HOST,
        "host",
        Host,
        "host_flag:i host_gaz:f host_yaw:f host_phi:f host_theta:f host_magneto_psi:f "
        "host_magneto_psi_accuracy:f",
        32,
    ),
)

_LAYOUT_BY_TAG: dict[int, _Layout] = {lay.tag: lay for lay in _LAYOUT_LIST if lay.cls is not Gps}
_LAYOUT_BY_CLASS: dict[type[Any], _Layout] = {lay.cls: lay for lay in _LAYOUT_LIST}
_GPS_LAYOUT = _LAYOUT_BY_CLASS[Gps]

_DEMO_STRUCT = struct.Struct("<IIfffifffI9f3fII9f3f")
_DEMO_SIZE = 4 + _DEMO_STRUCT.size  # 148
_TIME_SIZE = 8
_DEMO_HEADER = _OPTION_HEADER.pack(NavdataTag.DEMO, _DEMO_SIZE)

_OPTION_NAME_BY_CLASS: dict[type[Any], str] = {
    Demo: "demo",
    Time: "time",
    **{lay.cls: lay.name for lay in _LAYOUT_LIST},
}
_OPTION_TAG_BY_NAME: dict[str, int] = {
    "demo": NavdataTag.DEMO,
    "time": NavdataTag.TIME,
    **{lay.name: lay.tag for lay in _LAYOUT_LIST},
}


def _decode_demo(data: bytes | bytearray | memoryview, offset: int) -> Demo:
    v = _DEMO_STRUCT.unpack_from(data, offset)
    ctrl = v[0]
    demo: Demo = _new(Demo)
    demo.__dict__.update(
        flight_state=ctrl >> 16,
        minor_state=ctrl & 0xFFFF,
        battery_percent=v[1],
        theta_rad=v[2] * _MDEG_TO_RAD,
        phi_rad=v[3] * _MDEG_TO_RAD,
        psi_rad=v[4] * _MDEG_TO_RAD,
        altitude_m=v[5] / 1000.0,
        vx_mps=v[6] / 1000.0,
        vy_mps=v[7] / 1000.0,
        vz_mps=v[8] / 1000.0,
        num_frames=v[9],
        detection_camera_rot=v[10:19],
        detection_camera_trans=v[19:22],
        detection_tag_index=v[22],
        detection_camera_type=v[23],
        drone_camera_rot=v[24:33],
        drone_camera_trans=v[33:36],
    )
    return demo


def _encode_demo(demo: Demo) -> bytes:
    try:
        body = _DEMO_STRUCT.pack(
            demo.ctrl_state,
            demo.battery_percent,
            demo.theta_rad * _RAD_TO_MDEG,
            demo.phi_rad * _RAD_TO_MDEG,
            demo.psi_rad * _RAD_TO_MDEG,
            round(demo.altitude_m * 1000.0),
            demo.vx_mps * 1000.0,
            demo.vy_mps * 1000.0,
            demo.vz_mps * 1000.0,
            demo.num_frames,
            *demo.detection_camera_rot,
            *demo.detection_camera_trans,
            demo.detection_tag_index,
            demo.detection_camera_type,
            *demo.drone_camera_rot,
            *demo.drone_camera_trans,
        )
    except (struct.error, OverflowError) as exc:
        raise ValueError(f"Demo: a value does not fit its wire type ({exc})") from exc
    return _DEMO_HEADER + body


def _decode_time(data: bytes | bytearray | memoryview, offset: int) -> Time:
    raw = _U32.unpack_from(data, offset)[0]
    return Time(seconds=raw >> 21, microseconds=raw & 0x1FFFFF)


_DecodeEntry = tuple[str, int, _Decoder]
_DECODE_TABLE: tuple[_DecodeEntry, ...] = tuple(
    ("demo", _DEMO_SIZE, _decode_demo)
    if tag == NavdataTag.DEMO
    else ("time", _TIME_SIZE, _decode_time)
    if tag == NavdataTag.TIME
    else (_LAYOUT_BY_TAG[tag].name, _LAYOUT_BY_TAG[tag].size, _LAYOUT_BY_TAG[tag].decode)
    for tag in range(NavdataTag.HOST + 1)
)
_GPS_ENTRY: _DecodeEntry = (_GPS_LAYOUT.name, _GPS_LAYOUT.size, _GPS_LAYOUT.decode)
_GPS_SIZE = _GPS_LAYOUT.size
_TAG_27 = int(NavdataTag.ZIMMU_3000)


def encode_option(option: NavdataOption) -> bytes:
    """One option with its 4-byte tag/size header."""
    if isinstance(option, Demo):
        return _encode_demo(option)
    if isinstance(option, Time):
        if not (0 <= option.seconds < 1 << 11 and 0 <= option.microseconds < 1 << 21):
            raise ValueError("Time: seconds must fit 11 bits and microseconds 21 bits")
        return _OPTION_HEADER.pack(NavdataTag.TIME, _TIME_SIZE) + _U32.pack(option.time)
    if isinstance(option, RawOption):
        return _OPTION_HEADER.pack(option.tag, 4 + len(option.payload)) + option.payload
    layout = _LAYOUT_BY_CLASS.get(type(option))
    if layout is None:
        raise TypeError(f"not a navdata option: {type(option).__name__}")
    return layout.encode(option)


def option_name(option: object) -> str:
    """The SDK option name under which :class:`Navdata` stores ``option`` (``"demo"``, ``"gps"``...)."""
    name = _OPTION_NAME_BY_CLASS.get(type(option))
    if name is None:
        raise TypeError(f"not a decoded navdata option: {type(option).__name__}")
    return name


# ---------------------------------------------------------------------------------------------
# The packet
# ---------------------------------------------------------------------------------------------

_OptT = TypeVar("_OptT")
_STATE_CACHE: dict[int, ArdroneState] = {}


def _state(word: int) -> ArdroneState:
    # IntFlag construction costs ~0.5 us; a link sees only a handful of distinct state words.
    state = _STATE_CACHE.get(word)
    if state is None:
        state = ArdroneState(word)
        if len(_STATE_CACHE) < 4096:
            _STATE_CACHE[word] = state
    return state


@dataclass(frozen=True)
class Navdata:
    """One decoded navdata datagram.

    ``options`` maps SDK option names to their dataclasses, in wire order (a :class:`NavdataOptions`
    from :func:`decode_navdata`: each built on first read; any Mapping when constructed by hand).
    ``unknown_options`` keeps the payload (after the 4-byte option header) of every option that was
    not decoded: unknown tags and known tags shorter than their layout (those are also counted in
    ``short_options``).
    ``checksum`` is the received value (None when the packet had no checksum option, accepted only
    with ``verify_checksum=False``); ``checksum_ok`` whether it matched.
    """

    header: int
    state: ArdroneState
    sequence: int
    vision_flag: int
    options: Mapping[str, object] = field(default_factory=dict)
    unknown_options: Mapping[int, bytes] = field(default_factory=dict)
    checksum: int | None = None
    checksum_ok: bool = False
    short_options: int = 0
    trailing_bytes: int = 0

    @property
    def demo(self) -> Demo | None:
        demo = self.options.get("demo")
        return demo if isinstance(demo, Demo) else None

    def has(self, flag: ArdroneState) -> bool:
        """Whether every bit of ``flag`` is set in the state word."""
        return (int(self.state) & int(flag)) == int(flag)

    def get(self, cls: type[_OptT]) -> _OptT | None:
        """The decoded option of type ``cls`` (``nav.get(Pwm)``), or None."""
        value = self.options.get(_OPTION_NAME_BY_CLASS.get(cls, ""))
        return value if isinstance(value, cls) else None


class NavdataOptions(Mapping[str, object]):
    """The options of one datagram by SDK name, in wire order, each decoded when first read.

    :func:`decode_navdata` checks the header, the option framing and the checksum before it
    returns, so every malformed datagram is still refused there; what it defers is building the
    option dataclasses, most of which a ground station never reads (it reads ``demo``). An
    option's object is built on first access from the datagram's bytes (kept, immutable) and
    cached: reading it twice gives the same instance. Compares equal to a dict of the same
    options; pickles (and ``repr``) as that dict.
    """

    __slots__ = ("_cache", "_data", "_spans")

    def __init__(self, data: bytes, spans: Mapping[str, tuple[_Decoder, int]]) -> None:
        self._data = data
        self._spans = spans  # name -> (decoder, payload offset); shared by packets of one layout
        self._cache: dict[str, object] = {}

    # Each datagram gets its own view, so the first read of a name (a miss) is the common case:
    # tested with ``in``, not by catching a KeyError (raising costs more than the decode).
    def __getitem__(self, name: str) -> object:
        cache = self._cache
        if name in cache:
            return cache[name]
        decode, offset = self._spans[name]  # a KeyError here is the Mapping's own
        value = cache[name] = decode(self._data, offset)
        return value

    def get(self, name: str, default: object = None, /) -> object:
        cache = self._cache
        if name in cache:
            return cache[name]
        span = self._spans.get(name)
        if span is None:
            return default
        value = cache[name] = span[0](self._data, span[1])
        return value

    def __contains__(self, name: object) -> bool:
        return name in self._spans

    def __iter__(self) -> Iterator[str]:
        return iter(self._spans)

    def __len__(self) -> int:
        return len(self._spans)

    def __repr__(self) -> str:
        return repr(dict(self.items()))

    def __reduce__(self) -> tuple[type[dict[str, object]], tuple[dict[str, object]]]:
        return (dict, (dict(self.items()),))

    def decoded(self) -> tuple[str, ...]:
        """The names of the options built so far (diagnostics and tests of the laziness)."""
        return tuple(self._cache)


def decode_navdata(data: bytes | bytearray | memoryview, *, verify_checksum: bool = True) -> Navdata:
    """Decode one datagram; raises only :class:`NavdataError` (and its :class:`ChecksumError`).

    ``verify_checksum=False`` is for diagnostics: a mismatching or missing checksum is then
    reported through ``checksum_ok`` instead of raising.

    Header, option framing and checksum are checked here; the option objects are built when read
    (:class:`NavdataOptions`). A drone sends the same option layout in every packet, so a layout
    seen twice gets a checker compiled for it (see :func:`_compile_layout`).
    """
    if type(data) is not bytes:
        data = bytes(data)  # the lazy options read these bytes later: never a mutable buffer
    fast = _FAST_BY_LENGTH.get(len(data))
    if fast is not None:
        nav = fast(data, verify_checksum)
        if nav is not None:
            return nav
    return _decode_walking(data, verify_checksum)


def _navdata(
    magic: int,
    state_word: int,
    sequence: int,
    vision_flag: int,
    options: NavdataOptions,
    unknown: dict[int, bytes],
    received: int | None,
    ok: bool,
    short: int,
    trailing: int,
) -> Navdata:
    # The frozen __init__ (one object.__setattr__ per field) is bypassed: every field is set here,
    # in field order, as __init__ would.
    nav: Navdata = _new(Navdata)
    state = _STATE_CACHE.get(state_word)
    nav.__dict__.update(
        header=magic,
        state=_state(state_word) if state is None else state,
        sequence=sequence,
        vision_flag=vision_flag,
        options=options,
        unknown_options=unknown,
        checksum=received,
        checksum_ok=ok,
        short_options=short,
        trailing_bytes=trailing,
    )
    return nav


def _decode_walking(data: bytes, verify_checksum: bool) -> Navdata:
    """The general decoder: walks the options one by one (first packets, unusual layouts)."""
    n = len(data)
    if n > MAX_NAVDATA_BYTES:
        raise NavdataError(f"navdata datagram of {n} bytes is over the {MAX_NAVDATA_BYTES}-byte limit")
    if n < NAVDATA_HEADER_SIZE:
        raise NavdataError(f"navdata datagram of {n} bytes is shorter than the 16-byte header")
    magic, state_word, sequence, vision_flag = _HEADER.unpack_from(data, 0)
    if magic not in _MAGICS:
        raise NavdataError(f"bad navdata magic 0x{magic:08X}")
    spans: dict[str, tuple[_Decoder, int]] = {}
    unknown: dict[int, bytes] = {}
    short = 0
    received: int | None = None
    computed = 0
    ok = False
    pos = NAVDATA_HEADER_SIZE
    unpack_option = _OPTION_HEADER.unpack_from
    layout: list[tuple[int, int]] = []
    while pos < n:
        if pos + 4 > n:
            raise NavdataError(f"truncated option header at offset {pos}")
        tag, size = unpack_option(data, pos)
        end = pos + size
        if size < 4 or end > n:
            if size < 4:
                raise NavdataError(f"option tag {tag} at offset {pos} has invalid size {size}")
            raise NavdataError(f"option tag {tag} at offset {pos} (size {size}) runs past the end ({n})")
        layout.append((tag, size))
        if tag == NAVDATA_CKS_TAG:
            if size != NAVDATA_CKS_SIZE:
                raise NavdataError(f"checksum option at offset {pos} has size {size}, expected 8")
            received = _U32.unpack_from(data, pos + 4)[0]
            computed = checksum_of(data, pos)
            ok = received == computed
            pos = end
            break
        entry = _entry(tag, size)
        if entry is None:
            unknown[tag] = data[pos + 4 : end]
        elif entry[1] <= size:
            spans[entry[0]] = (entry[2], pos + 4)
        else:
            # Too short for its layout: keeping the bytes is the only sound reading.
            unknown[tag] = data[pos + 4 : end]
            short += 1
        pos = end
    if received is None:
        if verify_checksum:
            raise ChecksumError("navdata datagram has no checksum option")
    else:
        # The walk succeeded up to the checksum: the layout is sound whatever the checksum says.
        _remember_layout(n, tuple(layout))
        if not ok and verify_checksum:
            raise ChecksumError(f"navdata checksum mismatch: received {received}, computed {computed}")
    options = NavdataOptions(data, spans)
    return _navdata(magic, state_word, sequence, vision_flag, options, unknown, received, ok, short, n - pos)


def _entry(tag: int, size: int) -> _DecodeEntry | None:
    """The (name, known size, decoder) of an option tag; tag 27 by its size (zimmu or GPS)."""
    if tag >= len(_DECODE_TABLE):
        return None
    if tag == _TAG_27 and size >= _GPS_SIZE:
        return _GPS_ENTRY
    return _DECODE_TABLE[tag]


# ---------------------------------------------------------------------------------------------
# Per-layout checkers
#
# The walk above depends only on the packet length and on the (tag, size) pair of each option it
# visits. So for one (length, layout) it always takes the same path and records the same option
# offsets: a checker compiled for it reads every option header (and the checksum) with ONE struct
# that skips the payloads, compares them with the layout's, and reuses the layout's offsets. Any
# difference falls back to the walk.
# ---------------------------------------------------------------------------------------------

_FastDecoder = Callable[[bytes, bool], "Navdata | None"]

_FAST_BY_LENGTH: dict[int, _FastDecoder] = {}
_FAST_BY_LAYOUT: dict[tuple[int, tuple[tuple[int, int], ...]], _FastDecoder] = {}
_SEEN_LAYOUTS: dict[tuple[int, tuple[tuple[int, int], ...]], None] = {}
_MAX_COMPILED_LAYOUTS = 32
_MAX_SEEN_LAYOUTS = 256


def _clear_layout_cache() -> None:
    """Forget every seen and compiled layout (tests, to exercise both decoders)."""
    _FAST_BY_LENGTH.clear()
    _FAST_BY_LAYOUT.clear()
    _SEEN_LAYOUTS.clear()


def _remember_layout(n: int, layout: tuple[tuple[int, int], ...]) -> None:
    """Compile a checker for a layout the second time it is seen (a one-off costs only a dict entry)."""
    key = (n, layout)
    fast = _FAST_BY_LAYOUT.get(key)
    if fast is None:
        if key not in _SEEN_LAYOUTS:
            if len(_SEEN_LAYOUTS) >= _MAX_SEEN_LAYOUTS:
                _SEEN_LAYOUTS.clear()
            _SEEN_LAYOUTS[key] = None
            return
        if len(_FAST_BY_LAYOUT) >= _MAX_COMPILED_LAYOUTS:
            _FAST_BY_LAYOUT.clear()
            _FAST_BY_LENGTH.clear()
        fast = _compile_layout(n, layout)
        _FAST_BY_LAYOUT[key] = fast
    _FAST_BY_LENGTH[n] = fast


def _compile_layout(n: int, layout: tuple[tuple[int, int], ...]) -> _FastDecoder:
    """The checker of one (length, layout), mirroring :func:`_decode_walking` step by step."""
    codes = ["<IIII"]
    expected: list[int] = []
    spans: dict[str, tuple[_Decoder, int]] = {}
    unknown_spans: list[tuple[int, int, int]] = []
    short = 0
    pos = NAVDATA_HEADER_SIZE
    cks_pos = -1
    for tag, size in layout:
        expected += (tag, size)
        if tag == NAVDATA_CKS_TAG:
            codes.append("HHI")
            cks_pos = pos
            pos += size
            break
        codes.append(f"HH{size - 4}x")  # the payload is skipped, not unpacked
        entry = _entry(tag, size)
        if entry is not None and entry[1] <= size:
            spans[entry[0]] = (_compiled_option(tag, size), pos + 4)
        else:
            unknown_spans.append((tag, pos + 4, pos + size))
            short += entry is not None
        pos += size
    if cks_pos < 0 or pos > n:
        raise ValueError("a compiled navdata layout must end with its checksum option, within the packet")
    # Generated rather than a closure: the checksum chunks unrolled, the objects filled with plain
    # attribute stores (see _builder_class) and no call per packet cost half the time of a loop.
    namespace: dict[str, Any] = {
        "_unpack_from": struct.Struct("".join(codes)).unpack_from,
        "_WANT": tuple(expected),
        "_SPANS": spans,
        "_adler32": _adler32,
        "_new": _new,
        "_STATE_CACHE": _STATE_CACHE,
        "_state": _state,
        "NavdataOptions": NavdataOptions,
        "Navdata": Navdata,
        "NavdataBuilder": _builder_class(Navdata),
        "NavdataError": NavdataError,
        "ChecksumError": ChecksumError,
    }
    # The checksum as in checksum_of: exact adler32 sums of at most 256 bytes (no modulo wrap).
    chunks = " + ".join(
        f"(_adler32(data[{a}:{min(a + _CKS_CHUNK, cks_pos)}], 0) & 0xFFFF)"
        for a in range(0, cks_pos, _CKS_CHUNK)
    )
    unknowns = ", ".join(f"{tag}: data[{a}:{b}]" for tag, a, b in unknown_spans)
    source = "\n".join(
        [
            "def decode(data, verify):",
            "    v = _unpack_from(data)",
            "    if v[4:-1] != _WANT:",
            "        return None",
            "    magic = v[0]",
            f"    if magic != {NAVDATA_HEADER} and magic != {NAVDATA_HEADER_DIFFERENTIAL}:",
            "        raise NavdataError(f'bad navdata magic 0x{magic:08X}')",
            "    received = v[-1]",
            f"    computed = ({chunks}) & 0xFFFFFFFF",
            "    ok = received == computed",
            "    if not ok and verify:",
            "        raise ChecksumError(",
            "            f'navdata checksum mismatch: received {received}, computed {computed}'",
            "        )",
            "    state = _STATE_CACHE.get(v[1])",
            "    if state is None:",
            "        state = _state(v[1])",
            "    options = _new(NavdataOptions)",
            "    options._data = data",
            "    options._spans = _SPANS",
            "    options._cache = {}",
            "    nav = _new(NavdataBuilder)",
            "    nav.header = magic",
            "    nav.state = state",
            "    nav.sequence = v[2]",
            "    nav.vision_flag = v[3]",
            "    nav.options = options",
            f"    nav.unknown_options = {{{unknowns}}}",
            "    nav.checksum = received",
            "    nav.checksum_ok = ok",
            f"    nav.short_options = {short}",
            f"    nav.trailing_bytes = {n - pos}",
            "    nav.__class__ = Navdata",
            "    return nav",
        ]
    )
    exec(compile(source, f"<navdata layout {n} B, {len(layout)} options>", "exec"), namespace)
    decoder: _FastDecoder = namespace["decode"]
    return decoder


_BUILDERS: dict[type[Any], type[Any]] = {}


def _builder_class(cls: type[Any]) -> type[Any]:
    """A plain class with the same instance layout as the frozen dataclass ``cls``.

    A compiled checker fills an instance of it with plain attribute stores (which the frozen
    ``__setattr__`` of ``cls`` refuses; filling the instance ``__dict__`` by ``update`` costs
    more), then assigns ``__class__ = cls``, which Python allows between classes of the same
    layout: the result is an ordinary ``cls`` instance whose ``__dict__`` holds exactly the fields,
    in field order, as the dataclass ``__init__`` would have set them.
    """
    builder = _BUILDERS.get(cls)
    if builder is None:
        builder = type(f"_{cls.__name__}Builder", (), {"__module__": __name__})
        _BUILDERS[cls] = builder
    return builder


# ---------------------------------------------------------------------------------------------
# Per-option compiled decoders
#
# The walk's option decoders (above) are generic. An option a compiled layout carries gets a
# decoder generated for its class instead, the first time such a layout is compiled: one unpack
# into locals ``v0``, ``v1``..., plain attribute stores on a builder instance (see
# _builder_class), arrays as tuple displays of those locals. Same objects, about half the time.
# ---------------------------------------------------------------------------------------------

# How one field is read from the unpacked values ``v<i>``: an index, a slice (an array), row slices
# (an array of arrays) or a Python expression over them (the SI conversions of Demo, Time's bits).
_FieldRead = int | slice | tuple[slice, ...] | str
_FieldReads = Callable[[int], list[tuple[str, _FieldRead]]]
# (option name, known size, dataclass, struct codes of the known prefix, field reads)
_FastEntry = tuple[str, int, type[Any], str, _FieldReads]

def _layout_reads(layout: _Layout) -> _FieldReads:
    plan = layout.plan

    def reads(base: int) -> list[tuple[str, _FieldRead]]:
        out: list[tuple[str, _FieldRead]] = []
        for fname, start, outer, inner in plan:
            i = base + start
            if outer == 0:
                out.append((fname, i))
            elif inner == 0:
                out.append((fname, slice(i, i + outer)))
            else:
                out.append((fname, tuple(slice(i + r * inner, i + (r + 1) * inner) for r in range(outer))))
        return out

    return reads


def _demo_reads(base: int) -> list[tuple[str, _FieldRead]]:
    """What :func:`_decode_demo` computes, on the unpacked values from ``v<base>`` on."""
    to_rad = f"* {_MDEG_TO_RAD!r}"  # repr round-trips: the same float as the constant

    def at(k: int) -> str:
        return f"v{base + k}"

    def span(a: int, b: int) -> slice:
        return slice(base + a, base + b)

    return [
        ("flight_state", f"{at(0)} >> 16"),
        ("minor_state", f"{at(0)} & 0xFFFF"),
        ("battery_percent", base + 1),
        ("theta_rad", f"{at(2)} {to_rad}"),
        ("phi_rad", f"{at(3)} {to_rad}"),
        ("psi_rad", f"{at(4)} {to_rad}"),
        ("altitude_m", f"{at(5)} / 1000.0"),
        ("vx_mps", f"{at(6)} / 1000.0"),
        ("vy_mps", f"{at(7)} / 1000.0"),
        ("vz_mps", f"{at(8)} / 1000.0"),
        ("num_frames", base + 9),
        ("detection_camera_rot", span(10, 19)),
        ("detection_camera_trans", span(19, 22)),
        ("detection_tag_index", base + 22),
        ("detection_camera_type", base + 23),
        ("drone_camera_rot", span(24, 33)),
        ("drone_camera_trans", span(33, 36)),
    ]


def _time_reads(base: int) -> list[tuple[str, _FieldRead]]:
    return [("seconds", f"v{base} >> 21"), ("microseconds", f"v{base} & 0x1FFFFF")]


def _values(key: slice) -> str:
    """The tuple display of the values ``v<i>`` in ``key``."""
    return "(" + "".join(f"v{i}, " for i in range(key.start, key.stop)) + ")"


def _field_lines(reads: list[tuple[str, _FieldRead]], target: str) -> list[str]:
    """Statements setting the attributes of ``target`` in field order, from the locals ``v<i>``.

    Arrays are tuple displays of those locals: building a small tuple from locals costs a few
    times less than slicing it out of the unpacked tuple.
    """
    lines: list[str] = []
    for fname, read in reads:
        if isinstance(read, int):
            value = f"v{read}"
        elif isinstance(read, slice):
            value = _values(read)
        elif isinstance(read, str):
            value = read
        else:
            value = "(" + "".join(f"{_values(row)}, " for row in read) + ")"
        lines.append(f"    {target}.{fname} = {value}")
    return lines


def _fast_entry(name: str, known: int, cls: type[Any], codes: str, reads: _FieldReads) -> _FastEntry:
    if 4 + struct.calcsize("<" + codes) != known:
        raise TypeError(f"navdata fast layout of {name} disagrees with its size")
    return (name, known, cls, codes, reads)


def _layout_entry(layout: _Layout) -> _FastEntry:
    codes = layout.struct.format.lstrip("<")
    return _fast_entry(layout.name, layout.size, layout.cls, codes, _layout_reads(layout))


_FAST_TABLE: tuple[_FastEntry, ...] = tuple(
    _fast_entry("demo", _DEMO_SIZE, Demo, _DEMO_STRUCT.format.lstrip("<"), _demo_reads)
    if tag == NavdataTag.DEMO
    else _fast_entry("time", _TIME_SIZE, Time, "I", _time_reads)
    if tag == NavdataTag.TIME
    else _layout_entry(_LAYOUT_BY_TAG[tag])
    for tag in range(NavdataTag.HOST + 1)
)
_FAST_GPS_ENTRY = _layout_entry(_GPS_LAYOUT)
if [(e[0], e[1]) for e in _FAST_TABLE] != [(e[0], e[1]) for e in _DECODE_TABLE]:
    raise TypeError("navdata fast table disagrees with the decode table")

_COMPILED_OPTIONS: dict[str, _Decoder] = {}


def _compiled_option(tag: int, size: int) -> _Decoder:
    """The generated decoder of the option ``tag`` (of ``size`` >= its known size); cached by name."""
    entry = _FAST_GPS_ENTRY if tag == _TAG_27 and size >= _GPS_SIZE else _FAST_TABLE[tag]
    name, _known, cls, codes, reads = entry
    decoder = _COMPILED_OPTIONS.get(name)
    if decoder is None:
        count = len(struct.unpack("<" + codes, bytes(struct.calcsize("<" + codes))))
        namespace: dict[str, Any] = {
            "_unpack_from": struct.Struct("<" + codes).unpack_from,
            "_new": _new,
            "B": _builder_class(cls),
            "C": cls,
        }
        source = "\n".join(
            [
                "def decode(data, offset):",
                f"    {''.join(f'v{i}, ' for i in range(count))}= _unpack_from(data, offset)",
                "    o = _new(B)",
                *_field_lines(reads(0), "o"),
                "    o.__class__ = C",
                "    return o",
            ]
        )
        exec(compile(source, f"<navdata option {name}>", "exec"), namespace)
        decoder = _COMPILED_OPTIONS[name] = namespace["decode"]
    return decoder


# ---------------------------------------------------------------------------------------------
# Encoder (for the emulator)
# ---------------------------------------------------------------------------------------------


def encode_navdata(
    state: int,
    sequence: int,
    options: Iterable[NavdataOption],
    vision_flag: int = 1,
    *,
    header: int = NAVDATA_HEADER,
) -> bytes:
    """A full datagram: header, ``options`` in the given order, then the checksum option."""
    try:
        parts = [_HEADER.pack(header, int(state), sequence, vision_flag)]
    except struct.error as exc:
        raise ValueError(f"navdata header value out of the u32 range ({exc})") from exc
    parts.extend(encode_option(option) for option in options)
    body = b"".join(parts)
    if len(body) + NAVDATA_CKS_SIZE > MAX_NAVDATA_BYTES:
        raise ValueError(f"navdata datagram of {len(body) + NAVDATA_CKS_SIZE} bytes is too long")
    return body + _CKS.pack(NAVDATA_CKS_TAG, NAVDATA_CKS_SIZE, checksum_of(body))


def encode_bootstrap(state: int, sequence: int, vision_flag: int = 0) -> bytes:
    """The 24-byte bootstrap datagram (header + checksum), as a drone sends before configuration.

    The captured bootstrap packet has vision_defined 0, hence the default.
    """
    return encode_navdata(state, sequence, (), vision_flag)


_DEFAULT_VISION_DETECT = VisionDetect()


def encode_demo_packet(state: int, sequence: int, demo: Demo, vision_flag: int = 1) -> bytes:
    """The 500-byte demo-mode datagram: demo + vision_detect (nothing detected) + checksum."""
    return encode_navdata(state, sequence, (demo, _DEFAULT_VISION_DETECT), vision_flag)


# ---------------------------------------------------------------------------------------------
# JSON view (the `groundstation decode` object)
# ---------------------------------------------------------------------------------------------


def _json_value(value: object) -> object:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, tuple):
        return [_json_value(v) for v in value]
    if isinstance(value, bytes):
        return value.hex()
    return value


def _option_json(option: object) -> dict[str, object]:
    if isinstance(option, Demo):
        return {
            "ctrl_state": option.ctrl_state,
            "vbat_flying_percentage": option.battery_percent,
            "theta": _json_value(_f32(option.theta_rad * _RAD_TO_MDEG)),
            "phi": _json_value(_f32(option.phi_rad * _RAD_TO_MDEG)),
            "psi": _json_value(_f32(option.psi_rad * _RAD_TO_MDEG)),
            "altitude": round(option.altitude_m * 1000.0) if math.isfinite(option.altitude_m) else None,
            "vx": _json_value(_f32(option.vx_mps * 1000.0)),
            "vy": _json_value(_f32(option.vy_mps * 1000.0)),
            "vz": _json_value(_f32(option.vz_mps * 1000.0)),
            "num_frames": option.num_frames,
            "detection_camera_rot": _json_value(option.detection_camera_rot),
            "detection_camera_trans": _json_value(option.detection_camera_trans),
            "detection_tag_index": option.detection_tag_index,
            "detection_camera_type": option.detection_camera_type,
            "drone_camera_rot": _json_value(option.drone_camera_rot),
            "drone_camera_trans": _json_value(option.drone_camera_trans),
            "flight_state": option.flight_state,
            "minor_state": option.minor_state,
            "battery_percent": option.battery_percent,
            "theta_rad": _json_value(option.theta_rad),
            "phi_rad": _json_value(option.phi_rad),
            "psi_rad": _json_value(option.psi_rad),
            "altitude_m": _json_value(option.altitude_m),
            "vx_mps": _json_value(option.vx_mps),
            "vy_mps": _json_value(option.vy_mps),
            "vz_mps": _json_value(option.vz_mps),
        }
    if isinstance(option, Time):
        return {"time": option.time, "seconds": option.seconds, "microseconds": option.microseconds}
    return {f.name: _json_value(getattr(option, f.name)) for f in fields(option)}  # type: ignore[arg-type]


def navdata_to_json(nav: Navdata) -> dict[str, object]:
    """A JSON-safe dict: header fields, state word, options by SDK name (unknown tags as hex)."""
    options: dict[str, object] = {name: _option_json(option) for name, option in nav.options.items()}
    out: dict[str, object] = {
        "header": nav.header,
        "state": int(nav.state),
        "sequence": nav.sequence,
        "vision_flag": nav.vision_flag,
        "checksum": nav.checksum,
        "checksum_ok": nav.checksum_ok,
        "options": options,
    }
    if nav.unknown_options:
        out["unknown_options"] = {str(tag): payload.hex() for tag, payload in nav.unknown_options.items()}
    if nav.short_options:
        out["short_options"] = nav.short_options
    if nav.trailing_bytes:
        out["trailing_bytes"] = nav.trailing_bytes
    return out
