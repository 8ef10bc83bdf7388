"""The NXT firmware emulator: ``VirtualBrick`` answers telegrams like a brick running LEGO firmware 1.29.

See docs/emulator.md for the modules and docs/deviations.md for every place it deliberately differs.
"""

from .brick import VirtualBrick
from .config import BrickConfig

__all__ = ["VirtualBrick", "BrickConfig"]
