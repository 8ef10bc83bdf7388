"""Motors and the session's safety stop, checked against the plant's truth (VirtualBrick.observe)."""

from __future__ import annotations

import pytest

import hil
from hil.motor import Motor, MotorTimeout, SyncedMotors
from nxt_proto.constants import OutputMode, RunState


@pytest.mark.parametrize("power, degrees", [(30, 90), (50, 360), (75, 720), (100, 360), (-50, 180), (50, -180)])
def test_turn_stops_within_a_few_degrees(b, vbrick, power, degrees):
    m = Motor(b, "A")
    st = m.turn(power, degrees)
    assert st.idle
    b.sleep(0.3)
    target = degrees if power > 0 else -degrees
    assert abs(m.tacho_count_deg() - target) <= 6
    assert abs(vbrick.observe()["m0_speed_deg_per_s"]) < 1.0
    assert m.state().mode & OutputMode.BRAKE


def test_single_segment_turn_overshoots_more(b):
    m = Motor(b, "A")
    m.turn(75, 360, approach_deg=0)
    b.sleep(0.3)
    assert m.tacho_count_deg() - 360 > 20  # the firmware coasts at its limit (§6)


def test_successive_turns_do_not_accumulate_error(b):
    m = Motor(b, "A")
    for d in (90, 90, -180, 360, 45):
        m.turn(40, d)
    b.sleep(0.3)
    assert abs(m.tacho_count_deg() - 405) <= 10  # the last, short turn has only a 22° slow segment


def test_turn_of_stalled_motor_times_out_and_brakes(b):
    m = Motor(b, "A")
    with pytest.raises(MotorTimeout, match="motor A"):
        m.turn(5, 360, timeout_s=0.5)  # below the minimum movement power: it never gets there
    assert m.state().mode & OutputMode.BRAKE


def test_run_brake_coast_and_counters(b, vbrick):
    m = Motor(b, 1)
    m.run(50)
    b.sleep(1.0)
    start = m.rotation_count_deg()
    b.sleep(1.0)
    assert 350 < m.rotation_count_deg() - start < 650  # speed 50 ≈ 495 °/s (§6)
    m.brake()
    b.sleep(0.3)
    assert abs(vbrick.observe()["m1_speed_deg_per_s"]) < 1
    moved = m.rotation_count_deg()
    assert moved == m.block_tacho_count_deg() == m.tacho_count_deg() > 700
    m.reset_position(relative=True)
    b.sleep(0.002)
    assert m.block_tacho_count_deg() == 0 and m.rotation_count_deg() == moved
    m.reset_position(relative=False)
    m.reset_tacho_count()
    b.sleep(0.002)
    assert m.state().rotation_count_deg == 0 and m.tacho_count_deg() == 0
    m.run(-30, regulated=False)
    b.sleep(0.5)
    m.coast()
    st = m.state()
    assert st.mode == OutputMode.IDLE and st.rotation_count_deg < -50


def test_synced_motors_drive_straight(b, vbrick):
    pair = SyncedMotors(b, "B", "C")
    pair.run(50)
    b.sleep(1.0)
    obs = vbrick.observe()
    assert obs["m1_speed_deg_per_s"] > 200
    assert abs(obs["m1_angle_deg"] - obs["m2_angle_deg"]) < 10
    pair.brake()
    s1, s2 = pair.turn(40, 360)
    assert s1.idle and s2.idle
    with pytest.raises(ValueError, match="two different ports"):
        SyncedMotors(b, "A", 0)


def test_exception_inside_the_session_stops_every_motor(new_brick):
    brick, vb = new_brick()
    with pytest.raises(ZeroDivisionError), brick as b:
        Motor(b, "A").run(80)
        Motor(b, "C").run(-60, regulated=False)
        b.sleep(0.5)
        assert vb.observe()["m0_speed_deg_per_s"] > 300
        raise ZeroDivisionError("a bug in the user's code")
    assert brick.closed
    vb.run_for(300)
    obs = vb.observe()
    for port in (0, 1, 2):
        assert abs(obs[f"m{port}_speed_deg_per_s"]) < 1.0 and obs[f"m{port}_pwm_percent"] == 0
    for port in (0, 2):  # braked, then left coasting: no brake, no drive, IDLE
        out = vb.output.observe(port)
        assert (out["brake"], out["pwm_percent"], out["run_state"]) == (False, 0, RunState.IDLE)


def test_keyboard_interrupt_also_stops_the_motors(new_brick):
    brick, vb = new_brick()
    with pytest.raises(KeyboardInterrupt), brick as b:
        Motor(b, "B").run(100)
        b.sleep(0.3)
        raise KeyboardInterrupt
    vb.run_for(300)
    assert abs(vb.observe()["m1_speed_deg_per_s"]) < 1.0


def test_sigterm_runs_the_same_cleanup(new_brick):
    import os
    import signal

    brick, vb = new_brick()
    restore = hil.install_signal_handlers()
    try:
        with pytest.raises(SystemExit) as info, brick as b:
            Motor(b, "A").run(70)
            b.sleep(0.3)
            os.kill(os.getpid(), signal.SIGTERM)
            b.sleep(10)  # not reached: the handler raises
    finally:
        restore()
    assert info.value.code == 143
    vb.run_for(300)
    assert abs(vb.observe()["m0_speed_deg_per_s"]) < 1.0


def test_cleanup_only_touches_ports_the_session_started(new_brick):
    brick, vb = new_brick()
    with brick as b:
        Motor(b, "B").turn(50, 90)
        assert b.started_ports == {1}
    assert brick.started_ports == frozenset()


def test_state_decodes_enums(b):
    m = Motor(b, "A")
    m.run(20)
    b.sleep(0.2)
    st = m.state()
    assert st.run_state is RunState.RUNNING and st.mode == OutputMode.MOTORON | OutputMode.BRAKE | OutputMode.REGULATED
    assert repr(m).startswith("<Motor A")


def test_regulated_run_holds_the_set_speed_in_brake_mode():
    """power 50 regulated = 50 counts per ~100 ms regulation period ≈ 495 °/s once settled (reference §6)."""
    import hil as _hil

    with _hil.connect("emu://?seed=1") as b:
        m = _hil.Motor(b, "B")
        m.run(50)
        b.sleep(1.0)
        start = m.rotation_count_deg()
        b.sleep(1.0)
        speed = m.rotation_count_deg() - start
    assert 470 <= speed <= 520
