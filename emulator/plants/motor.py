"""NXT interactive servo motor (9842): DC motor + gearbox + encoder, averaged H-bridge PWM drive.

Model (constants referred to the output shaft, inductance neglected as in Yamamoto 2008, models.md §1)::

    i   = (v − Kb·ω) / Rm                      (brake mode; coast: see below)
    J·ω̇ = Kt·i − fm·ω − T_coulomb − T_load

with ``v = pwm/100 · Vmax`` and ``Vmax = 0.001089·V_B[mV] − 0.625``. The speed equation is linear between
friction events, so each step is integrated *exactly* (exponential of the linear part); the Coulomb
term is held piecewise constant and a zero crossing of ω inside the step is located analytically, where the
shaft sticks if the driving torque is below the static (breakaway) friction. That is stable for any dt
and cannot chatter.

Brake vs coast (averaged over a PWM period):

* ``brake=True``: the bridge shorts the winding in the off-phase, so the winding always sees the average
  voltage d·V and ``i = (d·Vmax − Kb·ω)/Rm``; at pwm 0 this is the electrical brake −Kt·Kb/Rm·ω.
* ``brake=False`` (coast/float): the off-phase leaves the winding to the flyback diodes, which let the current
  keep flowing in the drive direction but never reverse it: while the winding conducts it sees the same average
  voltage as in brake mode, ``i = (d·Vmax − Kb·ω)/Rm``, but once the back-EMF exceeds d·Vmax the current stops
  and the shaft free-wheels against friction (no electrical braking). So float mode drives like brake mode and
  differs when slowing down: a coasting rotor decelerates by friction only. This matches what NXT users
  measure (float runs at about brake-mode speed, slightly slower, never faster — e.g. the ROBOTC forum's
  "float mode" motor tests); the zero-inductance "current only in the on-fraction" model would make float run
  far faster than brake at low PWM, which no brick does. At pwm 0 no current flows.

Backlash sits between the encoder and the load: on the NXT the encoder disc is on the motor side before the
last gear stages, so ``encoder_counts`` is exact (quantised) motor rotation while ``load_angle_deg`` lags
inside a ±backlash dead band. The load behind the play is massless (its inertia ``load_inertia_kg_m2`` is
lumped onto the motor): inside the gap the external load torque is not felt by the motor, at either stop
it is.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

_DEG = 180.0 / math.pi
_RAD = math.pi / 180.0

#: PWM → available voltage of the H-bridge, from the NXTway-GS controller (models.md §1).
VMAX_SLOPE_V_PER_MV = 0.001089
VMAX_OFFSET_V = 0.625


def vmax_v(vbat_mv: float) -> float:
    """Voltage at 100 % PWM for a battery terminal voltage ``vbat_mv`` (never negative)."""
    v = VMAX_SLOPE_V_PER_MV * vbat_mv - VMAX_OFFSET_V
    return v if v > 0.0 else 0.0


@runtime_checkable
class MotorPort(Protocol):
    """What an output port of the brick sees of a motor (implemented by MotorPlant and the NXTway wheels)."""

    def drive(self, pwm_percent: int, brake: bool) -> None: ...

    @property
    def encoder_counts(self) -> int: ...

    @property
    def current_a(self) -> float: ...

    @property
    def supply_current_a(self) -> float: ...

    @property
    def angle_deg(self) -> float: ...

    @property
    def speed_deg_per_s(self) -> float: ...

    @property
    def applied_pwm_percent(self) -> int: ...


@dataclass
class MotorParams:
    """Parameters of one NXT motor plus what hangs on it, all referred to the output shaft.

    Electrical constants: Yamamoto, "NXTway-GS Model-Based Design" (2008), Table of motor parameters
    (models.md §1). With them the no-load speed at 9 V is ≈ 17.5 rad/s ≈ 1000 °/s and the stall torque
    ≈ 43 N·cm (measured: ~170 rpm, ~50 N·cm — P. Hurbain, "NXT motor internals", philohome.com).

    Attributes:
        rm_ohm: armature resistance Rm (6.69 Ω).
        kb_v_s_per_rad: back-EMF constant Kb (0.468 V·s/rad).
        kt_nm_per_a: torque constant Kt (0.317 N·m/A; ≠ Kb because gearbox losses are lumped in).
        fm_nm_s_per_rad: viscous friction fm (0.0022 N·m·s/rad).
        inertia_kg_m2: effective inertia of rotor, gear train and hub at the output shaft. Default 1.7e-3
            kg·m², chosen so the unloaded mechanical time constant τ = J/(Kt·Kb/Rm + fm) ≈ 0.070 s: measured
            unloaded NXT step responses settle with τ ≈ 50–100 ms (Hurbain's speed-vs-time curves; Watanabe's
            NXT motor identification). Yamamoto's Jm = 1e-5 kg·m² would give τ ≈ 0.4 ms, which no real
            motor shows.
        coulomb_friction_nm: dynamic (Coulomb) friction torque while turning. Default 0.020 N·m: a turning
            motor stops below ≈ 4.6 % PWM at 9 V.
        static_friction_nm: breakaway torque. Default 0.045 N·m: a resting motor starts at ≈ 10–11 % PWM at
            9 V (the seed's "minimum PWM to start", section 2.1).
        backlash_deg: half-width of the gear play between encoder and load (±2°, seed section 2.1).
        drive_delay_s: dead time from a ``drive`` call to the bridge switching (default 1 ms: one firmware
            output-module pass).
        load_inertia_kg_m2: inertia of the load on the output shaft (lumped onto the motor; default 0).
        current_noise_std_a: std of white noise on the reported current (default 0: noiseless; needs rng).
    """

    rm_ohm: float = 6.69
    kb_v_s_per_rad: float = 0.468
    kt_nm_per_a: float = 0.317
    fm_nm_s_per_rad: float = 0.0022
    inertia_kg_m2: float = 1.7e-3
    coulomb_friction_nm: float = 0.020
    static_friction_nm: float = 0.045
    backlash_deg: float = 2.0
    drive_delay_s: float = 0.001
    load_inertia_kg_m2: float = 0.0
    current_noise_std_a: float = 0.0

    @property
    def damping_nm_s_per_rad(self) -> float:
        """Total linear damping with the winding shorted/driven: Kt·Kb/Rm + fm."""
        return self.kt_nm_per_a * self.kb_v_s_per_rad / self.rm_ohm + self.fm_nm_s_per_rad

    @property
    def tau_s(self) -> float:
        """Mechanical time constant of the linear motor (brake mode) with its load."""
        return (self.inertia_kg_m2 + self.load_inertia_kg_m2) / self.damping_nm_s_per_rad

    def no_load_speed_rad_per_s(self, voltage_v: float) -> float:
        """Steady speed of the linear model (no Coulomb friction) at ``voltage_v``."""
        return self.kt_nm_per_a * voltage_v / self.rm_ohm / self.damping_nm_s_per_rad

    def stall_torque_nm(self, voltage_v: float) -> float:
        """Torque at zero speed: Kt·V/Rm."""
        return self.kt_nm_per_a * voltage_v / self.rm_ohm

    def ideal(self) -> MotorParams:
        """A copy with friction, backlash, delay and noise removed: the linear motor."""
        return MotorParams(
            rm_ohm=self.rm_ohm, kb_v_s_per_rad=self.kb_v_s_per_rad, kt_nm_per_a=self.kt_nm_per_a,
            fm_nm_s_per_rad=self.fm_nm_s_per_rad, inertia_kg_m2=self.inertia_kg_m2,
            coulomb_friction_nm=0.0, static_friction_nm=0.0, backlash_deg=0.0, drive_delay_s=0.0,
            load_inertia_kg_m2=self.load_inertia_kg_m2, current_noise_std_a=0.0,
        )


def analytic_step_response(params: MotorParams, voltage_v: float, t_s: float) -> float:
    """Speed in rad/s of the ideal linear motor ``t_s`` after a voltage step from rest: ω∞(1 − e^{−t/τ})."""
    return params.no_load_speed_rad_per_s(voltage_v) * (1.0 - math.exp(-t_s / params.tau_s))


def linearised_tf(params: MotorParams, vbat_mv: float) -> tuple[float, float]:
    """First-order model PWM % → speed °/s, K/(τs + 1), of the linear motor at battery ``vbat_mv``.

    Returns ``(gain_deg_per_s_per_pwm, tau_s)`` — what system identification of a real motor should find
    (friction makes a real fit's gain a little lower around small PWM).
    """
    volts_per_pwm = vmax_v(vbat_mv) / 100.0
    return params.no_load_speed_rad_per_s(volts_per_pwm) * _DEG, params.tau_s


class TorqueSchedule:
    """External load torques switched on and off at chosen times (seed 2.3: friction applied 3–5 s).

    ``segments`` are ``(t_start_s, t_end_s, torque_nm)`` (of the schedule's ``kind``) or
    ``(t_start_s, t_end_s, torque_nm, kind)`` with kind ``"constant"`` (a torque in the positive direction
    of rotation, e.g. a weight on a winch) or ``"friction"`` (a magnitude that opposes motion, like a finger
    on the hub). Active segments add up. Once attached (``World.add_torque_schedule``) the schedule owns the
    motor's external torque: ``apply`` sets both kinds every step, to 0 outside all segments.
    """

    __slots__ = ("segments",)

    def __init__(self, segments: Iterable[Sequence], kind: str = "constant") -> None:
        segs: list[tuple[float, float, float, str]] = []
        for seg in segments:
            if len(seg) == 3:
                t0, t1, nm = seg
                k = kind
            elif len(seg) == 4:
                t0, t1, nm, k = seg
            else:
                raise ValueError(f"torque segment {seg!r}: expected (t_start_s, t_end_s, torque_nm[, kind])")
            if k not in ("constant", "friction"):
                raise ValueError(f"torque segment {seg!r}: kind must be 'constant' or 'friction', not {k!r}")
            if t1 < t0:
                raise ValueError(f"torque segment {seg!r}: ends before it starts")
            if k == "friction" and nm < 0:
                raise ValueError(f"torque segment {seg!r}: a friction magnitude cannot be negative")
            segs.append((float(t0), float(t1), float(nm), k))
        self.segments = tuple(segs)

    def torque_at(self, t_s: float) -> tuple[float, float]:
        """``(constant_nm, friction_nm)`` active at ``t_s`` (start inclusive, end exclusive)."""
        const = 0.0
        fric = 0.0
        for t0, t1, nm, k in self.segments:
            if t0 <= t_s < t1:
                if k == "constant":
                    const += nm
                else:
                    fric += nm
        return const, fric

    def apply(self, motor: MotorPlant, t_s: float) -> None:
        """Set ``motor``'s external torques to what is active at ``t_s``."""
        const, fric = self.torque_at(t_s)
        motor.set_external_torque(const, "constant")
        motor.set_external_torque(fric, "friction")


_COAST_QUEUES: dict[tuple[float, float], list[list]] = {}


def _coast_queue(delay_s: float, dt_s: float) -> list[list]:
    """The drive-delay queue a motor settles into when the firmware sends ``drive(0, False)`` before every step
    of ``dt_s``: found by running exactly the float operations of ``drive`` and ``step`` until it repeats."""
    key = (delay_s, dt_s)
    queue = _COAST_QUEUES.get(key)
    if queue is None:
        queue = []
        for _ in range(100_000):
            before = [list(c) for c in queue]
            queue.append([delay_s, 0, False])
            while queue and queue[0][0] <= 1e-12:
                queue.pop(0)
            for cmd in queue:
                cmd[0] -= dt_s
            if queue == before:
                break
        _COAST_QUEUES[key] = queue
    return queue


class BridgeDrive:
    """The H-bridge side of a ``MotorPort``: the commanded PWM/brake, applied after the drive delay, and the
    winding and supply currents the plant computes. Shared by every plant that owns motors."""

    __slots__ = ("_pwm", "_brake", "_pending", "_delay", "_current", "_supply")

    def _init_drive(self, delay_s: float) -> None:
        self._delay = delay_s
        self._pwm = 0
        self._brake = False
        self._pending: list[list] = []  # [remaining_s, pwm, brake]
        self._current = 0.0
        self._supply = 0.0

    def drive(self, pwm_percent: int, brake: bool) -> None:
        """Set the bridge to ``pwm_percent`` (clamped to ±100), brake or coast mode, after the drive delay."""
        pwm = int(pwm_percent)
        pwm = 100 if pwm > 100 else (-100 if pwm < -100 else pwm)
        if self._delay <= 0.0:
            self._pwm = pwm
            self._brake = bool(brake)
        else:
            self._pending.append([self._delay, pwm, bool(brake)])

    def holds(self, pwm_percent: int, brake: bool, dt_s: float) -> bool:
        """True when ``drive(pwm_percent, brake)`` followed by a step's queue advance would leave the bridge as it
        is (its fixed point under that command: the applied PWM and brake, and the drive-delay queue), worked out
        on a copy with the same float operations."""
        pwm = int(pwm_percent)
        pwm = 100 if pwm > 100 else (-100 if pwm < -100 else pwm)
        brake = bool(brake)
        if self._delay <= 0.0:
            return self._pwm == pwm and self._brake == brake and not self._pending
        queue = [list(c) for c in self._pending]
        queue.append([self._delay, pwm, brake])
        applied = (self._pwm, self._brake)
        while queue and queue[0][0] <= 1e-12:
            _, p, b = queue.pop(0)
            applied = (p, b)
        for cmd in queue:
            cmd[0] -= dt_s
        return applied == (self._pwm, self._brake) and queue == self._pending

    def _advance_pending(self, dt_s: float) -> None:
        pending = self._pending
        while pending and pending[0][0] <= 1e-12:
            _, self._pwm, self._brake = pending.pop(0)
        for cmd in pending:
            cmd[0] -= dt_s

    @property
    def current_a(self) -> float:
        """Average winding current over a PWM period (signed; < 0 when braking a forward-turning shaft)."""
        return self._current

    @property
    def supply_current_a(self) -> float:
        """Average current drawn from the battery."""
        return self._supply

    @property
    def applied_pwm_percent(self) -> int:
        """PWM the bridge is applying now (after the drive delay)."""
        return self._pwm

    @property
    def applied_brake(self) -> bool:
        return self._brake


class MotorPlant(BridgeDrive):
    """One simulated NXT motor on an output port (implements ``MotorPort``).

    State is plain floats; ``step`` costs a few microseconds. Angles are in degrees at the interface and
    radians inside.
    """

    __slots__ = (
        "params", "_rng", "_theta", "_omega", "_load",
        "_ext_const", "_ext_fric", "_plant_torque", "_j", "_kv", "_be", "_fm",
        "_kb", "_rm", "_tc", "_ts", "_bl", "_noise",
    )

    def __init__(self, params: MotorParams | None = None, rng=None) -> None:
        p = params if params is not None else MotorParams()
        self.params = p
        self._rng = rng
        if p.current_noise_std_a > 0.0 and rng is None:
            raise ValueError("MotorParams.current_noise_std_a > 0 needs a numpy.random.Generator (rng)")
        self._j = p.inertia_kg_m2 + p.load_inertia_kg_m2
        if self._j <= 0.0:
            raise ValueError(f"motor inertia must be positive, got {self._j} kg·m²")
        self._kv = p.kt_nm_per_a / p.rm_ohm
        self._be = p.kt_nm_per_a * p.kb_v_s_per_rad / p.rm_ohm
        self._fm = p.fm_nm_s_per_rad
        self._kb = p.kb_v_s_per_rad
        self._rm = p.rm_ohm
        self._tc = p.coulomb_friction_nm
        self._ts = max(p.static_friction_nm, p.coulomb_friction_nm)
        self._bl = p.backlash_deg * _RAD
        self._noise = p.current_noise_std_a
        self._init_drive(p.drive_delay_s)
        self._theta = 0.0  # motor (encoder) angle, rad
        self._omega = 0.0  # rad/s
        self._load = 0.0  # load angle behind the backlash, rad
        self._ext_const = 0.0
        self._ext_fric = 0.0
        self._plant_torque = 0.0  # torque a host plant (cart) applies directly at the motor shaft

    # --- commands -------------------------------------------------------------------------------------
    def set_external_torque(self, nm: float, kind: str = "constant") -> None:
        """Load torque on the output: ``"constant"`` (signed N·m) or ``"friction"`` (magnitude vs motion)."""
        if kind == "constant":
            self._ext_const = float(nm)
        elif kind == "friction":
            if nm < 0:
                raise ValueError(f"friction torque magnitude must be ≥ 0, got {nm} N·m")
            self._ext_fric = float(nm)
        else:
            raise ValueError(f"external torque kind must be 'constant' or 'friction', not {kind!r}")

    def reset(self, angle_deg: float = 0.0) -> None:
        """Put the shaft at rest at ``angle_deg`` with the load centred in the play; bridge off."""
        self._theta = self._load = angle_deg * _RAD
        self._omega = 0.0
        self._pwm = 0
        self._brake = False
        self._pending.clear()
        self._current = self._supply = 0.0

    # --- state ----------------------------------------------------------------------------------------
    @property
    def angle_deg(self) -> float:
        """True motor-side angle (degrees, unquantised)."""
        return self._theta * _DEG

    @property
    def speed_deg_per_s(self) -> float:
        return self._omega * _DEG

    @property
    def speed_rad_per_s(self) -> float:
        return self._omega

    @property
    def encoder_counts(self) -> int:
        """Encoder reading: 1 count per degree, floor of the motor angle."""
        return math.floor(self._theta * _DEG)

    @property
    def load_angle_deg(self) -> float:
        """Angle of the load behind the gear play (lags the motor by up to ``backlash_deg``)."""
        return self._load * _DEG

    # --- integration ----------------------------------------------------------------------------------
    def step(self, dt_s: float, vbat_mv: float) -> None:
        """Advance ``dt_s`` seconds with the battery at ``vbat_mv`` (terminal voltage)."""
        if self._pending:
            self._advance_pending(dt_s)
        pwm = self._pwm
        duty = (pwm if pwm >= 0 else -pwm) * 0.01
        vm = VMAX_SLOPE_V_PER_MV * vbat_mv - VMAX_OFFSET_V
        if vm < 0.0:
            vm = 0.0
        v_on = vm if pwm >= 0 else -vm  # bridge voltage in the on-phase
        v_avg = duty * v_on
        b = self._be + self._fm
        tau0 = self._kv * v_avg + self._plant_torque
        conducting = True
        if not self._brake:
            # float: the diodes carry current in the drive direction only (module docstring)
            drive = v_avg - self._kb * self._omega
            if duty == 0.0 or (drive <= 0.0 if pwm > 0 else drive >= 0.0):
                conducting = False
                b = self._fm
                tau0 = self._plant_torque

        # Which load torques reach the motor through the play (massless load, see module docstring).
        theta = self._theta
        omega = self._omega
        bl = self._bl
        tl = self._ext_const
        fl = self._ext_fric
        pressed = 0.0
        if bl <= 0.0:
            engaged = True
        elif (tl if tl >= 0.0 else -tl) > fl:
            engaged = True  # the load torque holds the load against one stop
            pressed = 1.0 if tl > 0.0 else -1.0
        else:
            gap = theta - self._load  # > 0: motor ahead of the load
            drive_dir = omega if omega != 0.0 else tau0 + tl
            edge = bl * 0.999999
            engaged = (gap >= edge and drive_dir > 0.0) or (gap <= -edge and drive_dir < 0.0)
        if engaged:
            tau0 += tl
            f_dyn = self._tc + fl
            f_stat = self._ts + fl
        else:
            f_dyn = self._tc
            f_stat = self._ts

        j = self._j
        rem = dt_s
        for _ in range(4):
            if omega == 0.0:
                if (tau0 if tau0 >= 0.0 else -tau0) <= f_stat:
                    break  # stuck for the rest of the step
                sgn = 1.0 if tau0 > 0.0 else -1.0
            else:
                sgn = 1.0 if omega > 0.0 else -1.0
            u = tau0 - sgn * f_dyn
            if b > 0.0:
                k = b / j
                w_inf = u / b
                e = math.exp(-k * rem)
                w_end = w_inf + (omega - w_inf) * e
                if w_end * sgn >= 0.0:
                    theta += w_inf * rem + (omega - w_inf) * (1.0 - e) / k
                    omega = w_end
                    break
                # ω reaches zero inside the step: integrate to the crossing, then re-decide stick/slip
                t0 = math.log((omega - w_inf) / (-w_inf)) / k
                theta += w_inf * t0 + (omega - w_inf) * (1.0 - math.exp(-k * t0)) / k
            else:  # no damping at all: constant acceleration
                a = u / j
                w_end = omega + a * rem
                if w_end * sgn >= 0.0:
                    theta += (omega + w_end) * 0.5 * rem
                    omega = w_end
                    break
                t0 = -omega / a
                theta += omega * 0.5 * t0
            omega = 0.0
            rem -= t0
            if rem <= 0.0:
                break
        self._theta = theta
        self._omega = omega

        if bl > 0.0:
            if pressed:
                self._load = theta + pressed * bl
            else:
                lo = theta - bl
                hi = theta + bl
                ld = self._load
                self._load = lo if ld < lo else (hi if ld > hi else ld)
        else:
            self._load = theta

        emf = self._kb * omega
        if pwm == 0:
            self._current = -emf / self._rm if self._brake else 0.0
            self._supply = 0.0
        else:
            # The battery supplies the winding only in the on-phase. Brake mode: the winding current is
            # continuous (PWM period ≪ L/R), so the battery sees duty × it; coast: all of it flows in the
            # on-phase.
            if self._brake:
                i = (v_avg - emf) / self._rm
                self._current = i
                self._supply = duty * (i if pwm > 0 else -i)
            else:
                i = (v_avg - emf) / self._rm
                if not conducting or (i < 0.0 if pwm > 0 else i > 0.0):
                    i = 0.0
                self._current = i
                self._supply = duty * (i if pwm > 0 else -i)
        if self._noise > 0.0:
            self._current += self._noise * float(self._rng.standard_normal())

    @property
    def draws_per_step(self) -> int:
        """Random numbers a step draws (the current noise): the brick's steady passes need to know (World)."""
        return 1 if self._noise > 0.0 else 0

    def idle(self, driven: bool = True, dt_s: float = 0.001) -> bool:
        """True when a step of ``dt_s`` changes nothing: bridge off and coasting, shaft at rest and held there by
        friction, the load at rest in its play, no noise to draw, and the drive-delay queue in the steady state of
        a firmware that calls ``drive(0, False)`` every pass (``driven``) or empty (no firmware pass)."""
        if self._pwm or self._brake or self._omega != 0.0 or self._plant_torque != 0.0 or self._noise > 0.0:
            return False
        if self._pending != (_coast_queue(self._delay, dt_s) if driven and self._delay > 0.0 else []):
            return False
        tl, fl = self._ext_const, self._ext_fric
        if (tl if tl >= 0.0 else -tl) > self._ts + fl:
            return False  # the load torque would break the shaft loose
        bl, theta, load = self._bl, self._theta, self._load
        if bl <= 0.0:
            if load != theta:
                return False
        elif (tl if tl >= 0.0 else -tl) > fl:
            if load != theta + (1.0 if tl > 0.0 else -1.0) * bl:
                return False
        elif not theta - bl <= load <= theta + bl:
            return False
        # a coasting bridge at rest reads exactly +0.0 A (the step writes 0.0, not -0.0)
        return self._current == 0.0 and self._supply == 0.0 and math.copysign(1.0, self._current) > 0.0 \
            and math.copysign(1.0, self._supply) > 0.0
