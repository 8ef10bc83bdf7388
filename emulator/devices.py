"""Sensor devices on the input ports: what the brick's ADC reads, or what answers on the I²C bus (§7).

Contract (docs/architecture.md): an analog device has ``raw_adc(now_ms) -> int`` (0..1023) and optionally
``set_pins(digi0, digi1, power_9v)``; an I²C device has ``address`` and ``transact(tx, rx_len, now_ms) ->
bytes | None`` (None = NACK). :func:`make_device` builds one from the config.

**Sources.** Wherever a device reads a changing quantity (pressed, reflectance, sound level, angular rate,
angle, distance) it takes a *source*: a number (constant), a callable ``f(t_s) -> value`` of the brick time
in seconds, or a zero-argument callable ``f() -> value`` (e.g. reading plant state). :func:`make_device` also
accepts a plant signal name (a key of ``world.observe()``, e.g. ``"m0_angle_deg"``); motor keys
``m<port>_<attr>`` read the motor attribute directly, plant keys ``p<i>_<key>`` call only that plant's
``observe()`` (or read the plant's property ``<key>`` when observe() has no such key, e.g. the cart's
``p0_sensor_angle_deg``), any other key calls ``world.observe()`` at every reading.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any

try:  # reuse the plant engineer's physical gyro model (§7 HiTechnic gyro)
    from emulator.plants.sensors import HiTechnicGyro
except ImportError:  # pragma: no cover - plants ship together with this module
    HiTechnicGyro = None  # type: ignore[assignment,misc]

ADC_MAX = 1023  #: an unconnected port reads 1023 (§7)


def _clamp_adc(x: float) -> int:
    v = int(round(x))
    return 0 if v < 0 else (ADC_MAX if v > ADC_MAX else v)


def as_source(value: Any) -> Callable[[float], Any]:
    """Normalise a source (number, ``f(t_s)`` or ``f()``) to a callable of ``t_s``."""
    if not callable(value):
        const = value
        return lambda t_s: const
    try:
        params = [p for p in inspect.signature(value).parameters.values()
                  if p.default is p.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    except (TypeError, ValueError):  # builtins without a signature: assume f(t_s)
        return value
    if not params:
        return lambda t_s: value()
    return value


class NoDevice:
    """Nothing plugged in: the ADC reads 1023 (§7) and the I²C bus gets no ACK."""

    address = None

    def raw_adc(self, now_ms: int) -> int:
        return ADC_MAX

    def transact(self, tx: bytes, rx_len: int, now_ms: int) -> None:
        return None


class TouchSensor:
    """NXT touch sensor (9843): a switch pulling the analog pin low.

    Raw ≈ 183 pressed and 1023 released, so the firmware's boolean threshold (1 if ≤ 460, §7) sees it. The
    state is ``pressed`` (a source: bool, ``f(t_s)``, ``f()``), a list of ``(t_start_s, t_end_s)`` pressed
    intervals, or set with :meth:`set_pressed` (which overrides the source from then on).
    """

    RAW_PRESSED = 183
    RAW_RELEASED = ADC_MAX

    def __init__(self, pressed: Any = False, intervals: Iterable[Sequence[float]] | None = None) -> None:
        self._intervals = tuple((float(a), float(b)) for a, b in intervals) if intervals else ()
        self._source = as_source(pressed)
        self._forced: bool | None = None

    def set_pressed(self, pressed: bool | None) -> None:
        """Force the state (``None`` goes back to the source/intervals)."""
        self._forced = None if pressed is None else bool(pressed)

    def pressed(self, now_ms: int) -> bool:
        if self._forced is not None:
            return self._forced
        t_s = now_ms / 1000.0
        if self._intervals:
            return any(a <= t_s < b for a, b in self._intervals)
        return bool(self._source(t_s))

    def raw_adc(self, now_ms: int) -> int:
        return self.RAW_PRESSED if self.pressed(now_ms) else self.RAW_RELEASED


class LightSensor:
    """NXT light sensor (9844): a phototransistor; more light → lower raw; DIGI0 high lights the LED (§7).

    Model: ``level = ambient + (reflectance · led_gain if LED on)``, clamped to 0..1, and
    ``raw = dark_raw − (dark_raw − bright_raw) · level``. With the defaults (dark 900, bright 200 — the
    firmware's LIGHT normalisation window, min 200 / 68 % of 1023) white paper under the LED (reflectance
    0.9, ambient 0.1) reads ≈ 64 %, black (0.2) ≈ 20 %, a dark room with the LED off ≈ 10 %.
    """

    def __init__(self, reflectance: Any = 0.5, ambient: Any = 0.1, led_gain: float = 0.6,
                 dark_raw: int = 900, bright_raw: int = 200) -> None:
        self._reflectance = as_source(reflectance)
        self._ambient = as_source(ambient)
        self.led_gain = float(led_gain)
        self.dark_raw = int(dark_raw)
        self.bright_raw = int(bright_raw)
        self.led_on = False

    def set_pins(self, digi0: bool, digi1: bool, power_9v: bool) -> None:
        self.led_on = bool(digi0)

    def set_reflectance(self, reflectance: Any) -> None:
        """Replace the reflectance source (0..1, a source as in the constructor): ``Physics.mod``'s light value."""
        self._reflectance = as_source(reflectance)

    def raw_adc(self, now_ms: int) -> int:
        t_s = now_ms / 1000.0
        level = float(self._ambient(t_s))
        if self.led_on:
            level += float(self._reflectance(t_s)) * self.led_gain
        level = 0.0 if level < 0.0 else (1.0 if level > 1.0 else level)
        return _clamp_adc(self.dark_raw - (self.dark_raw - self.bright_raw) * level)


class SoundSensor:
    """NXT sound sensor (9845): DIGI0 high selects dB, DIGI1 high dBA (§7); louder → lower raw.

    ``level_pct`` (a source, 0..100 % of full scale — what the brick shows) is what the dB setting reads; the
    dBA setting reads ``dba_level_pct`` (default: ``level_pct · 0.8``, A-weighting dropping low-frequency
    noise). raw = 162 + (100 − level)·0.83·1023/100, the inverse of the firmware's SOUND normalisation
    (min 162, 83 %), so PCTFULLSCALE returns ≈ the level.
    """

    def __init__(self, level_pct: Any = 5.0, dba_level_pct: Any = None) -> None:
        self._db = as_source(level_pct)
        self._dba = as_source(dba_level_pct) if dba_level_pct is not None else None
        self.dba = False

    def set_pins(self, digi0: bool, digi1: bool, power_9v: bool) -> None:
        self.dba = bool(digi1) and not digi0

    def set_level_pct(self, level_pct: Any) -> None:
        """Replace the dB level source (a source as in the constructor): ``Physics.mod``'s sound value."""
        self._db = as_source(level_pct)

    def raw_adc(self, now_ms: int) -> int:
        t_s = now_ms / 1000.0
        if self.dba:
            level = float(self._dba(t_s)) if self._dba is not None else 0.8 * float(self._db(t_s))
        else:
            level = float(self._db(t_s))
        level = 0.0 if level < 0.0 else (100.0 if level > 100.0 else level)
        n = level * ADC_MAX / 100.0
        return _clamp_adc(162 + (ADC_MAX - n) * 83 / 100)


class _RateGyro:
    """Fallback gyro signal model (only used if emulator.plants.sensors is missing)."""

    def __init__(self, offset_counts, drift_counts_per_s, noise_std_counts, rng, rate_source):
        self.offset_counts = offset_counts
        self.drift_counts_per_s = drift_counts_per_s
        self.noise_std_counts = noise_std_counts
        self.rng = rng
        self.rate_source = rate_source
        self.t_s = 0.0

    def step(self, dt_s: float, vbat_mv: float = 0.0) -> None:
        self.t_s += dt_s

    def raw_adc(self) -> int:
        rate = max(-360.0, min(360.0, float(self.rate_source())))
        value = self.offset_counts + self.drift_counts_per_s * self.t_s + rate
        if self.noise_std_counts > 0.0:
            value += self.noise_std_counts * float(self.rng.standard_normal())
        return _clamp_adc(value)


class HiTechnicGyroDevice:
    """HiTechnic gyro (NGY1044) on an analog port: ≈1 count per °/s about an offset ≈ 600, ±360 °/s (§7).

    Wraps :class:`emulator.plants.sensors.HiTechnicGyro` (offset, drift, noise with the given numpy
    Generator, 1-count quantisation, range clamp). The rate source is called at every reading. The gyro's
    drift clock is advanced by the time between readings, unless ``stepped_by_world`` (the gyro is then a
    plant the World steps).
    """

    def __init__(self, rate_source: Any = 0.0, offset_counts: float = 600.0, drift_counts_per_s: float = 0.0,
                 noise_std_counts: float = 0.0, rng=None, gyro: Any = None, stepped_by_world: bool = False,
                 **gyro_params: Any) -> None:
        src = as_source(rate_source)
        self._t_s = 0.0
        rate = (lambda: src(self._t_s))  # noqa: E731 — the plant model wants f()
        if getattr(rate_source, "pure", False):
            rate = rate_source  # a plant signal's own getter (zero arguments): two calls fewer per reading
        if gyro is None:
            if HiTechnicGyro is not None:
                gyro = HiTechnicGyro(offset_counts=offset_counts, drift_counts_per_s=drift_counts_per_s,
                                     noise_std_counts=noise_std_counts, rng=rng, rate_source=rate, **gyro_params)
            else:  # pragma: no cover
                gyro = _RateGyro(offset_counts, drift_counts_per_s, noise_std_counts, rng, rate)
        self.gyro = gyro
        self.stepped_by_world = stepped_by_world
        self._last_ms: int | None = None
        # a constant or a marked plant signal: reading it draws nothing, so unseen readings can be skipped
        self._skippable = (not callable(rate_source) or bool(getattr(rate_source, "pure", False))) \
            and hasattr(gyro, "skip_readings")

    @property
    def read_draws(self) -> int | None:
        """Random numbers one reading draws, or None when unseen readings cannot be skipped (a source that may
        draw or depend on being read; the fallback gyro model)."""
        if not self._skippable:
            return None
        gyro = self.gyro
        return gyro.draws_per_reading + (0 if self.stepped_by_world else gyro.draws_per_step)

    def skip_reads(self, n: int, now_ms: int) -> None:
        """``n`` readings at ``now_ms``, ``now_ms + 1`` … that nobody sees (the input module's steady passes): the
        drift clock and the rng stream end where ``n`` calls of :meth:`raw_adc` leave them."""
        if n <= 0:
            return
        if self.stepped_by_world:
            first = dt = None
        else:
            last = self._last_ms
            first = (now_ms - last) / 1000.0 if last is not None and now_ms > last else None
            dt = 1 / 1000.0  # (m − (m − 1)) / 1000.0, as raw_adc computes it
            self._last_ms = now_ms + n - 1
        self._t_s = (now_ms + n - 1) / 1000.0
        self.gyro.skip_readings(n, dt, first)

    def raw_adc(self, now_ms: int) -> int:
        if not self.stepped_by_world:
            if self._last_ms is not None and now_ms > self._last_ms:
                self.gyro.step((now_ms - self._last_ms) / 1000.0, 0.0)
            self._last_ms = now_ms
        self._t_s = now_ms / 1000.0
        return int(self.gyro.raw_adc())


class AngleDevice:
    """RCX rotation sensor (ANGLE type, read in ANGLESTEPS mode): 16 steps per turn, 4 analog levels.

    Model: the shaft angle (a source, degrees) selects step ``k = floor(angle / 22.5°)``; the sensor
    outputs one of four raw levels that cycle ``L0 → L1 → L3 → L2 → L0`` as ``k`` increases — the order the
    firmware's quadrature decoder counts as +1 on its thresholds 450/675/910 (§7). Levels: L0 = 330
    (< 450), L1 = 560 (450–675), L2 = 790 (675–910), L3 = 980 (≥ 910). Transitions are instantaneous (the
    real sensor's output slews through intermediate levels; the firmware's slow-speed oversampling guards
    against that and still runs on these clean levels).

    ``gear``: the sensor's shaft turns ``gear`` times the source angle (a step-up gear train between what is
    measured and the sensor: 45 turns 22.5° steps into 0.5° at the load; negative reverses the direction).
    """

    LEVELS = (330, 560, 790, 980)
    SEQUENCE = (0, 1, 3, 2)  # level index by step k mod 4
    DEG_PER_STEP = 22.5

    def __init__(self, angle_deg: Any = 0.0, gear: float = 1.0) -> None:
        try:
            g = float(gear)
        except (TypeError, ValueError):
            raise ValueError(f"angle sensor: gear must be a number, got {gear!r}") from None
        if not math.isfinite(g) or g == 0.0:
            raise ValueError(f"angle sensor: gear must be a finite non-zero ratio, got {gear!r}")
        self.gear = g
        self._angle = as_source(angle_deg)

    def raw_adc(self, now_ms: int) -> int:
        k = math.floor(self.gear * float(self._angle(now_ms / 1000.0)) / self.DEG_PER_STEP)
        return self.LEVELS[self.SEQUENCE[k % 4]]


class UltrasonicSensor:
    """LEGO ultrasonic sensor (9846) at I²C address 0x02 (§7), powered on LOWSPEED_9V.

    Registers: 0x00 version "V1.0", 0x08 product id "LEGO", 0x10 sensor type "Sonar", 0x14 units "10E-2m"
    (each read from its start address, NUL-padded to the count asked); 0x40 continuous interval (stored);
    0x41 command — 0 off, 1 single shot, 2 continuous (the power-on mode), 3 event capture, 4 reset;
    0x42–0x49 measurements 0–7 in cm, 255 = nothing seen. Any other address reads the plain register file.

    Model: ``distance_cm`` (a source; None, NaN, ∞ or ≥ 255 = nothing seen) is sampled every
    ``period_ms`` in continuous mode (a reading returns the latest sample); a single shot or event capture
    samples once at the command, into measurement 0 (1–7 stay 255: one echo). Off keeps the last values.
    """

    STRINGS = {0x00: b"V1.0", 0x08: b"LEGO", 0x10: b"Sonar", 0x14: b"10E-2m"}
    MODE_OFF, MODE_SINGLE, MODE_CONTINUOUS, MODE_EVENT, MODE_RESET = 0, 1, 2, 3, 4

    def __init__(self, distance_cm: Any = 255.0, address: int = 0x02, period_ms: int = 30) -> None:
        self.address = int(address)
        self._distance = as_source(distance_cm)
        self.period_ms = int(period_ms)
        self._regs = bytearray(0x100)
        self._reset_registers()
        self._last_sample_ms: int | None = None

    def set_distance_cm(self, distance_cm: Any) -> None:
        """Replace the distance source (a source as in the constructor): ``Physics.mod``'s ultrasonic value."""
        self._distance = as_source(distance_cm)

    def _reset_registers(self) -> None:
        self._regs[:] = bytes(0x100)
        self._regs[0x40] = 0x01
        self._regs[0x41] = self.MODE_CONTINUOUS
        self._regs[0x42:0x4A] = b"\xff" * 8

    def _cm(self, now_ms: int) -> int:
        d = self._distance(now_ms / 1000.0)
        if d is None:
            return 255
        d = float(d)
        if math.isnan(d) or d >= 255.0:
            return 255
        return max(0, int(round(d)))

    def _sample(self, now_ms: int) -> None:
        self._regs[0x42] = self._cm(now_ms)
        self._regs[0x43:0x4A] = b"\xff" * 7
        self._last_sample_ms = now_ms

    def _command(self, value: int, now_ms: int) -> None:
        if value == self.MODE_RESET:
            self._reset_registers()
            self._last_sample_ms = None
        elif value in (self.MODE_SINGLE, self.MODE_EVENT):
            self._sample(now_ms)
        elif value == self.MODE_CONTINUOUS:
            self._last_sample_ms = None  # measures again at once

    def transact(self, tx: bytes, rx_len: int, now_ms: int) -> bytes | None:
        """One I²C transaction: ``tx = [address, register, data…]``; returns ``rx_len`` bytes, None on NACK."""
        if not tx or (tx[0] & 0xFE) != self.address:
            return None
        if len(tx) >= 3:
            reg = tx[1]
            for i, b in enumerate(tx[2:]):
                if reg + i < 0x100:
                    self._regs[reg + i] = b
            if reg <= 0x41 < reg + len(tx) - 2:
                self._command(self._regs[0x41], now_ms)
        if rx_len <= 0:
            return b""
        reg = tx[1] if len(tx) >= 2 else 0
        if self._regs[0x41] == self.MODE_CONTINUOUS and (
                self._last_sample_ms is None or now_ms - self._last_sample_ms >= self.period_ms):
            last = self._last_sample_ms
            self._sample(now_ms if last is None else now_ms - (now_ms - last) % self.period_ms)
        if reg in self.STRINGS:
            return self.STRINGS[reg][:rx_len].ljust(rx_len, b"\0")
        data = bytes(self._regs[reg:reg + rx_len])
        return data.ljust(rx_len, b"\0")


# --- the registry ---------------------------------------------------------------------------------------------
def resolve_signal(world: Any, name: str) -> Callable[[], float]:
    """A zero-argument getter of the plant signal ``name`` (a key of ``world.observe()``)."""
    if world is None:
        raise ValueError(f"sensor source {name!r} names a plant signal but there is no world")
    if name.startswith("m") and "_" in name and name[1:name.index("_")].isdigit():
        port = int(name[1:name.index("_")])
        attr = name[name.index("_") + 1:]
        motor = getattr(world, "motors", {}).get(port)
        if motor is not None and hasattr(motor, attr):
            return _pure(lambda: float(getattr(motor, attr)))
    plants = getattr(world, "plants", [])
    if name.startswith("p") and "_" in name and name[1:name.index("_")].isdigit():
        idx = int(name[1:name.index("_")])
        key = name[name.index("_") + 1:]
        plant = plants[idx] if idx < len(plants) else None
        if plant is not None and isinstance(getattr(type(plant), key, None), property):
            # the property itself, whether observe() logs it (the same value, without building its dict at every
            # reading) or not (e.g. the cart's sensor_angle_deg, with its zero offset and noise)
            getter = lambda: float(getattr(plant, key))  # noqa: E731
            return getter if key in getattr(plant, "random_signals", ()) else _pure(getter)
        obs = getattr(plant, "observe", None)
        if obs is not None and key in obs():
            return lambda: float(obs()[key])  # only that plant's observe(), not the whole world's
    keys = world.observe()
    if name not in keys:
        raise ValueError(f"sensor source {name!r} is not a plant signal; world.observe() has: {', '.join(keys)}")
    return lambda: float(world.observe()[name])


def _pure(getter: Callable[[], float]) -> Callable[[], float]:
    """Mark a signal getter whose reading changes nothing (no random draw): a device may skip its unseen readings
    (the brick's steady passes, ``skip_reads``)."""
    getter.pure = True  # type: ignore[attr-defined]
    return getter


def _source_param(params: dict, key: str, world: Any, default: Any) -> Any:
    value = params.pop(key, default)
    if isinstance(value, str):
        return resolve_signal(world, value)
    return value


def make_device(kind: str, params: dict | None, world: Any = None, rng=None) -> Any:
    """Build the device of config ``kind`` (none, touch, light, sound, ultrasonic, gyro, angle).

    ``params`` are the device's constructor arguments; ``source`` is an alias of the main source argument
    (pressed / reflectance / level_pct / distance_cm / rate_source / angle_deg) and may be a plant signal
    name (see :func:`resolve_signal`).
    """
    p = dict(params or {})
    main = {"touch": "pressed", "light": "reflectance", "sound": "level_pct", "ultrasonic": "distance_cm",
            "gyro": "rate_source", "angle": "angle_deg"}
    if kind in main and "source" in p:
        p[main[kind]] = p.pop("source")
    try:
        if kind == "none":
            return NoDevice()
        if kind == "touch":
            return TouchSensor(pressed=_source_param(p, "pressed", world, False), **p)
        if kind == "light":
            return LightSensor(reflectance=_source_param(p, "reflectance", world, 0.5),
                               ambient=_source_param(p, "ambient", world, 0.1), **p)
        if kind == "sound":
            return SoundSensor(level_pct=_source_param(p, "level_pct", world, 5.0), **p)
        if kind == "ultrasonic":
            return UltrasonicSensor(distance_cm=_source_param(p, "distance_cm", world, 255.0), **p)
        if kind == "gyro":
            return HiTechnicGyroDevice(rate_source=_source_param(p, "rate_source", world, 0.0), rng=rng, **p)
        if kind == "angle":
            return AngleDevice(angle_deg=_source_param(p, "angle_deg", world, 0.0), **p)
    except TypeError as exc:
        raise ValueError(f"sensor device {kind!r}: bad parameters {sorted(params or {})}: {exc}") from None
    raise ValueError(f"unknown sensor device kind {kind!r}; known: none, touch, light, sound, ultrasonic, gyro, "
                     "angle")


DEVICE_KINDS = ("none", "touch", "light", "sound", "ultrasonic", "gyro", "angle")
