"""nxt-hil subcommands through hil.cli.main with captured output."""

from __future__ import annotations

import json

import pytest

from hil import cli


def run(capsys, *argv):
    code = cli.main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_decode(capsys):
    code, out, err = run(capsys, "decode", "0004004b0100002068010000", "000d", "020d0000000000")
    assert code == 0, err
    lines = out.splitlines()
    assert "SetOutputState(port=0, power=75" in lines[0] and "tacho_limit_deg=360" in lines[0]
    assert "KeepAlive" in lines[1] and "sleep_limit_ms=0" in lines[2]


def test_decode_bluetooth_prefix(capsys):
    assert run(capsys, "decode", "--bt", "0200000d")[0] == 0
    code, _, err = run(capsys, "decode", "--bt", "0500000d")
    assert code == 2 and "length prefix" in err


@pytest.mark.parametrize("argv, needle", [
    (["decode", "zz"], "'zz' is not a hexadecimal telegram"),
    (["motor", "D", "--power", "10"], "'D' is not an output port"),
    (["motor", "A", "--power", "200"], "--power 200 is out of range"),
    (["sensor", "S9", "--type", "touch"], "'S9' is not an input port"),
    (["info", "--brick", "nope"], "--brick 'nope' is not a link URL"),
    (["sensor", "1", "--type", "radar"], "invalid choice: 'radar'"),
    (["diag", "--count", "0"], "--count must be > 0"),
    (["frobnicate"], "invalid choice"),
])
def test_bad_input_exits_2_with_a_message(capsys, argv, needle):
    code, out, err = run(capsys, *argv)
    assert code == 2 and needle in err and "Traceback" not in err


def test_info(capsys):
    code, out, err = run(capsys, "info")
    assert code == 0, err
    assert "firmware:   protocol 1.124, firmware 1.29" in out and "battery:" in out and "after 10 min" in out


def test_files_put_ls_get_rm(capsys, tmp_path, monkeypatch):
    # every CLI call opens its own emu:// brick: share one virtual brick between the calls
    from emulator import VirtualBrick
    from hil import transports

    vb = VirtualBrick(seed=0)
    real = transports.open_transport
    monkeypatch.setattr(transports, "open_transport", lambda url, **kw: real(url, brick=vb, **kw))
    src = tmp_path / "hello.txt"
    src.write_bytes(b"hello brick")
    code, _, err = run(capsys, "files", "put", str(src))
    assert code == 0 and "put hello.txt" in err
    code, out, _ = run(capsys, "files", "ls")
    assert "      11  hello.txt" in out
    dest = tmp_path / "back.txt"
    assert run(capsys, "files", "get", "hello.txt", "-o", str(dest))[0] == 0
    assert dest.read_bytes() == b"hello brick"
    code, _, err = run(capsys, "files", "put", str(src))
    assert code == 1 and "file exists" in err and "hello.txt" in err
    assert run(capsys, "files", "rm", "hello.txt")[0] == 0
    code, _, err = run(capsys, "files", "get", "hello.txt")
    assert code == 1 and "file not found" in err
    code, _, err = run(capsys, "files", "put", str(tmp_path / "missing"))
    assert code == 2 and "no such local file" in err


def test_motor_turn_and_run(capsys):
    code, out, err = run(capsys, "motor", "A", "--power", "50", "--degrees", "360")
    assert code == 0, err
    moved = int(out.split("moved ")[1].split("°")[0])
    assert abs(moved - 360) <= 6
    code, out, _ = run(capsys, "motor", "B", "--power", "-40", "--seconds", "0.5", "--regulated")
    assert code == 0 and int(out.split("moved ")[1].split("°")[0]) < -100


@pytest.mark.parametrize("kind, needle", [("touch", "pressed=False"), ("ultrasonic", "distance="),
                                          ("light", "light="), ("sound", "sound=")])
def test_sensor(capsys, kind, needle):
    port = {"touch": "S1", "sound": "S2", "light": "S3", "ultrasonic": "S4"}[kind]
    code, out, err = run(capsys, "sensor", port, "--type", kind, "--watch", "--count", "3", "--period", "0.05")
    assert code == 0, err
    lines = out.splitlines()
    assert len(lines) == 3 and all(needle in ln for ln in lines)


def test_diag(capsys):
    code, out, _ = run(capsys, "diag", "-n", "5", "--brick", "emu://?link=usb")
    assert code == 0
    assert "5 × KeepAlive" in out and "5 × GetBatteryLevel" in out and "requests/s" in out


def test_trace_record_and_replay(capsys, tmp_path):
    path = tmp_path / "session.jsonl"
    code, out, err = run(capsys, "trace", "record", str(path))
    assert code == 0, err
    records = [json.loads(line) for line in path.read_text().splitlines()]
    assert records[0]["dir"] == "tx" and set(records[0]) == {"t_ms", "dir", "hex"}
    assert any(r["dir"] == "rx" for r in records)
    # the same emulated brick answers identically
    code, out, err = run(capsys, "trace", "replay", str(path))
    assert code == 0, out
    assert "0 differ" in out
    # a different brick (other seed → other Bluetooth address, other battery noise) differs, field by field
    code, out, _ = run(capsys, "trace", "replay", str(path), "--brick", "emu://?seed=7")
    assert code == 1 and "bt_address: recorded" in out
    code, _, err = run(capsys, "trace", "replay", str(tmp_path / "none.jsonl"))
    assert code == 2 and "cannot read" in err
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"dir": "tx"}\n')
    code, _, err = run(capsys, "trace", "replay", str(bad))
    assert code == 2 and "bad.jsonl:1" in err


def test_register_command_hook(capsys):
    seen = []
    cli.register_command("hello", lambda p: p.add_argument("--who", default="world"),
                         lambda args: seen.append((args.who, args.brick)) or 0, "say hello")
    try:
        assert run(capsys, "hello", "--who", "lab")[0] == 0
        assert seen == [("lab", "emu://")]
    finally:
        cli._REGISTRY.pop("hello")


def test_emulate_delegates_to_the_server(capsys, monkeypatch):
    import types

    fake = types.ModuleType("emulator.serve")
    fake.main = lambda argv: (print("serve", argv), 0)[1]
    monkeypatch.setitem(__import__("sys").modules, "emulator.serve", fake)
    code, out, _ = run(capsys, "emulate", "--tcp", "5555")
    assert code == 0 and "serve ['--tcp', '5555']" in out
