"""Wire constants of the AR.Drone 2.0, with the SDK names they come from.

Sources: Parrot ARDroneLib SDK 2.0.1 headers ``Soft/Common/config.h`` (ports, state mask),
``navdata_common.h`` / ``navdata_keys.h`` (option tags, magic), ``control_states.h`` (ctrl states),
``ardrone_api.h`` (REF bits, progressive-command flags), as summarised in
``shared/reference/ardrone-protocol.md``.
"""

from __future__ import annotations

import enum

# --- config.h: network -------------------------------------------------------------------
DRONE_DEFAULT_IP = "192.168.1.1"
FTP_PORT = 5551
AUTH_PORT = 5552
VIDEO_RECORDER_PORT = 5553
NAVDATA_PORT = 5554
VIDEO_PORT = 5555
AT_PORT = 5556
CONTROL_PORT = 5559

AT_MAX_DATAGRAM_BYTES = 1024
"""The SDK's AT queue buffer; a longer datagram is rejected by the drone."""

NAVDATA_TRIGGER_UNICAST = b"\x01\x00\x00\x00"

# --- navdata_common.h --------------------------------------------------------------------
NAVDATA_HEADER = 0x55667788
NAVDATA_HEADER_DIFFERENTIAL = 0x55667789  # Parrot's later headers ("quick ACK system")
NAVDATA_SEQUENCE_DEFAULT = 1
NAVDATA_CKS_TAG = 0xFFFF
NAVDATA_CKS_SIZE = 8
NAVDATA_HEADER_SIZE = 16
NAVDATA_NUM_TAGS = 28  # tags 0..27 in SDK 2.0; firmware 2.4.8 adds 28 and 29

NAVDATA_DEMO_PERIOD_S = 13 / 200  # 200 Hz loop sub-sampled by 13 (about 15 Hz)
NAVDATA_FULL_PERIOD_S = 1 / 200


class NavdataTag(enum.IntEnum):
    """``navdata_tag_t`` (navdata_keys.h), plus the two tags of firmware >= 2.4.8."""

    DEMO = 0
    TIME = 1
    RAW_MEASURES = 2
    PHYS_MEASURES = 3
    GYROS_OFFSETS = 4
    EULER_ANGLES = 5
    REFERENCES = 6
    TRIMS = 7
    RC_REFERENCES = 8
    PWM = 9
    ALTITUDE = 10
    VISION_RAW = 11
    VISION_OF = 12
    VISION = 13
    VISION_PERF = 14
    TRACKERS_SEND = 15
    VISION_DETECT = 16
    WATCHDOG = 17
    ADC_DATA_FRAME = 18
    VIDEO_STREAM = 19
    GAMES = 20
    PRESSURE_RAW = 21
    MAGNETO = 22
    WIND_SPEED = 23
    KALMAN_PRESSURE = 24
    HDVIDEO_STREAM = 25
    WIFI = 26
    ZIMMU_3000 = 27  # also the GPS block (216 bytes) on firmware 2.4.8
    CAMERA_SETTINGS = 28
    HOST = 29
    CKS = 0xFFFF


NAVDATA_OPTION_DEMO_MASK = (1 << NavdataTag.DEMO) | (1 << NavdataTag.VISION_DETECT)  # 65537
NAVDATA_OPTION_FULL_MASK = (1 << NAVDATA_NUM_TAGS) - 1  # 0x0FFFFFFF


class ArdroneState(enum.IntFlag):
    """``def_ardrone_state_mask_t`` (config.h): the 32-bit state word of every navdata header."""

    FLY = 1 << 0
    VIDEO = 1 << 1
    VISION = 1 << 2
    CONTROL = 1 << 3
    ALTITUDE = 1 << 4
    USER_FEEDBACK_START = 1 << 5
    COMMAND = 1 << 6  # control command ACK (config acknowledgement)
    CAMERA = 1 << 7
    TRAVELLING = 1 << 8
    USB = 1 << 9
    NAVDATA_DEMO = 1 << 10
    NAVDATA_BOOTSTRAP = 1 << 11
    MOTORS = 1 << 12
    COM_LOST = 1 << 13
    SOFTWARE_FAULT = 1 << 14
    VBAT_LOW = 1 << 15
    USER_EL = 1 << 16
    TIMER_ELAPSED = 1 << 17
    MAGNETO_NEEDS_CALIB = 1 << 18
    ANGLES_OUT_OF_RANGE = 1 << 19
    WIND = 1 << 20
    ULTRASOUND = 1 << 21
    CUTOUT = 1 << 22
    PIC_VERSION = 1 << 23
    ATCODEC_THREAD_ON = 1 << 24
    NAVDATA_THREAD_ON = 1 << 25
    VIDEO_THREAD_ON = 1 << 26
    ACQ_THREAD_ON = 1 << 27
    CTRL_WATCHDOG = 1 << 28
    ADC_WATCHDOG = 1 << 29
    COM_WATCHDOG = 1 << 30
    EMERGENCY = 1 << 31


class CtrlState(enum.IntEnum):
    """``CTRL_STATES`` (control_states.h): major control state, high 16 bits of demo ctrl_state."""

    DEFAULT = 0
    INIT = 1
    LANDED = 2
    FLYING = 3
    HOVERING = 4
    TEST = 5
    TRANS_TAKEOFF = 6
    TRANS_GOTOFIX = 7
    TRANS_LANDING = 8
    TRANS_LOOPING = 9


# --- ardrone_api.h: AT*REF input bits -----------------------------------------------------
REF_BASE = 0x11540000  # bits 18, 20, 22, 24, 28 "always set" = 290717696
REF_EMERGENCY_BIT = 1 << 8  # SDK "SELECT"
REF_TAKEOFF_BIT = 1 << 9  # SDK "START"


class PcmdFlag(enum.IntFlag):
    """``ARDRONE_PROGRESSIVE_CMD_FLAG``: flag 0 means hover in place."""

    PROGRESSIVE = 1 << 0
    COMBINED_YAW = 1 << 1
    ABSOLUTE_CONTROL = 1 << 2  # PCMD_MAG only: use psi


class CtrlMode(enum.IntEnum):
    """``ARDRONE_CONTROL_MODE`` values of AT*CTRL."""

    NO_CONTROL = 0
    ARDRONE_UPDATE_FILE = 1
    PIC_UPDATE_FILE = 2
    LOGS_GET = 3
    CFG_GET = 4  # send the configuration file on TCP 5559
    ACK = 5  # clear the config-ack bit
    CUSTOM_CFG_GET = 6


# --- PaVE (video_encapsulation.h) ---------------------------------------------------------
PAVE_SIGNATURE = b"PaVE"
