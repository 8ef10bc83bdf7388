import numpy as np
import pytest

from emulator.plants import (
    CartPendulumParams,
    CartPendulumPlant,
    HiTechnicGyro,
    MotorParams,
    MotorPlant,
    MotorPort,
    NxtwayParams,
    NxtwayPlant,
    TorqueSchedule,
    World,
)

DT = 0.001


def test_default_world_has_three_free_motors():
    w = World.default(np.random.default_rng(0))
    assert sorted(w.motors) == [0, 1, 2]
    assert all(isinstance(m, MotorPort) for m in w.motors.values())
    w.run(0.01)
    assert w.t_s == pytest.approx(0.01)
    assert w.battery.current_a == pytest.approx(0.1)  # quiescent only


def test_battery_sags_when_motors_load_it():
    w = World.default()
    idle = w.battery.voltage_mv
    for m in w.motors.values():
        m.set_external_torque(1.0, "friction")  # stalled
        m.drive(100, True)
    w.run(0.1)
    assert w.battery.voltage_mv < idle - 1000
    assert w.observe()["battery_mv"] == w.battery.voltage_mv


def test_scheduled_events_and_torque_schedule():
    w = World.default()
    w.motors[0].drive(50, True)
    w.add_torque_schedule(0, TorqueSchedule([(3.0, 5.0, 0.1)], kind="friction"))
    seen = []
    w.schedule(1.0, lambda: seen.append(round(w.t_s, 6)))
    speeds = {}
    for t_mark in (2.9, 4.9, 7.9):
        w.run(t_mark - w.t_s)
        speeds[t_mark] = w.motors[0].speed_deg_per_s
    assert seen == [1.0]
    assert speeds[4.9] < 0.8 * speeds[2.9]
    assert speeds[7.9] == pytest.approx(speeds[2.9], rel=1e-3)


def test_torque_schedule_values():
    s = TorqueSchedule([(0.0, 1.0, 0.2), (0.5, 2.0, 0.05, "friction"), (0.5, 1.5, -0.1, "constant")])
    assert s.torque_at(0.25) == (0.2, 0.0)
    assert s.torque_at(0.75) == pytest.approx((0.1, 0.05))
    assert s.torque_at(1.75) == (0.0, 0.05)
    assert s.torque_at(2.0) == (0.0, 0.0)
    with pytest.raises(ValueError):
        TorqueSchedule([(0.0, 1.0, 0.1, "viscous")])


def test_from_plants_maps_ports():
    bot = NxtwayPlant(NxtwayParams())
    cart = CartPendulumPlant(CartPendulumParams())
    gyro = bot.make_gyro()
    w = World.from_plants([bot, cart, gyro], devices={0: gyro})
    assert w.motors == {1: bot.left, 2: bot.right, 0: cart.motor}
    w.run(0.01)
    obs = w.observe()
    assert {"m0_angle_deg", "m1_current_a", "m2_pwm_percent", "p0_pitch_deg", "p1_pendulum_angle_deg"} <= set(obs)
    with pytest.raises(ValueError):
        World.from_plants([bot, NxtwayPlant(NxtwayParams())])
    w2 = World.from_plants([bot], fill_free_ports=True)
    assert isinstance(w2.motors[0], MotorPlant)


def test_gyro_signal():
    rate = [0.0]
    g = HiTechnicGyro(offset_counts=601.4, drift_counts_per_s=0.5, rate_source=lambda: rate[0])
    assert g.raw_adc() == 601
    rate[0] = 100.0
    assert g.raw_adc() == 701
    rate[0] = -1000.0  # beyond the ±360 °/s range
    assert g.raw_adc() == 601 - 360
    rate[0] = 0.0
    for _ in range(2000):
        g.step(DT)
    assert g.raw_adc() == 602
    assert HiTechnicGyro(offset_counts=1000, rate_source=lambda: 300.0).raw_adc() == 1023


def simulate(seed: int) -> list[tuple]:
    rng = np.random.default_rng(seed)
    params = MotorParams(current_noise_std_a=0.01)
    w = World.default(rng, motor_params=params)
    bot = NxtwayPlant(NxtwayParams(), rng, tilt_deg=0.5)
    gyro = bot.make_gyro(noise_std_counts=1.0, drift_walk_counts_per_sqrt_s=0.1)
    w2 = World.from_plants([bot, gyro])
    out = []
    for k in range(500):
        if k % 10 == 0:
            w.motors[0].drive(int(rng.integers(-100, 101)), bool(rng.integers(2)))
        w.step(DT)
        w2.step(DT)
        out.append((tuple(w.observe().values()), tuple(w2.observe().values()), gyro.raw_adc()))
    return out


def test_same_seed_same_trajectory():
    assert simulate(7) == simulate(7)
    assert simulate(7) != simulate(8)
