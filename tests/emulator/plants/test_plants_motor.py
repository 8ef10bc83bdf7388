import math

import pytest

from emulator.plants.motor import (
    VMAX_OFFSET_V,
    VMAX_SLOPE_V_PER_MV,
    MotorParams,
    MotorPlant,
    analytic_step_response,
    linearised_tf,
    vmax_v,
)

DT = 0.001


def vbat_for(voltage_v: float) -> float:
    """Battery millivolts that make Vmax equal ``voltage_v``."""
    return (voltage_v + VMAX_OFFSET_V) / VMAX_SLOPE_V_PER_MV


def run(m: MotorPlant, seconds: float, vbat_mv: float = 9000.0) -> list[float]:
    speeds = []
    for _ in range(round(seconds / DT)):
        m.step(DT, vbat_mv)
        speeds.append(m.speed_deg_per_s)
    return speeds


def test_vmax_mapping():
    assert vmax_v(8000) == pytest.approx(8.087)
    assert vmax_v(0) == 0.0


def test_default_inertia_gives_realistic_time_constant():
    p = MotorParams()
    assert 0.05 <= p.tau_s <= 0.1
    assert p.tau_s == pytest.approx(0.0697, abs=0.001)


def test_step_response_matches_analytic_within_1_percent():
    p = MotorParams().ideal()
    m = MotorPlant(p)
    m.drive(100, brake=True)
    w_inf = p.no_load_speed_rad_per_s(6.0)
    for k in range(1, 501):
        m.step(DT, vbat_for(6.0))
        expected = analytic_step_response(p, 6.0, k * DT)
        assert m.speed_rad_per_s == pytest.approx(expected, abs=0.01 * w_inf)
    # angle is the integral of the analytic speed
    tau = p.tau_s
    t = 0.5
    angle = w_inf * (t - tau * (1 - math.exp(-t / tau)))
    assert math.radians(m.angle_deg) == pytest.approx(angle, rel=0.01)


def test_no_load_speed_and_stall_torque_at_9v():
    p = MotorParams()
    assert math.degrees(p.no_load_speed_rad_per_s(9.0)) == pytest.approx(1000, rel=0.1)
    assert p.stall_torque_nm(9.0) * 100 == pytest.approx(43, abs=1.0)  # N·cm
    m = MotorPlant(p)
    m.drive(100, brake=True)
    speeds = run(m, 1.0, vbat_for(9.0))
    assert speeds[-1] == pytest.approx(1000, rel=0.1)  # with Coulomb friction: ≈ 955 °/s


def start_pwm(vbat_mv: float = 9000.0) -> int:
    for pwm in range(1, 40):
        m = MotorPlant(MotorParams())
        m.drive(pwm, brake=True)
        if max(run(m, 0.5, vbat_mv)) > 0.0:
            return pwm
    raise AssertionError("motor never started")


def test_minimum_start_pwm():
    assert 5 <= start_pwm() <= 15


def test_stuck_motor_is_exactly_still():
    pwm = start_pwm() - 1
    m = MotorPlant(MotorParams())
    m.drive(pwm, brake=True)
    assert set(run(m, 1.0)) == {0.0}
    assert m.angle_deg == 0.0


def test_static_friction_above_dynamic():
    breakaway = start_pwm()
    m = MotorPlant(MotorParams())
    m.drive(30, brake=True)
    run(m, 0.5)
    stop_pwm = None
    for pwm in range(30, 0, -1):
        m.drive(pwm, brake=True)
        run(m, 0.5)
        if m.speed_deg_per_s == 0.0:
            stop_pwm = pwm
            break
    assert stop_pwm is not None
    assert stop_pwm < breakaway
    # a motor that stopped stays still without chattering
    assert set(run(m, 0.5)) == {0.0}


def test_backlash_load_lags_on_reversal():
    m = MotorPlant(MotorParams())
    m.drive(30, brake=True)
    run(m, 0.5)
    assert m.angle_deg - m.load_angle_deg == pytest.approx(2.0)
    m.drive(-30, brake=True)
    gaps = []
    for _ in range(500):
        m.step(DT, 9000)
        gaps.append(m.angle_deg - m.load_angle_deg)
    assert max(abs(g) for g in gaps) <= 2.0 + 1e-9
    assert gaps[-1] == pytest.approx(-2.0)  # the load lagged by the full 4° of play


def test_friction_load_is_not_felt_inside_the_gap():
    p = MotorParams()
    m = MotorPlant(p)
    m.set_external_torque(0.3, "friction")  # far above what 20 % can overcome
    m.drive(20, brake=True)
    run(m, 0.5)
    # the motor crosses the play (2° forward from centre) freely, hits the load and the load friction stops
    # it within a fraction of a degree (its momentum carries the load a little)
    assert 2.0 <= m.angle_deg < 3.0
    assert m.angle_deg - m.load_angle_deg == pytest.approx(2.0)
    assert m.speed_deg_per_s == 0.0
    m.drive(-20, brake=True)
    run(m, 0.5)  # backwards across the gap, again free of the load friction
    assert m.angle_deg - m.load_angle_deg == pytest.approx(-2.0)
    assert m.speed_deg_per_s == 0.0


def test_constant_external_torque_stalls_motor():
    p = MotorParams()
    m = MotorPlant(p)
    m.set_external_torque(-p.stall_torque_nm(vmax_v(9000)) - 0.1, "constant")
    m.drive(100, brake=True)
    run(m, 0.5)
    assert m.speed_deg_per_s < 0.0  # back-driven
    with pytest.raises(ValueError):
        m.set_external_torque(1.0, "spring")


def test_brake_stops_faster_than_coast():
    def stop_time(brake: bool) -> float:
        m = MotorPlant(MotorParams())
        m.drive(100, brake=True)
        run(m, 1.0)
        m.drive(0, brake=brake)
        for k in range(1, 5000):
            m.step(DT, 9000)
            if m.speed_deg_per_s == 0.0:
                return k * DT
        raise AssertionError("never stopped")

    t_brake, t_coast = stop_time(True), stop_time(False)
    assert t_brake < 0.5 * t_coast


def test_coast_pwm_zero_draws_no_current():
    m = MotorPlant(MotorParams())
    m.drive(80, brake=False)
    run(m, 0.5)
    assert m.current_a > 0.0
    m.drive(0, brake=False)
    run(m, 0.01)
    assert m.current_a == 0.0 and m.supply_current_a == 0.0
    m.drive(0, brake=True)
    run(m, 0.002)
    assert m.current_a < 0.0  # regenerative braking current


def test_encoder_quantisation_floors():
    m = MotorPlant(MotorParams())
    for angle, counts in [(0.0, 0), (0.99, 0), (1.0, 1), (-0.01, -1), (-1.0, -1), (359.5, 359)]:
        m.reset(angle)
        assert m.encoder_counts == counts
    m.reset(0.0)
    m.drive(40, brake=True)
    for _ in range(300):
        m.step(DT, 9000)
        assert m.encoder_counts == math.floor(m.angle_deg)


def test_drive_delay():
    m = MotorPlant(MotorParams(drive_delay_s=0.002))
    m.drive(50, brake=True)
    m.step(DT, 9000)
    m.step(DT, 9000)
    assert m.applied_pwm_percent == 0
    m.step(DT, 9000)
    assert m.applied_pwm_percent == 50
    m.drive(150, brake=True)
    run(m, 0.01)
    assert m.applied_pwm_percent == 100


def test_linearised_tf_matches_ideal_simulation():
    p = MotorParams().ideal()
    gain, tau = linearised_tf(p, 8000.0)
    m = MotorPlant(p)
    m.drive(40, brake=True)
    run(m, 10 * tau, 8000.0)
    assert m.speed_deg_per_s == pytest.approx(40 * gain, rel=1e-3)
    assert tau == pytest.approx(p.tau_s)


def test_current_follows_ohms_law():
    p = MotorParams()
    m = MotorPlant(p)
    m.drive(60, brake=True)
    run(m, 1.0)
    v = 0.6 * vmax_v(9000)
    expected = (v - p.kb_v_s_per_rad * m.speed_rad_per_s) / p.rm_ohm
    assert m.current_a == pytest.approx(expected)
    assert m.supply_current_a == pytest.approx(0.6 * expected)


@pytest.mark.parametrize("pwm", [30, 50, 75])
def test_float_mode_drives_like_brake_mode_never_faster(pwm):
    """Float (coast) PWM runs a free motor at about brake-mode speed, never faster (NXT users' measurements)."""
    speeds = {}
    for brake in (True, False):
        m = MotorPlant(MotorParams())
        m.drive(pwm, brake=brake)
        speeds[brake] = run(m, 1.5)[-1]
    assert speeds[False] <= speeds[True] * 1.001
    assert speeds[False] == pytest.approx(speeds[True], rel=0.02)


def test_float_mode_cannot_brake_a_rotor_running_faster_than_its_pwm():
    """Lowering a float-mode PWM leaves the rotor to friction (the diodes block reverse current)."""
    def decay(brake: bool) -> float:
        m = MotorPlant(MotorParams())
        m.drive(100, brake=True)
        run(m, 1.0)
        m.drive(20, brake=brake)
        return run(m, 0.1)[-1]

    fast_float, fast_brake = decay(False), decay(True)
    assert fast_float > fast_brake + 200  # °/s: brake mode pulls the rotor down to its PWM at once
    m = MotorPlant(MotorParams())
    m.drive(100, brake=True)
    run(m, 1.0)
    m.drive(20, brake=False)
    run(m, 0.05)
    assert m.current_a == 0.0  # no current while the back-EMF exceeds the applied voltage
