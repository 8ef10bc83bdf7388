"""Fixtures of the link suite; the cases themselves are in links_helpers.py."""

from __future__ import annotations

import pytest
from links_helpers import CASES, open_case

from emulator import VirtualBrick


@pytest.fixture
def brick():
    b = VirtualBrick(seed=1)
    yield b
    if b.realtime:
        b.stop_realtime()
    b.close()


@pytest.fixture(params=CASES)
def case(request) -> str:
    return request.param


@pytest.fixture
def transport(case, brick):
    with open_case(case, brick) as t:
        yield t
