"""Fixtures of the reliability suite: bricks, an in-process server, and the served emulator process."""

from __future__ import annotations

import pytest

from emulator import VirtualBrick
from emulator.serve import Server


@pytest.fixture
def brick():
    b = VirtualBrick(seed=7)
    yield b
    b.close()


@pytest.fixture
def served(brick):
    """The brick served in this process on a pty, TCP and nxt-server (127.0.0.1, ports picked by the OS), without
    latency model so that timeouts measure the faults, not the modelled Bluetooth delays."""
    import io

    log = io.StringIO()
    with Server(brick, pty=True, tcp=("127.0.0.1", 0), nxt_server=("127.0.0.1", 0), link="none",
                log=log) as server:
        server.note_log = log  # type: ignore[attr-defined]
        yield server
