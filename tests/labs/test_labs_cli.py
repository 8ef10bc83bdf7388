"""``nxt-hil lab`` and ``nxt-hil demo`` through hil.cli."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil import cli


def test_lab_command_writes_summary_and_prints_a_table(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    code = cli.main(["lab", "sysid", "--brick", "emu://", "--out", str(tmp_path), "--duration", "5", "--seed", "4",
                     "--link", "usb"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "DC gain" in printed and "summary.json" in printed
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["brick"] == "emu://" and s["options"]["link"] == "usb" and "plant" in s


def test_unknown_lab_is_a_usage_error(capsys: pytest.CaptureFixture) -> None:
    assert cli.main(["lab", "no-such-lab"]) == 2


def test_demo_short_writes_index_html(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert cli.main(["demo", "--out", str(tmp_path), "--short"]) == 0
    index = (tmp_path / "index.html").read_text()
    assert "sysid/verification.png" in index and "model-pid/bode.png" in index
    for src in index.split("src='")[1:]:
        assert (tmp_path / src.split("'")[0]).is_file()
    assert "model-pid: overshoot predicted / measured" in capsys.readouterr().out
