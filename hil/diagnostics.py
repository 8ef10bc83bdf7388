"""Link diagnostics: round-trip latency and the achievable request rate, measured on the transport clock.

On ``emu://`` the clock is virtual, so the numbers are the link model's (``emu://?link=bluetooth``); on a real link
they include the host's OS, driver and Python time (reference §1: USB ~10–20 ms, Bluetooth ~100–150 ms per sensor
read in host loops).

Each report says what the transport knows about its link and labels it as such (:func:`hil.transports.link_info`):
on ``emu://`` the latency model, elsewhere only the framing — ``tcp://`` always speaks Bluetooth framing, whatever
latency model the server behind it applies.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .brick import Brick

__all__ = ["LinkReport", "measure_latency", "measure_rate", "diagnose"]

#: Commands suited to probing: tiny, side-effect free, answered at once.
PROBES = {"KeepAlive": "keep_alive", "GetBatteryLevel": "get_battery_level_mv"}


@dataclass(frozen=True)
class LinkReport:
    url: str
    link: str  #: the link model (emu://) or the framing (every other transport), see ``link_kind``
    command: str
    n: int
    min_ms: float
    median_ms: float
    p95_ms: float
    max_ms: float
    rate_hz: float  #: back-to-back requests per second
    link_kind: str = "framing"  #: "link model" or "framing": what ``link`` is

    def __str__(self) -> str:
        return (f"{self.url} ({self.link_kind} {self.link}): {self.n} × {self.command}: "
                f"round trip min {self.min_ms:.3f} ms, "
                f"median {self.median_ms:.3f} ms, p95 {self.p95_ms:.3f} ms, max {self.max_ms:.3f} ms; "
                f"{self.rate_hz:.1f} requests/s")


def _probe(brick: Brick, command: str):
    try:
        return getattr(brick, PROBES[command])
    except KeyError:
        raise ValueError(f"probe command {command!r}; expected one of {', '.join(PROBES)}") from None


def measure_latency(brick: Brick, n: int = 50, command: str = "KeepAlive") -> LinkReport:
    """Send ``n`` requests back to back, timing each on the transport clock."""
    if n < 1:
        raise ValueError(f"measure_latency: n must be ≥ 1, got {n}")
    probe = _probe(brick, command)
    clock = brick.clock
    rtt = np.empty(n)
    start = clock.monotonic()
    for i in range(n):
        t0 = clock.monotonic()
        probe()
        rtt[i] = clock.monotonic() - t0
    total = clock.monotonic() - start
    ms = rtt * 1e3
    from .transports import link_info

    link, kind = link_info(brick.transport)
    return LinkReport(brick.url, link, command, n, float(ms.min()),
                      float(np.median(ms)), float(np.percentile(ms, 95)), float(ms.max()),
                      float(n / total) if total > 0 else float("inf"), kind)


def measure_rate(brick: Brick, n: int = 50, command: str = "KeepAlive") -> float:
    """Requests per second achieved back to back."""
    return measure_latency(brick, n, command).rate_hz


def diagnose(brick: Brick, n: int = 50) -> list[LinkReport]:
    """Both probes, KeepAlive and GetBatteryLevel."""
    return [measure_latency(brick, n, c) for c in PROBES]
