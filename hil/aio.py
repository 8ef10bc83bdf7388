"""The asyncio twin: :class:`AsyncBrick` and async twins of the motor, sensor and file objects.

Nothing is written twice: :func:`async_twin` derives, from a synchronous class, a class whose public methods are
coroutines that run the synchronous method in a worker thread (``asyncio.to_thread``), one at a time per brick
(an ``asyncio.Lock``), so transport I/O never blocks the event loop and the semantics are exactly the sync ones.
Attributes that are not methods (``port``, ``transport``, counters) are read straight from the sync object.

    async with hil.aconnect("emu://") as b:
        mv = await b.get_battery_level_mv()
        await AsyncMotor(b, "A").turn(50, 360)
"""

from __future__ import annotations

import asyncio
import functools
import inspect
from collections.abc import Awaitable, Callable, Generator
from typing import Any, TypeVar

from . import sensors as _sensors
from .brick import Brick
from .mailbox import Mailbox
from .motor import Motor, SyncedMotors

__all__ = [
    "AsyncBrick", "aconnect", "async_twin", "AsyncMotor", "AsyncSyncedMotors", "AsyncTouchSensor",
    "AsyncLightSensor", "AsyncSoundSensor", "AsyncAngleSensor", "AsyncHiTechnicGyro", "AsyncUltrasonicSensor",
    "AsyncMailbox",
]

T = TypeVar("T")

#: Methods of the sync classes that stay synchronous on the twin (no I/O, or handled by the twin itself).
_KEEP_SYNC = frozenset({"close", "keep_alive_every"})


class _Runner:
    """Runs sync callables in a thread, one at a time (the asyncio.Lock is made lazily inside the running loop)."""

    def __init__(self) -> None:
        self._lock: asyncio.Lock | None = None

    async def __call__(self, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        if self._lock is None:
            self._lock = asyncio.Lock()
        async with self._lock:
            return await asyncio.to_thread(fn, *args, **kwargs)


def _coroutine_method(name: str, sync_fn: Callable[..., Any]) -> Callable[..., Awaitable[Any]]:
    @functools.wraps(sync_fn)
    async def method(self: Any, *args: Any, **kwargs: Any) -> Any:
        return await self._runner(getattr(self._sync, name), *args, **kwargs)

    return method


def async_twin(sync_cls: type, name: str | None = None, base: type | None = None,
               keep_sync: frozenset[str] = _KEEP_SYNC) -> type:
    """A class whose public methods are coroutine versions of ``sync_cls``'s.

    Without ``base`` the twin is built as ``Twin(async_brick, *args)`` → ``sync_cls(async_brick.sync, *args)``;
    constructors of the wrapped classes must therefore do no I/O (the objects here configure lazily on first use).
    ``base`` supplies its own construction (used for :class:`AsyncBrick`).
    """
    ns: dict[str, Any] = {"__doc__": f"Async twin of :class:`{sync_cls.__module__}.{sync_cls.__qualname__}`: the "
                                     f"same methods, as coroutines.\n\n{sync_cls.__doc__ or ''}",
                          "sync_class": sync_cls, "__module__": __name__}
    for attr, value in inspect.getmembers(sync_cls):
        if attr.startswith("_") or attr in keep_sync or not inspect.isfunction(value):
            continue
        ns[attr] = _coroutine_method(attr, value)
    if base is not None:
        return type(name or f"Async{sync_cls.__name__}", (base,), ns)

    def __init__(self: Any, brick: AsyncBrick, *args: Any, **kwargs: Any) -> None:
        self._runner = brick._runner
        self._sync = sync_cls(brick.sync, *args, **kwargs)

    def __getattr__(self: Any, attr: str) -> Any:
        if attr.startswith("__"):
            raise AttributeError(attr)
        return getattr(self._sync, attr)

    def __repr__(self: Any) -> str:
        return f"<async {self._sync!r}>"

    ns.update(__init__=__init__, __getattr__=__getattr__, __repr__=__repr__)
    return type(name or f"Async{sync_cls.__name__}", (), ns)


class _AsyncBrickBase:
    def __init__(self, brick: Brick) -> None:
        self.sync = brick
        self._sync = brick
        self._runner = _Runner()

    def __getattr__(self, attr: str) -> Any:
        if attr.startswith("__"):
            raise AttributeError(attr)
        return getattr(self._sync, attr)

    def keep_alive_every(self, seconds: float | None) -> None:
        self._sync.keep_alive_every(seconds)

    async def close(self) -> None:
        """Stop the session's motors and close the transport (see :meth:`hil.brick.Brick.close`)."""
        # Shielded: a cancelled task must still leave the motors stopped.
        await asyncio.shield(self._runner(self._sync.close))

    async def __aenter__(self) -> AsyncBrick:
        from .brick import _SIGTERM_GUARD

        _SIGTERM_GUARD.enter()  # SIGTERM unwinds the block, as for the sync Brick
        return self  # type: ignore[return-value]

    async def __aexit__(self, *exc: object) -> None:
        from .brick import _SIGTERM_GUARD

        try:
            await self.close()
        finally:
            _SIGTERM_GUARD.exit()

    def __repr__(self) -> str:
        return f"<AsyncBrick {self._sync.url}>"


AsyncBrick = async_twin(Brick, "AsyncBrick", base=_AsyncBrickBase)
AsyncBrick.__doc__ = ("Async twin of :class:`hil.brick.Brick` — the same methods, as coroutines, run one at a time "
                      "in a worker thread.  Build it with ``AsyncBrick(brick)`` or ``await hil.aconnect(url)``.")


class _Connecting:
    """What :func:`aconnect` returns: await it for an AsyncBrick, or use it directly in ``async with``."""

    def __init__(self, url: str, kw: dict[str, Any]) -> None:
        self._url, self._kw = url, kw
        self._brick: Any = None

    async def _open(self) -> Any:
        from .brick import connect

        return AsyncBrick(await asyncio.to_thread(connect, self._url, **self._kw))

    def __await__(self) -> Generator[Any, None, Any]:
        return self._open().__await__()

    async def __aenter__(self) -> Any:
        self._brick = await self._open()
        return await self._brick.__aenter__()

    async def __aexit__(self, *exc: object) -> None:
        await self._brick.__aexit__(*exc)


def aconnect(url: str = "emu://", **kw: Any) -> Any:
    """``b = await hil.aconnect(url)`` or ``async with hil.aconnect(url) as b:`` — an :class:`AsyncBrick`."""
    return _Connecting(url, kw)


AsyncMotor = async_twin(Motor)
AsyncSyncedMotors = async_twin(SyncedMotors)
AsyncTouchSensor = async_twin(_sensors.TouchSensor)
AsyncLightSensor = async_twin(_sensors.LightSensor)
AsyncSoundSensor = async_twin(_sensors.SoundSensor)
AsyncAngleSensor = async_twin(_sensors.AngleSensor)
AsyncHiTechnicGyro = async_twin(_sensors.HiTechnicGyro)
AsyncUltrasonicSensor = async_twin(_sensors.UltrasonicSensor)
AsyncMailbox = async_twin(Mailbox)
