"""pytest plugin ``nxt_hil`` (entry point in pyproject.toml): run a test suite against any brick.

    pytest --nxt-brick usb://            # the same tests, on hardware (also: usb, usb:SERIAL)
    pytest --nxt-brick /dev/rfcomm0      # a serial device path (or COM5) means serial://PATH
    pytest                               # emu:// (or $NXT_BRICK)

Fixtures: ``nxt_brick_url``, ``nxt_transport`` (a raw transport, what tests/conformance uses), ``brick``
(:class:`hil.Brick`) and ``async_brick`` (:class:`hil.aio.AsyncBrick`; a plain fixture, usable from
``@pytest.mark.asyncio`` tests).  Each test gets its own link — on emu:// a fresh virtual brick.  Tests marked
``emulator_only`` are skipped when the URL is not ``emu://``.  Only ``pytest`` is imported at load time, so a
problem in the project never breaks collection of unrelated tests.  A URL given with ``--nxt-brick`` or
``$NXT_BRICK`` is checked once, in ``pytest_configure``: a malformed one stops the run with a usage error naming
the option, instead of failing every test that opens it.
"""

from __future__ import annotations

import os

import pytest

DEFAULT_URL = "emu://"


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("nxt-hil")
    group.addoption("--nxt-brick", dest="nxt_brick", metavar="URL", default=None,
                    help=f"brick URL for the nxt-hil fixtures (default $NXT_BRICK or {DEFAULT_URL})")


_URL_KEY = pytest.StashKey[str]()


def normalise_url(text: str) -> str:
    """The URL meant by a ``--nxt-brick`` value: ``usb`` → ``usb://``, ``usb:SERIAL`` → ``usb://SERIAL``, a device
    path (``/dev/…``, ``COM5``) → ``serial://PATH``; a full URL is returned unchanged."""
    value = text.strip()
    if "://" in value:
        return value
    if value.lower() == "usb":
        return "usb://"
    if value.lower().startswith("usb:"):
        return f"usb://{value[4:]}"
    if value.startswith("/dev/") or (value[:3].upper() == "COM" and value[3:].isdigit()):
        return f"serial://{value}"
    return value


def _given(config: pytest.Config) -> tuple[str, str] | None:
    """(where it came from, the value) when the user chose a brick."""
    option = config.getoption("nxt_brick", None)
    if option:
        return "--nxt-brick", option
    env = os.environ.get("NXT_BRICK")
    return ("$NXT_BRICK", env) if env else None


def _url(config: pytest.Config) -> str:
    url = config.stash.get(_URL_KEY, None)
    if url is None:
        given = _given(config)
        url = normalise_url(given[1]) if given else DEFAULT_URL
    return url


def _is_emulator(url: str) -> bool:
    return url.lower().startswith("emu://")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "emulator_only: needs the emulator (skipped with --nxt-brick other than emu://)")
    given = _given(config)
    if given is None:
        config.stash[_URL_KEY] = DEFAULT_URL
        return
    source, value = given
    url = normalise_url(value)
    from hil.errors import LinkError
    from hil.transports import check_url

    try:
        check_url(url)
    except LinkError as exc:
        raise pytest.UsageError(f"{source} {value!r}: {exc}; expected a brick URL such as emu://, usb://, "
                                f"usb:SERIAL, serial:///dev/rfcomm0, /dev/ttyACM0, COM5, tcp://HOST:PORT") from None
    config.stash[_URL_KEY] = url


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
