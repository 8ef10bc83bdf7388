"""Sensor device models (reference §7) and the make_device registry."""

from __future__ import annotations

import numpy as np
import pytest

from emulator.devices import (
    DEVICE_KINDS,
    AngleDevice,
    HiTechnicGyroDevice,
    LightSensor,
    NoDevice,
    SoundSensor,
    TouchSensor,
    UltrasonicSensor,
    as_source,
    make_device,
)
from emulator.plants import World


def test_sources_accept_constants_time_functions_and_getters():
    assert as_source(3)(1.0) == 3
    assert as_source(lambda t: 2 * t)(1.5) == 3.0
    assert as_source(lambda: 7)(99.0) == 7


def test_touch_raw_levels_and_schedule():
    t = TouchSensor(intervals=[(1.0, 2.0)])
    assert t.raw_adc(500) == 1023 and t.raw_adc(1500) == 183 and t.raw_adc(2000) == 1023
    assert t.raw_adc(1500) <= 460 < t.raw_adc(500)  # the firmware's boolean threshold separates them
    t.set_pressed(True)
    assert t.raw_adc(0) == 183
    t.set_pressed(None)
    assert t.raw_adc(0) == 1023


def test_light_led_follows_digi0_and_raw_is_plausible():
    s = LightSensor(reflectance=0.9, ambient=0.1)
    dark = s.raw_adc(0)
    s.set_pins(True, False, False)
    lit = s.raw_adc(0)
    assert 200 <= lit < dark <= 900
    black = LightSensor(reflectance=0.2, ambient=0.1)
    black.set_pins(True, False, False)
    assert lit < black.raw_adc(0) < dark


def test_sound_db_and_dba():
    s = SoundSensor(level_pct=50.0)
    s.set_pins(True, False, False)
    db = s.raw_adc(0)
    s.set_pins(False, True, False)
    dba = s.raw_adc(0)
    assert 162 < db < dba < 1023  # quieter (A-weighted) → higher raw


def test_gyro_offset_rate_range_and_noise():
    g = HiTechnicGyroDevice(rate_source=lambda t: 100.0, offset_counts=600)
    assert g.raw_adc(0) == 700
    assert HiTechnicGyroDevice(rate_source=1000.0, offset_counts=600).raw_adc(0) == 960  # clamped ±360 °/s
    a = HiTechnicGyroDevice(noise_std_counts=2.0, rng=np.random.default_rng(1))
    b = HiTechnicGyroDevice(noise_std_counts=2.0, rng=np.random.default_rng(1))
    ra = [a.raw_adc(t) for t in range(200)]
    assert ra == [b.raw_adc(t) for t in range(200)] and len(set(ra)) > 3
    d = HiTechnicGyroDevice(drift_counts_per_s=10.0)
    assert d.raw_adc(0) == 600 and d.raw_adc(1000) == 610  # drift clock follows the readings


def test_angle_levels_cycle_in_quadrature_order():
    angle = [0.0]
    dev = AngleDevice(lambda: angle[0])
    seq = []
    for k in range(8):
        angle[0] = k * 22.5 + 1
        seq.append(dev.raw_adc(0))
    assert seq[:4] == [330, 560, 980, 790] and seq[4:] == seq[:4]


def test_angle_gear_steps_up_the_shaft():
    angle = [0.0]
    plain, geared = AngleDevice(lambda: angle[0]), AngleDevice(lambda: angle[0], gear=45)
    seq_plain, seq_geared = [], []
    for k in range(8):  # 0.5° at the load is one 22.5° step on a 45:1 shaft
        angle[0] = k * 0.5 + 0.01
        seq_plain.append(plain.raw_adc(0))
        seq_geared.append(geared.raw_adc(0))
    assert seq_geared[:4] == [330, 560, 980, 790] and seq_geared[4:] == seq_geared[:4]
    assert set(seq_plain) == {330}
    angle[0] = -0.51
    assert AngleDevice(lambda: angle[0], gear=-45).raw_adc(0) == 560  # reversed: one step forward
    for bad in (0, float("nan"), "fast", None):
        with pytest.raises(ValueError, match="angle sensor: gear"):
            AngleDevice(0.0, gear=bad)


def test_ultrasonic_registers_and_modes():
    d = [42.4]
    us = UltrasonicSensor(distance_cm=lambda: d[0])
    assert us.transact(b"\x02\x00", 8, 0) == b"V1.0\0\0\0\0"
    assert us.transact(b"\x02\x08", 8, 0) == b"LEGO\0\0\0\0"
    assert us.transact(b"\x02\x10", 8, 0) == b"Sonar\0\0\0"
    assert us.transact(b"\x02\x14", 7, 0) == b"10E-2m\0"
    assert us.transact(b"\x02\x42", 1, 0) == bytes([42])
    d[0] = 100.0
    assert us.transact(b"\x02\x42", 1, 10) == bytes([42])  # continuous: the next sample is due at 30 ms
    assert us.transact(b"\x02\x42", 1, 30) == bytes([100])
    d[0] = float("inf")
    assert us.transact(b"\x02\x42", 8, 60) == b"\xff" * 8
    assert us.transact(b"\x02\x41\x00", 0, 70) == b""  # off: keeps the last values
    d[0] = 12.0
    assert us.transact(b"\x02\x42", 1, 200) == b"\xff"
    us.transact(b"\x02\x41\x01", 0, 210)  # single shot
    assert us.transact(b"\x02\x42", 2, 211) == b"\x0c\xff"
    assert us.transact(b"\x02\x41", 1, 212) == b"\x01"
    us.transact(b"\x02\x41\x04", 0, 220)  # reset → continuous
    assert us.transact(b"\x02\x41", 1, 221) == b"\x02"
    assert us.transact(b"\x04\x42", 1, 0) is None  # wrong address: NACK


def test_no_device_reads_unconnected():
    assert NoDevice().raw_adc(0) == 1023 and NoDevice().transact(b"\x02\x42", 1, 0) is None


@pytest.mark.parametrize("kind", DEVICE_KINDS)
def test_make_device_every_kind(kind):
    dev = make_device(kind, {}, World.default(), np.random.default_rng(0))
    assert hasattr(dev, "raw_adc") or hasattr(dev, "transact")


def test_make_device_sources_and_plant_signals():
    world = World.default()
    angle = make_device("angle", {"source": "m0_angle_deg"}, world, None)
    assert angle.raw_adc(0) == 330
    world.motors[0].reset(angle_deg=30.0)
    assert angle.raw_adc(0) == 560
    gyro = make_device("gyro", {"source": "battery_mv", "offset_counts": 0}, world, None)
    assert gyro.raw_adc(0) == 360  # clamped: the battery is not a rate, but the name resolves
    us = make_device("ultrasonic", {"source": 25}, None, None)
    assert us.transact(b"\x02\x42", 1, 0) == bytes([25])
    with pytest.raises(ValueError, match="not a plant signal"):
        make_device("gyro", {"source": "nope"}, world, None)
    with pytest.raises(ValueError, match="unknown sensor device kind"):
        make_device("laser", {}, world, None)
    with pytest.raises(ValueError, match="bad parameters"):
        make_device("touch", {"colour": 1}, world, None)
