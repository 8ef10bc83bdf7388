"""nxt-hil client: talk to a LEGO NXT brick — real (usb://, bt://, serial://, tcp://) or emulated (emu://).

    import hil
    with hil.connect("emu://") as brick:          # or "usb://"
        hil.Motor(brick, "A").turn(50, 360)

Names are imported lazily, so ``import hil`` stays cheap (the pytest plugin relies on it).
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "connect", "aconnect", "Brick", "AsyncBrick", "Motor", "SyncedMotors", "TouchSensor", "LightSensor",
    "SoundSensor", "UltrasonicSensor", "HiTechnicGyro", "AngleSensor", "Mailbox", "ControlLoop", "Recorder",
    "install_signal_handlers",
]

_WHERE = {
    "connect": "brick", "Brick": "brick", "install_signal_handlers": "brick",
    "aconnect": "aio", "AsyncBrick": "aio",
    "Motor": "motor", "SyncedMotors": "motor",
    "TouchSensor": "sensors", "LightSensor": "sensors", "SoundSensor": "sensors", "UltrasonicSensor": "sensors",
    "HiTechnicGyro": "sensors", "AngleSensor": "sensors",
    "Mailbox": "mailbox", "ControlLoop": "loop", "Recorder": "datalog",
}


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'hil' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
