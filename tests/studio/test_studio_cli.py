"""``nxt-hil studio`` as a user starts it: a subprocess, its ready file, the page over HTTP, SIGTERM."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
import urllib.request

import pytest

pytest.importorskip("bokeh", reason="the studio needs bokeh: pip install -e '.[studio]'")

from hil.cli import main  # noqa: E402
from hil.studio.server import StudioServer, is_loopback  # noqa: E402


def test_studio_serves_and_stops_on_sigterm(tmp_path):
    ready = tmp_path / "ready.json"
    proc = subprocess.Popen([sys.executable, "-m", "hil.cli", "studio", "--brick", "emu://", "--port", "0",
                             "--ready-file", str(ready)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not ready.exists():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no ready file"
            time.sleep(0.05)
        url = json.loads(ready.read_text())["url"]
        assert url.startswith("http://127.0.0.1:") and url.endswith("/")
        page = urllib.request.urlopen(url, timeout=60).read().decode()
        assert "NXT studio" in page
        csv = urllib.request.urlopen(url + "scope.csv", timeout=60).read().decode()
        assert csv.startswith("t_s,A.rotation_deg")
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert f"emu:// at {url}" in out


def test_bad_options_are_refused_with_exit_2(capsys):
    assert main(["studio", "--brick", "emu://?nope=1"]) == 2
    assert "nope" in capsys.readouterr().err
    assert main(["studio", "--port", "-1"]) == 2


def test_off_loopback_gets_a_token_and_an_empty_one_is_refused():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.2")
    assert StudioServer(None, None, host="0.0.0.0").token
    assert StudioServer(None, None).token is None
    assert StudioServer(None, None, token="s3cret").token == "s3cret"
    with pytest.raises(ValueError, match="needs a token"):
        StudioServer(None, None, host="0.0.0.0", token="")


def test_open_shows_the_page_and_a_bluetooth_brick_is_said_to_be_slow(monkeypatch, capsys, tmp_path):
    """``--open`` hands the page's address to the default browser; on a Bluetooth link the studio says, on the page
    and on stderr, that it polls slowly (≈ 16 requests/s)."""
    import argparse
    import webbrowser

    from hil.studio import cli as studio_cli

    opened: list[str] = []
    monkeypatch.setattr(webbrowser, "open", opened.append)
    monkeypatch.setattr(StudioServer, "wait", lambda self: None)  # serve nothing: return once it would listen
    args = argparse.Namespace(brick="emu://?link=bluetooth", host="127.0.0.1", port=0,
                              ready_file=str(tmp_path / "ready.json"), open=True)
    assert studio_cli.run(args) == 0
    url = json.loads((tmp_path / "ready.json").read_text())["url"]
    assert opened == [url] and url.startswith("http://127.0.0.1:")
    assert "Bluetooth is slow" in capsys.readouterr().err


def test_each_link_gets_its_polling_plan():
    from hil.studio.poller import PLANS, plan_for
    from hil.transports import open_transport

    for url, plan in (("emu://", "emu"), ("emu://?link=usb", "usb"), ("emu://?link=bluetooth", "bluetooth")):
        with open_transport(url) as t:
            assert plan_for(t) == PLANS[plan], url
    assert PLANS["bluetooth"].period_s >= 5 * PLANS["usb"].period_s  # a slow link is polled less often
