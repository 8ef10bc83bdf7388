"""NXTway-GS balance control (Yamamoto 2008; models.md §2): the LQR servo design and the on-brick estimator.

Pure: no I/O, no clock. :func:`design_nxtway_lqr` turns the plant parameters into gains;
:class:`NxtwayController` turns one gyro reading and the two motor counts into two PWM values — the same
object runs inside the emulator as a brick program (4 ms, as nxtOSEK does) and on the PC over a link.

Design (Yamamoto §4): the state x = [θ, ψ, θ̇, ψ̇] (mean wheel angle, body pitch, rad and rad/s) is augmented
with z = ∫(θ − θref) dt, the LQR servo of weights Q = diag(1, 6·10⁵, 1, 1, 4·10²), R = 10³·I₂ on the inputs
[vl, vr] (volts). Both wheels get the same voltage for pitch (the rows of the 2×5 gain are equal by symmetry),
so the gains are the 4 + 1 numbers of the original: u = vl = vr = −k_f·(x − x_ref) − k_i·z. The original then
multiplies the θ̇ gain by 0.85 "to calm the robot"; both sets are reported. Yaw is held separately by a
proportional term on the wheel-angle difference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import control
import numpy as np

__all__ = [
    "Gains", "design_nxtway_lqr", "NxtwayController", "vmax_v", "Q_NXTWAY", "R_NXTWAY", "THETA_DOT_SCALE",
    "closed_loop_poles",
]

#: LQR weights of the original design on [θ, ψ, θ̇, ψ̇, ∫θ error] and [vl, vr] (models.md §2).
Q_NXTWAY = np.diag([1.0, 6e5, 1.0, 1.0, 4e2])
R_NXTWAY = 1e3 * np.eye(2)
#: The original's factor on the θ̇ gain.
THETA_DOT_SCALE = 0.85

_RAD_PER_DEG = math.pi / 180.0


def vmax_v(vbat_mv: float) -> float:
    """Motor voltage at 100 % PWM as the NXTway-GS controller assumes it: 0.001089·V_B − 0.625 (models.md §1)."""
    return max(0.0, 0.001089 * float(vbat_mv) - 0.625)


@dataclass(frozen=True)
class Gains:
    """LQR servo gains in volts per rad, rad/s and rad·s (u = −k_f·(x − x_ref) − k_i·∫(θ − θref)dt).

    ``k_f`` is the pure LQR result; ``k_f_scaled`` has the θ̇ gain (index 2) × 0.85 as in the original.
    ``a``/``b`` are the augmented 5-state model (b: the common-voltage input, 5×1), ``q``/``r`` the weights.
    """

    k_f: tuple[float, float, float, float]
    k_i: float
    k_f_scaled: tuple[float, float, float, float]
    a: np.ndarray = field(repr=False)
    b: np.ndarray = field(repr=False)
    q: np.ndarray = field(repr=False)
    r: np.ndarray = field(repr=False)
    vbat_mv: float = 8000.0

    def as_dict(self) -> dict[str, object]:
        return {"k_f": [float(k) for k in self.k_f], "k_i": float(self.k_i),
                "k_f_scaled": [float(k) for k in self.k_f_scaled]}

    def k_used(self, scaled: bool) -> tuple[float, float, float, float]:
        return self.k_f_scaled if scaled else self.k_f


def design_nxtway_lqr(params=None, vbat_mv: float = 8000.0, q: np.ndarray | None = None,
                      r: np.ndarray | None = None) -> Gains:
    """LQR servo with integral action for the NXTway-GS linearised about upright.

    ``params`` is an :class:`emulator.plants.nxtway.NxtwayParams` (default: the nominal robot); the input is in
    volts, so ``vbat_mv`` only enters the PWM conversion later (kept for one signature with
    ``linearise(params, vbat_mv)``). With the nominal parameters k_f = [−0.8351, −34.19, −1.2935, −2.8141],
    k_i = −0.4472 (the original's published k_f(3) = −1.0995 is −1.2935 × 0.85).
    """
    from emulator.plants.nxtway import NxtwayParams, linearise

    p = params if params is not None else NxtwayParams()
    a4, b4, _c, _d = linearise(p, vbat_mv)
    q = Q_NXTWAY if q is None else np.asarray(q, dtype=float)
    r = R_NXTWAY if r is None else np.asarray(r, dtype=float)
    aa = np.zeros((5, 5))
    aa[:4, :4] = a4
    aa[4, 0] = 1.0  # ż = θ − θref
    ba = np.zeros((5, 2))
    ba[:4, :] = b4
    k, _s, _e = control.lqr(aa, ba, q, r)
    k = np.asarray(k)
    if not np.allclose(k[0], k[1], rtol=1e-6, atol=1e-9):
        raise ValueError(f"LQR rows differ ({k[0]} vs {k[1]}): the pitch design needs symmetric wheels")
    kf = tuple(float(v) for v in k[0, :4])
    ks = (kf[0], kf[1], kf[2] * THETA_DOT_SCALE, kf[3])
    b_common = ba.sum(axis=1, keepdims=True)  # vl = vr = u
    return Gains(kf, float(k[0, 4]), ks, aa, b_common, q, r, float(vbat_mv))  # type: ignore[arg-type]


def closed_loop_poles(gains: Gains, scaled: bool = False) -> np.ndarray:
    """Poles of the continuous augmented loop with the common-voltage input (rad/s)."""
    k = np.array([*gains.k_used(scaled), gains.k_i]).reshape(1, 5)
    return np.linalg.eigvals(gains.a - gains.b @ k)


@dataclass
class NxtwayController:
    """The on-brick balance controller of the original (nxtOSEK ``balance_control``), one call per period.

    Estimation (models.md §2): ψ̇ = (gyro − offset)·π/180; ψ = ∫ψ̇; θ = mean(motor angles) + ψ (the encoders
    measure the wheel relative to the body); θ̇ = low-pass (coefficient 0.8) of the difference of θ; the gyro
    offset is calibrated at rest and then tracked slowly (offset ← 0.999·offset + 0.001·gyro).
    Control: u = −k_f·(x − x_ref) − k_i·∫(θ − θref)dt [V], PWM = u / Vmax(V_B) · 100 rounded and saturated to
    ±100; yaw: ∓``yaw_gain_v_per_rad``·(θl − θr)/2 on the left/right wheel keeps the wheels together.

    Args:
        gains: from :func:`design_nxtway_lqr`.
        period_s: control period (0.004 on the brick).
        scaled: use the original's 0.85-scaled θ̇ gain (default) or the pure LQR gain.
        theta_dot_lpf: low-pass coefficient of θ̇ (0.8).
        offset_tracking: weight of a new gyro sample in the offset (0.001).
        yaw_gain_v_per_rad: volts per rad of half the wheel-angle difference.
        battery_lpf: low-pass coefficient of the battery voltage (0.8, as the original's a_b).
        offset_counts: initial gyro offset (600: a typical HiTechnic unit) until :meth:`calibrate`.
    """

    gains: Gains
    period_s: float = 0.004
    scaled: bool = True
    theta_dot_lpf: float = 0.8
    offset_tracking: float = 0.001
    yaw_gain_v_per_rad: float = 0.5
    battery_lpf: float = 0.8
    offset_counts: float = 600.0
    vbat_mv: float = 8000.0
    theta_ref_rad: float = 0.0
    # estimator state
    psi_rad: float = 0.0
    psi_dot_rad_per_s: float = 0.0
    theta_rad: float = 0.0
    theta_dot_rad_per_s: float = 0.0
    integral_rad_s: float = 0.0
    u_v: float = 0.0
    steps: int = 0
    _theta_prev: float | None = field(default=None, repr=False)

    # -- calibration ------------------------------------------------------------------------------------------
    def calibrate(self, gyro_samples: list[int] | np.ndarray) -> float:
        """Set the gyro offset to the mean of raw readings taken at rest; returns it (counts)."""
        samples = np.asarray(gyro_samples, dtype=float)
        if samples.size == 0:
            raise ValueError("calibrate: no gyro samples")
        self.offset_counts = float(samples.mean())
        return self.offset_counts

    def reset(self) -> None:
        """Forget the estimator state (keep the gains and the gyro offset)."""
        self.psi_rad = self.psi_dot_rad_per_s = self.theta_rad = self.theta_dot_rad_per_s = 0.0
        self.integral_rad_s = self.u_v = 0.0
        self.steps = 0
        self._theta_prev = None

    def set_battery_mv(self, vbat_mv: float, filtered: bool = True) -> None:
        if filtered and self.steps > 0:
            self.vbat_mv = self.battery_lpf * self.vbat_mv + (1.0 - self.battery_lpf) * float(vbat_mv)
        else:
            self.vbat_mv = float(vbat_mv)

    # -- one period -------------------------------------------------------------------------------------------
    def step(self, gyro_raw: float, left_counts: float, right_counts: float,
             vbat_mv: float | None = None, dt_s: float | None = None) -> tuple[int, int]:
        """One control period: raw gyro ADC value and the two motor encoder counts (deg) → (pwm_l, pwm_r) %.

        ``dt_s``: the time since the previous sample when it is not the nominal ``period_s`` (a PC loop that
        overran); the integrals use it.
        """
        dt = self.period_s if dt_s is None or dt_s <= 0 else float(dt_s)
        if vbat_mv is not None:
            self.set_battery_mv(vbat_mv)
        rate = (float(gyro_raw) - self.offset_counts) * _RAD_PER_DEG
        a = self.offset_tracking
        self.offset_counts = (1.0 - a) * self.offset_counts + a * float(gyro_raw)
        self.psi_dot_rad_per_s = rate
        self.psi_rad += rate * dt
        motor_mean = 0.5 * (float(left_counts) + float(right_counts)) * _RAD_PER_DEG
        theta = motor_mean + self.psi_rad
        if self._theta_prev is None:
            self._theta_prev = theta
        lp = self.theta_dot_lpf
        self.theta_dot_rad_per_s = lp * self.theta_dot_rad_per_s + (1.0 - lp) * (theta - self._theta_prev) / dt
        self._theta_prev = theta
        self.theta_rad = theta
        err = theta - self.theta_ref_rad
        k1, k2, k3, k4 = self.gains.k_used(self.scaled)
        u = -(k1 * err + k2 * self.psi_rad + k3 * self.theta_dot_rad_per_s + k4 * self.psi_dot_rad_per_s
              + self.gains.k_i * self.integral_rad_s)
        self.integral_rad_s += err * dt
        self.u_v = u
        du = self.yaw_gain_v_per_rad * 0.5 * (float(left_counts) - float(right_counts)) * _RAD_PER_DEG
        self.steps += 1
        return self.pwm(u - du), self.pwm(u + du)

    def pwm(self, volts: float) -> int:
        """u [V] → PWM % at the current battery voltage, rounded, saturated to ±100."""
        vmax = vmax_v(self.vbat_mv)
        if vmax <= 0.0:
            return 0
        pwm = round(volts / vmax * 100.0)
        return 100 if pwm > 100 else (-100 if pwm < -100 else int(pwm))

    @classmethod
    def for_period(cls, gains: Gains, period_s: float, **kwargs: object) -> NxtwayController:
        """A controller for a period other than 4 ms with the filters' time constants kept: the θ̇ low-pass
        0.8 and the offset tracking 0.001 are per 4 ms step in the original, so they are rescaled to
        0.8^(T/4 ms) and 1 − 0.999^(T/4 ms)."""
        n = period_s / 0.004
        kw: dict = {"theta_dot_lpf": 0.8**n, "offset_tracking": 1.0 - 0.999**n}
        kw.update(kwargs)
        return cls(gains, period_s=period_s, **kw)

    @property
    def pitch_deg(self) -> float:
        return self.psi_rad / _RAD_PER_DEG

    @property
    def theta_deg(self) -> float:
        return self.theta_rad / _RAD_PER_DEG
