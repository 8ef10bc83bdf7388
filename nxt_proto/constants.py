"""Enumerations of the NXT protocol (reference §1, §2, §3).

Every numeric constant of the wire format lives here once; the command table, the emulator and the client
read them from this module.
"""

from __future__ import annotations

from enum import IntEnum, IntFlag


class TelegramType(IntEnum):
    """Byte 0 of every telegram (§1)."""

    DIRECT = 0x00
    SYSTEM = 0x01
    REPLY = 0x02
    DIRECT_NO_REPLY = 0x80
    SYSTEM_NO_REPLY = 0x81


#: Set in byte 0 when the sender wants no reply.
NO_REPLY_BIT = 0x80
#: The values of byte 0 that start a request (every type but the reply 0x02).
REQUEST_TYPES: frozenset[int] = frozenset(int(t) for t in TelegramType if t != TelegramType.REPLY)


class OutputPort(IntEnum):
    A = 0
    B = 1
    C = 2
    ALL = 0xFF


class InputPort(IntEnum):
    S1 = 0
    S2 = 1
    S3 = 2
    S4 = 3


class OutputMode(IntFlag):
    """Mode bits of SetOutputState (§2, output constants)."""

    IDLE = 0x00
    MOTORON = 0x01
    BRAKE = 0x02
    REGULATED = 0x04


class RegulationMode(IntEnum):
    IDLE = 0
    SPEED = 1
    SYNC = 2


class RunState(IntEnum):
    IDLE = 0x00
    RAMPUP = 0x10
    RUNNING = 0x20
    RAMPDOWN = 0x40


class SensorType(IntEnum):
    NO_SENSOR = 0x00
    SWITCH = 0x01
    TEMPERATURE = 0x02
    REFLECTION = 0x03
    ANGLE = 0x04
    LIGHT_ACTIVE = 0x05
    LIGHT_INACTIVE = 0x06
    SOUND_DB = 0x07
    SOUND_DBA = 0x08
    CUSTOM = 0x09
    LOWSPEED = 0x0A
    LOWSPEED_9V = 0x0B
    HIGHSPEED = 0x0C
    COLORFULL = 0x0D
    COLORRED = 0x0E
    COLORGREEN = 0x0F
    COLORBLUE = 0x10
    COLORNONE = 0x11


class SensorMode(IntEnum):
    """High 3 bits of the sensor mode byte; the low 5 bits are the slope (§2)."""

    RAW = 0x00
    BOOLEAN = 0x20
    TRANSITIONCNT = 0x40
    PERIODCOUNTER = 0x60
    PCTFULLSCALE = 0x80
    CELSIUS = 0xA0
    FAHRENHEIT = 0xC0
    ANGLESTEPS = 0xE0


#: Mask of the mode part of the sensor mode byte; the rest is the slope.
SENSOR_MODE_MASK = 0xE0
SENSOR_SLOPE_MASK = 0x1F


class ModuleId(IntEnum):
    """Firmware module ids for RequestFirstModule / ReadIOMap / WriteIOMap (§3)."""

    COMMAND = 0x00010001
    OUTPUT = 0x00020001
    INPUT = 0x00030001
    BUTTON = 0x00040001
    COMM = 0x00050001
    IOCTRL = 0x00060001
    SOUND = 0x00080001
    LOADER = 0x00090001
    DISPLAY = 0x000A0001
    LOWSPEED = 0x000B0001
    UI = 0x000C0001


class Property(IntEnum):
    """SetProperty / GetProperty selectors (§2, 0x1F/0x20)."""

    BT_ON_OFF = 0
    SOUND_LEVEL = 1
    SLEEP_TIMEOUT = 2


#: Loudest SOUND_LEVEL (volumes 0–4); a brick leaves the factory at it.
SOUND_LEVEL_MAX = 4


# Limits (§1, §2, §3, §4, §8).
OUTPUT_PORTS = 3  #: A, B, C
BT_CONNECTIONS = 4  #: Bluetooth connection slots (0 = the master link, 1–3 slaves)
DATALOG_ENTRY_BYTES = 60  #: one DatalogRead entry
INPUT_PORTS = 4  #: sensor ports 1–4
MAX_TELEGRAM_USB = 64  #: one bulk transfer
MAX_DIRECT_TELEGRAM_BT = 64  #: a direct-command telegram including its type byte
BT_RECEIVE_BUFFER = 128  #: the brick's Bluetooth receive buffer
FILENAME_FIELD = 20  #: 19 characters + NUL
FILENAME_MAX_CHARS = 19
BRICK_NAME_FIELD = 16
BRICK_NAME_MAX_CHARS = 15
MAILBOX_COUNT = 20
MAILBOX_INBOXES = 10  #: 0–9 inboxes, 10–19 outboxes
MAILBOX_DEPTH = 5
MESSAGE_MAX_BYTES = 59  #: including the NUL terminator
MESSAGE_MAX_CHARS = 58
LS_BUFFER = 16
USB_READ_MAX = 58  #: data bytes of one Read reply over USB
USB_WRITE_MAX = 61  #: data bytes of one Write request over USB
BT_READ_MAX = 122  #: above this a READ is answered by one extended reply
BT_MESSAGE_MAX = 0xFFFF  #: the 2-byte length prefix bounds every Bluetooth message
READ_REPLY_HEADER = 6  #: ``02 op status handle count(u16)`` before a Read reply's data
BT_EXTENDED_READ_MAX = BT_MESSAGE_MAX - READ_REPLY_HEADER  #: data bytes of one extended READ reply
USB_IOMAP_READ_MAX = 55
BT_IOMAP_READ_MAX = 119
USB_POLL_MAX = 57
BT_POLL_MAX = 121
USB_VENDOR_ID = 0x0694
USB_PRODUCT_ID = 0x0002
USB_EP_OUT = 0x01
USB_EP_IN = 0x82
SAMBA_VENDOR_ID = 0x03EB
SAMBA_PRODUCT_ID = 0x6124
NXT_SERVER_PORT = 2727
NXT_SERVER_LINK_QUERY = 0x98
NXT_SERVER_CLOSE = 0x99
BOOT_MAGIC = b"Let's dance: SAMBA\x00"
BOOT_REPLY = b"Yes\x00"
