"""The seed's DC-motor labs (sections 2.1–2.4) and the demo, each ``run(brick_url, out_dir, **options) -> dict``.

| lab | module | seed |
|---|---|---|
| ``pid-observe`` | :mod:`hil.labs.pid_observe` | 2.1 the firmware's speed regulation under friction |
| ``pid-position`` | :mod:`hil.labs.pid_position` | 2.2 host position PID, Z-N / T-L tuning, dead zone |
| ``sysid`` | :mod:`hil.labs.sysid` | 2.3 PRBS, ``tfest``, validation, verification |
| ``model-pid`` | :mod:`hil.labs.model_pid` | 2.4 PID designed on the identified model |
| ``nxtway`` | :mod:`hil.labs.nxtway` | 4 NXTway-GS balancing robot, LQR servo on the brick or from the PC |
| ``cart`` | :mod:`hil.labs.cart` | 6 pendulum on a cart, sway-minimising cart control |

Every lab writes ``summary.json``, CSV logs and PNG figures into its output directory and prints a short table.
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["LABS", "lab_module"]

#: CLI name → module (imported on demand, so ``nxt-hil --help`` stays fast).
LABS: dict[str, str] = {
    "pid-observe": "hil.labs.pid_observe",
    "pid-position": "hil.labs.pid_position",
    "sysid": "hil.labs.sysid",
    "model-pid": "hil.labs.model_pid",
    "nxtway": "hil.labs.nxtway",
    "cart": "hil.labs.cart",
}


def lab_module(name: str) -> ModuleType:
    try:
        return importlib.import_module(LABS[name])
    except KeyError:
        raise ValueError(f"unknown lab {name!r}; labs: {', '.join(LABS)}") from None
