"""Pendulum hanging from a cart driven by an NXT motor (seed section 6, models.md §3).

The cart runs on wheels of radius r on the motor's output shaft: x = r·θmotor (the cart follows the encoder
side; the motor's backlash only shows in ``motor.load_angle_deg``). The pendulum is a point mass on a light
rod of length L, angle θ from hanging straight down, positive towards +x::

    L·θ̈ = −g·sin(θ − θb) − ẍ·cosθ − c·θ̇,     c = 2·ζ·ω0·L (light pivot damping)

θb is the weight-balance offset (a rod not quite balanced hangs at θb). The cart's and the bob's mass are
reflected onto the motor shaft as load inertia (m_cart + m_bob)·r²; the rest of the pendulum's reaction,
−r·m_bob·(L·θ̈·cosθ − L·θ̇²·sinθ), is applied as a torque on the motor shaft, evaluated at the start of each
step (one step late — harmless because it is small next to the reflected motor inertia J/r² ≈ 2 kg, and the
lag is 1 ms against a swing period of ~1 s). The cart acceleration is taken constant over a step (the motor's
exact speed change divided by dt) and the pendulum is integrated with RK4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from emulator.plants.motor import MotorParams, MotorPlant, MotorPort

_DEG = 180.0 / math.pi
_RAD = math.pi / 180.0


@dataclass
class CartPendulumParams:
    """Cart-pendulum rig parameters (seed section 6 builds one from NXT parts; values are typical).

    Attributes:
        motor: the driving motor (``MotorParams`` defaults; the cart's masses are added as load inertia).
        wheel_radius_m: 0.028 m (LEGO 56 mm tyre).
        cart_mass_kg: cart without pendulum, incl. brick: 0.6 kg.
        pendulum_length_m: pivot to bob centre: 0.30 m (ω0 = √(g/L) ≈ 5.7 rad/s, 0.91 Hz).
        pendulum_mass_kg: bob: 0.05 kg.
        damping_ratio: pivot friction as a damping ratio ζ of the small swing (0.01: light).
        balance_offset_deg: static hanging angle from mass imbalance θb (0.0).
        sensor_zero_offset_deg: what the angle sensor reads with the pendulum at θ = 0 (calibratable; 0.0).
        sensor_resolution_deg: quantisation of the angle sensor (0 = none; HiTechnic angle 0.5, RCX 22.5).
        sensor_noise_std_deg: white noise on the sensor reading (0; needs rng).
        g_m_per_s2: 9.81.
    """

    motor: MotorParams = field(default_factory=MotorParams)
    wheel_radius_m: float = 0.028
    cart_mass_kg: float = 0.6
    pendulum_length_m: float = 0.30
    pendulum_mass_kg: float = 0.05
    damping_ratio: float = 0.01
    balance_offset_deg: float = 0.0
    sensor_zero_offset_deg: float = 0.0
    sensor_resolution_deg: float = 0.0
    sensor_noise_std_deg: float = 0.0
    g_m_per_s2: float = 9.81
    motor_port: int = 0


class CartPendulumPlant:
    """Cart + hanging pendulum; ``motor`` is the MotorPort of the cart's drive motor."""

    def __init__(self, params: CartPendulumParams | None = None, rng=None, angle_deg: float = 0.0) -> None:
        p = params if params is not None else CartPendulumParams()
        if p.sensor_noise_std_deg > 0 and rng is None:
            raise ValueError("CartPendulumParams.sensor_noise_std_deg > 0 needs a numpy.random.Generator")
        self.params = p
        self._rng = rng
        r = p.wheel_radius_m
        mp = replace(p.motor, load_inertia_kg_m2=p.motor.load_inertia_kg_m2
                     + (p.cart_mass_kg + p.pendulum_mass_kg) * r * r)
        self.motor = MotorPlant(mp, rng)
        self._r = r
        self._l = p.pendulum_length_m
        self._g = p.g_m_per_s2
        self._c = 2.0 * p.damping_ratio * self.omega0_rad_per_s * p.pendulum_length_m
        self._thb = p.balance_offset_deg * _RAD
        self._th = angle_deg * _RAD
        self._dth = 0.0
        self._xdd = 0.0

    @property
    def omega0_rad_per_s(self) -> float:
        """Small-swing natural frequency √(g/L)."""
        return math.sqrt(self.params.g_m_per_s2 / self.params.pendulum_length_m)

    def motor_ports(self) -> dict[int, MotorPort]:
        return {self.params.motor_port: self.motor}

    #: properties whose reading draws random numbers (a sensor source on them cannot skip unseen readings)
    random_signals = frozenset({"sensor_angle_deg"})

    @property
    def draws_per_step(self) -> int:
        return self.motor.draws_per_step

    def set_pendulum(self, angle_deg: float, rate_deg_per_s: float = 0.0) -> None:
        self._th = angle_deg * _RAD
        self._dth = rate_deg_per_s * _RAD

    def _acc(self, th: float, dth: float, xdd: float) -> float:
        return (-self._g * math.sin(th - self._thb) - xdd * math.cos(th) - self._c * dth) / self._l

    def step(self, dt_s: float, vbat_mv: float) -> None:
        th, dth = self._th, self._dth
        l = self._l
        thdd = self._acc(th, dth, self._xdd)
        f_bob = self.params.pendulum_mass_kg * l * (thdd * math.cos(th) - dth * dth * math.sin(th))
        motor = self.motor
        motor._plant_torque = -self._r * f_bob
        v0 = motor._omega
        motor.step(dt_s, vbat_mv)
        xdd = (motor._omega - v0) * self._r / dt_s
        self._xdd = xdd
        acc = self._acc
        h = dt_s
        hh = 0.5 * h
        k1 = acc(th, dth, xdd)
        k2 = acc(th + hh * dth, dth + hh * k1, xdd)
        k3 = acc(th + hh * (dth + hh * k1), dth + hh * k2, xdd)
        k4 = acc(th + h * (dth + hh * k2), dth + h * k3, xdd)
        self._th = th + h / 6.0 * (6.0 * dth + h * (k1 + k2 + k3))
        self._dth = dth + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    # --- state ----------------------------------------------------------------------------------------
    @property
    def cart_position_m(self) -> float:
        return self._r * self.motor._theta

    @property
    def cart_velocity_m_per_s(self) -> float:
        return self._r * self.motor._omega

    @property
    def cart_acceleration_m_per_s2(self) -> float:
        return self._xdd

    @property
    def pendulum_angle_deg(self) -> float:
        return self._th * _DEG

    @property
    def pendulum_rate_deg_per_s(self) -> float:
        return self._dth * _DEG

    @property
    def sensor_angle_deg(self) -> float:
        """What the angle sensor reads: true angle + zero offset (+ noise), quantised to its resolution."""
        p = self.params
        a = self._th * _DEG + p.sensor_zero_offset_deg
        if p.sensor_noise_std_deg > 0.0:
            a += p.sensor_noise_std_deg * float(self._rng.standard_normal())
        res = p.sensor_resolution_deg
        if res > 0.0:
            a = math.floor(a / res + 0.5) * res
        return a

    @property
    def load_position_m(self) -> float:
        """Horizontal position of the bob: x + L·sinθ."""
        return self.cart_position_m + self._l * math.sin(self._th)

    def observe(self) -> dict[str, float]:
        return {
            "cart_position_m": self.cart_position_m, "cart_velocity_m_per_s": self.cart_velocity_m_per_s,
            "pendulum_angle_deg": self.pendulum_angle_deg, "load_position_m": self.load_position_m,
        }
