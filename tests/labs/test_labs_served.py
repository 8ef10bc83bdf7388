"""The same labs over real links to the served emulator (``python -m emulator.serve`` in its own process:
pty → ``serial://``, ``--nxt-server`` → ``nxt-server://``).

The served brick runs on its real-time clock in a separate interpreter, so the lab's numerics and the brick's 1 ms
ticks do not share a GIL; the records are still short (a few seconds of wall time each)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from emulator.plants.motor import MotorParams, linearised_tf
from emulator.serve import ServedProcess
from hil.labs import pid_observe, sysid

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="needs a pty")

# 40 ms samples and a 0.4 s PRBS clock: the brick is paced to the wall clock, so the host's scheduling jitter is in
# the samples; 40 ms keeps it small against the period.  The verification pulse is not asserted here: kept short.
SHORT_SYSID = {"settle_s": 0.5, "duration_s": 4.0, "pulse_s": 0.2, "ts_s": 0.04, "switch_period_s": 0.4}
# The pty's own default is the Bluetooth model (a pty stands in for /dev/rfcomm0); a 4 s record at the ~120 ms
# period Bluetooth forces is too short to fit (that case is tested deterministically on emu://?link=bluetooth, and
# nxt-python runs over the Bluetooth pty in tests/compat), so this lab run overrides the pty to USB latency.
LINK_ARGS = {"pty": ["--link", "pty=usb"], "nxt_server": []}


# Tolerances of the served fit; emu:// (virtual time) asserts ±10 % gain, ±20 % τ and a fit > 80 %.  Measured over
# 5 runs per endpoint with a CPU hog (`python -c "while True: pass"`) on the 2-core test host: gain +2.6…+4.5 %,
# τ +1.3…+10.5 %, validation fit 87.7…91.2 % (idle: gain +3…+4.5 %, τ +2…+13 %, fit 88.8…91.4 %).
TOL = {"gain": 0.10, "tau": 0.25, "fit_percent": 75}


def _served(kind: str, *extra: str) -> ServedProcess:
    return ServedProcess(*(["--pty"] if kind == "pty" else ["--nxt-server", "127.0.0.1:0"]), *extra)


def _stopped_cleanly(served: ServedProcess) -> None:
    status = served.stop()
    assert status == 0, f"emulator.serve exited with {status}: {served.log[-2000:]}"


# A record whose loop overran more than this many 40 ms periods was taken on a starved host (the sample instants
# are not the ones the lab asked for); it is taken again once, on a fresh served brick, before anything is asserted.
MAX_OVERRUNS = 3


def _served_sysid(kind: str, tmp_path: Path) -> dict:
    for attempt in (1, 2):
        with _served(kind, "--seed", "2", *LINK_ARGS[kind]) as served:
            assert f"{kind} {served.endpoints[kind]} (link model usb)" in served.log
            s = sysid.run(served.url(kind), tmp_path / f"run{attempt}", **SHORT_SYSID)
            _stopped_cleanly(served)
        if s["overruns"] <= MAX_OVERRUNS:
            break
    assert s["overruns"] <= MAX_OVERRUNS, f"the host was too busy for a 40 ms loop, twice ({s['overruns']} overruns)"
    return s


@pytest.mark.parametrize("kind", ["pty", "nxt_server"])
def test_sysid_over_a_served_link(kind: str, tmp_path: Path) -> None:
    s = _served_sysid(kind, tmp_path)
    assert "plant" not in s and not s["emulated"]  # nothing read behind the wire
    assert s["round_trip_s"] < 0.02 and s["ts_s"] == SHORT_SYSID["ts_s"]  # USB latency: the period is kept
    # The plant is known from the configuration: default motor at the battery voltage read over the wire.
    gain, tau = linearised_tf(MotorParams(), s["battery_mv"])
    seen = (f"gain {s['dc_gain']:.2f} (plant {gain:.2f}), tau {s['tau_s']:.4f} s (plant {tau:.4f}), fit "
            f"{s['fit_validation_percent']:.1f} %, {s['overruns']} overruns")
    assert s["dc_gain"] == pytest.approx(gain, rel=TOL["gain"]), seen
    assert s["tau_s"] == pytest.approx(tau, rel=TOL["tau"]), seen
    assert s["fit_validation_percent"] > TOL["fit_percent"], seen


def test_pid_observe_over_nxt_server(tmp_path: Path) -> None:
    # The friction a student's hand would apply, in the served brick's configuration (brick time from its start).
    # The lab's clock starts a little after the brick's (process start, connection), so the event outlasts the
    # lab's analysis window (1.5–2.5 s of lab time) by 0.5 s.
    config = tmp_path / "friction.toml"
    config.write_text('[[events]]\nt_s = 1.5\nuntil_s = 3.0\nport = "B"\ntorque_nm = 0.1\nkind = "friction"\n',
                      encoding="utf-8")
    with _served("nxt_server", "--config", str(config), "--seed", "3") as served:
        s = pid_observe.run(served.url("nxt_server"), tmp_path / "out", duration_s=3.5, friction_start_s=1.5,
                            friction_end_s=2.5)
        _stopped_cleanly(served)
    assert s["dip_deg_per_s"] > 50 and s["pwm_rise_percent"] > 10
