"""Clocks of the virtual brick (architecture: "Time belongs to the brick's clock").

:class:`VirtualClock` — time moves only when the brick ticks; a client's ``sleep(s)`` advances the brick by that
many 1 ms ticks, so an emulated run is deterministic and as fast as the CPU allows.
:class:`RealTimeClock` — a daemon thread ticks the brick paced to the wall clock (``time.perf_counter``),
catching up in bursts when it falls behind; ``sleep`` waits on the wall clock.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol

__all__ = ["Tickable", "VirtualClock", "RealTimeClock"]


class Tickable(Protocol):
    lock: threading.RLock
    now_ms: int

    def tick(self) -> None: ...


class VirtualClock:
    """The brick's own time: ``monotonic()`` is brick time in seconds; ``sleep(s)`` runs ``round(s·1000)`` ticks."""

    def __init__(self, brick: Tickable) -> None:
        self.brick = brick

    def monotonic(self) -> float:
        return self.brick.now_ms / 1000.0

    def sleep(self, seconds: float) -> None:
        n = round(seconds * 1000.0)
        if n > 0:
            with self.brick.lock:
                tick = self.brick.tick
                for _ in range(n):
                    tick()


class RealTimeClock:
    """Ticks ``brick`` once per wall-clock millisecond from a daemon thread.

    If the thread is late (GC pause, busy host) it runs the missed ticks in a burst of at most ``max_burst``
    (beyond that it drops the backlog and counts it in ``dropped_ms``) so brick time never runs away from the wall.
    """

    def __init__(self, brick: Tickable, max_burst: int = 200) -> None:
        self.brick = brick
        self.max_burst = max_burst
        self.dropped_ms = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def monotonic(self) -> float:
        return self.brick.now_ms / 1000.0

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        if self.running:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="nxt-brick-realtime", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._thread = None

    def _run(self) -> None:
        brick = self.brick
        perf = time.perf_counter
        start = perf()
        done = 0
        while not self._stop.is_set():
            due = int((perf() - start) * 1000.0) - done
            if due > self.max_burst:
                self.dropped_ms += due - self.max_burst
                done += due - self.max_burst
                due = self.max_burst
            if due > 0:
                with brick.lock:
                    for _ in range(due):
                        brick.tick()
                done += due
            next_at = start + (done + 1) / 1000.0
            wait = next_at - perf()
            if wait > 0:
                self._stop.wait(wait)
