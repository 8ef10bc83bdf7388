"""VirtualBrick: the contract (handle, tick, run_for, observe, realtime, disconnect, close) and determinism."""

from __future__ import annotations

import threading
import time

import numpy as np

from emulator import BrickConfig, VirtualBrick
from nxt_proto import codec
from nxt_proto.commands import COMMANDS


def _script(seed: int) -> list[bytes]:
    """A mixed stream of telegrams (motors, sensors, files, I²C, errors) chosen by a seeded generator."""
    rng = np.random.default_rng(seed)
    out = [codec.encode_request("SetInputMode", port=3, sensor_type=0x0B, sensor_mode=0),
           codec.encode_request("SetInputMode", port=2, sensor_type=5, sensor_mode=0x80),
           codec.encode_request("OpenWrite", filename="a.bin", size_bytes=100)]
    for i in range(300):
        k = int(rng.integers(0, 8))
        if k == 0:
            out.append(codec.encode_request("SetOutputState", port=int(rng.integers(0, 3)),
                                            power=int(rng.integers(-100, 101)), mode=7, regulation_mode=1,
                                            turn_ratio=0, run_state=0x20, tacho_limit_deg=int(rng.integers(0, 720))))
        elif k == 1:
            out.append(codec.encode_request("GetOutputState", port=int(rng.integers(0, 3))))
        elif k == 2:
            out.append(codec.encode_request("GetInputValues", port=int(rng.integers(0, 4))))
        elif k == 3:
            out.append(codec.encode_request("LSWrite", port=3, rx_len=1, tx_data=b"\x02\x42"))
        elif k == 4:
            out.append(codec.encode_request("LSRead", port=3))
        elif k == 5:
            out.append(codec.encode_request("Write", handle=0, data=bytes([i % 256]) * 7))
        elif k == 6:
            out.append(codec.encode_request("GetBatteryLevel"))
        else:
            out.append(bytes(rng.integers(0, 256, size=int(rng.integers(1, 12)), dtype=np.uint8)))
    return out


def _run(seed: int, script: list[bytes]) -> list[bytes | None]:
    b = VirtualBrick(seed=seed)
    replies = []
    for i, telegram in enumerate(script):
        replies.append(b.handle(telegram))
        b.run_for(1 + i % 7)
    replies.append(repr(sorted(b.observe().items())).encode())
    return replies


def test_same_seed_same_reply_stream():
    script = _script(7)
    assert _run(3, script) == _run(3, script)


def test_different_seed_changes_the_address():
    a, b = VirtualBrick(seed=1), VirtualBrick(seed=2)
    ga = a.handle(codec.encode_request("BTGetAddress"))
    assert ga != b.handle(codec.encode_request("BTGetAddress"))


def test_fuzz_never_raises_nor_counts_internal_errors():
    b = VirtualBrick()
    rng = np.random.default_rng(0)
    keys = list(COMMANDS)
    for _ in range(5000):
        system, op = keys[int(rng.integers(0, len(keys)))]
        ttype = int(rng.choice([0x00, 0x01, 0x80, 0x81])) if rng.random() < 0.1 else (0x01 if system else 0x00)
        body = bytes(rng.integers(0, 256, size=int(rng.integers(0, 70)), dtype=np.uint8))
        if op == 0x97:  # Boot would stop the brick answering
            continue
        b.handle(bytes((ttype, op)) + body, "usb" if rng.random() < 0.5 else "bluetooth")
        b.tick()
    assert b.stats["internal_errors"] == 0


def test_tick_advances_time_and_physics():
    b = VirtualBrick()
    b.handle(codec.encode_request("SetOutputState", port=0, power=100, mode=1, regulation_mode=0, turn_ratio=0,
                                  run_state=0x20, tacho_limit_deg=0))
    b.tick()
    assert b.now_ms == 1 and abs(b.world.t_s - 0.001) < 1e-12
    b.run_for(499)
    assert b.now_ms == 500
    obs = b.observe()
    assert obs["brick_ms"] == 500.0 and obs["m0_angle_deg"] > 50


def wait_until(condition, timeout_s: float = 10.0) -> None:
    """Poll ``condition`` until it holds; fail after ``timeout_s`` (a bound, never a pace)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "condition not reached before the deadline"
        time.sleep(0.001)


class SteppedWall:
    """Stands in for the wall clock the real-time runner reads (``emulator.clock.time``): it moves only when the
    test advances it, so the ticks the runner owes are known exactly."""

    def __init__(self) -> None:
        self.ms = 0
        self._lock = threading.Lock()
        self._started = False

    def advance(self, ms: int) -> None:
        with self._lock:
            self.ms += ms

    def perf_counter(self) -> float:
        with self._lock:
            if not self._started:  # the runner's start reading
                self._started = True
                return self.ms / 1000.0
            # later readings sit half a ms past each whole ms, so int() of the elapsed ms never loses one to rounding
            return (self.ms + 0.5) / 1000.0

    def __getattr__(self, name: str):
        return getattr(time, name)


def test_realtime_runs_the_ticks_the_wall_clock_owes(monkeypatch):
    import emulator.clock

    wall = SteppedWall()
    monkeypatch.setattr(emulator.clock, "time", wall)
    b = VirtualBrick()
    b.start_realtime()
    try:
        assert b.realtime
        wall.advance(25)
        wait_until(lambda: b.now_ms >= 25)
        assert b.now_ms == 25
        replies = []

        def client():
            for _ in range(50):
                replies.append(b.handle(codec.encode_request("GetOutputState", port=0)))
                wall.advance(1)

        threads = [threading.Thread(target=client) for _ in range(3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert all(r is not None and r[2] == 0 for r in replies) and len(replies) == 150
        wait_until(lambda: b.now_ms >= 175)
        assert b.now_ms == 175
        # a backlog beyond max_burst (200 ms) is dropped, not run: brick time never runs away from the wall
        wall.advance(1000)
        wait_until(lambda: b.now_ms >= 375)
        assert b.now_ms == 375 and b.clock.dropped_ms == 800
        runner = b.clock._thread
    finally:
        b.stop_realtime()
    assert not b.realtime and not runner.is_alive()
    stopped = b.now_ms
    wall.advance(100)
    b.clock.sleep(0.010)  # back on the virtual clock: only the brick's own sleep moves time
    assert b.now_ms == stopped + 10


def test_realtime_on_the_real_wall_clock_never_runs_ahead():
    b = VirtualBrick()
    t0 = time.perf_counter()
    b.start_realtime()
    try:
        wait_until(lambda: b.now_ms >= 20)
        ticks = b.now_ms
        elapsed_ms = (time.perf_counter() - t0) * 1000
        assert ticks <= elapsed_ms + 1
    finally:
        b.stop_realtime()


def test_on_disconnect_and_close_flush(tmp_path):
    b = VirtualBrick(BrickConfig(flash_dir=str(tmp_path)))
    h = codec.decode_reply(b.handle(codec.encode_request("OpenWriteData", filename="d.log", size_bytes=50)),
                           "OpenWriteData").handle
    b.handle(codec.encode_request("Write", handle=h, data=b"abc"))
    b.on_disconnect("bluetooth")
    assert b.loader.handles[h] is not None
    b.on_disconnect("usb")
    assert b.loader.handles[h] is None
    b.close()
    b2 = VirtualBrick(BrickConfig(flash_dir=str(tmp_path)))
    assert bytes(b2.loader.store.get("d.log").data) == b"abc"


def test_data_file_writes_are_persisted_within_a_second(tmp_path):
    b = VirtualBrick(BrickConfig(flash_dir=str(tmp_path)))
    h = codec.decode_reply(b.handle(codec.encode_request("OpenWriteData", filename="d.log", size_bytes=50)),
                           "OpenWriteData").handle
    b.handle(codec.encode_request("Write", handle=h, data=b"xyz"))
    b.run_for(1001)
    from emulator.flash import FlashStore

    assert bytes(FlashStore(tmp_path).get("d.log").data) == b"xyz"
