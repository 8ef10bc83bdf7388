import math

import numpy as np
import pytest

from emulator.plants.cart import CartPendulumParams, CartPendulumPlant

DT = 0.001


def swing(plant: CartPendulumPlant, seconds: float) -> list[float]:
    angles = []
    for _ in range(round(seconds / DT)):
        plant.step(DT, 9000.0)
        angles.append(plant.pendulum_angle_deg)
    return angles


def upward_zero_crossings(angles: list[float]) -> list[float]:
    times = []
    for k in range(1, len(angles)):
        a0, a1 = angles[k - 1], angles[k]
        if a0 < 0.0 <= a1:
            times.append((k - 1 + (-a0) / (a1 - a0)) * DT)
    return times


def test_free_swing_frequency_matches_omega0():
    plant = CartPendulumPlant(CartPendulumParams(damping_ratio=0.0), angle_deg=5.0)
    angles = swing(plant, 10.0)
    assert plant.cart_position_m == 0.0  # the reaction is below the motor's static friction: cart still
    zc = upward_zero_crossings(angles)
    period = (zc[-1] - zc[0]) / (len(zc) - 1)
    assert 2 * math.pi / period == pytest.approx(plant.omega0_rad_per_s, rel=0.02)
    assert plant.omega0_rad_per_s == pytest.approx(math.sqrt(9.81 / 0.30))
    assert max(angles[-2000:]) == pytest.approx(5.0, abs=0.01)  # no damping: no decay


def test_pivot_damping_decays_amplitude():
    zeta = 0.02
    plant = CartPendulumPlant(CartPendulumParams(damping_ratio=zeta), angle_deg=5.0)
    angles = swing(plant, 10.0)
    late = max(angles[-1200:])
    expected = 5.0 * math.exp(-zeta * plant.omega0_rad_per_s * 9.5)
    assert late < 0.5 * 5.0
    assert late == pytest.approx(expected, rel=0.1)


def test_balance_offset_and_sensor_zero():
    params = CartPendulumParams(balance_offset_deg=1.5, sensor_zero_offset_deg=-3.0, damping_ratio=0.2)
    plant = CartPendulumPlant(params)
    swing(plant, 10.0)
    assert plant.pendulum_angle_deg == pytest.approx(1.5, abs=0.01)
    assert plant.sensor_angle_deg == pytest.approx(-1.5, abs=0.01)
    quantised = CartPendulumPlant(CartPendulumParams(sensor_resolution_deg=0.5), angle_deg=1.3)
    assert quantised.sensor_angle_deg == 1.5


def test_accelerating_cart_swings_pendulum_back():
    plant = CartPendulumPlant(CartPendulumParams())
    plant.motor.drive(60, True)
    swing(plant, 0.15)
    assert plant.cart_velocity_m_per_s > 0.05
    assert plant.pendulum_angle_deg < -0.5
    x = plant.cart_position_m
    assert x == pytest.approx(plant.params.wheel_radius_m * math.radians(plant.motor.angle_deg))
    l = plant.params.pendulum_length_m
    assert plant.load_position_m == pytest.approx(x + l * math.sin(math.radians(plant.pendulum_angle_deg)))
    assert plant.motor_ports() == {0: plant.motor}


def test_sensor_noise_is_seeded():
    params = CartPendulumParams(sensor_noise_std_deg=0.2)
    a = CartPendulumPlant(params, np.random.default_rng(5))
    b = CartPendulumPlant(params, np.random.default_rng(5))
    assert [a.sensor_angle_deg for _ in range(20)] == [b.sensor_angle_deg for _ in range(20)]
    with pytest.raises(ValueError):
        CartPendulumPlant(params)
