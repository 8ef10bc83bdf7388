"""pytest plugin ``nxt_hil`` (entry point in pyproject.toml): run a test suite against any brick.

    pytest --nxt-brick usb://            # the same tests, on hardware
    pytest                               # emu:// (or $NXT_BRICK)

Fixtures: ``nxt_brick_url``, ``nxt_transport`` (a raw transport, what tests/conformance uses), ``brick``
(:class:`hil.Brick`) and ``async_brick`` (:class:`hil.aio.AsyncBrick`; a plain fixture, usable from
``@pytest.mark.asyncio`` tests).  Each test gets its own link — on emu:// a fresh virtual brick.  Tests marked
``emulator_only`` are skipped when the URL is not ``emu://``.  Only ``pytest`` is imported at load time, so a
problem in the project never breaks collection of unrelated tests.
"""

from __future__ import annotations

import os

import pytest

DEFAULT_URL = "emu://"


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("nxt-hil")
    group.addoption("--nxt-brick", dest="nxt_brick", metavar="URL", default=None,
                    help=f"brick URL for the nxt-hil fixtures (default $NXT_BRICK or {DEFAULT_URL})")


def _url(config: pytest.Config) -> str:
    return config.getoption("nxt_brick", None) or os.environ.get("NXT_BRICK") or DEFAULT_URL


def _is_emulator(url: str) -> bool:
    return url.lower().startswith("emu://")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "emulator_only: needs the emulator (skipped with --nxt-brick other than emu://)")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    url = _url(config)
    if _is_emulator(url):
        return
    skip = pytest.mark.skip(reason=f"emulator_only: --nxt-brick is {url}")
    for item in items:
        if item.get_closest_marker("emulator_only") is not None:
            item.add_marker(skip)


def pytest_report_header(config: pytest.Config) -> str:
    return f"nxt-hil brick: {_url(config)}"


@pytest.fixture(scope="session")
def nxt_brick_url(pytestconfig: pytest.Config) -> str:
    return _url(pytestconfig)


@pytest.fixture
def nxt_transport(nxt_brick_url: str):
    from hil.transports import open_transport

    transport = open_transport(nxt_brick_url)
    try:
        yield transport
    finally:
        transport.close()


@pytest.fixture
def brick(nxt_transport):
    from hil.brick import Brick

    b = Brick(nxt_transport)
    try:
        yield b
    finally:
        b.close()


@pytest.fixture
def async_brick(brick):
    from hil.aio import AsyncBrick

    # The sync brick's teardown stops the motors and closes the link.
    return AsyncBrick(brick)
