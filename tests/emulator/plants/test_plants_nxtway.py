import math

import control
import numpy as np
import pytest

from emulator.plants.motor import vmax_v
from emulator.plants.nxtway import NxtwayParams, NxtwayPlant, linearise

DT = 0.001
VBAT_MV = 8000.0


def test_upright_equilibrium_stays_exactly():
    plant = NxtwayPlant(NxtwayParams(), np.random.default_rng(0))
    for _ in range(3000):
        plant.step(DT, VBAT_MV)
    assert plant.pitch_deg == 0.0
    assert plant.wheel_angle_deg == 0.0
    assert not plant.fallen


def test_falls_from_one_degree_within_a_second_and_freezes():
    plant = NxtwayPlant(NxtwayParams(), tilt_deg=1.0)
    t_fall = None
    for k in range(1, 1001):
        plant.step(DT, VBAT_MV)
        if plant.fallen:
            t_fall = k * DT
            break
    assert t_fall is not None and t_fall < 1.0
    assert plant.pitch_deg == pytest.approx(90.0)
    assert plant.pitch_rate_deg_per_s == 0.0
    frozen = (plant.pitch_deg, plant.wheel_angle_deg, plant.left.encoder_counts)
    plant.left.drive(100, True)
    for _ in range(500):
        plant.step(DT, VBAT_MV)
    assert (plant.pitch_deg, plant.wheel_angle_deg, plant.left.encoder_counts) == frozen
    assert plant.left.current_a == pytest.approx(vmax_v(VBAT_MV) / plant.params.rm_ohm)  # stalled motor
    plant.reset(tilt_deg=-1.0)
    assert not plant.fallen and plant.pitch_deg == pytest.approx(-1.0)
    for _ in range(1000):
        plant.step(DT, VBAT_MV)
    assert plant.fallen and plant.pitch_deg == pytest.approx(-90.0)


def test_linearisation_has_one_unstable_pole_near_7_4():
    a, b, c, d = linearise(NxtwayParams(), VBAT_MV)
    poles = np.linalg.eigvals(a)
    unstable = [p.real for p in poles if p.real > 1e-9]
    assert len(unstable) == 1
    assert unstable[0] == pytest.approx(7.44, abs=0.05)
    assert b.shape == (4, 2) and c.shape == (4, 4) and d.shape == (4, 2)


def test_linearisation_matches_nonlinear_for_small_motion():
    p = NxtwayParams(drive_delay_s=0.0)
    a, b, _, _ = linearise(p)
    plant = NxtwayPlant(p, tilt_deg=0.1)
    plant.left.drive(0, True)  # the linear model is voltage-driven: 0 V = winding shorted (brake)
    plant.right.drive(0, True)
    x = np.array(plant.state)
    for _ in range(100):
        plant.step(DT, VBAT_MV)
    lin = control.forced_response(control.ss(a, b, np.eye(4), 0), T=[0, 0.1], U=np.zeros((2, 2)), X0=x)
    assert np.allclose(plant.state, lin.states[:, -1], rtol=1e-3, atol=1e-6)


def balance(plant: NxtwayPlant, seconds: float, push_at_s: float | None = None) -> list[float]:
    p = plant.params
    a, b, _, _ = linearise(p)
    b_sum = b[:, [0]] + b[:, [1]]  # same voltage on both wheels
    k, _, _ = control.lqr(a, b_sum, np.diag([1.0, 6e5, 1.0, 1.0]), 1e3)
    pitches = []
    for step in range(round(seconds / DT)):
        if step % 4 == 0:  # 4 ms controller period, as on the brick
            u_v = -float((k @ np.array(plant.state))[0])
            pwm = max(-100, min(100, round(u_v / vmax_v(VBAT_MV) * 100)))
            plant.left.drive(pwm, True)
            plant.right.drive(pwm, True)
        if push_at_s is not None and step == round(push_at_s / DT):
            plant.push(40.0)
        plant.step(DT, VBAT_MV)
        pitches.append(plant.pitch_deg)
    return pitches


def test_lqr_on_linear_model_balances_nonlinear_plant():
    plant = NxtwayPlant(NxtwayParams(), np.random.default_rng(1), tilt_deg=3.0)
    pitches = balance(plant, 5.0, push_at_s=2.5)
    assert not plant.fallen
    assert max(abs(x) for x in pitches[1000:2500]) < 0.5
    assert max(abs(x) for x in pitches[-1000:]) < 0.5
    assert max(abs(x) for x in pitches[2500:]) > 0.5  # the push did something


def test_encoders_measure_wheel_relative_to_body():
    plant = NxtwayPlant(NxtwayParams(), tilt_deg=5.0)
    for _ in range(150):
        plant.step(DT, VBAT_MV)
    rel = plant.wheel_angle_deg - plant.pitch_deg  # no yaw: both wheels = θ
    assert plant.left.angle_deg == pytest.approx(rel)
    assert plant.left.encoder_counts == math.floor(rel) == plant.right.encoder_counts
    assert plant.motor_ports() == {1: plant.left, 2: plant.right}


def test_opposite_drive_turns_without_pitching():
    plant = NxtwayPlant(NxtwayParams(drive_delay_s=0.0))
    plant.left.drive(-30, True)
    plant.right.drive(30, True)
    for _ in range(500):
        plant.step(DT, VBAT_MV)
    assert plant.yaw_deg > 10.0
    assert abs(plant.pitch_deg) < 1e-9 and abs(plant.wheel_angle_deg) < 1e-9


def test_push_adds_pitch_rate():
    plant = NxtwayPlant(NxtwayParams())
    plant.push(12.0)
    assert plant.pitch_rate_deg_per_s == pytest.approx(12.0)
