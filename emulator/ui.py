"""The ui module: battery level, keep-alive and the sleep timer, brick properties, buttons (reference §2).

- GetBatteryLevel: ``world.battery.reported_mv()`` — the AVR's 10-bit reading × 13.848 (§7).
- KeepAlive resets the sleep timer and answers the limit in ms (minutes × 60000, 0 = never).  Default: 10 minutes,
  the brick's factory setting.  Only KeepAlive resets the timer (the reference names no other command).
- When the timer expires the brick "turns off" — in the emulator: the running program stops, every motor is set
  to coast, ``brick.power_offs`` records the time; the brick keeps answering (a real one would be gone) and the
  timer starts again.
- SetProperty/GetProperty: 0 Bluetooth on/off (0/1), 1 volume 0–4, 2 sleep time-out in ms (u32); a value out of
  range or another property → 0xC0.
- GetButtonState is not implemented by the firmware → 0xBE (§2).
"""

from __future__ import annotations

import struct

from nxt_proto import codec
from nxt_proto.constants import SOUND_LEVEL_MAX, Property
from nxt_proto.status import Status

from .clock import IDLE_FOREVER_MS

__all__ = ["Ui", "DEFAULT_SLEEP_MINUTES"]

DEFAULT_SLEEP_MINUTES = 10
_U32 = struct.Struct("<I")


class Ui:
    #: Ui.mod IO map: pMenu, BatteryVoltage u16 @4, LMSfilename[20], Flags, State, Button, RunState, BatteryState,
    #: BluetoothState, UsbState, SleepTimeout (min) @33, SleepTimer, Rechargeable, Volume @36, Error, OBPPointer,
    #: ForceOff
    iomap_size = 40

    def __init__(self, world, sleep_minutes: int = DEFAULT_SLEEP_MINUTES, brick=None) -> None:
        self.world = world
        self.brick = brick
        self.sleep_limit_ms = sleep_minutes * 60_000
        self.last_keepalive_ms = 0
        self.bt_on = 1
        self.volume = SOUND_LEVEL_MAX
        self.power_offs: list[int] = []

    def tick(self, now_ms: int) -> None:
        limit = self.sleep_limit_ms
        if limit and now_ms - self.last_keepalive_ms >= limit:
            self.last_keepalive_ms = now_ms
            self.power_offs.append(now_ms)
            if self.brick is not None:
                self.brick.power_off(now_ms)

    def idle_ms(self, now_ms: int) -> int:
        """Passes before the sleep timer expires (unlimited when it is off)."""
        limit = self.sleep_limit_ms
        if not limit:
            return IDLE_FOREVER_MS
        return max(0, self.last_keepalive_ms + limit - now_ms)

    def GetBatteryLevel(self, msg, ctx):
        return codec.GetBatteryLevelReply(self.world.battery.reported_mv())

    def KeepAlive(self, msg, ctx):
        self.last_keepalive_ms = ctx.now_ms
        return codec.KeepAliveReply(self.sleep_limit_ms)

    def SetProperty(self, msg, ctx):
        prop, value = msg.property, msg.value
        if prop == Property.BT_ON_OFF and value <= 1:
            self.bt_on = value
        elif prop == Property.SOUND_LEVEL and value <= SOUND_LEVEL_MAX:
            self.volume = value
            sound = getattr(self.brick, "sound", None)
            if sound is not None:
                sound.volume = value
        elif prop == Property.SLEEP_TIMEOUT:
            self.sleep_limit_ms = value
            self.last_keepalive_ms = ctx.now_ms
        else:
            return Status.OUT_OF_RANGE
        return None

    def GetProperty(self, msg, ctx):
        prop = msg.property
        if prop == Property.BT_ON_OFF:
            return codec.GetPropertyReply(bytes((self.bt_on,)))
        if prop == Property.SOUND_LEVEL:
            return codec.GetPropertyReply(bytes((self.volume,)))
        if prop == Property.SLEEP_TIMEOUT:
            return codec.GetPropertyReply(_U32.pack(self.sleep_limit_ms))
        return Status.OUT_OF_RANGE

    def GetButtonState(self, msg, ctx):
        return Status.UNKNOWN_OPCODE

    def read_iomap(self, offset: int, count: int) -> bytes:
        raw = bytearray(self.iomap_size)
        raw[4:6] = struct.pack("<H", self.world.battery.reported_mv())
        raw[33] = min(self.sleep_limit_ms // 60_000, 255)
        raw[36] = self.volume
        return bytes(raw[offset:offset + count])

    def write_iomap(self, offset: int, data: bytes) -> None:
        raw = bytearray(self.read_iomap(0, self.iomap_size))
        raw[offset:offset + len(data)] = data
        self.volume = min(raw[36], SOUND_LEVEL_MAX)
