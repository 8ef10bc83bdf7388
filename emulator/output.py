"""The firmware's output module (c_output / d_output): three motor ports, counters, regulation, IO map.

Behaviour follows reference §6 (motors) and §2 (SetOutputState, GetOutputState, ResetMotorPosition,
UpdateResetCount); integer maths uses C semantics (:func:`_cdiv` truncates toward zero). The module is split
the way the firmware is:

* the **IO map** record of each port (``Speed``, ``Mode``, ``RegMode``, ``SyncTurnParameter``, ``RunState``,
  ``TachoLimit``, ``Flags``, ``RegP/I/DParameter`` …) is what direct commands and WriteIOMap write and what
  GetOutputState / ReadIOMap read; a write only sets *update flags*;
* the **driver** state (set/target/actual speed, counters, cumulative target, ramp and PID state) changes
  only in :meth:`Output.tick`, which first applies the pending update flags of every port (like the
  firmware's cOutputCtrl), then runs the 1 ms motor pass for the three ports, then sends every port's PWM
  and brake bit to its motor (``motor.drive``).

So a command takes effect at the next 1 ms pass, GetOutputState echoes power/mode/regmode/turn/limit as
last written, and RunState reads back as written until the next pass and live after it (§2).

IO-map writes (WriteIOMap): the fields a program may set — Flags, Mode, Speed, RegP/I/D, RunState, RegMode,
SyncTurnParameter, TachoLimit, PwnFreq — are stored and act through the Flags byte exactly as direct
commands do (UPDATE_MODE 0x01, UPDATE_SPEED 0x02, UPDATE_TACHO_LIMIT 0x04, UPDATE_RESET_COUNT 0x08,
UPDATE_PID_VALUES 0x10, UPDATE_RESET_BLOCK_COUNT 0x20, UPDATE_RESET_ROTATION_COUNT 0x40, PENDING_UPDATES
0x80 holds RunState). Writes to the driver-owned fields (the three counters, ActualSpeed, Overloaded) are
ignored: the firmware overwrites them on its next pass. MotorRPM is stored and read back but never updated
(the firmware does not compute it).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from nxt_proto import codec
from nxt_proto.constants import OUTPUT_PORTS, OutputMode, RegulationMode, RunState
from nxt_proto.iomap import OUTPUT_IOMAP, OUTPUT_RECORD, OUTPUT_RECORD_SIZE, patch_records, struct_of
from nxt_proto.status import Status

from .cint import cdiv as _cdiv
from .cint import s8 as _s8
from .cint import s16 as _s16
from .cint import s32 as _s32
from .clock import IDLE_FOREVER_MS

# --- firmware constants (§6) -------------------------------------------------------------------------------
_OUTPUT_STATE = codec.GetOutputStateReply
_MOTORON = int(OutputMode.MOTORON)
_BRAKE = int(OutputMode.BRAKE)
_REGULATED = int(OutputMode.REGULATED)
_REG_SPEED = int(RegulationMode.SPEED)  # RegMode is used as bit flags, as by the firmware
_REG_SYNC = int(RegulationMode.SYNC)
_IDLE = int(RunState.IDLE)
_RAMPUP = int(RunState.RAMPUP)
_RUNNING = int(RunState.RUNNING)
_RAMPDOWN = int(RunState.RAMPDOWN)

UPDATE_MODE = 0x01
UPDATE_SPEED = 0x02
UPDATE_TACHO_LIMIT = 0x04
UPDATE_RESET_COUNT = 0x08
UPDATE_PID_VALUES = 0x10
UPDATE_RESET_BLOCK_COUNT = 0x20
UPDATE_RESET_ROTATION_COUNT = 0x40
PENDING_UPDATES = 0x80

DEFAULT_P_GAIN = 96  #: stored gains; the regulator uses gain // 32 (§6)
DEFAULT_I_GAIN = 32
DEFAULT_D_GAIN = 32
REG_CONST_DIV = 32
REGULATION_TIME_MS = 100  #: the regulator runs when its counter exceeds this: every 101 ms (§6)
MIN_MOVEMENT_POWER = 10
MAX_COUNT_TO_RUN = 10_000_000  #: an unlimited motor's TachoCount wraps to 0 above this (fw)
DEFAULT_PWN_FREQ = 8  #: PwnFreq IO-map byte (kHz); stored only
#: a RUNNING count this close to MAX_COUNT_TO_RUN ticks (a held stretch of ≤ 101 passes at ≤ 1 turn per ms
#: cannot reach the wrap, which the last pass would then see late)
_STEADY_MARGIN = 101 * 360

# --- the IO map layout is defined once, in nxt_proto.iomap (§3) ---------------------------------------------
_RECORD, _RECORD_FIELDS = struct_of(OUTPUT_RECORD)
RECORD_SIZE = OUTPUT_RECORD_SIZE
IOMAP_SIZE = OUTPUT_IOMAP.sizeof()
_PWN_FREQ_OFFSET = OUTPUT_PORTS * RECORD_SIZE  #: PwnFreq follows the port records


def _bound(x: int, limit: int) -> int:
    return limit if x > limit else (-limit if x < -limit else x)


class _Port:
    """One output port: IO-map record fields plus the driver's motor data (firmware MOTORDATA)."""

    __slots__ = (
        # IO map (written by commands / WriteIOMap)
        "flags", "mode", "speed", "reg_mode", "turn", "run_state_io", "tacho_limit", "reg_p_io", "reg_i_io",
        "reg_d_io", "motor_rpm",
        # driver
        "set_speed", "target_speed", "actual_speed", "turn_param", "reg_p", "reg_i", "reg_d", "reg_time",
        "run_state", "regulation", "overloaded", "run_forever", "ramp_down_count", "ramp_down_inc",
        "ramp_up_count", "ramp_up_inc", "acc_error", "old_error", "delta", "tacho", "to_run", "block",
        "ramp_old", "ramp_start", "rotation", "brake", "last_encoder",
    )

    def __init__(self) -> None:
        self.flags = 0
        self.mode = 0
        self.speed = 0
        self.reg_mode = 0
        self.turn = 0
        self.run_state_io = _IDLE
        self.tacho_limit = 0
        self.reg_p_io = DEFAULT_P_GAIN
        self.reg_i_io = DEFAULT_I_GAIN
        self.reg_d_io = DEFAULT_D_GAIN
        self.motor_rpm = 0
        self.set_speed = 0
        self.target_speed = 0
        self.actual_speed = 0
        self.turn_param = 0
        self.reg_p = DEFAULT_P_GAIN
        self.reg_i = DEFAULT_I_GAIN
        self.reg_d = DEFAULT_D_GAIN
        self.reg_time = 0
        self.run_state = _IDLE
        self.regulation = 0
        self.overloaded = 0
        self.run_forever = 1
        self.ramp_down_count = 0
        self.ramp_down_inc = 0
        self.ramp_up_count = 0
        self.ramp_up_inc = 0
        self.acc_error = 0
        self.old_error = 0
        self.delta = 0
        self.tacho = 0  # TachoCount (firmware CurrentCaptureCount)
        self.to_run = 0  # cumulative target (MotorTachoCountToRun)
        self.block = 0
        self.ramp_old = 0
        self.ramp_start = 0
        self.rotation = 0
        self.brake = False  # the bridge's brake bit (INSERTMode)
        self.last_encoder = 0


class Output:
    """Output module of the NXT firmware over ``motors`` (port 0..2 → ``MotorPort``; missing ports idle).

    ``tick(now_ms)`` is the 1 ms pass; handlers ``SetOutputState``, ``GetOutputState``, ``ResetMotorPosition``,
    ``UpdateResetCount``; ``reset_all()`` for program start/stop; ``observe(port)`` for logging; IO map
    ``read_iomap`` / ``write_iomap`` (``iomap_size`` = 97: 3 × 32-byte records + PwnFreq).
    """

    iomap_size = IOMAP_SIZE

    def __init__(self, motors: Mapping[int, Any]) -> None:
        for port in motors:
            if port not in range(OUTPUT_PORTS):
                raise ValueError(f"Output: motor on port {port!r}; the NXT has output ports 0..2 (A..C)")
        self._motors = [motors.get(p) for p in range(OUTPUT_PORTS)]
        self._ports = [_Port() for _ in range(OUTPUT_PORTS)]
        for port, motor in zip(self._ports, self._motors):
            if motor is not None:
                port.last_encoder = int(motor.encoder_counts)
        self._pwn_freq = DEFAULT_PWN_FREQ
        # SYNCMOTORDATA: one shared set for the synchronised pair
        self._sync_dif = 0
        self._sync_turn = 0
        self._sync_old = 0
        self._sync_acc = 0

    # --- the 1 ms pass ----------------------------------------------------------------------------------------
    def tick(self, now_ms: int) -> None:
        ports = self._ports
        motors = self._motors
        for port in ports:
            if port.flags & 0x7F:
                self._apply_flags(port)
        for i in (0, 1, 2):
            p = ports[i]
            motor = motors[i]
            if motor is not None:
                enc = motor.encoder_counts
                d = enc - p.last_encoder
                if d:
                    p.last_encoder = enc
                    p.delta += d
                    p.tacho += d
                    p.block += d
                    p.rotation += d
            p.reg_time += 1
            # The state handlers run in this order and may fall through to the next (fw dOutputCtrl).
            if p.run_state == _RAMPUP:
                self._ramp_up(i, p)
            if p.run_state == _RAMPDOWN:
                self._ramp_down(i, p)
            if p.run_state == _RUNNING:
                if p.run_forever:  # _tacho_limit_control's unlimited branch written out (every pass of a driven motor)
                    if p.tacho > MAX_COUNT_TO_RUN:
                        p.tacho = 0
                    if p.target_speed != 0:
                        p.to_run = p.tacho
                    if p.regulation == 0:
                        p.actual_speed = p.target_speed
                else:
                    self._tacho_limit_control(i, p)
            if p.run_state == _IDLE:
                # §6: IDLE forces coast every ms and walks |PWM| (and the speed set points) down by 1.
                p.brake = False
                a = p.actual_speed
                if a:
                    p.actual_speed = a - 1 if a > 0 else a + 1
                a = p.target_speed
                if a:
                    p.target_speed = a - 1 if a > 0 else a + 1
                a = p.set_speed
                if a:
                    p.set_speed = a - 1 if a > 0 else a + 1
            if p.reg_time > REGULATION_TIME_MS:
                p.reg_time = 0
                self._regulate(i, p)
                p.delta = 0
        for i in (0, 1, 2):
            p = ports[i]
            motor = motors[i]
            if motor is not None:
                motor.drive(p.actual_speed, p.brake)
            if not p.flags & PENDING_UPDATES:
                p.run_state_io = p.run_state

    # --- idle: passes that change nothing but the regulation counter ---------------------------------------------
    def idle_ms(self, now_ms: int) -> int:
        """How many 1 ms passes from ``now_ms`` provably change nothing but what :meth:`skip` advances: unlimited
        when every port is IDLE at speed 0, coasting, unregulated, with no update pending and its motor's encoder
        where the last pass saw it (the pass then only counts ``reg_time`` and clears ``delta`` on each wrap);
        else 0."""
        motors = self._motors
        for i, p in enumerate(self._ports):
            if (p.flags & 0x7F or p.run_state != _IDLE or p.actual_speed or p.target_speed or p.set_speed
                    or p.brake or p.regulation):
                return 0
            if not p.flags & PENDING_UPDATES and p.run_state_io != p.run_state:
                return 0
            motor = motors[i]
            if motor is not None and motor.encoder_counts != p.last_encoder:
                return 0
        return IDLE_FOREVER_MS

    def skip(self, n: int, now_ms: int) -> None:
        """``n`` idle passes at once (see :meth:`idle_ms`): the regulation timer wraps as it would."""
        period = REGULATION_TIME_MS + 1
        for p in self._ports:
            to_wrap = max(1, period - p.reg_time)
            if n >= to_wrap:
                p.delta = 0  # _regulate is a no-op without regulation; the pass clears delta on each wrap
                p.reg_time = (n - to_wrap) % period
            else:
                p.reg_time += n

    # --- steady: passes that only count while the motors turn ------------------------------------------------
    def steady_ms(self, now_ms: int) -> int:
        """How many passes from ``now_ms`` may run as held passes and one ordinary last pass (the brick's steady
        stretch, docs/architecture.md): every port sends its motor the same PWM and brake each pass and changes
        nothing but counters that the last pass brings up to date from its encoder reading — no update pending,
        RunState read back live, and either IDLE at rest (speeds 0, coasting), RUNNING without a tacho limit
        (unregulated at its power, or regulated: its regulator acts only in the pass where ``reg_time`` wraps) or
        a RunState no handler runs for.  A port with a motor (or a regulator) limits the stretch to the pass where
        its regulation timer wraps, which is then the ordinary pass (it clears ``delta`` and regulates with the
        encoder as read there); a synchronised port to the pass before (the pair's regulation reads the partner's
        count of the previous pass).  Ramps, a tacho limit, a count near the 10,000,000 wrap or an IDLE port still
        walking its PWM down: 1 (tick)."""
        ahead = IDLE_FOREVER_MS
        motors = self._motors
        for i, p in enumerate(self._ports):
            if p.flags & 0x7F or (not p.flags & PENDING_UPDATES and p.run_state_io != p.run_state):
                return 1
            state = p.run_state
            if state == _RUNNING:
                if not p.run_forever or p.tacho > MAX_COUNT_TO_RUN - _STEADY_MARGIN:
                    return 1
                if not p.regulation and p.actual_speed != p.target_speed:
                    return 1
            elif state == _IDLE:
                if p.actual_speed or p.target_speed or p.set_speed or p.brake:
                    return 1
            elif state == _RAMPUP or state == _RAMPDOWN:
                return 1
            if p.regulation & _REG_SYNC:
                # the pair is regulated on both ports' BlockTachoCounts as the lower port's pass sees them, its
                # partner's from the pass before: the stretch ends before that pass, so both are ordinary passes
                left = REGULATION_TIME_MS - p.reg_time
            elif motors[i] is not None or p.regulation:
                left = REGULATION_TIME_MS + 1 - p.reg_time
            else:
                continue
            if left < ahead:
                ahead = left
        return ahead if ahead > 1 else 1

    def held_drives(self) -> list[tuple[Any, int, bool]]:
        """``(motor, pwm, brake)`` the held passes send (what :meth:`tick` would send in each of them)."""
        return [(m, p.actual_speed, p.brake) for m, p in zip(self._motors, self._ports) if m is not None]

    #: held passes (within :meth:`steady_ms`) advance what idle ones do: the regulation timers; the last, ordinary
    #: pass adds the encoder's whole movement to the counters
    hold = skip

    # --- update flags (c_output cOutputCtrl) ------------------------------------------------------------------
    def _apply_flags(self, p: _Port) -> None:
        flags = p.flags
        if flags & UPDATE_RESET_ROTATION_COUNT:
            p.rotation = 0
        if flags & UPDATE_RESET_COUNT:
            self._reset_tacho(p)
        if flags & UPDATE_RESET_BLOCK_COUNT:
            p.block = 0
        if flags & UPDATE_SPEED and p.mode & _MOTORON:
            self._set_speed(p, p.run_state_io, p.speed, p.turn)
        if flags & UPDATE_MODE:
            p.brake = bool(p.mode & _BRAKE)
            if p.mode & _MOTORON:
                if p.mode & _REGULATED:
                    self._enable_regulation(p, p.reg_mode)
                else:
                    p.regulation = 0
            else:
                # MOTORON clear: speed 0, IDLE, no regulation → the IDLE pass coasts the motor (§6).
                self._set_speed(p, _IDLE, 0, 0)
                p.regulation = 0
        if flags & UPDATE_TACHO_LIMIT:
            self._set_tacho_limit(p, p.tacho_limit)
        if flags & UPDATE_PID_VALUES:
            p.reg_p, p.reg_i, p.reg_d = p.reg_p_io, p.reg_i_io, p.reg_d_io
        p.flags &= PENDING_UPDATES  # the program (VM) owns that bit: it holds RunState while set

    def _reset_tacho(self, p: _Port) -> None:
        """UPDATE_RESET_COUNT: TachoCount and the cumulative target to 0 (both of a synchronised pair).

        The firmware also clears RunForever, so a motor running without a limit now has the target 0 and
        its next RUNNING pass stops it (§2 0x21 "stops a motor running unlimited"); a limited motor moving
        forward stops the same way (its target is now 0 too).
        """
        pair = [p]
        if p.regulation & _REG_SYNC:
            other = self._sync_partner(p)
            if other is not None:
                pair.append(other)
        for q in pair:
            q.tacho = 0
            q.to_run = 0
        p.run_forever = 0

    def _set_speed(self, p: _Port, new_state: int, speed: int, turn: int) -> None:
        """dOutputSetSpeed: take a new run state / power / turn ratio (only when one of them changed)."""
        if not (p.set_speed != speed or p.run_state != new_state or new_state == _IDLE or p.turn_param != turn):
            return
        if p.target_speed == 0:
            p.acc_error = 0
            p.old_error = 0
            p.reg_time = 0
            p.delta = 0
        if new_state == _IDLE:
            p.regulation = 0
        elif new_state == _RAMPUP:
            if p.set_speed == 0 or (speed > 0 and p.set_speed < speed) or (speed <= 0 and p.set_speed > speed):
                p.set_speed = speed
                p.turn_param = turn
                p.ramp_up_inc = 0
                p.ramp_start = p.tacho
                p.ramp_up_count = 0
            else:
                new_state = _RUNNING  # already at or above the requested power
        elif new_state == _RUNNING:
            p.set_speed = speed
            p.target_speed = speed
            p.turn_param = turn
        elif new_state == _RAMPDOWN:
            if (p.target_speed >= 0 and p.set_speed <= speed) or (p.target_speed < 0 and p.set_speed >= speed):
                new_state = _RUNNING
            else:
                p.set_speed = speed
                p.turn_param = turn
                p.ramp_down_inc = 0
                p.ramp_start = p.tacho
                p.ramp_down_count = 0
        # Any other run-state value is stored as is: no state handler runs for it (the PWM is frozen), fw.
        p.run_state = new_state
        p.overloaded = 0

    def _enable_regulation(self, p: _Port, reg_mode: int) -> None:
        p.regulation = reg_mode
        if reg_mode & _REG_SPEED and p.set_speed == 0 and p.run_state != _RAMPDOWN:
            p.acc_error = 0
            p.old_error = 0
        if reg_mode & _REG_SYNC and p.run_state != _RAMPDOWN:
            self._sync_dif = self._sync_acc = self._sync_old = self._sync_turn = 0

    def _set_tacho_limit(self, p: _Port, limit: int) -> None:
        """§6: the target is cumulative — a new limit counts from the previous target, signed by the power."""
        if limit == 0:
            p.run_forever = 1
            return
        p.run_forever = 0
        sign_src = p.target_speed if p.set_speed == 0 else p.set_speed
        if sign_src > 0:
            p.to_run += limit
        else:
            p.to_run -= limit

    # --- run states (d_output) --------------------------------------------------------------------------------
    def _ramp_up(self, i: int, p: _Port) -> None:
        """§6 RAMPUP: start at ±10, +1 every (limit − start)/(set − current) counts (unregulated: also +1
        after 100 ms without progress); at the limit the state goes IDLE with the power at the set point."""
        setsp = p.set_speed
        if p.target_speed == 0:
            p.target_speed = MIN_MOVEMENT_POWER if setsp > 0 else -MIN_MOVEMENT_POWER
        else:
            if p.ramp_up_inc == 0:
                delta = _s16(_cdiv(p.to_run - p.ramp_start, setsp - p.target_speed))
                p.ramp_up_inc = delta if setsp > 0 else -delta
                p.ramp_old = p.tacho
            if setsp > 0:
                if p.tacho > p.ramp_old + p.ramp_up_inc:
                    p.target_speed += 1
                    p.ramp_old = p.tacho
                    p.ramp_up_count = 0
                elif not p.regulation & _REG_SPEED:
                    p.ramp_up_count += 1
                    if p.ramp_up_count > 100:
                        p.ramp_up_count = 0
                        p.target_speed += 1
            else:
                if p.tacho < p.ramp_old + p.ramp_up_inc:
                    p.target_speed -= 1
                    p.ramp_old = p.tacho
                    p.ramp_up_count = 0
                elif not p.regulation & _REG_SPEED:
                    p.ramp_up_count += 1
                    if p.ramp_up_count > 100:
                        p.ramp_up_count = 0
                        p.target_speed -= 1
        if (setsp > 0 and p.tacho >= p.to_run) or (setsp <= 0 and p.tacho <= p.to_run):
            p.target_speed = setsp
            p.run_state = _IDLE
        if (setsp > 0 and p.target_speed > setsp) or (setsp <= 0 and p.target_speed < setsp):
            p.target_speed = setsp
        if p.regulation == 0:
            p.actual_speed = p.target_speed

    def _ramp_down(self, i: int, p: _Port) -> None:
        """§6 RAMPDOWN: −1 every N counts towards the set point, never below ±10; stop at the limit."""
        setsp = p.set_speed
        tgt = p.target_speed
        if p.ramp_down_inc == 0:
            left = p.to_run - p.tacho
            if tgt > 0:
                if tgt > MIN_MOVEMENT_POWER and setsp == 0:
                    p.ramp_down_inc = _s16(_cdiv(left, (tgt - setsp) - MIN_MOVEMENT_POWER))
                else:
                    p.ramp_down_inc = _s16(_cdiv(left, tgt - setsp))
            else:
                if tgt < -MIN_MOVEMENT_POWER and setsp == 0:
                    p.ramp_down_inc = _s16(-_cdiv(left, (tgt - setsp) + MIN_MOVEMENT_POWER))
                else:
                    p.ramp_down_inc = _s16(-_cdiv(left, tgt - setsp))
            p.ramp_old = p.tacho
        inc = p.ramp_down_inc
        if p.target_speed > 0:
            if p.tacho > p.ramp_old + inc:
                p.target_speed -= 1
                if p.target_speed < MIN_MOVEMENT_POWER:
                    p.target_speed = MIN_MOVEMENT_POWER
                p.ramp_old = p.tacho
                p.ramp_down_count = 0
                self._ramp_down_sync(i, p)
            elif not p.regulation & _REG_SPEED:
                p.ramp_down_count = (p.ramp_down_count + 1) & 0xFFFF
                if p.ramp_down_count > ((30 * inc) & 0xFFFF):
                    p.ramp_down_count = (20 * inc) & 0xFFFF
                    p.target_speed += 1
        else:
            if p.tacho < p.ramp_old + inc:
                p.target_speed += 1
                if p.target_speed > -MIN_MOVEMENT_POWER:
                    p.target_speed = -MIN_MOVEMENT_POWER
                p.ramp_old = p.tacho
                p.ramp_down_count = 0
                self._ramp_down_sync(i, p)
            elif not p.regulation & _REG_SPEED:
                p.ramp_down_count = (p.ramp_down_count + 1) & 0xFFFF
                if p.ramp_down_count > ((30 * -inc) & 0xFFFF):
                    p.ramp_down_count = (20 * -inc) & 0xFFFF
                    p.target_speed -= 1
        if p.regulation & _REG_SYNC and p.turn_param != 0:
            self._sync_tacho_limit(p)
            if p.run_state == _IDLE:
                self._reached_limit(p)
        elif (p.target_speed > 0 and p.tacho >= p.to_run) or (p.target_speed <= 0 and p.tacho <= p.to_run):
            self._reached_limit(p)
        if p.regulation == 0:
            p.actual_speed = p.target_speed

    def _tacho_limit_control(self, i: int, p: _Port) -> None:
        """§6 tacho limit in RUNNING: at the target RunState and RegMode go IDLE; unregulated PWM = power."""
        if not p.run_forever:
            if p.regulation & _REG_SYNC:
                self._sync_tacho_limit(p)
            elif (p.set_speed > 0 and p.tacho >= p.to_run) or (p.set_speed < 0 and p.tacho <= p.to_run):
                p.run_state = _IDLE
                p.regulation = 0
        else:
            if p.tacho > MAX_COUNT_TO_RUN:
                p.tacho = 0
            if p.target_speed != 0:
                # An unlimited motor keeps its target at the count, so a later limit counts from here.
                p.to_run = p.tacho
        if p.regulation == 0:
            p.actual_speed = p.target_speed

    def _reached_limit(self, p: _Port) -> None:
        if p.regulation & _REG_SYNC:
            other = self._sync_partner(p)
            for q in (p, other) if other is not None else (p,):
                q.set_speed = q.target_speed = q.actual_speed = 0
                q.run_state = _IDLE
                q.regulation = 0
        else:
            if p.set_speed == 0:
                p.target_speed = 0
                p.actual_speed = 0
            p.run_state = _IDLE
            p.regulation = 0

    # --- regulation -------------------------------------------------------------------------------------------
    def _regulate(self, i: int, p: _Port) -> None:
        if p.regulation & _REG_SPEED:
            self._speed_regulation(p)
        elif p.regulation & _REG_SYNC:
            # §6: the pair is A+B, else A+C, else B+C; it is regulated from its lower port only.
            ports = self._ports
            if i == 0:
                if ports[1].regulation & _REG_SYNC:
                    self._sync_regulation(ports[0], ports[1])
                elif ports[2].regulation & _REG_SYNC:
                    self._sync_regulation(ports[0], ports[2])
            elif i == 1 and ports[2].regulation & _REG_SYNC and not ports[0].regulation & _REG_SYNC:
                self._sync_regulation(ports[1], ports[2])
            # A lone SYNC motor is not regulated at all: its PWM stays where it was (fw).

    def _speed_regulation(self, p: _Port) -> None:
        """§6 speed regulation, every 101 ms, integer maths with the stored gains divided by 32."""
        kp = p.reg_p // REG_CONST_DIV
        ki = p.reg_i // REG_CONST_DIV
        kd = p.reg_d // REG_CONST_DIV
        err = p.old_error - p.delta + p.target_speed  # position error accumulated over the periods
        err = _bound(err, 32000 // kp if kp else 32000)
        pv = _bound(err * kp, 100)
        dv = (err - p.old_error) * kd
        p.old_error = err
        acc = _bound(_cdiv(p.acc_error * 3 + err, 4), 800)
        p.acc_error = acc
        iv = _bound(acc * ki, 100)
        total = _cdiv(pv + iv + dv, 2)
        if total > 100:
            total = 100
            p.overloaded = 1
        elif total < -100:
            total = -100
            p.overloaded = 1
        p.actual_speed = total

    def _sync_regulation(self, one: _Port, two: _Port) -> None:
        """§6 synchronisation of a pair on their BlockTachoCounts, with the turn ratio."""
        dif = one.block - two.block
        turn = one.turn_param
        if turn != 0:
            if one.block != 0 or two.block != 0:
                if one.target_speed >= 0:
                    temp = _cdiv(two.turn_param * two.target_speed, 100) if turn > 0 else \
                        _cdiv(one.turn_param * one.target_speed, 100)
                else:
                    temp = _cdiv(one.turn_param * -one.target_speed, 100) if turn > 0 else \
                        _cdiv(two.turn_param * -two.target_speed, 100)
            else:
                temp = turn
        else:
            temp = 0
        self._sync_turn += temp * 2
        dif = _bound(dif + self._sync_turn, 500)
        kp = one.reg_p // REG_CONST_DIV
        ki = one.reg_i // REG_CONST_DIV
        kd = one.reg_d // REG_CONST_DIV
        pv = dif * kp
        dv = (dif - self._sync_old) * kd
        self._sync_old = dif
        self._sync_acc = _bound(self._sync_acc + dif, 900)
        iv = self._sync_acc * ki
        corr = _cdiv(pv + iv + dv, 4)
        for q, speed in ((one, one.target_speed - corr), (two, two.target_speed + corr)):
            speed = _bound(speed, 100)
            if turn != 0:
                speed = _bound(speed, q.target_speed if q.target_speed > 0 else -q.target_speed)
            q.actual_speed = speed

    def _sync_partner(self, p: _Port) -> _Port | None:
        for q in self._ports:
            if q is not p and q.regulation & _REG_SYNC:
                return q
        return None

    def _sync_tacho_limit(self, one: _Port) -> None:
        """Tacho limit of a synchronised pair: with turn 0 either motor reaching its target stops both."""
        two = self._sync_partner(one)
        if two is None:
            return
        if one.turn_param != 0:
            # While turning, the motor that runs the longer way decides and the pair shares its count.
            forward = (two.target_speed >= 0) if one.turn_param > 0 else (one.target_speed >= 0)
            if one.turn_param > 0:
                lead, follow = (two, one) if forward else (one, two)
            else:
                lead, follow = (one, two) if forward else (two, one)
            if (forward and lead.tacho >= lead.to_run) or (not forward and lead.tacho <= lead.to_run):
                one.run_state = two.run_state = _IDLE
                follow.tacho = lead.tacho
                follow.to_run = lead.to_run
        elif one.set_speed > 0:
            if one.tacho >= one.to_run or two.tacho >= two.to_run:
                one.run_state = two.run_state = _IDLE
        elif one.set_speed < 0:
            if one.tacho <= one.to_run or two.tacho <= two.to_run:
                one.run_state = two.run_state = _IDLE

    def _ramp_down_sync(self, i: int, p: _Port) -> None:
        two = self._sync_partner(p) if p.regulation & _REG_SYNC else None
        if two is None or p.turn_param == 0:
            return
        if p.target_speed >= 0:
            if two.actual_speed < 0:
                two.target_speed -= 1
        elif two.actual_speed > 0:
            two.target_speed += 1

    # --- direct commands (§2) ---------------------------------------------------------------------------------
    def SetOutputState(self, msg, ctx):  # noqa: N802 — handlers are named after the commands
        """Store the settings in the port's IO-map record and flag MODE|SPEED|TACHO_LIMIT (fw); 0xFF = all."""
        port = msg.port
        if port == 0xFF:
            targets = self._ports
        elif 0 <= port < OUTPUT_PORTS:
            targets = (self._ports[port],)
        else:
            return Status.OUT_OF_RANGE
        for p in targets:
            p.speed = _s8(msg.power)
            p.mode = msg.mode & 0xFF
            p.reg_mode = msg.regulation_mode & 0xFF
            p.turn = _s8(msg.turn_ratio)
            p.run_state_io = msg.run_state & 0xFF
            p.tacho_limit = msg.tacho_limit_deg & 0xFFFFFFFF
            p.flags |= UPDATE_MODE | UPDATE_SPEED | UPDATE_TACHO_LIMIT
        return codec.SetOutputStateReply()

    def GetOutputState(self, msg, ctx):  # noqa: N802
        """Echo the IO-map settings as last written; RunState and the counters are live (§2)."""
        port = msg.port
        if not 0 <= port < OUTPUT_PORTS:
            return Status.OUT_OF_RANGE
        p = self._ports[port]
        # positional, in the table's field order (the hot query of every control loop: half the cost of keywords):
        # port, power, mode, regulation_mode, turn_ratio, run_state, tacho_limit, tacho_count, block_tacho_count,
        # rotation_count
        return _OUTPUT_STATE(port, p.speed, p.mode, p.reg_mode, p.turn, p.run_state_io, p.tacho_limit,
                             _s32(p.tacho), _s32(p.block), _s32(p.rotation))

    def ResetMotorPosition(self, msg, ctx):  # noqa: N802
        """relative ≠ 0 resets BlockTachoCount, 0 RotationCount; port 0xFF (or any > 2) → 0xC0 (§2)."""
        port = msg.port
        if not 0 <= port < OUTPUT_PORTS:
            return Status.OUT_OF_RANGE
        self._ports[port].flags |= UPDATE_RESET_BLOCK_COUNT if msg.relative else UPDATE_RESET_ROTATION_COUNT
        return codec.ResetMotorPositionReply()

    def UpdateResetCount(self, msg, ctx):  # noqa: N802
        """0x21: reset TachoCount and the cumulative target (see :meth:`_reset_tacho`); bad port → 0xC0."""
        port = msg.port
        if not 0 <= port < OUTPUT_PORTS:
            return Status.OUT_OF_RANGE
        self._ports[port].flags |= UPDATE_RESET_COUNT
        return codec.UpdateResetCountReply()

    # --- program start/stop -----------------------------------------------------------------------------------
    def reset_all(self) -> None:
        """Program start/end (§6): coast all motors and reset all counters, effective at once."""
        for p in self._ports:
            p.speed = 0
            p.mode = 0
            p.reg_mode = 0
            p.turn = 0
            p.run_state_io = _IDLE
            p.tacho_limit = 0
            p.flags = (UPDATE_MODE | UPDATE_SPEED | UPDATE_TACHO_LIMIT | UPDATE_RESET_COUNT
                       | UPDATE_RESET_BLOCK_COUNT | UPDATE_RESET_ROTATION_COUNT)
            self._apply_flags(p)
            p.run_forever = 1
            p.run_state_io = p.run_state

    def port_record(self, port: int) -> _Port:
        """Port ``port``'s IO-map fields and driver state: the program VM's SETOUT/GETOUT act on these, the same
        fields SetOutputState and the IO map use (emulator/vm/ioprops.py)."""
        return self._ports[port]

    # --- observation ------------------------------------------------------------------------------------------
    def observe(self, port: int) -> dict[str, int | bool]:
        """Driver truth of ``port`` for logging/tests: PWM and brake applied, counters, state."""
        p = self._ports[port]
        return {
            "pwm_percent": p.actual_speed,
            "brake": p.brake,
            "tacho_count_deg": p.tacho,
            "block_tacho_count_deg": p.block,
            "rotation_count_deg": p.rotation,
            "tacho_target_deg": p.to_run,
            "run_state": p.run_state,
            "regulation_mode": p.regulation,
            "overloaded": p.overloaded,
            "set_speed": p.set_speed,
            "target_speed": p.target_speed,
            "run_forever": bool(p.run_forever),
        }

    # --- IO map (§3) ------------------------------------------------------------------------------------------
    def _record(self, p: _Port) -> bytes:
        # the s32/s16/s8 wraps of emulator.cint written out as ((x + 2^(n−1)) mod 2^n) − 2^(n−1), the same values
        # (ReadIOMap, the counters' hot query, packs seven of them per port)
        return _RECORD.pack(
            ((p.tacho + 0x80000000) & 0xFFFFFFFF) - 0x80000000, ((p.block + 0x80000000) & 0xFFFFFFFF) - 0x80000000,
            ((p.rotation + 0x80000000) & 0xFFFFFFFF) - 0x80000000, p.tacho_limit & 0xFFFFFFFF,
            ((p.motor_rpm + 0x8000) & 0xFFFF) - 0x8000, p.flags, p.mode, ((p.speed + 0x80) & 0xFF) - 0x80,
            ((p.actual_speed + 0x80) & 0xFF) - 0x80, p.reg_p_io & 0xFF, p.reg_i_io & 0xFF, p.reg_d_io & 0xFF,
            p.run_state_io & 0xFF, p.reg_mode & 0xFF, p.overloaded & 0xFF, ((p.turn + 0x80) & 0xFF) - 0x80,
        )

    def _iomap(self) -> bytes:
        return b"".join(self._record(p) for p in self._ports) + bytes((self._pwn_freq & 0xFF,))

    def read_iomap(self, offset: int, count: int) -> bytes:
        """Bytes ``offset .. offset+count`` of the IO map (the caller checks the bounds, 0x91)."""
        return self._iomap()[offset:offset + count]

    def write_iomap(self, offset: int, data: bytes) -> None:
        """Overwrite IO-map bytes; settings act through the Flags byte at the next pass (module docstring)."""
        image = bytearray(self._iomap())
        end = offset + len(data)
        for n in patch_records(image, offset, data, RECORD_SIZE, len(self._ports)):
            p, lo = self._ports[n], n * RECORD_SIZE
            rec = dict(zip(_RECORD_FIELDS, _RECORD.unpack_from(image, lo)))
            p.flags = rec["Flags"]
            p.mode = rec["Mode"]
            p.speed = rec["Speed"]
            p.reg_p_io = rec["RegPParameter"]
            p.reg_i_io = rec["RegIParameter"]
            p.reg_d_io = rec["RegDParameter"]
            p.run_state_io = rec["RunState"]
            p.reg_mode = rec["RegMode"]
            p.turn = rec["SyncTurnParameter"]
            p.tacho_limit = rec["TachoLimit"]
            p.motor_rpm = rec["MotorRPM"]
        if end > _PWN_FREQ_OFFSET:
            self._pwn_freq = image[_PWN_FREQ_OFFSET]
