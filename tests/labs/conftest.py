"""Shared runs of the DC-motor labs (short records, virtual time)."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.labs import sysid


@pytest.fixture(scope="session")
def sysid_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("sysid")
    return out, sysid.run("emu://", out, duration_s=8.0, seed=1)
