"""Shared test configuration: a deterministic Hypothesis profile, and no Hypothesis files inside the repository.

``ci`` (the default): derandomised — every run draws the same examples, so a failure reproduces by re-running —
with no example database and no deadline (timing never decides a result).  ``explore`` draws fresh random
examples for a local bug hunt: ``HYPOTHESIS_PROFILE=explore python -m pytest tests/proto``.  Hypothesis' own
caches go to ``HYPOTHESIS_STORAGE_DIRECTORY`` or the system temporary directory, never to ``.hypothesis/`` here.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from hypothesis import settings
from hypothesis.configuration import set_hypothesis_home_dir

if not os.environ.get("HYPOTHESIS_STORAGE_DIRECTORY"):
    set_hypothesis_home_dir(Path(tempfile.gettempdir()) / "nxt-hil-hypothesis")

settings.register_profile("ci", derandomize=True, database=None, deadline=None, print_blob=True)
settings.register_profile("explore", derandomize=False, database=None, deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
