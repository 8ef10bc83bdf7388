"""Fixtures of the nxt-python acceptance suite: one brick per test, behind each of nxt-python's backends.

- ``devfile`` and ``socket``: the served emulator in its own process (``python -m emulator.serve --pty`` /
  ``--nxt-server 127.0.0.1:0``, :class:`emulator.serve.ServedProcess`) with the link models those wires imply
  (pty → bluetooth, nxt-server → usb).  The real-time brick then has its own interpreter and does not compete for
  the GIL with nxt-python, so the timing the client sees is the link's, not this process's load.  Teardown sends
  SIGTERM and checks the exit status is 0 (flash flushed, a clean stop).  Each test gets a fresh process; the next
  one is started while the current test runs (``_Spares``), which hides the ~0.3 s start-up of the interpreter.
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


SERVED_ARGS = {"devfile": ("--pty", "--seed", str(SEED)),
               "socket": ("--nxt-server", "127.0.0.1:0", "--seed", str(SEED))}


class _Spares:
    """One started, unused served process per backend, so a test never waits for an interpreter to start."""

    def __init__(self) -> None:
        self._spare: dict[str, object] = {}

    def take(self, backend: str):
        from emulator.serve import ServedProcess

        served = self._spare.pop(backend, None) or ServedProcess(*SERVED_ARGS[backend])
        self._spare[backend] = ServedProcess(*SERVED_ARGS[backend], wait=False)  # starts while this test runs
        served.wait_ready()
        return served

    def close(self) -> None:
        for served in self._spare.values():
            served.__exit__(None, None, None)
        self._spare.clear()


_spares = _Spares()


@pytest.fixture(scope="module", autouse=True)
def _close_spares_after_the_module():
    """The spare processes go when this directory's tests are done, not at the end of the session: idle served
    bricks still tick 1000 times a second and would load the host under later tests."""
    yield
    _spares.close()


@contextlib.contextmanager
def nxt_python_brick(backend: str) -> Iterator[tuple[object, Clock]]:
    import nxt.locator

    if backend in ("devfile", "socket"):
        with _spares.take(backend) as served:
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
