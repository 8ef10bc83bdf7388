"""Motors: :class:`Motor` (one output port) and :class:`SyncedMotors` (a synchronised pair).

``turn`` uses the firmware's own tacho limit (§6): SetOutputState with the limit, then GetOutputState is polled on
the transport clock until the run state is IDLE.  The firmware then coasts with |PWM| stepping down 1 per ms,
which is where the overshoot comes from; a slow final segment and ``brake=True`` ("off with brake") keep it small
(see :meth:`Motor.turn`).
Constructors do no I/O (so the objects have async twins in :mod:`hil.aio`).
"""

from __future__ import annotations

from dataclasses import dataclass

from nxt_proto.constants import OutputMode, RegulationMode, RunState

from .brick import Brick, port_number

__all__ = ["Motor", "SyncedMotors", "MotorState", "MotorTimeout"]

_LETTERS = "ABC"


class MotorTimeout(TimeoutError):
    """A motor did not reach IDLE in time (stalled, blocked, or a limit too far for the time-out)."""


@dataclass(frozen=True)
class MotorState:
    port: int
    power: int  #: set point in percent, as last written
    mode: OutputMode
    regulation_mode: RegulationMode
    turn_ratio: int
    run_state: RunState
    tacho_limit_deg: int
    tacho_count_deg: int
    block_tacho_count_deg: int
    rotation_count_deg: int

    @property
    def idle(self) -> bool:
        return self.run_state == RunState.IDLE


def _state(reply) -> MotorState:
    def enum(cls, v):
        try:
            return cls(v)
        except ValueError:
            return v

    return MotorState(reply.port, reply.power, OutputMode(reply.mode), enum(RegulationMode, reply.regulation_mode),
                      reply.turn_ratio, enum(RunState, reply.run_state), reply.tacho_limit_deg,
                      reply.tacho_count_deg, reply.block_tacho_count_deg, reply.rotation_count_deg)


def _default_timeout_s(power: int, degrees: int) -> float:
    # Power p runs at roughly 10·p °/s unloaded (§6: speed 100 ≈ 990 °/s); allow half that plus ramp time.
    return 2.0 + abs(degrees) / max(1.0, 5.0 * abs(power))


def _check_power(power: int) -> int:
    if not -100 <= int(power) <= 100:
        raise ValueError(f"power {power} is out of range; allowed: -100..100 percent")
    return int(power)


class Motor:
    """One servo motor on output port A–C (0–2)."""

    #: GetOutputState polling period while waiting for IDLE (on the transport clock).
    poll_s = 0.01

    def __init__(self, brick: Brick, port: int | str):
        self.brick = brick
        self.port = port_number(port, output=True)
        if self.port > 2:
            raise ValueError("Motor needs one port A-C (0-2), not 'all'")

    @property
    def name(self) -> str:
        return _LETTERS[self.port]

    def run(self, power: int, regulated: bool = True, brake: bool = True) -> None:
        """Run forever at ``power`` percent; regulated = the firmware's speed regulation (power is then a speed).

        ``brake=True`` (as NXT-G sends) drives the PWM off-phase in brake mode, where speed is linear in PWM and
        the regulator settles cleanly; ``brake=False`` floats the off-phase (nxt-python's default), where a lightly
        loaded motor runs nearly as fast at low PWM as at high PWM.
        """
        power = _check_power(power)
        mode = OutputMode.MOTORON | (OutputMode.BRAKE if brake else 0) | (OutputMode.REGULATED if regulated else 0)
        reg = RegulationMode.SPEED if regulated else RegulationMode.IDLE
        self.brick.set_output_state(self.port, power, mode, reg, 0, RunState.RUNNING, 0)

    def brake(self) -> None:
        """Off with brake: power 0, MOTORON|BRAKE, RUNNING (the firmware brakes only while RUNNING, §6)."""
        self.brick.set_output_state(self.port, 0, OutputMode.MOTORON | OutputMode.BRAKE, RegulationMode.IDLE, 0,
                                    RunState.RUNNING, 0)

    def coast(self) -> None:
        """Idle: no power, no brake."""
        self.brick.set_output_state(self.port, 0, OutputMode.IDLE, RegulationMode.IDLE, 0, RunState.IDLE, 0)

    idle = coast

    def turn(self, power: int, degrees: int, brake: bool = True, regulated: bool = False,
             timeout_s: float | None = None, approach_power: int = 15, approach_deg: int | None = None) -> MotorState:
        """Turn by ``degrees`` (its sign times power's gives the direction) with the firmware's tacho limit and wait
        until the run state is IDLE; with ``brake`` the motor is then held by "off with brake".

        At the limit the firmware goes IDLE and *coasts* (§6), so a fast motor overshoots by tens of degrees.  When
        ``|power| > approach_power`` the last ``approach_deg`` (default ``min(|degrees|/2, 1.5·|power|)``) are
        therefore run as a second limited segment at ``approach_power``; the firmware's targets are cumulative (a
        new limit counts from the previous target, not from where the motor is), so the two segments end exactly
        at ``degrees`` however far the motor coasted in between.  ``approach_deg=0`` sends one SetOutputState.
        Unregulated is the default: speed regulation keeps driving the set speed up to the limit and overshoots
        more (measured on the emulator: 20–50° at power 50–100 regulated, 3–8° unregulated with the approach).

        Returns the state read when the motor stopped. Raises :class:`MotorTimeout` (after braking) if it does not
        finish in ``timeout_s`` (default: from the power and the distance).
        """
        power = _check_power(power)
        total = abs(int(degrees))
        if total == 0:
            return self.state()
        if power == 0:
            raise ValueError(f"motor {self.name}: cannot turn {degrees}° with power 0")
        sign = -1 if (power < 0) != (degrees < 0) else 1
        if approach_deg is None:
            approach_deg = min(total // 2, int(1.5 * abs(power))) if abs(power) > approach_power else 0
        approach_deg = max(0, min(int(approach_deg), total - 1))
        segments = [(sign * abs(power), total - approach_deg)]
        if approach_deg:
            segments.append((sign * abs(approach_power), approach_deg))
        mode = OutputMode.MOTORON | (OutputMode.BRAKE if brake else 0) | (OutputMode.REGULATED if regulated else 0)
        reg = RegulationMode.SPEED if regulated else RegulationMode.IDLE
        clock = self.brick.clock
        deadline = clock.monotonic() + (_default_timeout_s(power, degrees) if timeout_s is None else timeout_s)
        try:
            for seg_power, limit in segments:
                self.brick.set_output_state(self.port, seg_power, mode, reg, 0, RunState.RUNNING, limit)
                final = self.wait_idle(max(0.0, deadline - clock.monotonic()))
        except MotorTimeout:
            self.brake()
            raise
        if brake:
            self.brake()
        return final

    def wait_idle(self, timeout_s: float = 10.0) -> MotorState:
        """Poll GetOutputState every ``poll_s`` on the transport clock until the run state is IDLE."""
        clock = self.brick.clock
        deadline = clock.monotonic() + timeout_s
        while True:
            st = self.state()
            if st.idle:
                return st
            if clock.monotonic() >= deadline:
                raise MotorTimeout(f"motor {self.name} still {getattr(st.run_state, 'name', st.run_state)} after "
                                   f"{timeout_s:.2f} s (tacho {st.tacho_count_deg}°, limit {st.tacho_limit_deg}°)")
            clock.sleep(self.poll_s)

    def state(self) -> MotorState:
        return _state(self.brick.get_output_state(self.port))

    def tacho_count_deg(self) -> int:
        """Degrees since the last :meth:`reset_tacho_count` (the count the tacho limit uses)."""
        return self.brick.get_output_state(self.port).tacho_count_deg

    def block_tacho_count_deg(self) -> int:
        """Degrees since the last ``reset_position(relative=True)``."""
        return self.brick.get_output_state(self.port).block_tacho_count_deg

    def rotation_count_deg(self) -> int:
        """Degrees since the last ``reset_position(relative=False)``."""
        return self.brick.get_output_state(self.port).rotation_count_deg

    def reset_position(self, relative: bool = False) -> None:
        """relative=True resets BlockTachoCount, False resets RotationCount (ResetMotorPosition, §6)."""
        self.brick.reset_motor_position(self.port, relative)

    def reset_tacho_count(self) -> None:
        """Reset TachoCount (UpdateResetCount; also stops a motor running without a limit)."""
        self.brick.update_reset_count(self.port)

    def __repr__(self) -> str:
        return f"<Motor {self.name} on {self.brick.url}>"


class SyncedMotors:
    """Two motors under the firmware's synchronisation (regmode SYNC, §6); ``turn_ratio`` −100..100 steers."""

    def __init__(self, brick: Brick, a: int | str, b: int | str, turn_ratio: int = 0):
        self.brick = brick
        self.leader = Motor(brick, a)
        self.follower = Motor(brick, b)
        if self.leader.port == self.follower.port:
            raise ValueError(f"SyncedMotors needs two different ports, got {self.leader.name} twice")
        if not -100 <= turn_ratio <= 100:
            raise ValueError(f"turn_ratio {turn_ratio} is out of range; allowed: -100..100 percent")
        self.turn_ratio = turn_ratio

    @property
    def motors(self) -> tuple[Motor, Motor]:
        return (self.leader, self.follower)

    def _sync(self, power: int, tacho_limit_deg: int, brake: bool, turn_ratio: int | None) -> None:
        ratio = self.turn_ratio if turn_ratio is None else turn_ratio
        # The firmware synchronises on BlockTachoCount differences: start both from zero.
        for m in self.motors:
            m.reset_position(relative=True)
        mode = OutputMode.MOTORON | OutputMode.REGULATED | (OutputMode.BRAKE if brake else 0)
        for m in self.motors:
            self.brick.set_output_state(m.port, power, mode, RegulationMode.SYNC, ratio, RunState.RUNNING,
                                        tacho_limit_deg)

    def run(self, power: int, turn_ratio: int | None = None) -> None:
        self._sync(_check_power(power), 0, False, turn_ratio)

    def turn(self, power: int, degrees: int, brake: bool = True, turn_ratio: int | None = None,
             timeout_s: float | None = None) -> tuple[MotorState, MotorState]:
        power = _check_power(power)
        signed = abs(power) * (-1 if (power < 0) != (degrees < 0) else 1)
        self._sync(signed, abs(int(degrees)), brake, turn_ratio)
        timeout = _default_timeout_s(power, degrees) if timeout_s is None else timeout_s
        try:
            states = (self.leader.wait_idle(timeout), self.follower.wait_idle(timeout))
        except MotorTimeout:
            self.brake()
            raise
        if brake:
            self.brake()
        return states

    def brake(self) -> None:
        for m in self.motors:
            m.brake()

    def coast(self) -> None:
        for m in self.motors:
            m.coast()

    def state(self) -> tuple[MotorState, MotorState]:
        return (self.leader.state(), self.follower.state())

    def __repr__(self) -> str:
        return f"<SyncedMotors {self.leader.name}+{self.follower.name} turn {self.turn_ratio}%>"
