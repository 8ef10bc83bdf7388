"""Fixtures of the client tests: an in-process virtual brick and a Brick over emu:// to it (observe() is the
plant truth the assertions check)."""

from __future__ import annotations

import pytest

from emulator import BrickConfig, VirtualBrick
from emulator.config import PortConfig
from hil.brick import Brick
from hil.transports import open_transport


def make_brick(config: BrickConfig | None = None, **transport_kw) -> tuple[Brick, VirtualBrick]:
    vb = VirtualBrick(config, seed=1)
    return Brick(open_transport("emu://", brick=vb, **transport_kw)), vb


@pytest.fixture
def new_brick():
    """``new_brick(config=None, **transport_kw) -> (Brick, VirtualBrick)``; the test owns (closes) the Brick."""
    return make_brick


@pytest.fixture
def vbrick() -> VirtualBrick:
    return VirtualBrick(BrickConfig(programs={"echo.rxe": "echo", "log.rxe": "datalogger"}), seed=1)


@pytest.fixture
def b(vbrick):
    with Brick(open_transport("emu://", brick=vbrick)) as brick:
        yield brick


@pytest.fixture
def gyro_brick():
    config = BrickConfig(sensors={1: PortConfig("gyro"), 2: PortConfig("angle"), 4: PortConfig("ultrasonic")})
    brick, vb = make_brick(config)
    with brick:
        yield brick, vb
