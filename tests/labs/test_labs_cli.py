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


def test_lab_nxtway_and_cart_are_lab_subcommands(tmp_path: Path) -> None:
    import json

    assert cli.main(["lab", "nxtway", "--brick", "emu://", "--mode", "on-brick", "--duration", "3", "--no-push",
                     "--out", str(tmp_path / "nx")]) == 0
    s = json.loads((tmp_path / "nx" / "summary.json").read_text())
    assert s["mode"] == "on-brick" and s["balanced"] is True and s["max_abs_pitch_deg"] < 3
    assert len(s["gains"]["k_f"]) == 4
    assert cli.main(["lab", "cart", "--out", str(tmp_path / "cart")]) == 0
    c = json.loads((tmp_path / "cart" / "summary.json").read_text())
    assert c["lab"] == "cart"
