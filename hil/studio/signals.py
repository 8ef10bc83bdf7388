"""What the studio knows about a brick at one instant, as plain data, and the signals its scope can plot.

:class:`Snapshot` is built from IO-map bytes read over the ordinary client (``Brick.read_iomap``), so it holds the
same on a real brick and on the emulator; :data:`SIGNALS` names every plottable quantity once (name, label, unit)
and :meth:`Snapshot.row` gives their values — the readouts, the scope and the CSV export all follow that table.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nxt_proto.constants import OutputMode, RegulationMode, RunState, SensorMode, SensorType
from nxt_proto.iomap import (
    DISPLAY_HEIGHT,
    DISPLAY_WIDTH,
    INPUT_RECORD,
    INPUT_RECORD_SIZE,
    OUTPUT_RECORD,
    OUTPUT_RECORD_SIZE,
    struct_of,
)

__all__ = ["Signal", "SIGNALS", "SIGNAL_BY_NAME", "MotorReading", "SensorReading", "Snapshot", "decode_outputs",
           "decode_inputs", "decode_screen", "SpeedEstimator", "sensor_unit", "describe_mode", "OUTPUT_LETTERS"]

OUTPUT_LETTERS = "ABC"
_OUT, _OUT_NAMES = struct_of(OUTPUT_RECORD)
_IN, _IN_NAMES = struct_of(INPUT_RECORD)


@dataclass(frozen=True)
class Signal:
    name: str  #: stable id, e.g. "A.speed_deg_per_s" (also the CSV column)
    label: str  #: what the page shows
    unit: str


def _signals() -> tuple[Signal, ...]:
    out: list[Signal] = []
    for p in OUTPUT_LETTERS:
        out += [Signal(f"{p}.rotation_deg", f"motor {p} rotation", "°"),
                Signal(f"{p}.speed_deg_per_s", f"motor {p} speed", "°/s"),
                Signal(f"{p}.pwm_percent", f"motor {p} PWM applied", "%"),
                Signal(f"{p}.power", f"motor {p} power set", "%")]
    for n in range(1, 5):
        out += [Signal(f"S{n}.value", f"sensor {n} value", ""), Signal(f"S{n}.raw", f"sensor {n} raw ADC", "")]
    out += [Signal("battery_mv", "battery", "mV"), Signal("pitch_deg", "robot pitch (emulator)", "°")]
    return tuple(out)


#: Every signal the scope can plot, in the order the page lists them.
SIGNALS: tuple[Signal, ...] = _signals()
SIGNAL_BY_NAME = {s.name: s for s in SIGNALS}


def describe_mode(mode: int) -> str:
    """``MOTORON|BRAKE|REGULATED`` → ``"on, brake, regulated"`` (an empty mode is ``"off (coast)"``)."""
    names = [n for flag, n in ((OutputMode.MOTORON, "on"), (OutputMode.BRAKE, "brake"),
                               (OutputMode.REGULATED, "regulated")) if mode & flag]
    return ", ".join(names) if names else "off (coast)"


def _enum_name(enum: Any, value: int) -> str:
    try:
        return enum(value).name
    except ValueError:
        return f"0x{value:02X}"


@dataclass(frozen=True)
class MotorReading:
    port: int
    power: int  #: the set point (Speed): PWM % unregulated, a speed when regulated
    pwm_percent: int  #: ActualSpeed, the PWM the firmware applies (it rises when a regulated motor is loaded)
    mode: int
    regulation_mode: int
    run_state: int
    rotation_deg: int  #: RotationCount
    tacho_deg: int  #: TachoCount
    tacho_limit_deg: int
    speed_deg_per_s: float = 0.0

    @property
    def letter(self) -> str:
        return OUTPUT_LETTERS[self.port]

    @property
    def run_state_name(self) -> str:
        return _enum_name(RunState, self.run_state)

    @property
    def regulation_name(self) -> str:
        return _enum_name(RegulationMode, self.regulation_mode)


@dataclass(frozen=True)
class SensorReading:
    port: int  #: 0..3 (S1..S4)
    sensor_type: int
    sensor_mode: int
    raw: int
    value: int  #: SensorValue (scaled by the mode)
    valid: bool
    distance_cm: int | None = None  #: an ultrasonic's reading (I²C), when the studio polls it

    @property
    def type_name(self) -> str:
        return _enum_name(SensorType, self.sensor_type)

    @property
    def mode_name(self) -> str:
        return _enum_name(SensorMode, self.sensor_mode & 0xE0)

    @property
    def shown_value(self) -> float:
        """What the readout shows: the distance for an ultrasonic, else the scaled value."""
        return float(self.distance_cm) if self.distance_cm is not None else float(self.value)


def sensor_unit(reading: SensorReading) -> str:
    if reading.distance_cm is not None:
        return "cm"
    mode = reading.sensor_mode & 0xE0
    return {SensorMode.PCTFULLSCALE: "%", SensorMode.CELSIUS: "°C", SensorMode.FAHRENHEIT: "°F",
            SensorMode.ANGLESTEPS: "steps", SensorMode.BOOLEAN: "(0/1)"}.get(mode, "")


def decode_outputs(raw: bytes) -> list[MotorReading]:
    """The three records of the Output IO map (reference §3)."""
    out = []
    for port in range(3):
        rec = dict(zip(_OUT_NAMES, _OUT.unpack_from(raw, port * OUTPUT_RECORD_SIZE)))
        out.append(MotorReading(port, rec["Speed"], rec["ActualSpeed"], rec["Mode"], rec["RegMode"], rec["RunState"],
                                rec["RotationCount"], rec["TachoCount"], rec["TachoLimit"]))
    return out


def decode_inputs(raw: bytes) -> list[SensorReading]:
    """The four records of the Input IO map (reference §3)."""
    out = []
    for port in range(4):
        rec = dict(zip(_IN_NAMES, _IN.unpack_from(raw, port * INPUT_RECORD_SIZE)))
        out.append(SensorReading(port, rec["SensorType"], rec["SensorMode"], rec["ADRaw"], rec["SensorValue"],
                                 not rec["InvalidData"]))
    return out


def decode_screen(raw: bytes) -> np.ndarray:
    """The 800 screen bytes (8 rows of 100 bytes, each byte a column of 8 pixels, bit 0 on top) as a 64×100
    array of 0/1, row 0 at the top."""
    data = np.frombuffer(bytes(raw).ljust(DISPLAY_WIDTH * DISPLAY_HEIGHT // 8, b"\0"), dtype=np.uint8)
    rows = data.reshape(DISPLAY_HEIGHT // 8, DISPLAY_WIDTH)
    bits = np.unpackbits(rows[:, None, :], axis=1, bitorder="little")  # (8 bands, 8 bits, 100 columns)
    return bits.reshape(DISPLAY_HEIGHT, DISPLAY_WIDTH)


#: Faster than any NXT motor turns (≈ 1000 °/s unloaded at 9 V): a count that moves faster, and by more than
#: RESET_MIN_DEG (a real-time emulator catching up after a stall of the host jumps by tens of degrees), was reset.
MAX_PLAUSIBLE_DEG_PER_S = 3000.0
RESET_MIN_DEG = 90


class SpeedEstimator:
    """Rotation speed from successive rotation counts: the slope over the samples of the last ``window_s`` (at
    least two), so a jittery poll period averages out.  A jump no motor could make — the firmware zeroes the
    counts when a program starts, or a client resets them — starts the estimate afresh instead of reporting
    thousands of degrees a second."""

    def __init__(self, window_s: float = 0.2) -> None:
        self.window_s = window_s
        self._samples: deque[tuple[float, int]] = deque()

    def update(self, t_s: float, count_deg: int) -> float:
        s = self._samples
        if s and abs(count_deg - s[-1][1]) > max(RESET_MIN_DEG, MAX_PLAUSIBLE_DEG_PER_S * (t_s - s[-1][0])):
            s.clear()
        s.append((t_s, count_deg))
        while len(s) > 2 and t_s - s[1][0] >= self.window_s:
            s.popleft()
        (t0, c0) = s[0]
        return (count_deg - c0) / (t_s - t0) if t_s > t0 else 0.0


@dataclass(frozen=True)
class Snapshot:
    t_s: float  #: host clock (the transport's), when the poll cycle ended
    motors: tuple[MotorReading, ...]
    sensors: tuple[SensorReading, ...]
    battery_mv: int | None = None
    program: str | None = None  #: the running program, None when none runs
    physics: dict[str, Any] | None = None  #: emulator only: the Physics.mod fields
    extra: dict[str, float] = field(default_factory=dict)

    def row(self) -> dict[str, float]:
        """``{signal name: value}`` for :data:`SIGNALS` (NaN where nothing is known), plus ``t_s``."""
        out: dict[str, float] = {"t_s": self.t_s}
        for m in self.motors:
            out[f"{m.letter}.rotation_deg"] = float(m.rotation_deg)
            out[f"{m.letter}.speed_deg_per_s"] = float(m.speed_deg_per_s)
            out[f"{m.letter}.pwm_percent"] = float(m.pwm_percent)
            out[f"{m.letter}.power"] = float(m.power)
        for s in self.sensors:
            out[f"S{s.port + 1}.value"] = s.shown_value
            out[f"S{s.port + 1}.raw"] = float(s.raw)
        out["battery_mv"] = float(self.battery_mv) if self.battery_mv is not None else math.nan
        robot = bool(self.physics and self.physics.get("features", 0) & 1)  # Physics.mod FEATURE_PUSH: a robot
        out["pitch_deg"] = float(self.physics["pitch_deg"]) if robot else math.nan
        out.update(self.extra)
        return out
