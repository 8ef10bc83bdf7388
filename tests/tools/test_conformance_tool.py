"""tools/conformance.py: runs the conformance suite against a brick URL and writes its report."""

from __future__ import annotations

import importlib.util
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def _tool():
    spec = importlib.util.spec_from_file_location("conformance_tool", REPO / "tools" / "conformance.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_report_on_the_emulator(tmp_path):
    tool = _tool()
    assert tool.main(["--brick", "emu://?link=usb", "--out", str(tmp_path), "-k", "firmware or battery"]) == 0
    text = (tmp_path / "conformance-emu-link-usb.md").read_text()
    assert text.startswith("# NXT protocol conformance — emu://?link=usb")
    counts = text.splitlines()[4]
    passed = int(counts.split()[0])
    assert passed >= 2 and " 0 failed" in counts
    assert "- pass `" in text and "FAIL" not in text
