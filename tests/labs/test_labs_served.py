"""The same labs over real links to the served emulator (emulator.serve: pty → serial://, nxt-server://).

The served brick runs on its real-time clock, so these records are short (a few seconds of wall time each)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from emulator import BrickConfig, VirtualBrick
from emulator.config import TorqueEvent
from emulator.plants.motor import MotorParams, linearised_tf
from emulator.serve import Server
from hil.labs import pid_observe, sysid

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="needs a pty")

# 40 ms samples and a 0.4 s PRBS clock: the served brick runs in wall time, and a host busy with other tests
# jitters a 20 ms loop enough to spoil the fit.
SHORT_SYSID = {"settle_s": 0.5, "duration_s": 4.0, "pulse_s": 0.6, "ts_s": 0.04, "switch_period_s": 0.4}


@pytest.mark.parametrize("kind", ["pty", "nxt_server"])
def test_sysid_over_a_served_link(kind: str, tmp_path: Path) -> None:
    brick = VirtualBrick(BrickConfig.default(), seed=2)
    want = {"pty": True} if kind == "pty" else {"nxt_server": ("127.0.0.1", 0)}
    with Server(brick, **want) as server:
        where = server.endpoints[kind]
        url = f"serial://{where}" if kind == "pty" else f"nxt-server://{where}"
        s = sysid.run(url, tmp_path, **SHORT_SYSID)
    brick.close()
    assert "plant" not in s and not s["emulated"]  # nothing read behind the wire
    # The plant is known from the configuration: default motor at the battery voltage read over the wire.
    gain, tau = linearised_tf(MotorParams(), s["battery_mv"])
    # Wall-clock loop: on a loaded host the sample instants jitter (seen: +22 % gain with another test run in
    # parallel on 2 cores); the strict ±10 % / ±20 % checks are on the deterministic emu:// brick.
    assert s["dc_gain"] == pytest.approx(gain, rel=0.25)
    assert s["tau_s"] == pytest.approx(tau, rel=0.50)
    assert s["fit_validation_percent"] > 60


def test_pid_observe_over_nxt_server(tmp_path: Path) -> None:
    # The friction a student's hand would apply, in the served brick's configuration (brick time from start).
    config = BrickConfig(events=[TorqueEvent(1.5, 2.5, 1, 0.1, "friction")])
    brick = VirtualBrick(config, seed=3)
    with Server(brick, nxt_server=("127.0.0.1", 0)) as server:
        s = pid_observe.run(f"nxt-server://{server.endpoints['nxt_server']}", tmp_path, duration_s=3.5,
                            friction_start_s=1.5, friction_end_s=2.5)
    brick.close()
    assert s["dip_deg_per_s"] > 50 and s["pwm_rise_percent"] > 10
