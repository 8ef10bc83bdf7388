"""The loop runner on the virtual clock: exact timing, overruns, signals, keep-alive."""

from __future__ import annotations

import numpy as np
import pytest

from hil.loop import ControlLoop


def test_virtual_clock_timing_is_exact(b):
    def step(ctx):
        y = ctx.brick.get_output_state(0).rotation_count_deg
        ctx.brick.set_output_state(0, 30)
        ctx.log(y=y)
        ctx.log(u=30)

    res = ControlLoop(b, period_s=0.01, step=step, duration_s=1.0).run()
    s = res.summary
    assert s.iterations == 100
    assert s.jitter_p50_ms == s.jitter_p95_ms == s.jitter_p99_ms == s.jitter_max_ms == 0.0
    assert s.overruns == s.skipped == 0
    assert s.achieved_rate_hz == pytest.approx(100.0, rel=1e-9)
    assert np.allclose(res.timing.scheduled_s, np.arange(100) * 0.01)
    sig = res.signals
    assert set(sig) == {"t_s", "y", "u"} and len(sig["y"]) == 100
    assert sig["y"][0] == 0 and sig["y"][-1] > 100 and np.all(sig["u"] == 30)
    assert b.clock.monotonic() == pytest.approx(1.0)


def test_command_latency_is_measured_on_the_link_model(new_brick):
    brick, _ = new_brick(link="bluetooth")
    with brick as b:
        res = ControlLoop(b, period_s=0.2, step=lambda ctx: ctx.brick.get_battery_level_mv(), duration_s=1.0).run()
    lat = res.timing.command_latency_s
    assert np.all(lat > 0.05) and np.allclose(lat, lat[0])  # ~60 ms+ per Bluetooth round trip (§1)
    assert res.summary.overruns == 0 and res.summary.jitter_max_ms < 1e-6


def test_overruns_skip_slots(b):
    def step(ctx):
        if ctx.iteration == 3:
            ctx.brick.sleep(0.025)  # 2.5 periods of work

    res = ControlLoop(b, period_s=0.01, step=step, duration_s=0.1, on_overrun="skip").run()
    s = res.summary
    assert s.overruns == 1 and s.skipped == 2
    assert list(res.timing.overrun).index(True) == 3
    assert res.timing.scheduled_s[4] == pytest.approx(0.06)  # the grid is kept
    assert s.iterations == 8


def test_overruns_slip_the_grid(b):
    def step(ctx):
        if ctx.iteration == 3:
            ctx.brick.sleep(0.025)

    res = ControlLoop(b, period_s=0.01, step=step, duration_s=0.1, on_overrun="slip").run()
    assert res.summary.overruns == 1 and res.summary.skipped == 0
    assert res.timing.scheduled_s[4] == pytest.approx(0.055)  # starts when the late step ends
    assert res.timing.scheduled_s[5] == pytest.approx(0.065)


def test_stop_conditions(b):
    assert ControlLoop(b, 0.01, lambda ctx: ctx.iteration == 4, max_iterations=100).run().summary.iterations == 5
    assert ControlLoop(b, 0.01, lambda ctx: ctx.stop(), duration_s=10).run().summary.iterations == 1
    n = iter(range(100))
    assert ControlLoop(b, 0.01, lambda ctx: None, stop=lambda: next(n) >= 7).run().summary.iterations == 7


def test_keep_alive_during_long_runs(b):
    res = ControlLoop(b, 0.5, lambda ctx: None, duration_s=100.0, keep_alive_s=30.0).run()
    assert res.summary.keep_alives == 3


def test_gc_freeze_restores_the_collector(b):
    import gc

    ControlLoop(b, 0.01, lambda ctx: None, duration_s=0.05, gc_freeze=True).run()
    assert gc.isenabled()


def test_bad_arguments(b):
    with pytest.raises(ValueError, match="period_s"):
        ControlLoop(b, 0, lambda ctx: None, duration_s=1)
    with pytest.raises(ValueError, match="on_overrun"):
        ControlLoop(b, 0.01, lambda ctx: None, duration_s=1, on_overrun="drop")
    with pytest.raises(ValueError, match="never ends"):
        ControlLoop(b, 0.01, lambda ctx: None)


def test_summary_text(b):
    res = ControlLoop(b, 0.01, lambda ctx: None, duration_s=0.1).run()
    assert "10 iterations at 100.00 Hz" in str(res.summary)
