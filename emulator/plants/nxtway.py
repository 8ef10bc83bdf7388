"""NXTway-GS two-wheeled inverted pendulum: the full nonlinear Lagrangian model of Yamamoto (2008).

Coordinates (models.md §2): θ mean wheel angle, ψ body pitch (0 = upright, positive = leaning forward),
φ yaw. Wheel angles θl = θ − (W/2R)·φ, θr = θ + (W/2R)·φ; a motor's encoder measures θl/r − ψ. With
E(ψ)·[θ̈, ψ̈]ᵀ = F and the yaw equation separate::

    [(2m+M)R² + 2Jw + 2n²Jm] θ̈ + (MLR cosψ − 2n²Jm) ψ̈ = Fθ + MLR ψ̇² sinψ
    (MLR cosψ − 2n²Jm) θ̈ + (ML² + Jψ + 2n²Jm) ψ̈ = Fψ + MgL sinψ + ML² φ̇² sinψ cosψ
    [½mW² + Jφ + W²/(2R²)(Jw + n²Jm) + ML² sin²ψ] φ̈ = Fφ − 2ML² ψ̇ φ̇ sinψ cosψ

with per-wheel motor torque τ = α·v − β·(θ̇wheel − ψ̇), α = nKt/Rm, β = nKtKb/Rm + fm (inductance
neglected), Fθ = τl + τr − fW(θ̇l + θ̇r), Fψ = −(τl + τr), Fφ = W/(2R)·(τr − τl − fW(θ̇r − θ̇l)), which is
Yamamoto's sum form. Motor voltage v = pwm/100·Vmax(V_B) (brake mode; coast scales the electrical damping
by the duty, as in ``emulator.plants.motor``). Integrated by RK4 with the input held over the step.

The wheel motors here are the ideal Yamamoto motors (no Coulomb friction or backlash); they do honour the
drive delay. Once |ψ| > ``fallen_pitch_deg`` the robot lies on the floor: state frozen at ψ = ±90°.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from emulator.plants.motor import VMAX_OFFSET_V, VMAX_SLOPE_V_PER_MV, BridgeDrive, MotorPort, vmax_v

_DEG = 180.0 / math.pi
_RAD = math.pi / 180.0


@dataclass
class NxtwayParams:
    """NXTway-GS parameters (seed Appendix table = Yamamoto 2008, Table 3-1). ``None`` fields are derived.

    Attributes:
        g_m_per_s2: gravity 9.81. m_kg: wheel mass 0.03. r_m: wheel radius 0.04. jw_kg_m2: wheel inertia
        (default m·R²/2). big_m_kg: body mass 0.6. w_m: body width 0.14. d_m: body depth 0.04.
        h_m: body height 0.144. l_m: distance wheel axle → body centre of mass (default H/2).
        jpsi_kg_m2: body pitch inertia (default M·L²/3). jphi_kg_m2: body yaw inertia (default
        M·(W²+D²)/12). jm_kg_m2: motor inertia 1e-5. rm_ohm 6.69, kb_v_s_per_rad 0.468, kt_nm_per_a 0.317,
        n gear ratio 1, fm_nm_s_per_rad 0.0022 (body–motor friction), fw_nm_s_per_rad 0 (wheel–floor).
        drive_delay_s: dead time of the bridges (1 ms, as for MotorPlant). fallen_pitch_deg: 45°.
        motor_ports: output ports of the (left, right) motors: (1, 2) = B, C as in the original.
    """

    g_m_per_s2: float = 9.81
    m_kg: float = 0.03
    r_m: float = 0.04
    jw_kg_m2: float | None = None
    big_m_kg: float = 0.6
    w_m: float = 0.14
    d_m: float = 0.04
    h_m: float = 0.144
    l_m: float | None = None
    jpsi_kg_m2: float | None = None
    jphi_kg_m2: float | None = None
    jm_kg_m2: float = 1e-5
    rm_ohm: float = 6.69
    kb_v_s_per_rad: float = 0.468
    kt_nm_per_a: float = 0.317
    n: float = 1.0
    fm_nm_s_per_rad: float = 0.0022
    fw_nm_s_per_rad: float = 0.0
    drive_delay_s: float = 0.001
    fallen_pitch_deg: float = 45.0
    motor_ports: tuple[int, int] = (1, 2)

    def __post_init__(self) -> None:
        if self.jw_kg_m2 is None:
            self.jw_kg_m2 = self.m_kg * self.r_m**2 / 2.0
        if self.l_m is None:
            self.l_m = self.h_m / 2.0
        if self.jpsi_kg_m2 is None:
            self.jpsi_kg_m2 = self.big_m_kg * self.l_m**2 / 3.0
        if self.jphi_kg_m2 is None:
            self.jphi_kg_m2 = self.big_m_kg * (self.w_m**2 + self.d_m**2) / 12.0

    @property
    def alpha(self) -> float:
        return self.n * self.kt_nm_per_a / self.rm_ohm

    @property
    def beta(self) -> float:
        return self.n * self.kt_nm_per_a * self.kb_v_s_per_rad / self.rm_ohm + self.fm_nm_s_per_rad


def linearise(params: NxtwayParams, vbat_mv: float | None = None) -> tuple[np.ndarray, ...]:
    """Linear model about upright for x = [θ, ψ, θ̇, ψ̇] (rad, rad/s), u = [vl, vr] (V), y = x.

    ``vbat_mv`` does not enter (the input is in volts); it is accepted so callers can keep one signature
    with the PWM-input form (divide B by Vmax(vbat)/100 for PWM %). Returns ``(A, B, C, D)``.
    """
    p = params
    mlr = p.big_m_kg * p.l_m * p.r_m
    e11 = (2 * p.m_kg + p.big_m_kg) * p.r_m**2 + 2 * p.jw_kg_m2 + 2 * p.n**2 * p.jm_kg_m2
    e12 = mlr - 2 * p.n**2 * p.jm_kg_m2
    e22 = p.big_m_kg * p.l_m**2 + p.jpsi_kg_m2 + 2 * p.n**2 * p.jm_kg_m2
    e = np.array([[e11, e12], [e12, e22]])
    a, b = p.alpha, p.beta
    # E·q̈ = G·q + Dm·q̇ + H·u
    g = np.array([[0.0, 0.0], [0.0, p.big_m_kg * p.g_m_per_s2 * p.l_m]])
    dm = np.array([[-2 * (b + p.fw_nm_s_per_rad), 2 * b], [2 * b, -2 * b]])
    h = np.array([[a, a], [-a, -a]])
    einv = np.linalg.inv(e)
    amat = np.zeros((4, 4))
    amat[0, 2] = amat[1, 3] = 1.0
    amat[2:, :2] = einv @ g
    amat[2:, 2:] = einv @ dm
    bmat = np.zeros((4, 2))
    bmat[2:, :] = einv @ h
    return amat, bmat, np.eye(4), np.zeros((4, 2))


class NxtwayMotor(BridgeDrive):
    """One wheel motor of the NXTway-GS, as the output port sees it (implements ``MotorPort``)."""

    __slots__ = ("_plant", "_side")

    def __init__(self, plant: NxtwayPlant, side: int, delay_s: float) -> None:
        self._plant = plant
        self._side = side  # -1 left, +1 right
        self._init_drive(delay_s)

    @property
    def _wheel_rad(self) -> float:
        pl = self._plant
        return pl._theta + self._side * pl._half_track * pl._phi

    @property
    def angle_deg(self) -> float:
        """Motor angle relative to the body, θwheel − ψ, in degrees."""
        return (self._wheel_rad - self._plant._psi) * _DEG

    @property
    def encoder_counts(self) -> int:
        # angle_deg inlined: the output module reads this twice per 1 ms pass
        pl = self._plant
        return math.floor((pl._theta + self._side * pl._half_track * pl._phi - pl._psi) * _DEG)

    @property
    def speed_deg_per_s(self) -> float:
        pl = self._plant
        return (pl._dtheta + self._side * pl._half_track * pl._dphi - pl._dpsi) * _DEG


class NxtwayPlant:
    """The NXTway-GS robot on a flat floor. ``left``/``right`` are its wheel motors (MotorPort)."""

    def __init__(self, params: NxtwayParams | None = None, rng=None, tilt_deg: float = 0.0) -> None:
        p = params if params is not None else NxtwayParams()
        self.params = p
        self._rng = rng
        mlr = p.big_m_kg * p.l_m * p.r_m
        n2jm2 = 2 * p.n**2 * p.jm_kg_m2
        self._e11 = (2 * p.m_kg + p.big_m_kg) * p.r_m**2 + 2 * p.jw_kg_m2 + n2jm2
        self._mlr = mlr
        self._n2jm2 = n2jm2
        self._e22 = p.big_m_kg * p.l_m**2 + p.jpsi_kg_m2 + n2jm2
        self._mgl = p.big_m_kg * p.g_m_per_s2 * p.l_m
        self._ml2 = p.big_m_kg * p.l_m**2
        self._jphi0 = (0.5 * p.m_kg * p.w_m**2 + p.jphi_kg_m2
                       + p.w_m**2 / (2 * p.r_m**2) * (p.jw_kg_m2 + p.n**2 * p.jm_kg_m2))
        self._half_track = p.w_m / (2 * p.r_m)
        self._alpha = p.alpha
        self._be = p.n * p.kt_nm_per_a * p.kb_v_s_per_rad / p.rm_ohm
        self._fm = p.fm_nm_s_per_rad
        self._fw = p.fw_nm_s_per_rad
        self._fallen_rad = p.fallen_pitch_deg * _RAD
        self.left = NxtwayMotor(self, -1, p.drive_delay_s)
        self.right = NxtwayMotor(self, +1, p.drive_delay_s)
        self.reset(tilt_deg)

    def reset(self, tilt_deg: float = 0.0) -> None:
        """Stand the robot up at pitch ``tilt_deg``, at rest, wheels at 0."""
        self._theta = 0.0
        self._psi = tilt_deg * _RAD
        self._phi = 0.0
        self._dtheta = self._dpsi = self._dphi = 0.0
        self.fallen = False

    def push(self, pitch_rate_deg_per_s: float) -> None:
        """An impulse: add ``pitch_rate_deg_per_s`` to ψ̇ (ignored once fallen)."""
        if not self.fallen:
            self._dpsi += pitch_rate_deg_per_s * _RAD

    def motor_ports(self) -> dict[int, MotorPort]:
        lp, rp = self.params.motor_ports
        return {lp: self.left, rp: self.right}

    # --- state ----------------------------------------------------------------------------------------
    @property
    def pitch_deg(self) -> float:
        return self._psi * _DEG

    @property
    def pitch_rate_deg_per_s(self) -> float:
        return self._dpsi * _DEG

    @property
    def wheel_angle_deg(self) -> float:
        return self._theta * _DEG

    @property
    def wheel_rate_deg_per_s(self) -> float:
        return self._dtheta * _DEG

    @property
    def yaw_deg(self) -> float:
        return self._phi * _DEG

    @property
    def position_m(self) -> float:
        """Distance travelled by the axle centre, R·θ."""
        return self.params.r_m * self._theta

    @property
    def state(self) -> tuple[float, float, float, float]:
        """[θ, ψ, θ̇, ψ̇] in rad and rad/s (the linear model's state)."""
        return self._theta, self._psi, self._dtheta, self._dpsi

    # --- dynamics -------------------------------------------------------------------------------------
    def _deriv(self, psi, dth, dps, dph, vl, vr, bl, br):
        sp = math.sin(psi)
        cp = math.cos(psi)
        ht = self._half_track
        wl = dth - ht * dph
        wr = dth + ht * dph
        tl = self._alpha * vl - bl * (wl - dps)
        tr = self._alpha * vr - br * (wr - dps)
        fw = self._fw
        f_th = tl + tr - fw * (wl + wr) + self._mlr * dps * dps * sp
        f_ps = -(tl + tr) + self._mgl * sp + self._ml2 * dph * dph * sp * cp
        e12 = self._mlr * cp - self._n2jm2
        e11 = self._e11
        e22 = self._e22
        det = e11 * e22 - e12 * e12
        ddth = (e22 * f_th - e12 * f_ps) / det
        ddps = (e11 * f_ps - e12 * f_th) / det
        f_ph = ht * (tr - tl - fw * (wr - wl)) - 2.0 * self._ml2 * dps * dph * sp * cp
        ddph = f_ph / (self._jphi0 + self._ml2 * sp * sp)
        return ddth, ddps, ddph

    def _motor_terms(self, motor: NxtwayMotor, vm: float) -> tuple[float, float, float]:
        pwm = motor._pwm
        duty = (pwm if pwm >= 0 else -pwm) * 0.01
        v_on = vm if pwm >= 0 else -vm
        b = self._be + self._fm if motor._brake else duty * self._be + self._fm
        return duty * v_on, b, v_on

    def step(self, dt_s: float, vbat_mv: float) -> None:
        """Advance ``dt_s`` (RK4, sub-stepped to ≤ 1 ms) with the battery at ``vbat_mv``."""
        left, right = self.left, self.right
        if left._pending:
            left._advance_pending(dt_s)
        if right._pending:
            right._advance_pending(dt_s)
        self._integrate(1, dt_s, vbat_mv, None, 0.0, True)

    def step_alone(self, dt_s: float, battery, base_current_a: float, left_first: bool) -> None:
        """:meth:`step` as ``World.step`` runs it for a world of this plant alone: the pack's terminal voltage in,
        the motors' supply currents plus ``base_current_a`` drawn from it, in one call (same float operations)."""
        left, right = self.left, self.right
        if left._pending:
            left._advance_pending(dt_s)
        if right._pending:
            right._advance_pending(dt_s)
        self._integrate(1, dt_s, 0.0, battery, base_current_a, left_first)

    # What the firmware's steady passes need (World.advance_held): no step draws random numbers.
    draws_per_step = 0

    def run_held(self, n: int, dt_s: float, drives, battery, base_current_a: float, left_first: bool) -> None:
        """``n`` steps of a :class:`~emulator.plants.world.World` holding this plant alone, each after the firmware
        drove every motor with its held command (``drives``: ``(motor, pwm, brake)``), as ``n`` × (``drive`` then
        ``World.step``) would do them, bit for bit, but in one loop (the world's clock is the caller's).

        ``battery`` is the world's pack (its voltage feeds each step, the motors' supply currents plus
        ``base_current_a`` drain it, summed left motor first when ``left_first``).  The bridges' drive-delay queues
        are run command by command until they stop changing (a fixed point of drive + step); from then on the
        applied PWM is constant and the loop integrates without them."""
        k = 0
        motors = [m for m, _, _ in drives]
        settled = True
        for m, pwm, brake in drives:
            if not m.holds(pwm, brake, dt_s):
                settled = False
                break
        while k < n and not settled:
            before = [(m._pwm, m._brake, [tuple(c) for c in m._pending]) for m in motors]
            for m, pwm, brake in drives:
                m.drive(pwm, brake)
            v = battery.open_circuit_mv - battery.current_a * battery._r_mohm
            self.step(dt_s, v if v > 0.0 else 0.0)
            first, second = (self.left, self.right) if left_first else (self.right, self.left)
            current = base_current_a
            current += first._supply
            current += second._supply
            battery.step(dt_s, current)
            k += 1
            # every bridge at its fixed point: drive + step no longer change it
            settled = before == [(m._pwm, m._brake, [tuple(c) for c in m._pending]) for m in motors]
        if k < n:
            self._integrate(n - k, dt_s, 0.0, battery, base_current_a, left_first)

    def _integrate(self, n: int, dt_s: float, vbat_mv: float, battery, base_current_a: float,
                   left_first: bool) -> None:
        """``n`` steps with the bridges' applied PWM and brake as they are: the RK4 of :meth:`_deriv` inlined, and
        the same float operations in the same order as :meth:`_deriv`, :meth:`_motor_terms` and the motors'
        current (so a step gives the same bits whichever way it is run).  ``battery`` None: one step at
        ``vbat_mv``; else every step reads the pack's terminal voltage and drains it as ``World.step`` does."""
        left, right = self.left, self.right
        pwm_l, pwm_r = left._pwm, right._pwm
        brake_l, brake_r = left._brake, right._brake
        duty_l = (pwm_l if pwm_l >= 0 else -pwm_l) * 0.01
        duty_r = (pwm_r if pwm_r >= 0 else -pwm_r) * 0.01
        be, fm = self._be, self._fm
        bl = be + fm if brake_l else duty_l * be + fm
        br = be + fm if brake_r else duty_r * be + fm
        alpha = self._alpha
        ht = self._half_track
        hl = -1 * ht  # the wheels' side * half track, as NxtwayMotor.speed_deg_per_s multiplies them
        hr = 1 * ht
        fw = self._fw
        mlr, mgl, ml2 = self._mlr, self._mgl, self._ml2
        n2jm2, e11, e22 = self._n2jm2, self._e11, self._e22
        e1122 = e11 * e22
        jphi0 = self._jphi0
        ml2x2 = 2.0 * ml2
        fallen_rad = self._fallen_rad
        nsub = max(1, math.ceil(dt_s / 0.001 - 1e-9))
        h = dt_s / nsub
        hh = 0.5 * h
        h6 = h / 6.0
        rm = self.params.rm_ohm
        kb = self.params.kb_v_s_per_rad * self.params.n
        sin, cos = math.sin, math.cos
        th, ps, ph = self._theta, self._psi, self._phi
        d1, d2, d3 = self._dtheta, self._dpsi, self._dphi
        fallen = self.fallen
        if battery is not None:
            voc = battery.open_circuit_mv
            cur = battery.current_a
            r_mohm = battery._r_mohm
            k_dis = battery.params.discharge_mv_per_as
            floor_mv = battery.params.min_open_circuit_mv
        sup_l = sup_r = cur_l = cur_r = 0.0
        for _ in range(n):
            if battery is not None:
                v = voc - cur * r_mohm
                vbat_mv = v if v > 0.0 else 0.0
            vm = VMAX_SLOPE_V_PER_MV * vbat_mv - VMAX_OFFSET_V
            if vm < 0.0:
                vm = 0.0
            von_l = vm if pwm_l >= 0 else -vm
            von_r = vm if pwm_r >= 0 else -vm
            vl = duty_l * von_l
            vr = duty_r * von_r
            avl = alpha * vl
            avr = alpha * vr
            if not fallen:
                for _ in range(nsub):
                    # stage 1 (each stage is _deriv(psi, dth, dps, dph, ...) written out)
                    sp = sin(ps)
                    cp = cos(ps)
                    hz = ht * d3
                    wl = d1 - hz
                    wr = d1 + hz
                    tl = avl - bl * (wl - d2)
                    tr = avr - br * (wr - d2)
                    tt = tl + tr
                    f_th = tt - fw * (wl + wr) + mlr * d2 * d2 * sp
                    f_ps = -tt + mgl * sp + ml2 * d3 * d3 * sp * cp
                    e12 = mlr * cp - n2jm2
                    det = e1122 - e12 * e12
                    a1 = (e22 * f_th - e12 * f_ps) / det
                    b1 = (e11 * f_ps - e12 * f_th) / det
                    c1 = (ht * (tr - tl - fw * (wr - wl)) - ml2x2 * d2 * d3 * sp * cp) / (jphi0 + ml2 * sp * sp)
                    # stage 2
                    x2 = d1 + hh * a1
                    y2 = d2 + hh * b1
                    z2 = d3 + hh * c1
                    q = ps + hh * d2
                    sp = sin(q)
                    cp = cos(q)
                    hz = ht * z2
                    wl = x2 - hz
                    wr = x2 + hz
                    tl = avl - bl * (wl - y2)
                    tr = avr - br * (wr - y2)
                    tt = tl + tr
                    f_th = tt - fw * (wl + wr) + mlr * y2 * y2 * sp
                    f_ps = -tt + mgl * sp + ml2 * z2 * z2 * sp * cp
                    e12 = mlr * cp - n2jm2
                    det = e1122 - e12 * e12
                    a2 = (e22 * f_th - e12 * f_ps) / det
                    b2 = (e11 * f_ps - e12 * f_th) / det
                    c2 = (ht * (tr - tl - fw * (wr - wl)) - ml2x2 * y2 * z2 * sp * cp) / (jphi0 + ml2 * sp * sp)
                    # stage 3
                    x3 = d1 + hh * a2
                    y3 = d2 + hh * b2
                    z3 = d3 + hh * c2
                    q = ps + hh * y2
                    sp = sin(q)
                    cp = cos(q)
                    hz = ht * z3
                    wl = x3 - hz
                    wr = x3 + hz
                    tl = avl - bl * (wl - y3)
                    tr = avr - br * (wr - y3)
                    tt = tl + tr
                    f_th = tt - fw * (wl + wr) + mlr * y3 * y3 * sp
                    f_ps = -tt + mgl * sp + ml2 * z3 * z3 * sp * cp
                    e12 = mlr * cp - n2jm2
                    det = e1122 - e12 * e12
                    a3 = (e22 * f_th - e12 * f_ps) / det
                    b3 = (e11 * f_ps - e12 * f_th) / det
                    c3 = (ht * (tr - tl - fw * (wr - wl)) - ml2x2 * y3 * z3 * sp * cp) / (jphi0 + ml2 * sp * sp)
                    # stage 4
                    x4 = d1 + h * a3
                    y4 = d2 + h * b3
                    z4 = d3 + h * c3
                    q = ps + h * y3
                    sp = sin(q)
                    cp = cos(q)
                    hz = ht * z4
                    wl = x4 - hz
                    wr = x4 + hz
                    tl = avl - bl * (wl - y4)
                    tr = avr - br * (wr - y4)
                    tt = tl + tr
                    f_th = tt - fw * (wl + wr) + mlr * y4 * y4 * sp
                    f_ps = -tt + mgl * sp + ml2 * z4 * z4 * sp * cp
                    e12 = mlr * cp - n2jm2
                    det = e1122 - e12 * e12
                    a4 = (e22 * f_th - e12 * f_ps) / det
                    b4 = (e11 * f_ps - e12 * f_th) / det
                    c4 = (ht * (tr - tl - fw * (wr - wl)) - ml2x2 * y4 * z4 * sp * cp) / (jphi0 + ml2 * sp * sp)
                    # positions: x' = v, so the RK4 position increment uses the stage velocities
                    th += h6 * (d1 + 2 * x2 + 2 * x3 + x4)
                    ps += h6 * (d2 + 2 * y2 + 2 * y3 + y4)
                    ph += h6 * (d3 + 2 * z2 + 2 * z3 + z4)
                    d1 += h6 * (a1 + 2 * a2 + 2 * a3 + a4)
                    d2 += h6 * (b1 + 2 * b2 + 2 * b3 + b4)
                    d3 += h6 * (c1 + 2 * c2 + 2 * c3 + c4)
                if abs(ps) > fallen_rad:
                    fallen = True
                    ps = math.copysign(math.pi / 2, ps)
                    d1 = d2 = d3 = 0.0
            # the motors' winding and battery currents (as MotorPlant.step); emf from the wheel speed in °/s
            emf = kb * ((d1 + hl * d3 - d2) * _DEG) * _RAD
            if pwm_l == 0:
                cur_l = -emf / rm if brake_l else 0.0
                sup_l = 0.0
            elif brake_l:
                cur_l = (vl - emf) / rm
                sup_l = duty_l * (cur_l if pwm_l > 0 else -cur_l)
            else:
                cur_l = duty_l * (von_l - emf) / rm
                sup_l = cur_l if pwm_l > 0 else -cur_l
            emf = kb * ((d1 + hr * d3 - d2) * _DEG) * _RAD
            if pwm_r == 0:
                cur_r = -emf / rm if brake_r else 0.0
                sup_r = 0.0
            elif brake_r:
                cur_r = (vr - emf) / rm
                sup_r = duty_r * (cur_r if pwm_r > 0 else -cur_r)
            else:
                cur_r = duty_r * (von_r - emf) / rm
                sup_r = cur_r if pwm_r > 0 else -cur_r
            if battery is not None:  # World.step: the quiescent current, then each motor's, then Battery.step
                cur = base_current_a
                if left_first:
                    cur += sup_l
                    cur += sup_r
                else:
                    cur += sup_r
                    cur += sup_l
                if k_dis and cur > 0.0:
                    v = voc - k_dis * cur * dt_s
                    voc = v if v > floor_mv else floor_mv
        self._theta, self._psi, self._phi = th, ps, ph
        self._dtheta, self._dpsi, self._dphi = d1, d2, d3
        self.fallen = fallen
        left._current, left._supply = cur_l, sup_l
        right._current, right._supply = cur_r, sup_r
        if battery is not None:
            battery.open_circuit_mv = voc
            battery.current_a = cur

    def make_gyro(self, rng=None, **kwargs):
        """A HiTechnic gyro mounted to measure this robot's pitch rate (kwargs: see ``HiTechnicGyro``)."""
        from emulator.plants.sensors import HiTechnicGyro

        return HiTechnicGyro(rng=rng if rng is not None else self._rng,
                             rate_source=lambda: self._dpsi * _DEG, **kwargs)

    def observe(self) -> dict[str, float]:
        return {
            "pitch_deg": self.pitch_deg, "pitch_rate_deg_per_s": self.pitch_rate_deg_per_s,
            "wheel_angle_deg": self.wheel_angle_deg, "wheel_rate_deg_per_s": self.wheel_rate_deg_per_s,
            "yaw_deg": self.yaw_deg, "fallen": float(self.fallen),
        }


__all__ = ["NxtwayMotor", "NxtwayParams", "NxtwayPlant", "linearise", "vmax_v"]
