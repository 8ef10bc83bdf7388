"""Low-speed (I²C) module (reference §7, §2): LSWrite / LSGetStatus / LSRead with the ultrasonic sensor."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from emulator.devices import UltrasonicSensor
from emulator.input import Input
from emulator.lowspeed import LowSpeed, transaction_ms
from nxt_proto import codec

LOWSPEED, LOWSPEED_9V, SWITCH = 0x0A, 0x0B, 0x01


class Bench:
    def __init__(self, devices: dict) -> None:
        self.inp = Input(devices)
        self.ls = LowSpeed(self.inp)
        self.now_ms = 0

    def ctx(self):
        return SimpleNamespace(link="usb", now_ms=self.now_ms, brick=None)

    def run(self, ms: int) -> None:
        for _ in range(ms):
            self.inp.tick(self.now_ms)
            self.ls.tick(self.now_ms)
            self.now_ms += 1

    def mode(self, port: int, sensor_type: int) -> None:
        self.inp.SetInputMode(codec.SetInputMode(port=port, sensor_type=sensor_type, sensor_mode=0), None)

    def write(self, port: int, tx: bytes, rx_len: int):
        return self.ls.LSWrite(codec.LSWrite(port=port, rx_len=rx_len, tx_data=tx), self.ctx())

    def status(self, port: int):
        return self.ls.LSGetStatus(codec.LSGetStatus(port=port), self.ctx())

    def read(self, port: int):
        return self.ls.LSRead(codec.LSRead(port=port), self.ctx())

    def wait_done(self, port: int, limit_ms: int = 100) -> int:
        for waited in range(limit_ms):
            if self.status(port)[0] != 0x20:
                return waited
            self.run(1)
        raise AssertionError("transaction never finished")


def us_bench(distance_cm=37.0) -> Bench:
    bench = Bench({0: UltrasonicSensor(distance_cm=distance_cm)})
    bench.mode(0, LOWSPEED_9V)
    bench.run(25)
    return bench


def test_transaction_time_is_a_few_ms_at_10_kbit():
    assert transaction_ms(2, 1) == 1 + 4  # (2 + 1 + restart) × 9 bits at 10 bits/ms
    assert transaction_ms(3, 0) == 1 + 3
    assert transaction_ms(16, 16) == 1 + 30


def test_ultrasonic_full_flow_like_the_brick_menu():
    bench = us_bench(37.0)
    assert bench.write(0, b"\x02\x41\x02", 0) == codec.LSWriteReply()
    assert bench.status(0)[0] == 0x20
    bench.wait_done(0)
    assert bench.status(0) == (0, codec.LSGetStatusReply(bytes_ready=0))
    assert bench.write(0, b"\x02\x42", 1) == codec.LSWriteReply()
    status, reply = bench.read(0)
    assert status == 0x20 and reply.count == 0 and reply.data == bytes(16)
    waited = bench.wait_done(0)
    assert 3 <= waited <= 8
    assert bench.status(0) == (0, codec.LSGetStatusReply(bytes_ready=1))
    status, reply = bench.read(0)
    assert status == 0 and reply.count == 1 and reply.data == bytes([37]) + bytes(15)
    # reading consumes the buffer
    status, reply = bench.read(0)
    assert status == 0 and reply.count == 0
    assert bench.status(0)[1].bytes_ready == 0


def test_read_product_id_16_bytes():
    bench = us_bench()
    bench.write(0, b"\x02\x08", 8)
    bench.wait_done(0)
    status, reply = bench.read(0)
    assert status == 0 and reply.count == 8 and reply.data[:8] == b"LEGO\0\0\0\0"


def test_busy_port_refuses_a_second_write():
    bench = us_bench()
    bench.write(0, b"\x02\x42", 1)
    assert bench.write(0, b"\x02\x42", 1) == 0xE0
    bench.wait_done(0)
    assert bench.write(0, b"\x02\x42", 1) == codec.LSWriteReply()


def test_unconfigured_port_is_0xe0():
    bench = Bench({1: UltrasonicSensor()})
    assert bench.write(1, b"\x02\x42", 1) == 0xE0
    assert bench.status(1)[0] == 0xE0
    assert bench.read(1)[0] == 0xE0
    bench.mode(1, SWITCH)
    bench.run(25)
    assert bench.write(1, b"\x02\x42", 1) == 0xE0
    bench.mode(1, LOWSPEED)
    bench.run(1)
    assert bench.write(1, b"\x02\x42", 1) == codec.LSWriteReply()


def test_sizes_over_16_are_0xed_checked_before_the_port_type():
    bench = Bench({})
    assert bench.write(0, bytes(17), 0) == 0xED  # port not even configured: size is checked first
    bench = us_bench()
    assert bench.write(0, b"\x02\x42", 17) == 0xED
    assert bench.write(0, bytes([2]) + bytes(16), 1) == 0xED
    assert bench.write(0, bytes([2]) + bytes(15), 16) == codec.LSWriteReply()


def test_nack_on_wrong_address_is_bus_error_after_retries():
    bench = us_bench()
    assert bench.write(0, b"\x04\x42", 1) == codec.LSWriteReply()
    waited = bench.wait_done(0)
    assert waited > transaction_ms(2, 1)  # three retries cost bus time
    status, reply = bench.status(0)
    assert status == 0xDD and reply.bytes_ready == 0
    status, reply = bench.read(0)
    assert status == 0xDD and reply.count == 0
    # the port recovers with the next write
    bench.write(0, b"\x02\x42", 1)
    bench.wait_done(0)
    assert bench.status(0) == (0, codec.LSGetStatusReply(bytes_ready=1))


def test_nothing_plugged_in_naks():
    bench = Bench({})
    bench.mode(2, LOWSPEED_9V)
    bench.run(25)
    bench.write(2, b"\x02\x42", 1)
    bench.wait_done(2)
    assert bench.status(2)[0] == 0xDD


@pytest.mark.parametrize("port", [4, 0xFF])
def test_bad_port_has_no_payload_marker(port):
    bench = us_bench()
    assert bench.ls.LSGetStatus(codec.LSGetStatus(port=0)._replace(port=port), bench.ctx()) == (0xC0, None)
    assert bench.ls.LSRead(codec.LSRead(port=0)._replace(port=port), bench.ctx()) == (0xC0, None)
    msg = codec.LSWrite(port=0, rx_len=1, tx_data=b"\x02\x42")._replace(port=port)
    assert bench.ls.LSWrite(msg, bench.ctx()) == 0xC0


def test_type_change_during_a_transaction_ends_it():
    bench = us_bench()
    bench.write(0, b"\x02\x42", 1)
    bench.mode(0, SWITCH)
    bench.run(2)
    assert bench.status(0)[0] == 0xE0
    assert not bench.ls.busy(0)
