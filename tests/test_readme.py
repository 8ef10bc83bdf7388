"""The README's promises: its first commands and its five-line controller (run here on emu://)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def test_readme_begins_with_the_two_commands():
    blocks = re.findall(r"```sh\n(.*?)\n```", README, flags=re.S)
    assert blocks[0].strip().endswith("nxt-hil demo --out out")
    assert blocks[1].strip().endswith("pip install -e '.[test]' && python -m pytest -q")
    ci = (Path(__file__).resolve().parents[1] / ".ci" / "run").read_text()
    assert blocks[1].strip() in ci  # CI runs exactly the README's test command


def test_readme_controller_runs_unchanged_on_the_emulator(monkeypatch, capsys):
    code = re.search(r"## One controller, any brick.*?```python\n(.*?)\n```", README, flags=re.S).group(1)
    monkeypatch.setattr(sys, "argv", ["controller.py", "emu://"])
    ns: dict = {}
    exec(compile(code, "README.md", "exec"), ns)  # noqa: S102 - our own README
    y = ns["result"].recorder["y"]
    assert len(y) == 200
    assert abs(y[-1] - 360) <= 10  # the PID brought motor A to its 360° setpoint
    assert "0 overruns" in capsys.readouterr().out
