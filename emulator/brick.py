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
from .program import RXE_PLACEHOLDER, Program, resolve_factory
from .sound import Sound
from .ui import Ui

__all__ = ["VirtualBrick"]

log = logging.getLogger("emulator.brick")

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
        self.now_ms = 0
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
            ModuleId.OUTPUT: self.output, ModuleId.INPUT: self.input, ModuleId.LOWSPEED: self.lowspeed,
            ModuleId.SOUND: self.sound, ModuleId.LOADER: self.loader, ModuleId.DISPLAY: self.display,
            ModuleId.UI: self.ui,
        })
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
        self._ticks = [m.tick for m in (self.output, self.input, self.lowspeed, self.program, self.ui,
                                        self.loader, self.sound) if hasattr(m, "tick")]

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
            tracer = self.tracer
            if tracer is not None:
                tracer("in", bytes(telegram), self.now_ms)
            if self.samba:
                return None
            reply = self.command.handle(telegram, link, self.now_ms)
            if tracer is not None and reply is not None:
                tracer("out", reply, self.now_ms)
            return reply

    # -- time -------------------------------------------------------------------------------------------
    def tick(self) -> None:
        """One firmware pass, then one 1 ms physics step."""
        with self.lock:
            now = self.now_ms
            if not self.samba:
                for t in self._ticks:
                    t(now)
            self._step(0.001)
            self.now_ms = now + 1

    def run_for(self, ms: int) -> None:
        with self.lock:
            tick = self.tick
            for _ in range(int(ms)):
                tick()

    def start_realtime(self) -> None:
        """Tick from a daemon thread paced to the wall clock (``time.perf_counter``)."""
        if self._realtime is None:
            self._realtime = RealTimeClock(self)
        self.clock = self._realtime
        self._realtime.start()

    def stop_realtime(self) -> None:
        if self._realtime is not None:
            self._realtime.stop()
        self.clock = VirtualClock(self)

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
        self.output.SetOutputState(msg, Context("internal", self.now_ms, self))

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

    def leave_samba(self) -> None:
        """As if the firmware had been re-flashed and the brick rebooted (state is kept)."""
        self.samba = False

    def observe(self) -> dict[str, float]:
        """Plant truth for logging (``world.observe()`` plus the brick's time)."""
        with self.lock:
            out = self.world.observe()
            out["brick_ms"] = float(self.now_ms)
            return out

    def close(self) -> None:
        """Stop the real-time thread and flush the flash."""
        self.stop_realtime()
        with self.lock:
            self.loader.flush()

    def __enter__(self) -> VirtualBrick:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<VirtualBrick {self.comm.name!r} {self.comm.bt_address} t={self.now_ms} ms>"
