"""The virtual brick: one entry (telegram bytes in, reply bytes or nothing out) over the firmware modules.

Architecture contract: ``VirtualBrick(config=None, seed=0)`` → ``handle(telegram, link="usb")``, ``tick()`` (one
1 ms firmware pass — output, input, lowspeed, program, ui sleep timer, loader, sound — then one 1 ms physics step),
``run_for(ms)``, ``now_ms``, ``world``, ``observe()``, ``start_realtime()``/``stop_realtime()``,
``on_disconnect(link)``, ``close()``, ``stats`` and ``lock`` (an RLock around handle and tick).

Determinism: one ``numpy.random.Generator`` is seeded once from ``seed`` and handed to everything that draws
random numbers (plants, devices, the Bluetooth address), so two bricks with the same config and seed answer the
same telegrams with the same bytes.
"""

from __future__ import annotations

import inspect
import logging
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from nxt_proto.commands import BY_NAME
from nxt_proto.constants import ModuleId, OutputMode, RunState

from .clock import RealTimeClock, VirtualClock
from .comm import Comm, seeded_bt_address
from .command import CommandModule, Context
from .config import BrickConfig, build_world
from .display import Display
from .flash import FlashStore
from .input import Input
from .iomap import IOMap
from .loader import Loader
from .lowspeed import LowSpeed
from .output import Output
from .physics import MODULE_ID as PHYSICS_MODULE_ID
from .physics import MODULE_NAME as PHYSICS_MODULE_NAME
from .physics import PhysicsIOMap
from .program import RXE_PLACEHOLDER, Program, resolve_factory
from .sound import Sound
from .ui import Ui

__all__ = ["VirtualBrick"]

log = logging.getLogger("emulator.brick")

#: Passes a request waits on every link before its reply leaves (:meth:`VirtualBrick.turnaround_s`).
TURNAROUND_PASSES = 1
#: While the brick is busy, ``run_for`` looks again whether it has become idle after this many ticks.
_TICKS_BETWEEN_IDLE_CHECKS = 8
#: While the brick is not steady, ``run_for`` ticks one pass and asks again this many times, then ticks
#: _TICKS_BETWEEN_IDLE_CHECKS passes between its checks (a regulated ramp, a running program …).
_STEADY_RETRIES = 2
#: (system bit, opcode) of the commands a client polls with, which only read: they cannot give a quiescent brick
#: work, so the real-time brick skips the idle check after them (the pacer would notice within IDLE_REVISIT_MS).
_QUERIES = frozenset((int(c.system), c.opcode) for c in (BY_NAME[name] for name in (
    "GetOutputState", "GetInputValues", "GetBatteryLevel", "KeepAlive", "LSGetStatus", "GetCurrentProgramName",
    "ReadIOMap", "GetFirmwareVersion", "GetDeviceInfo", "BTGetAddress", "PollCommandLength", "GetProperty")))

Tracer = Callable[[str, bytes, int], None]


def _construct(cls, available: dict[str, Any]):
    """Build a firmware module whose constructor takes any of ``available`` by name (world, rng, brick, …)."""
    kwargs = {}
    for name, param in inspect.signature(cls).parameters.items():
        if name in available:
            kwargs[name] = available[name]
        elif param.default is inspect.Parameter.empty and param.kind not in (
                inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD):
            raise TypeError(f"cannot build {cls.__name__}: no value for its parameter {name!r}")
    return cls(**kwargs)


class VirtualBrick:
    """A LEGO NXT brick in software (see the module doc)."""

    def __init__(self, config: BrickConfig | None = None, seed: int = 0,
                 programs: dict[str, Callable] | None = None) -> None:
        self.config = config if config is not None else BrickConfig.default()
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.lock = threading.RLock()
        self._now_ms = 0
        self._advancing = False  # inside run_for/tick: reading now_ms must not try to catch up
        self.tracer: Tracer | None = None
        self.samba = False
        self.power_offs: list[int] = []
        address = self.config.bt_address
        if address is None:
            address = seeded_bt_address(self.rng)
        self.world = build_world(self.config, self.rng)
        self.clock: VirtualClock | RealTimeClock = VirtualClock(self)
        self._realtime: RealTimeClock | None = None

        available = {"world": self.world, "rng": self.rng, "brick": self, "config": self.config,
                     "devices": self.world.devices, "motors": self.world.motors, "battery": self.world.battery}
        self.output = _construct(Output, available)
        self.input = _construct(Input, available)
        available["input"] = self.input
        available["input_module"] = self.input
        self.lowspeed = _construct(LowSpeed, available)
        self.loader = Loader(FlashStore(self.config.flash_dir))
        progs = {name: resolve_factory(spec) for name, spec in self.config.programs.items()}
        progs.update(programs or {})
        self.program = Program(self, progs)
        for name in progs:
            if self.loader.store.get(name) is None:
                self._install_placeholder(name)
        self.comm = Comm(self.config.name, address, self)
        self.sound = Sound(self)
        self.ui = Ui(self.world, self.config.sleep_minutes, self)
        self.display = Display()
        self.iomap = IOMap({
            ModuleId.COMMAND: self.program, ModuleId.OUTPUT: self.output, ModuleId.INPUT: self.input,
            ModuleId.LOWSPEED: self.lowspeed,
            ModuleId.SOUND: self.sound, ModuleId.LOADER: self.loader, ModuleId.DISPLAY: self.display,
            ModuleId.UI: self.ui, ModuleId.BUTTON: self.ui.buttons,
        })
        self.physics = PhysicsIOMap(self)  # the world's knobs over the wire (emulator/physics.py)
        self.iomap.attach(PHYSICS_MODULE_ID, PHYSICS_MODULE_NAME, self.physics)
        self.modules = [self.output, self.input, self.lowspeed, self.loader, self.program, self.comm, self.sound,
                        self.ui, self.iomap]
        self.command = CommandModule(self.modules, self)
        if self.command.missing:
            names = ", ".join(c.name for c in self.command.missing)
            raise RuntimeError(f"no firmware module handles: {names}")
        #: telegrams in / replies out / dropped / unknown_opcode / short / internal_errors / program_errors
        self.stats = self.command.stats
        self.stats["program_errors"] = 0
        self._step = self.world.step
        # the order of the firmware's 1 ms pass
        ticked = [m for m in (self.output, self.input, self.lowspeed, self.program, self.ui, self.loader,
                              self.sound) if hasattr(m, "tick")]
        self._ticks = [m.tick for m in ticked]
        # Idle passes (docs/architecture.md, "Idle passes"): every ticked module and every plant says how many
        # passes ahead change nothing but time counters; a module that cannot tell keeps the brick ticking.
        self._idle_checks = [getattr(m, "idle_ms", None) for m in ticked]
        self._skips = [m.skip for m in ticked if hasattr(m, "skip")]
        self._can_idle = all(self._idle_checks) and all(hasattr(p, "idle") for p in self.world.plants)
        # Steady stretches (docs/architecture.md, "Steady passes"): a module that is not idle may still know that
        # the next passes only count (motors at a held PWM, a sensor read whose value only the last pass keeps);
        # such a stretch runs as held passes (module counters, the world's held steps) and one ordinary last pass.
        # A module without steady_ms holds only while idle (idle_ms, its skip).  Only on the virtual clock: a brick on
        # the real-time clock ticks its steady passes (it runs about one pass per wall ms anyway, and a served brick
        # that held them failed the served sysid lab in 6 of 11 runs at load 3-5 — identified gain 10-35 % high; 6 of 6
        # passed on a quiet host — for a reason not found: the same telegrams and run_for calls on the virtual clock
        # give the bits of ticking, test_batch.py).
        # the output module first: pending updates (a new PWM) are what most often keeps a pass from holding
        self._steady_checks = [m.steady_ms for m in ticked if hasattr(m, "steady_ms")]
        self._steady_idle = [m.idle_ms for m in ticked if not hasattr(m, "steady_ms") and hasattr(m, "idle_ms")]
        self._holds = [getattr(m, "hold", None) or m.skip for m in ticked if hasattr(m, "hold") or hasattr(m, "skip")]
        self._can_hold = (len(self._steady_checks) + len(self._steady_idle) == len(ticked)
                          and hasattr(self.world, "advance_held"))
        # The idle horizon (run_for): brick ms before which every pass is known idle, or -1.  Kept only while the
        # brick is on the real-time clock, where telegrams and passes are all that change it (a served brick): each
        # request then catches the brick up by a pass, and the horizon makes that O(1) instead of asking every
        # module again.  A telegram that may give work, a ticked pass, SAM-BA and idle_changed() forget it.
        self._idle_until = -1
        self._keep_horizon = False

    def _install_placeholder(self, name: str) -> None:
        status, handle = self.loader.open_write(name, len(RXE_PLACEHOLDER), "internal")
        if status:
            raise RuntimeError(f"cannot create program file {name!r} in flash: status 0x{status:02X}")
        self.loader.write(handle, RXE_PLACEHOLDER)
        self.loader.close(handle)

    # -- the one entry ----------------------------------------------------------------------------------
    def handle(self, telegram: bytes, link: str = "usb") -> bytes | None:
        """Run one request telegram (reference §1) and return the reply telegram, or None."""
        with self.lock:
            rt = self._realtime
            if rt is not None and rt.active and rt.wall() >= rt.due_at:
                rt.catch_up()  # the telegram meets the brick where the wall clock has brought it
            now = self._now_ms
            tracer = self.tracer
            if tracer is not None:
                tracer("in", bytes(telegram), now)
            if self.samba:
                return None
            reply = self.command.handle(telegram, link, now)
            if tracer is not None and reply is not None:
                tracer("out", reply, now)
            if len(telegram) < 2 or (telegram[0] & 1, telegram[1]) not in _QUERIES:
                self._idle_until = -1  # it may have given the brick work
                if (rt is not None and rt.active and not rt.busy and self._can_idle and self.idle_ms() <= 0):
                    rt.poke()  # the telegram gave a quiescent brick work: the pacer ticks it from now on
            return reply

    def turnaround_s(self) -> float:
        """The firmware's turnaround for a request a link has just had handled (reference §1: the command module
        takes a request in its next 1 ms pass and answers in that pass), so no brick answers in microseconds,
        whatever the link.  Every link calls it right after :meth:`handle` and holds the reply back by the result.

        On the real-time clock: the wall seconds until the brick's next pass (0 < s ≤ 0.001), which the link
        waits.  On the virtual clock: the brick runs that pass now (brick time + 1 ms; the request's own effects
        take hold in it) and the result is 0 — it costs no wall time.  :meth:`handle` itself stays immediate (the
        firmware modules' tests and the conformance checks call it between passes)."""
        with self.lock:
            rt = self._realtime
            if rt is not None and rt.active:
                return max(0.0, rt.due_at - rt.wall())
            if not self._advancing:  # a program or test double calling from inside a pass: no nested pass
                self.run_for(TURNAROUND_PASSES)
            return 0.0

    # -- time -------------------------------------------------------------------------------------------
    @property
    def now_ms(self) -> int:
        """Brick time in ms (on the real-time clock, first caught up to the wall clock)."""
        rt = self._realtime
        if rt is not None and rt.active and not self._advancing and rt.wall() >= rt.due_at:
            rt.catch_up()
        return self._now_ms

    def tick(self) -> None:
        """One firmware pass, then one 1 ms physics step."""
        with self.lock:
            advancing, self._advancing = self._advancing, True
            try:
                self._pass()
            finally:
                self._advancing = advancing

    def _pass(self) -> None:
        # tick() without the lock and the flag: run_for holds both for all its passes
        now = self._now_ms
        if not self.samba:
            for t in self._ticks:
                t(now)
        self._step(0.001)
        self._now_ms = now + 1

    def run_for(self, ms: int) -> None:
        """Advance ``ms`` passes.  Stretches of idle passes (:meth:`idle_ms`) are skipped in one step that
        advances only what depends on time — the modules' counters, the world's clock and battery, ``now_ms`` —
        with the same result as ticking through them (tests/emulator/test_idle.py compares every observable)."""
        left = int(ms)
        if left <= 0:
            return
        with self.lock:
            world = self.world
            if self._idle_until >= self._now_ms + left and not (world._events or world._schedules):
                self._skip(left)  # within the idle horizon (a served brick caught up by each request): O(1)
                return
            advancing, self._advancing = self._advancing, True
            try:
                tick = self._pass
                can_idle = self._can_idle
                misses = 0 if self._can_hold and not self._keep_horizon else _STEADY_RETRIES
                while left > 0:
                    if not can_idle:
                        ahead = 0
                    elif self._idle_until > self._now_ms and not (world._events or world._schedules):
                        ahead = self._idle_until - self._now_ms  # the horizon still holds (see __init__)
                    else:
                        ahead = self._idle_passes()
                        if self._keep_horizon and ahead > 0:
                            self._idle_until = self._now_ms + ahead
                    if ahead > 0:
                        n = ahead if ahead < left else left
                        self._skip(n)
                        left -= n
                        continue
                    self._idle_until = -1
                    if left > 1 and misses < _STEADY_RETRIES:
                        h = self._steady_passes(left)
                        if h > 1:
                            self._hold(h)
                            left -= h
                            misses = 0
                            continue
                        misses += 1
                        n = 1  # a pass often ends what keeps the brick from steady (pending updates, a new PWM)
                    else:
                        n = left if left < _TICKS_BETWEEN_IDLE_CHECKS else _TICKS_BETWEEN_IDLE_CHECKS
                        if misses and self._can_hold:
                            misses = _STEADY_RETRIES - 1  # one check after each batch of ticks
                    for _ in range(n):
                        tick()
                    left -= n
            finally:
                self._advancing = advancing

    def _steady_passes(self, limit: int) -> int:
        """``h`` ≤ ``limit``: the next ``h`` passes may run as ``h − 1`` held passes and one ordinary pass
        (:meth:`_hold`); 1 when they may not.  Every module and the world must agree, and the held passes' random
        draws must keep the order ticking gives them: only one port's device may draw, and then no plant."""
        if self.samba:
            return 1
        h = limit
        now = self._now_ms
        for check in self._steady_checks:
            k = check(now)
            if k < h:
                if k < 2:
                    return 1
                h = k
        for check in self._steady_idle:  # idle passes, then the ordinary one
            k = check(now) + 1
            if k < h:
                if k < 2:
                    return 1
                h = k
        world = self.world
        h = world.steady_steps(h)  # the step of a timed event is the ordinary one
        if h < 2:
            return 1
        if world.draws_per_step() != 0 and self.input.drawing_ports():
            return 1  # the plants' draws and a sensor's would come in another order
        return h

    def _hold(self, h: int) -> None:
        """``h − 1`` held passes — each module advances its counters (``hold``/``skip``), the devices skip the
        readings nobody sees, the world steps with the motors driven as the output module drives them — then one
        ordinary pass, which reads the encoders and sensors and brings every counter up to date.  The result is
        the one of ticking ``h`` passes (tests/emulator/test_batch.py compares every observable)."""
        now = self._now_ms
        m = h - 1
        drives = self.output.held_drives()
        for hold in self._holds:
            hold(m, now)
        self.world.advance_held(m, 0.001, drives)
        self._now_ms = now + m
        self._pass()

    def idle_ms(self) -> int:
        """How many passes from now provably change nothing but time counters (0: the next pass is needed).
        Always asks every module and plant afresh."""
        with self.lock:
            if not self._can_idle:
                return 0
            ahead = self._idle_passes()
            self._idle_until = self._now_ms + ahead if self._keep_horizon and ahead > 0 else -1
            return ahead

    def idle_changed(self) -> None:
        """Something changed the brick or its world other than by a telegram or a pass (a direct call on a module
        or a plant while the brick is on the real-time clock): forget the idle horizon, so the next pass asks."""
        with self.lock:
            self._idle_until = -1

    def _idle_passes(self) -> int:
        now = self._now_ms
        ahead = self.world.idle_steps(not self.samba, 0.001)
        if ahead <= 0 or self.samba:  # in SAM-BA no firmware pass runs: the world alone decides
            return ahead
        for check in self._idle_checks:
            n = check(now)
            if n <= 0:
                return 0
            if n < ahead:
                ahead = n
        return ahead

    def _skip(self, n: int) -> None:
        now = self._now_ms
        if not self.samba:
            for skip in self._skips:
                skip(n, now)
        self.world.skip(n, 0.001)
        self._now_ms = now + n

    def start_realtime(self) -> None:
        """Pace the ticks to the wall clock (``time.perf_counter``): caught up on demand and by the process's
        pacer thread (:class:`emulator.clock.RealTimeClock`)."""
        if self._realtime is None:
            self._realtime = RealTimeClock(self)
        self.clock = self._realtime
        with self.lock:
            self._keep_horizon = True
            self._idle_until = -1
        self._realtime.start()

    def stop_realtime(self) -> None:
        if self._realtime is not None:
            self._realtime.stop()
        self.clock = VirtualClock(self)
        with self.lock:
            self._keep_horizon = False
            self._idle_until = -1

    @property
    def realtime(self) -> bool:
        return self._realtime is not None and self._realtime.running

    # -- events -----------------------------------------------------------------------------------------
    def on_disconnect(self, link: str) -> None:
        """A link went away: close the file handles opened over it (§4)."""
        with self.lock:
            self.loader.on_disconnect(link)

    def coast_all(self) -> None:
        """SetOutputState(all ports, power 0, coast, IDLE) through the output module's own handler."""
        from nxt_proto import codec

        msg = codec.SetOutputState(port=0xFF, power=0, mode=int(OutputMode.IDLE), regulation_mode=0, turn_ratio=0,
                                   run_state=int(RunState.IDLE), tacho_limit_deg=0)
        self.output.SetOutputState(msg, Context("internal", self._now_ms, self))

    def power_off(self, now_ms: int) -> None:
        """The sleep timer expired: stop the program and coast the motors; the brick keeps answering."""
        self.power_offs.append(now_ms)
        log.info("brick %s: sleep timer expired at %d ms (motors coast, program stopped)", self.comm.name, now_ms)
        if self.program.running is not None:
            self.program.stop()
        self.coast_all()

    def enter_samba(self) -> None:
        """Boot (§3): the brick leaves the firmware for the SAM-BA bootloader and answers nothing more."""
        self.coast_all()
        self.samba = True
        self._idle_until = -1

    def leave_samba(self) -> None:
        """As if the firmware had been re-flashed and the brick rebooted (state is kept)."""
        self.samba = False
        self._idle_until = -1

    def observe(self) -> dict[str, float]:
        """Plant truth for logging (``world.observe()`` plus the brick's time)."""
        with self.lock:
            out = self.world.observe()
            out["brick_ms"] = float(self.now_ms)
            return out

    def close(self) -> None:
        """Leave the real-time clock and flush the flash."""
        self.stop_realtime()
        with self.lock:
            self.loader.flush()

    def __enter__(self) -> VirtualBrick:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<VirtualBrick {self.comm.name!r} {self.comm.bt_address} t={self.now_ms} ms>"
