import pytest

from emulator.plants.battery import Battery, BatteryParams


def test_terminal_voltage_sags_with_current():
    b = Battery(BatteryParams(open_circuit_mv=9000, internal_resistance_ohm=0.75))
    assert b.voltage_mv == 9000
    b.step(0.001, 2.0)
    assert b.voltage_mv == pytest.approx(7500)
    b.step(0.001, 0.0)
    assert b.voltage_mv == 9000


def test_avr_reading_and_reported_millivolts():
    b = Battery(BatteryParams(open_circuit_mv=9000))
    assert b.avr_reading() == int(9000 / 13.848) == 649
    assert b.reported_mv() == int(649 * 13.848) == 8987
    b = Battery(BatteryParams(open_circuit_mv=20000))
    assert b.avr_reading() == 1023


def test_slow_discharge():
    b = Battery(BatteryParams(discharge_mv_per_as=0.5, min_open_circuit_mv=8990))
    for _ in range(1000):
        b.step(0.01, 1.0)  # 10 A·s
    assert b.open_circuit_mv == pytest.approx(8995)
    for _ in range(10000):
        b.step(0.01, 1.0)
    assert b.open_circuit_mv == 8990
