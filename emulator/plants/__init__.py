"""Physical plant models of the emulator: motors, battery, NXTway-GS, cart-pendulum, sensor signals.

Everything here is pure, deterministic Python: time only moves when ``step(dt_s, ...)`` is called and every
random source is a ``numpy.random.Generator`` passed in. See ``docs/plants.md`` for equations and sources.
"""

from emulator.plants.battery import Battery, BatteryParams
from emulator.plants.cart import CartPendulumParams, CartPendulumPlant
from emulator.plants.motor import (
    MotorParams,
    MotorPlant,
    MotorPort,
    TorqueSchedule,
    analytic_step_response,
    linearised_tf,
    vmax_v,
)
from emulator.plants.nxtway import NxtwayParams, NxtwayPlant, linearise
from emulator.plants.sensors import HiTechnicGyro
from emulator.plants.world import Plant, World

__all__ = [
    "Battery",
    "BatteryParams",
    "CartPendulumParams",
    "CartPendulumPlant",
    "HiTechnicGyro",
    "MotorParams",
    "MotorPlant",
    "MotorPort",
    "NxtwayParams",
    "NxtwayPlant",
    "Plant",
    "TorqueSchedule",
    "World",
    "analytic_step_response",
    "linearise",
    "linearised_tf",
    "vmax_v",
]
