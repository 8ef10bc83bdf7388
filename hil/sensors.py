"""Sensors: touch, light, sound, RCX angle, HiTechnic gyro (analog) and the ultrasonic (I²C).

Constructors do no I/O (so every class has an async twin in :mod:`hil.aio`); the port is configured with
SetInputMode on first use (or by :meth:`AnalogSensor.configure`) and reads wait until the firmware marks the value
valid again — it is invalid for 20 ms after a type change, 300 ms for sound (§7).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from nxt_proto import status
from nxt_proto.constants import SensorMode, SensorType

from .brick import Brick, port_number

__all__ = [
    "Reading", "AnalogSensor", "TouchSensor", "LightSensor", "SoundSensor", "AngleSensor", "HiTechnicGyro",
    "UltrasonicSensor", "SensorError", "SensorTimeout", "NO_ECHO_CM",
]

#: What the ultrasonic reports when nothing reflects (§7).
NO_ECHO_CM = 255
ULTRASONIC_ADDRESS = 0x02


class SensorError(RuntimeError):
    """A sensor answered something unusable."""


class SensorTimeout(SensorError, TimeoutError):
    """A reading did not become valid / an I²C transaction did not finish in time."""


@dataclass(frozen=True)
class Reading:
    """One GetInputValues answer."""

    valid: bool
    raw_adc: int  #: 10-bit A/D value
    normalized: int
    scaled: int
    sensor_type: int
    sensor_mode: int


class AnalogSensor:
    """A sensor read by GetInputValues; subclasses set ``sensor_type`` and ``sensor_mode``."""

    sensor_type: int = SensorType.CUSTOM
    sensor_mode: int = SensorMode.RAW
    #: How long to wait for a valid reading after configuring, on the transport clock.
    valid_timeout_s = 1.0
    poll_s = 0.005

    def __init__(self, brick: Brick, port: int | str):
        self.brick = brick
        self.port = port_number(port, output=False)
        self.configured = False

    def configure(self) -> None:
        self.brick.set_input_mode(self.port, self.sensor_type, self.sensor_mode)
        self.configured = True

    def read(self) -> Reading:
        """A valid reading (configuring the port first if needed)."""
        if not self.configured:
            self.configure()
        clock = self.brick.clock
        deadline = clock.monotonic() + self.valid_timeout_s
        while True:
            r = self.brick.get_input_values(self.port)
            if r.valid:
                return Reading(True, r.raw_adc, r.normalized, r.scaled, r.sensor_type, r.sensor_mode)
            if clock.monotonic() >= deadline:
                raise SensorTimeout(f"{type(self).__name__} on S{self.port + 1}: reading still invalid "
                                    f"{self.valid_timeout_s:.2f} s after configuring (type 0x{r.sensor_type:02X})")
            clock.sleep(self.poll_s)

    def raw_adc(self) -> int:
        return self.read().raw_adc

    def scaled(self) -> int:
        return self.read().scaled

    def __repr__(self) -> str:
        return f"<{type(self).__name__} S{self.port + 1}>"


class TouchSensor(AnalogSensor):
    sensor_type = SensorType.SWITCH
    sensor_mode = SensorMode.BOOLEAN

    def is_pressed(self) -> bool:
        return bool(self.read().scaled)


class LightSensor(AnalogSensor):
    """``active=True`` lights the LED (reflected light); False measures ambient light."""

    sensor_mode = SensorMode.PCTFULLSCALE

    def __init__(self, brick: Brick, port: int | str, active: bool = True):
        super().__init__(brick, port)
        self.active = active
        self.sensor_type = SensorType.LIGHT_ACTIVE if active else SensorType.LIGHT_INACTIVE

    def intensity_pct(self) -> int:
        return self.read().scaled


class SoundSensor(AnalogSensor):
    """``dba=True`` weights like the human ear (SOUND_DBA); False is flat dB."""

    sensor_mode = SensorMode.PCTFULLSCALE
    valid_timeout_s = 1.5  # sound readings are invalid for 300 ms after a type change (§7)

    def __init__(self, brick: Brick, port: int | str, dba: bool = False):
        super().__init__(brick, port)
        self.dba = dba
        self.sensor_type = SensorType.SOUND_DBA if dba else SensorType.SOUND_DB

    def level_pct(self) -> int:
        return self.read().scaled


class AngleSensor(AnalogSensor):
    """The RCX rotation sensor: ANGLE type in ANGLESTEPS mode counts 16 steps a revolution (22.5° each)."""

    sensor_type = SensorType.ANGLE
    sensor_mode = SensorMode.ANGLESTEPS
    DEG_PER_STEP = 22.5

    def steps(self) -> int:
        return self.read().scaled

    def angle_deg(self) -> float:
        return self.steps() * self.DEG_PER_STEP

    def reset(self) -> None:
        if not self.configured:
            self.configure()
        self.brick.reset_input_scaled_value(self.port)


class HiTechnicGyro(AnalogSensor):
    """HiTechnic NGY1044: analog, about 1 raw count per °/s around a rest offset of ~600 (§7)."""

    sensor_type = SensorType.LIGHT_INACTIVE
    sensor_mode = SensorMode.RAW
    DEG_PER_S_PER_COUNT = 1.0

    def __init__(self, brick: Brick, port: int | str, offset: float = 600.0):
        super().__init__(brick, port)
        self.offset = float(offset)

    def calibrate(self, samples: int = 100, period_s: float = 0.005) -> float:
        """Average ``samples`` raw readings taken every ``period_s`` (transport clock) with the gyro at rest;
        the mean becomes :attr:`offset` and is returned."""
        if samples < 1:
            raise ValueError(f"calibrate: samples must be ≥ 1, got {samples}")
        clock = self.brick.clock
        total = 0
        for i in range(samples):
            total += self.read().raw_adc
            if i + 1 < samples and period_s > 0:
                clock.sleep(period_s)
        self.offset = total / samples
        return self.offset

    def rate_deg_per_s(self) -> float:
        return (self.read().raw_adc - self.offset) * self.DEG_PER_S_PER_COUNT


class UltrasonicSensor:
    """LEGO ultrasonic (I²C address 0x02 on a LOWSPEED_9V port).

    Fewest round trips: the first read configures the port and puts the sensor in continuous mode (``02 41 02``)
    once; every read after that is LSWrite(``02 42``, rx 1), a wait of the expected bus time, LSGetStatus
    (repeated while the bus answers 0x20 pending, ``poll_s`` apart on the transport clock) and LSRead.
    :attr:`last_round_trips` and :attr:`round_trips` count the request/reply transactions.
    """

    poll_s = 0.002
    timeout_s = 0.5

    def __init__(self, brick: Brick, port: int | str):
        self.brick = brick
        self.port = port_number(port, output=False)
        self.configured = False
        self.round_trips = 0
        self.last_round_trips = 0
        self._this_read = 0

    @staticmethod
    def bus_time_s(tx_len: int, rx_len: int) -> float:
        """Expected duration of an I²C transaction: bytes (plus the repeated address of a read) × 9 bits at
        ~10 kbit/s in whole ms, plus 2 ms for loading the buffer and the firmware's 1 ms pass granularity."""
        n = tx_len + rx_len + (1 if rx_len else 0)
        return (math.ceil(n * 9 / 10) + 2) / 1000

    def _rt(self) -> None:
        self.round_trips += 1
        self._this_read += 1

    def configure(self) -> None:
        self._this_read = 0
        self.brick.set_input_mode(self.port, SensorType.LOWSPEED_9V, SensorMode.RAW)
        self._rt()
        self._transaction(bytes((ULTRASONIC_ADDRESS, 0x41, 0x02)), 0)
        self.configured = True

    def _transaction(self, tx: bytes, rx_len: int) -> bytes:
        clock = self.brick.clock
        deadline = clock.monotonic() + self.timeout_s
        while True:  # the port may still be busy just after configuring (0x20 / 0xE0)
            try:
                self._rt()
                self.brick.ls_write(self.port, tx, rx_len)
                break
            except (status.PendingCommunication, status.ChannelNotConfigured):
                if clock.monotonic() >= deadline:
                    raise
                clock.sleep(self.poll_s)
        # Wait out the bus time first (≈10 kbit/s, 9 bits a byte, §7) so that one status poll usually suffices.
        clock.sleep(self.bus_time_s(len(tx), rx_len))
        while True:
            try:
                self._rt()
                ready = self.brick.ls_get_status(self.port)
                if ready >= rx_len:
                    break
            except status.PendingCommunication:
                pass
            if clock.monotonic() >= deadline:
                raise SensorTimeout(f"ultrasonic on S{self.port + 1}: I²C transaction {tx.hex()} not finished "
                                    f"after {self.timeout_s:.2f} s")
            clock.sleep(self.poll_s)
        if rx_len == 0:
            return b""
        self._rt()
        return self.brick.ls_read(self.port)

    def distance_cm(self) -> int:
        """Distance in cm of the first echo; :data:`NO_ECHO_CM` (255) when nothing is seen."""
        extra = 0
        if not self.configured:
            self.configure()
            extra = self._this_read
        self._this_read = 0
        data = self._transaction(bytes((ULTRASONIC_ADDRESS, 0x42)), 1)
        self.last_round_trips = self._this_read + extra
        if not data:
            raise SensorError(f"ultrasonic on S{self.port + 1}: LSRead returned no byte for register 0x42")
        return data[0]

    def __repr__(self) -> str:
        return f"<UltrasonicSensor S{self.port + 1}>"
