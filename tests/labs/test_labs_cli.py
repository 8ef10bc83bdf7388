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
    printed = capsys.readouterr().out
    assert "model-pid: overshoot predicted / measured" in printed
    table = {line.split("  ")[0]: line for line in printed.splitlines() if line.startswith(("nxtway:", "cart:"))}
    assert set(table) == {"nxtway: balanced", "nxtway: max |pitch|", "nxtway: tilt after a 150 °/s push",
                          "nxtway: mode / link / period", "cart: residual sway naive / LQR-sway / ZV-shaped",
                          "cart: sway reduction LQR-sway / ZV-shaped"}
    nx = json.loads((tmp_path / "nxtway" / "summary.json").read_text())
    cart = json.loads((tmp_path / "cart" / "summary.json").read_text())
    assert table["nxtway: balanced"].split()[-1] == ("yes" if nx["balanced"] else "no")
    assert f"{nx['max_abs_pitch_deg']:.4g}" in table["nxtway: max |pitch|"]
    assert "on-brick / none in the loop / 4  ms" in table["nxtway: mode / link / period"]
    sway = cart["residual_sway_deg"]
    assert (f"{sway['naive']:.2f} / {sway['lqr_sway']:.2f} / {sway['zv_shaped']:.2f}  °"
            in table["cart: residual sway naive / LQR-sway / ZV-shaped"])
    red = cart["sway_reduction"]
    assert f"{100 * red['lqr_sway']:.0f} / {100 * red['zv_shaped']:.0f}  %" in table[
        "cart: sway reduction LQR-sway / ZV-shaped"]
    assert sway["lqr_sway"] < sway["naive"] and not any("gyro_offset_counts" in line for line in printed.splitlines())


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


@pytest.mark.parametrize("argv, needle", [
    (["lab", "sysid", "--duration", "-1"], "--duration must be > 0 s, got '-1'"),
    (["lab", "pid-observe", "--ts", "0"], "--ts must be > 0 s, got '0'"),
    (["lab", "sysid", "--switch-period", "abc"], "--switch-period must be a number, got 'abc'"),
    (["lab", "pid-observe", "--friction", "-0.1"], "--friction must be ≥ 0 N·m"),
    (["lab", "model-pid", "--overshoot", "150"], "--overshoot must be between 0 and 100 %"),
    (["lab", "model-pid", "--model-from", "/no/such/summary.json"],
     "--model-from: no such file '/no/such/summary.json'"),
    (["lab", "nxtway", "--period-ms", "0"], "--period-ms must be > 0 ms, got '0'"),
    (["lab", "nxtway", "--duration", "-2"], "--duration must be > 0 s"),
    (["lab", "cart", "--period-ms", "-5"], "--period-ms must be > 0 ms"),
])
def test_lab_options_are_checked_before_anything_runs(capsys, tmp_path, argv, needle):
    code = cli.main([*argv, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and "Traceback" not in err and "n_samples" not in err
    assert err.startswith(f"nxt-hil: lab {argv[1]}: argument ") and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("argv, needle", [
    (["lab", "nxtway", "--mode", "on-brick", "--link", "usb"], "nxt-hil: lab nxtway: nxtway: link (--link usb) is the "
                                                               "PC–brick link of --mode hil; in mode on-brick"),
    (["lab", "sysid", "--brick", "tcp://127.0.0.1:9", "--link", "usb"],
     "nxt-hil: lab sysid: --link only applies to emu:// (the emulated brick); --brick is tcp://127.0.0.1:9"),
    (["lab", "sysid", "--brick", "emu://?sed=1"], "nxt-hil: lab sysid: --brick 'emu://?sed=1': unknown parameter sed"),
    (["demo", "--brick", "emu://?seed=x"], "nxt-hil: demo: --brick 'emu://?seed=x': seed='x' is not an integer"),
])
def test_lab_input_errors_are_one_line(capsys, tmp_path, argv, needle):
    code = cli.main([*argv, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err


def test_model_from_a_file_that_is_no_sysid_summary(capsys, tmp_path):
    bad = tmp_path / "summary.json"
    bad.write_text('{"lab": "cart"}')
    code = cli.main(["lab", "model-pid", "--model-from", str(bad), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and f"{bad}" in err and "not a sysid summary" in err and "KeyError" not in err
    bad.write_text("{not json")
    code = cli.main(["lab", "model-pid", "--model-from", str(bad), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "not a sysid summary" in err and len(err.strip().splitlines()) == 1
