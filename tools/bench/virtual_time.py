"""Virtual time: simulated seconds per CPU second of the balancing lab over emu://, every command encoded and
decoded, against the bare plant step (the limit) measured in the same run.

- ``naive RK4``: the baseline of issue 13 — a plain pure-Python RK4 of the same robot (the NXTway-GS plant's own
  equations of motion, ``NxtwayPlant._deriv``) at 1 ms with a constant motor input, nothing else: what the physics
  alone costs in a naive loop.  Target: the lab's marginal rate ≥ 0.5× this; moonshot ≥ 100× real time;
- ``plant``: ``World.step(0.001)`` of the NXTway-GS world alone (no firmware, no telegrams);
- ``brick``: ``VirtualBrick.tick()`` (firmware 1 ms pass + plant step), as the virtual clock runs it, with the lab's
  input set-up (gyro read every pass, both wheels driven); in both the robot is kept from "falling" (a fallen plant
  skips its equations, which made these two rows measure nothing before 2026-12-16);
- ``lab hil``: ``hil.labs.nxtway.run("emu://", mode="hil", link=…)`` — the LQR controller on the PC every 10 ms,
  per period GetInputValues + ReadIOMap (+ GetBatteryLevel once a second) with replies and two no-reply
  SetOutputStates, each telegram encoded by nxt_proto, handled by the brick and decoded; the link's latency is
  spent in virtual time.  Over ``link=usb`` the lab runs with ``delay_band_ms=0``: its default ±2 ms delay band
  makes the design cost ~5 CPU s on this host, the same in the short and the long run but noisy enough to swamp
  their difference; the loop itself is the same (the band only changes the gains).

The target of issue 13.3 is the lab over ``link=none`` (the firmware's passes and the telegrams, no latency model);
the verdict line also gives the ratio over ``link=usb``, whose latency model splits each period into many short
waits
(so fewer of its passes are steady).  Each lab rate is the best of two (short, long) pairs.

Every rate is simulated s per CPU second of this process (``time.process_time``: all runs here are single-threaded
on the virtual clock, and on the shared host wall time mostly measures waiting for a core).
Prints simulated s / CPU s per path and the ratio to the naive RK4 loop (target for the lab: ≥ 0.5×).  The naive
loop and both labs run in ``--rounds`` interleaved rounds and each path's best round counts (as timeit's best of:
the least disturbed run — on the shared 2-core host a run's CPU time swings by 3× with what the other processes
do); the median of the rounds' own ratios is printed beside it.  The older absolute target ≥ 20× is printed too.
Run: ``python tools/bench/virtual_time.py [--seconds S] [--rounds N]``.
"""

from __future__ import annotations

import os

# The lab's LQR design calls OpenBLAS, whose worker threads then spin for a while on the other core: CPU time of
# this process that no emulator code spends (it doubled the first simulated second after each design).  One BLAS
# thread keeps the CPU-time rates the emulator's own; set before numpy is imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

from emulator import VirtualBrick  # noqa: E402
from emulator.config import build_world  # noqa: E402
from hil.labs import nxtway  # noqa: E402
from nxt_proto import codec  # noqa: E402


def machine() -> str:
    load = ", load average {:.1f} {:.1f} {:.1f}".format(*os.getloadavg())
    return (f"machine: {os.cpu_count()} cores {platform.machine()} {platform.python_implementation()} "
            f"{platform.python_version()}{load}")


def naive_rk4_rate(seconds: float) -> float:
    """Simulated s per CPU s of a naive RK4 loop of the NXTway-GS equations at 1 ms (constant input)."""
    import numpy as np

    from emulator.plants.nxtway import NxtwayPlant

    plant = NxtwayPlant(rng=np.random.default_rng(0), tilt_deg=1.0)
    f = plant._deriv
    vl = vr = 0.5  # V: a constant drive, as between two commands
    bl = br = plant._fm
    h = 0.001
    state = [0.0, math.radians(1.0), 0.0, 0.0, 0.0, 0.0]  # theta, psi, phi, dtheta, dpsi, dphi
    n = int(seconds * 1000)
    t0 = time.process_time()
    for _ in range(n):
        th, ps, ph, d1, d2, d3 = state

        def rhs(ps_, d1_, d2_, d3_):
            a, b, c = f(ps_, d1_, d2_, d3_, vl, vr, bl, br)
            return (d1_, d2_, d3_, a, b, c)

        k1 = rhs(ps, d1, d2, d3)
        k2 = rhs(ps + h / 2 * k1[1], d1 + h / 2 * k1[3], d2 + h / 2 * k1[4], d3 + h / 2 * k1[5])
        k3 = rhs(ps + h / 2 * k2[1], d1 + h / 2 * k2[3], d2 + h / 2 * k2[4], d3 + h / 2 * k2[5])
        k4 = rhs(ps + h * k3[1], d1 + h * k3[3], d2 + h * k3[4], d3 + h * k3[5])
        state = [x + h / 6 * (a + 2 * b + 2 * c + d) for x, a, b, c, d in zip(state, k1, k2, k3, k4)]
    wall = time.process_time() - t0
    assert all(math.isfinite(x) for x in state)
    return seconds / wall


def _never_falls(world) -> None:
    """Keep the robot's equations running: undriven it falls within a second, and a fallen plant skips its RK4,
    so a rate measured on it would say nothing of the lab's passes (the robot swings on, as a pendulum would)."""
    for plant in world.plants:
        if hasattr(plant, "_fallen_rad"):
            plant._fallen_rad = math.inf


def plant_rate(seconds: float) -> float:
    import numpy as np

    world = build_world(nxtway.nxtway_config(), np.random.default_rng(0))
    _never_falls(world)
    n = int(seconds * 1000)
    t0 = time.process_time()
    step = world.step
    for _ in range(n):
        step(0.001)
    return seconds / (time.process_time() - t0)


def brick_rate(seconds: float) -> float:
    brick = VirtualBrick(nxtway.nxtway_config(), seed=0)
    _never_falls(brick.world)
    # the lab's input set-up: the gyro read every pass (raw), both wheel motors on at a constant power
    brick.handle(codec.encode_request("SetInputMode", port=0, sensor_type=0x06, sensor_mode=0x00))  # light, raw
    for port in (1, 2):  # 20 %, MOTORON|BRAKE, unregulated, RUNNING, no limit
        brick.handle(codec.encode_request("SetOutputState", port=port, power=20, mode=0x03, regulation_mode=0,
                                          turn_ratio=0, run_state=0x20, tacho_limit_deg=0))
    t0 = time.process_time()
    brick.run_for(int(seconds * 1000))
    wall = time.process_time() - t0
    brick.close()
    return seconds / wall


def _lab(seconds: float, link: str) -> tuple[float, float, dict]:
    options = {"delay_band_ms": 0.0} if link == "usb" else {}  # see the module doc
    with tempfile.TemporaryDirectory() as out:
        t0 = time.process_time()
        summary = nxtway.run("emu://", out, mode="hil", link=link, duration_s=seconds, plots=False, **options)
        wall = time.process_time() - t0
    return summary["sim_seconds"], wall, summary


def lab_rate(seconds: float, link: str, repeat: int = 2) -> tuple[float, float, dict]:
    """(marginal rate, whole-run rate, summary): the marginal rate divides the extra simulated time of a long run
    over a short one by the extra CPU time, so the fixed cost (LQR design, calibration, CSV) drops out; the best of
    ``repeat`` pairs."""
    _lab(1.0, link)  # warm-up: the first run imports scipy & co. and would count that as the short run's cost
    best = None
    for _ in range(repeat):
        sim1, wall1, _ = _lab(1.0, link)
        sim2, wall2, summary = _lab(seconds, link)
        rate = (sim2 - sim1) / max(1e-9, wall2 - wall1)
        if best is None or rate > best[0]:
            best = (rate, sim2 / wall2, summary)
    return best


def main(argv=None) -> int:
    import contextlib
    import io
    import statistics

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                 allow_abbrev=False)
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per path (default 20)")
    ap.add_argument("--rounds", type=int, default=5,
                    help="rounds of naive loop + both labs, interleaved so that every path meets the same spells of "
                         "a shared host (default 5)")
    args = ap.parse_args(argv)
    print(machine())
    # the naive loop, the plant and the brick: best of 3 (the least disturbed run, as timeit)
    naive = [max(naive_rk4_rate(args.seconds / 2) for _ in range(3))]
    rows = [("plant step (World.step, 1 ms)", max(plant_rate(args.seconds / 2) for _ in range(3)), None),
            ("brick tick (firmware + plant)", max(brick_rate(args.seconds / 2) for _ in range(3)), None)]
    # (over link=bluetooth the robot falls — 2 round trips of ~60 ms do not fit a 10 ms period — and the run ends
    # at the fall, so its rate says nothing; the lab's sweep reports that limit)
    labs: dict[str, list[float]] = {"none": [], "usb": []}
    ratios: dict[str, list[float]] = {"none": [], "usb": []}
    notes: dict[str, str] = {}
    for _ in range(max(1, args.rounds)):
        naive.append(naive_rk4_rate(args.seconds))
        for link in labs:
            with contextlib.redirect_stdout(io.StringIO()):
                rate, whole, summary = lab_rate(args.seconds, link, repeat=1)
            labs[link].append(rate)
            ratios[link].append(rate / naive[-1])
            notes[link] = (f"whole run incl. design+calibration {whole:.1f}x; {summary['round_trips_per_period']:.2f} "
                           f"round trips + 2 no-reply per {summary['period_ms']:g} ms period, "
                           f"balanced={summary['balanced']}")
    baseline = max(naive)
    rounds = ", ".join(f"{r:.1f}" for r in naive)
    rows.insert(0, ("naive RK4 of the robot (baseline, 1 ms)", baseline, f"rounds {rounds}"))
    for link in labs:
        per_round = ", ".join(f"{r:.2f}" for r in ratios[link])
        rows.append((f"lab nxtway hil over emu://?link={link}", max(labs[link]),
                     f"{notes[link]}; per round vs that round's naive loop: {per_round}"))
    print(f"{'path (best of the runs)':<42}{'sim s / CPU s':>16}{'vs naive':>10}")
    for name, rate, note in rows:
        print(f"{name:<42}{rate:>16.1f}{rate / baseline:>10.3f}" + (f"   {note}" if note else ""))
    best = max(labs["none"])
    target = best / baseline
    ok = target >= 0.5
    print(f"lab over link=none: best {best:.1f}x real time = {target:.2f}x the best naive RK4 loop (target ≥ 0.50x: "
          f"{'PASS' if ok else 'FAIL'}; median of the rounds' ratios {statistics.median(ratios['none']):.2f}x; "
          f"moonshot ≥ 100x real time: {'met' if best >= 100 else 'not met'}); over link=usb: "
          f"{max(labs['usb']) / baseline:.2f}x (median {statistics.median(ratios['usb']):.2f}x); the older target "
          f"≥ 20x on every link: {'met' if min(max(v) for v in labs.values()) >= 20 else 'not met'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
