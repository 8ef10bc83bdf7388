"""Everything physical behind the brick: battery, the motors on the output ports, plants, timed events."""

from __future__ import annotations

import heapq
from collections.abc import Callable, Iterable, Mapping
from typing import Protocol, runtime_checkable

from emulator.plants.battery import Battery, BatteryParams
from emulator.plants.motor import MotorParams, MotorPlant, MotorPort, TorqueSchedule

#: Current of the brick itself (ARM, AVR, display, Bluetooth idle), drawn from the battery at all times.
#: ~0.1 A: Hurbain measured 60–120 mA for an idle NXT with display on (philohome.com, NXT power).
QUIESCENT_CURRENT_A = 0.1
#: What :meth:`World.idle_steps` answers when no step ahead is needed.
IDLE_FOREVER_STEPS = 1 << 62


@runtime_checkable
class Plant(Protocol):
    """Something the world steps: it may own motors on output ports."""

    def step(self, dt_s: float, vbat_mv: float) -> None: ...

    def motor_ports(self) -> dict[int, MotorPort]: ...


class FreeMotors:
    """Motors with nothing but their own hub on the shaft (the seed's bench set-up)."""

    def __init__(self, motors: Mapping[int, MotorPlant]) -> None:
        self.motors = dict(motors)
        self._list = list(self.motors.values())

    def step(self, dt_s: float, vbat_mv: float) -> None:
        for m in self._list:
            m.step(dt_s, vbat_mv)

    def motor_ports(self) -> dict[int, MotorPort]:
        return dict(self.motors)

    def idle(self, driven: bool = True, dt_s: float = 0.001) -> bool:
        return all(m.idle(driven, dt_s) for m in self._list)

    @property
    def draws_per_step(self) -> int:
        return sum(m.draws_per_step for m in self._list)


class World:
    """The physical world. ``step(dt_s)`` steps every plant with the battery's terminal voltage, then the
    battery with the sum of the motors' supply currents plus the brick's quiescent current.

    Args:
        battery: the pack (default: fresh ``BatteryParams()``).
        plants: plants to step, in order; their ``motor_ports()`` fill ``motors`` (a port used twice is an
            error).
        devices: what sits on the input ports 0..3 (e.g. a ``HiTechnicGyro``), for the firmware's input
            module.
        quiescent_current_a: brick current besides the motors.
    """

    def __init__(
        self,
        battery: Battery | None = None,
        plants: Iterable[Plant] = (),
        devices: Mapping[int, object] | None = None,
        quiescent_current_a: float = QUIESCENT_CURRENT_A,
    ) -> None:
        self.battery = battery if battery is not None else Battery(BatteryParams())
        self.plants: list[Plant] = list(plants)
        self.devices: dict[int, object] = dict(devices or {})
        self.quiescent_current_a = quiescent_current_a
        self.motors: dict[int, MotorPort] = {}
        for plant in self.plants:
            for port, motor in plant.motor_ports().items():
                if port in self.motors:
                    raise ValueError(f"output port {port} has two motors: {plant!r} and an earlier plant")
                if port not in (0, 1, 2):
                    raise ValueError(f"output port {port} of {plant!r}: the NXT has ports 0..2 (A..C)")
                self.motors[port] = motor
        self._motor_list = list(self.motors.values())
        self.t_s = 0.0
        self._events: list[tuple[float, int, Callable[[], object]]] = []
        self._seq = 0
        self._schedules: list[tuple[MotorPlant, TorqueSchedule]] = []
        # advance_held's one-loop path: a world of one plant that can run held steps itself (the NXTway-GS robot)
        self._held_plant = None
        self._held_left_first = True
        if len(self.plants) == 1 and hasattr(self.plants[0], "run_held") and hasattr(self.plants[0], "step_alone"):
            plant = self.plants[0]
            mine = [getattr(plant, "left", None), getattr(plant, "right", None)]
            if sorted(map(id, self._motor_list)) == sorted(map(id, mine)):
                self._held_plant = plant
                self._held_left_first = self._motor_list[0] is mine[0]

    @classmethod
    def default(cls, rng=None, motor_params: MotorParams | None = None,
                battery_params: BatteryParams | None = None) -> World:
        """Three free motors on A, B, C and a fresh battery."""
        motors = {port: MotorPlant(motor_params, rng) for port in (0, 1, 2)}
        return cls(Battery(battery_params), [FreeMotors(motors)])

    @classmethod
    def from_plants(cls, plants: Iterable[Plant], battery: Battery | None = None,
                    devices: Mapping[int, object] | None = None, rng=None,
                    motor_params: MotorParams | None = None, fill_free_ports: bool = False,
                    quiescent_current_a: float = QUIESCENT_CURRENT_A) -> World:
        """A world of ``plants``; with ``fill_free_ports`` the unused output ports get free motors."""
        plants = list(plants)
        if fill_free_ports:
            used = {port for plant in plants for port in plant.motor_ports()}
            free = {port: MotorPlant(motor_params, rng) for port in (0, 1, 2) if port not in used}
            if free:
                plants.append(FreeMotors(free))
        return cls(battery, plants, devices, quiescent_current_a)

    # --- events ---------------------------------------------------------------------------------------
    def schedule(self, t_s: float, fn: Callable[[], object]) -> None:
        """Call ``fn()`` at the start of the first step that begins at or after ``t_s`` (FIFO on ties)."""
        heapq.heappush(self._events, (float(t_s), self._seq, fn))
        self._seq += 1

    def add_torque_schedule(self, port: int, schedule: TorqueSchedule) -> None:
        """Let ``schedule`` drive the external torque of the motor on ``port`` (must be a ``MotorPlant``)."""
        motor = self.motors.get(port)
        if not isinstance(motor, MotorPlant):
            raise ValueError(f"output port {port}: torque schedules need a MotorPlant there, found {motor!r}")
        self._schedules.append((motor, schedule))

    # --- time -----------------------------------------------------------------------------------------
    def step(self, dt_s: float) -> None:
        t = self.t_s
        events = self._events
        while events and events[0][0] <= t + 1e-9:
            heapq.heappop(events)[2]()
        plant = self._held_plant
        if plant is not None and not self._schedules and len(self.plants) == 1:
            # one plant that steps with the battery itself (the NXTway-GS robot): the same float operations
            plant.step_alone(dt_s, self.battery, self.quiescent_current_a, self._held_left_first)
            self.t_s = t + dt_s
            return
        for motor, sched in self._schedules:
            sched.apply(motor, t)
        vbat = self.battery.voltage_mv
        for plant in self.plants:
            plant.step(dt_s, vbat)
        current = self.quiescent_current_a
        for m in self._motor_list:
            current += m.supply_current_a
        self.battery.step(dt_s, current)
        self.t_s = t + dt_s

    def idle_steps(self, driven: bool = True, dt_s: float = 0.001) -> int:
        """How many steps of ``dt_s`` provably change nothing but ``t_s`` and the battery (see :meth:`skip`):
        0 with a timed event or torque schedule, or a plant that is not idle or cannot tell (no ``idle``); else
        unlimited.  ``driven``: the firmware drives the motors before every step (else the brick is in SAM-BA)."""
        if self._events or self._schedules:
            return 0
        for plant in self.plants:
            idle = getattr(plant, "idle", None)
            if idle is None or not idle(driven, dt_s):
                return 0
        return IDLE_FOREVER_STEPS

    def skip(self, n: int, dt_s: float) -> None:
        """``n`` idle steps at once (:meth:`idle_steps` > 0): the same float operations on the time and the
        battery as ``n`` calls of :meth:`step`, nothing else (the plants are at a fixed point)."""
        current = self.quiescent_current_a
        for m in self._motor_list:
            current += m.supply_current_a
        battery = self.battery
        if battery.params.discharge_mv_per_as and current > 0.0:
            for _ in range(n):
                battery.step(dt_s, current)
        else:
            battery.step(dt_s, current)  # sets current_a; the charge does not move
        t = self.t_s
        for _ in range(n):
            t += dt_s
        self.t_s = t

    # --- held steps: the firmware's steady passes (VirtualBrick.run_for, docs/architecture.md) ----------------
    def steady_steps(self, limit: int, dt_s: float = 0.001) -> int:
        """How many of the next ``limit`` steps may run as held steps and one ordinary last step: ``h`` such that
        no timed event is due in the first ``h − 1`` steps (the ``h``-th may run one: it is an ordinary
        :meth:`step`).  The float clock is advanced exactly as :meth:`step` advances it."""
        events = self._events
        if not events:
            return limit
        due = events[0][0]
        t = self.t_s
        k = 0
        while k < limit - 1 and not due <= t + 1e-9:
            t += dt_s
            k += 1
        return k + 1

    def draws_per_step(self) -> int | None:
        """Random numbers the plants draw in one step (None: a plant that cannot tell, counted as drawing)."""
        total = 0
        for plant in self.plants:
            n = getattr(plant, "draws_per_step", None)
            if n is None:
                return None
            total += n
        return total

    def advance_held(self, n: int, dt_s: float, drives) -> None:
        """``n`` steps as ``n`` × (every motor in ``drives`` — ``(motor, pwm, brake)`` — driven with its command, then
        :meth:`step`) would run them, for a stretch without timed events (:meth:`steady_steps`): the same float
        operations, so the same plants, battery and clock.  A world of one plant with ``run_held`` (the NXTway-GS
        robot) runs them in that plant's own loop; any other world steps as usual, without the firmware's pass."""
        if n <= 0:
            return
        plant = self._held_plant
        if plant is not None and not self._schedules and len(self.plants) == 1:
            plant.run_held(n, dt_s, drives, self.battery, self.quiescent_current_a, self._held_left_first)
            t = self.t_s
            for _ in range(n):
                t += dt_s
            self.t_s = t
            return
        step = self.step
        for _ in range(n):
            for motor, pwm, brake in drives:
                motor.drive(pwm, brake)
            step(dt_s)

    def run(self, duration_s: float, dt_s: float = 0.001) -> None:
        """Step ``round(duration_s / dt_s)`` times."""
        for _ in range(round(duration_s / dt_s)):
            self.step(dt_s)

    def observe(self) -> dict[str, float]:
        """Plant truth for logging: flat ``name → float``; motor keys are ``m<port>_...``."""
        out: dict[str, float] = {
            "t_s": self.t_s,
            "battery_mv": self.battery.voltage_mv,
            "battery_current_a": self.battery.current_a,
        }
        for port, m in sorted(self.motors.items()):
            out[f"m{port}_angle_deg"] = m.angle_deg
            out[f"m{port}_speed_deg_per_s"] = m.speed_deg_per_s
            out[f"m{port}_encoder_counts"] = float(m.encoder_counts)
            out[f"m{port}_pwm_percent"] = float(m.applied_pwm_percent)
            out[f"m{port}_current_a"] = m.current_a
            load = getattr(m, "load_angle_deg", None)
            if load is not None:
                out[f"m{port}_load_angle_deg"] = load
        for i, plant in enumerate(self.plants):
            obs = getattr(plant, "observe", None)
            if obs is not None:
                for k, v in obs().items():
                    out[f"p{i}_{k}"] = float(v)
        return out
