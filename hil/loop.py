"""Fixed-rate control loops on the transport's clock.

On ``emu://`` the clock is the brick's virtual clock: waiting for the next period advances the brick and its
physics by exactly that much, so a run is deterministic and faster than real time; on real links it is the wall
clock.  Iteration ``k`` is scheduled at ``t0 + k·period`` ("skip": a late iteration drops the slots it missed and
keeps the grid) or, after an overrun, as soon as the step ends ("slip": the grid moves by the delay).

    def step(ctx):
        y = ctx.brick.get_output_state(0).rotation_count_deg
        u = pid.update(setpoint, y)
        ctx.brick.set_output_state(0, int(u))
        ctx.log(y=y, u=u)

    result = ControlLoop(brick, period_s=0.01, step=step, duration_s=2.0).run()
    print(result.summary)
"""

from __future__ import annotations

import gc
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .datalog import Recorder

__all__ = ["ControlLoop", "LoopContext", "LoopResult", "LoopSummary", "LoopTiming"]


@dataclass
class LoopContext:
    """What a step sees. ``t_s`` is the scheduled time since the loop started; ``now_s`` the actual start."""

    brick: Any
    period_s: float
    iteration: int = 0
    t_s: float = 0.0
    now_s: float = 0.0
    _recorder: Recorder = field(default_factory=Recorder, repr=False)
    _stop: bool = field(default=False, repr=False)

    def log(self, **signals: float) -> None:
        """Record named signals for this iteration (several calls merge into one row, with ``t_s``)."""
        self._recorder.update_last(**signals)

    def stop(self) -> None:
        """End the loop after this iteration."""
        self._stop = True


@dataclass(frozen=True)
class LoopSummary:
    iterations: int
    overruns: int  #: iterations whose step ended after the next iteration's scheduled start
    skipped: int  #: periods dropped by on_overrun="skip"
    jitter_p50_ms: float  #: start delay (actual − scheduled) percentiles
    jitter_p95_ms: float
    jitter_p99_ms: float
    jitter_max_ms: float
    achieved_rate_hz: float
    period_s: float
    command_latency_mean_ms: float  #: time inside brick calls per step
    command_latency_max_ms: float
    keep_alives: int

    def __str__(self) -> str:
        return (f"{self.iterations} iterations at {self.achieved_rate_hz:.2f} Hz (period {self.period_s * 1e3:g} ms); "
                f"jitter p50/p95/p99/max {self.jitter_p50_ms:.3f}/{self.jitter_p95_ms:.3f}/{self.jitter_p99_ms:.3f}/"
                f"{self.jitter_max_ms:.3f} ms; {self.overruns} overruns, {self.skipped} skipped; command latency "
                f"mean {self.command_latency_mean_ms:.3f} ms, max {self.command_latency_max_ms:.3f} ms")


@dataclass
class LoopTiming:
    """Per iteration, in seconds since the loop started (on the transport clock)."""

    scheduled_s: np.ndarray
    started_s: np.ndarray
    step_s: np.ndarray  #: duration of the step
    command_latency_s: np.ndarray  #: of which spent inside brick calls
    overrun: np.ndarray  #: bool

    @property
    def jitter_ms(self) -> np.ndarray:
        """Start delays, rounded to 1 ns: below that the difference is float noise of ``k·period``."""
        return np.round((self.started_s - self.scheduled_s) * 1e3, 6) + 0.0


@dataclass
class LoopResult:
    recorder: Recorder
    timing: LoopTiming
    summary: LoopSummary

    @property
    def signals(self) -> dict[str, np.ndarray]:
        return self.recorder.arrays()


class ControlLoop:
    """Run ``step(ctx)`` every ``period_s`` until ``duration_s`` elapses, ``stop()`` returns True, the step returns
    True or calls ``ctx.stop()``.

    ``keep_alive_s``: send a KeepAlive between iterations when that long has passed (None = never), so a long run
    does not let the brick fall asleep.  ``gc_freeze``: freeze and disable the garbage collector during the run
    (fewer pauses on real links).  ``clock`` defaults to ``brick.transport.clock``.
    """

    def __init__(self, brick: Any, period_s: float, step: Callable[[LoopContext], bool | None],
                 on_overrun: str = "skip", duration_s: float | None = None, stop: Callable[[], bool] | None = None,
                 gc_freeze: bool = False, keep_alive_s: float | None = 30.0, max_iterations: int | None = None,
                 clock: Any = None):
        if period_s <= 0:
            raise ValueError(f"ControlLoop: period_s must be > 0, got {period_s}")
        if on_overrun not in ("skip", "slip"):
            raise ValueError(f"ControlLoop: on_overrun={on_overrun!r}; expected 'skip' or 'slip'")
        if duration_s is None and stop is None and max_iterations is None:
            raise ValueError("ControlLoop: give duration_s, stop or max_iterations, or the loop never ends")
        self.brick = brick
        self.period_s = float(period_s)
        self.step = step
        self.on_overrun = on_overrun
        self.duration_s = duration_s
        self.stop = stop
        self.gc_freeze = gc_freeze
        self.keep_alive_s = keep_alive_s
        self.max_iterations = max_iterations
        self.clock = clock if clock is not None else brick.transport.clock

    def run(self) -> LoopResult:
        frozen = self.gc_freeze and gc.isenabled()
        if frozen:
            gc.collect()
            gc.freeze()
            gc.disable()
        try:
            return self._run()
        finally:
            if frozen:
                gc.enable()
                gc.unfreeze()

    def _io_time_s(self) -> float:
        return getattr(self.brick, "io_time_s", 0.0) if self.brick is not None else 0.0

    def _run(self) -> LoopResult:
        clock, period = self.clock, self.period_s
        rec = Recorder()
        ctx = LoopContext(self.brick, period, _recorder=rec)
        scheduled: list[float] = []
        started: list[float] = []
        steps: list[float] = []
        latency: list[float] = []
        overrun: list[bool] = []
        skipped = keep_alives = 0
        t0 = clock.monotonic()
        last_keep_alive = t0
        slot = 0  # index on the grid (skip mode)
        next_s = 0.0  # scheduled start of the next iteration, relative to t0
        # Tolerance for float grids (e.g. 0.1 s periods): a start within 1 µs of its slot is on time.
        eps = 1e-6
        while True:
            if self.duration_s is not None and next_s >= self.duration_s - eps:
                # the last iteration owns its whole period: return at t0 + duration_s
                rest = self.duration_s - (clock.monotonic() - t0)
                if rest > 0:
                    clock.sleep(rest)
                break
            if self.max_iterations is not None and len(started) >= self.max_iterations:
                break
            if self.stop is not None and self.stop():
                break
            wait = next_s - (clock.monotonic() - t0)
            if wait > 0:
                clock.sleep(wait)
            start = clock.monotonic() - t0
            io0 = self._io_time_s()
            ctx.iteration, ctx.t_s, ctx.now_s = len(started), next_s, start
            rec.record(t_s=next_s)
            done = self.step(ctx)
            end = clock.monotonic() - t0
            scheduled.append(next_s)
            started.append(start)
            steps.append(end - start)
            latency.append(self._io_time_s() - io0)
            # An overrun: the step ran into the next iteration's slot.
            late = end > next_s + period + eps
            overrun.append(late)
            if self.on_overrun == "skip":
                nxt = max(slot + 1, int(np.ceil((end - eps) / period)))
                skipped += nxt - slot - 1
                slot = nxt
                next_s = slot * period
            else:
                next_s = end if late else next_s + period
            if done is True or ctx._stop:
                break
            if self.keep_alive_s is not None and self.brick is not None and \
                    clock.monotonic() - last_keep_alive >= self.keep_alive_s:
                self.brick.keep_alive()
                keep_alives += 1
                last_keep_alive = clock.monotonic()
        timing = LoopTiming(np.asarray(scheduled), np.asarray(started), np.asarray(steps), np.asarray(latency),
                            np.asarray(overrun, dtype=bool))
        return LoopResult(rec, timing, self._summary(timing, skipped, keep_alives))

    def _summary(self, timing: LoopTiming, skipped: int, keep_alives: int) -> LoopSummary:
        n = len(timing.started_s)
        jit = timing.jitter_ms if n else np.zeros(1)
        lat = timing.command_latency_s * 1e3 if n else np.zeros(1)
        rate = (n - 1) / (timing.started_s[-1] - timing.started_s[0]) if n > 1 and timing.started_s[-1] > \
            timing.started_s[0] else 0.0
        return LoopSummary(
            iterations=n, overruns=int(timing.overrun.sum()), skipped=skipped,
            jitter_p50_ms=float(np.percentile(jit, 50)), jitter_p95_ms=float(np.percentile(jit, 95)),
            jitter_p99_ms=float(np.percentile(jit, 99)), jitter_max_ms=float(np.max(jit)),
            achieved_rate_hz=float(rate), period_s=self.period_s,
            command_latency_mean_ms=float(np.mean(lat)), command_latency_max_ms=float(np.max(lat)),
            keep_alives=keep_alives)
