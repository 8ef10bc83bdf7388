"""Fixtures of the nxt-python acceptance suite: one brick per test, behind each of nxt-python's backends.

- ``devfile`` and ``socket``: the served emulator in its own process (``python -m emulator.serve --pty`` /
  ``--nxt-server 127.0.0.1:0``, :class:`emulator.serve.ServedProcess`) with the link models those wires imply
  (pty → bluetooth, nxt-server → usb).  The real-time brick then has its own interpreter and does not compete for
  the GIL with nxt-python, so the timing the client sees is the link's, not this process's load.  Teardown sends
  SIGTERM and checks the exit status is 0 (flash flushed, a clean stop).
- ``usb``: nxt-python's pyusb backend finds the brick through ``emulator.usb.plug`` — in process by design (pyusb
  has to load our backend), with the ``usb`` link model applied in real time.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import pytest

BACKENDS = ["devfile", "socket", "usb"]
SEED = 5


@dataclass
class Clock:
    """Where the brick's time comes from: its own clock in process (usb), the wall clock across processes
    (the served brick is paced to the wall clock in its own process)."""

    monotonic: Callable[[], float]
    kind: str


@contextlib.contextmanager
def nxt_python_brick(backend: str) -> Iterator[tuple[object, Clock]]:
    import nxt.locator

    from emulator.serve import ServedProcess

    if backend in ("devfile", "socket"):
        args = ["--pty"] if backend == "devfile" else ["--nxt-server", "127.0.0.1:0"]
        with ServedProcess(*args, "--seed", str(SEED)) as served:
            if backend == "devfile":
                b = nxt.locator.find(backends=["devfile"], filename=served.endpoints["pty"])
            else:
                host, port = served.address("nxt_server")
                b = nxt.locator.find(backends=["socket"], server_host=host, server_port=port)
            try:
                yield b, Clock(time.monotonic, "wall")
            finally:
                b.close()
            status = served.stop()
            assert status == 0, f"emulator.serve exited with {status}: {served.log[-2000:]}"
    else:
        from emulator import VirtualBrick
        from emulator.usb import plug

        brick = VirtualBrick(seed=SEED)
        brick.start_realtime()
        try:
            with plug(brick):
                b = nxt.locator.find(backends=["usb"])
                try:
                    yield b, Clock(lambda: brick.now_ms / 1000.0, "brick")
                finally:
                    b.close()
        finally:
            brick.stop_realtime()
            brick.close()


@pytest.fixture(params=BACKENDS)
def backend(request) -> str:
    return request.param


@pytest.fixture
def brick_and_clock(backend):
    pytest.importorskip("nxt.locator")
    with nxt_python_brick(backend) as pair:
        yield pair


@pytest.fixture
def b(brick_and_clock):
    return brick_and_clock[0]


@pytest.fixture
def clock(brick_and_clock) -> Clock:
    return brick_and_clock[1]
