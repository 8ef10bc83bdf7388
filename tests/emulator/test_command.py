"""The command module: dispatch by the table, type-byte rules (§1), unknown opcodes, short telegrams, handler
results and handler failures."""

from __future__ import annotations

import construct as cs
import pytest

from emulator import VirtualBrick
from emulator.command import CommandModule
from nxt_proto import codec
from nxt_proto.codec import REPLIES, REQUESTS
from nxt_proto.commands import BY_NAME, COMMANDS
from nxt_proto.fields import AsciiZ, natural_range

RESERVED_DIRECT = [0x14, 0x15, 0x16, 0x17, 0x18] + list(range(0x22, 0x100))
UNKNOWN_SYSTEM = [op for op in range(0x100) if (True, op) not in COMMANDS]


@pytest.fixture
def brick():
    b = VirtualBrick()
    yield b
    b.close()


def sample_request(cmd) -> bytes:
    """A request built from the table with the lowest legal value of every field."""
    fields = {}
    for spec in cmd.request_fields:
        if spec.computed:
            continue
        con = spec.con
        if isinstance(con, AsciiZ):
            fields[spec.name] = "*.*" if spec.pattern else "a.txt"
        elif spec.nul_terminated:
            fields[spec.name] = b"x\0"
        elif spec.allowed:
            fields[spec.name] = spec.allowed[0][0]
        elif natural_range(con) is not None or isinstance(con, cs.Switch):
            fields[spec.name] = 0
        else:
            fields[spec.name] = b"\0"
    return REQUESTS[cmd](**fields).encode()


def test_every_table_command_has_exactly_one_handler(brick):
    assert brick.command.missing == []
    assert set(brick.command.handlers) == set(COMMANDS.values())
    for cmd, owner in brick.command.owners.items():
        others = [m for m in brick.modules if m is not owner and callable(getattr(m, cmd.name, None))]
        assert others == [], cmd


def test_two_owners_are_refused():
    class A:
        def PlayTone(self, msg, ctx):  # noqa: N802
            return None

    with pytest.raises(ValueError, match="PlayTone"):
        CommandModule([A(), A()])


@pytest.mark.parametrize("cmd", list(COMMANDS.values()), ids=lambda c: c.name)
def test_every_opcode_answered_with_its_layout(brick, cmd):
    reply = brick.handle(sample_request(cmd))
    assert reply is not None and reply[0] == 0x02 and reply[1] == cmd.opcode
    status = reply[2]
    if status == 0:
        decoded = codec.decode_reply(reply, cmd)
        assert decoded.encode(0) == reply
    else:
        layout = REPLIES[cmd]._layout
        fixed = layout.fixed_size - 3 if layout.fast else 0
        assert len(reply) in (3, 3 + fixed)
    assert brick.stats["internal_errors"] == 0


@pytest.mark.parametrize("op", RESERVED_DIRECT)
def test_reserved_and_unknown_direct_opcodes_answer_be(brick, op):
    assert brick.handle(bytes((0x00, op))) == bytes((0x02, op, 0xBE))
    assert brick.handle(bytes((0x80, op))) is None


@pytest.mark.parametrize("op", UNKNOWN_SYSTEM)
def test_system_opcodes_without_handler_answer_8a(brick, op):
    assert brick.handle(bytes((0x01, op, 1, 2, 3))) == bytes((0x02, op, 0x8A))
    assert brick.handle(bytes((0x81, op))) is None


def test_rename_file_and_open_read_linear_are_unhandled(brick):
    assert brick.handle(codec.encode_request("RenameFile", old_filename="a", new_filename="b")) == b"\x02\xa3\x8a"
    assert brick.handle(codec.encode_request("OpenReadLinear", filename="a")) == b"\x02\x8a\x8a"


@pytest.mark.parametrize("ttype", [0x02] + [t for t in range(3, 0x100) if t not in (0x80, 0x81)])
def test_other_type_bytes_are_dropped(brick, ttype):
    assert brick.handle(bytes((ttype, 0x0B))) is None


def test_no_reply_types_still_run(brick):
    assert brick.handle(codec.encode_request("PlayTone", reply=False, frequency_hz=440, duration_ms=100)) is None
    assert brick.sound.log[-1][1:] == ("tone", 440, 100)
    assert brick.handle(codec.encode_request("SetBrickName", reply=False, name="Quiet")) is None
    assert brick.comm.name == "Quiet"


def test_empty_and_one_byte_telegrams_are_dropped(brick):
    assert brick.handle(b"") is None
    assert brick.handle(b"\x00") is None
    assert brick.stats["dropped"] == 2


@pytest.mark.parametrize("cmd", [c for c in COMMANDS.values() if REQUESTS[c]._layout.fixed_size > 2
                                 or REQUESTS[c]._layout.tail not in (None, "greedy")], ids=lambda c: c.name)
def test_short_telegrams_answer_cleanly(brick, cmd):
    full = sample_request(cmd)
    for cut in range(2, len(full)):
        short = full[:cut]
        try:
            codec.decode_request(short)
        except codec.ShortTelegramError:
            pass
        else:
            continue
        reply = brick.handle(short)
        status = 0x8A if cmd.system else 0xC0
        assert reply == codec.error_reply(cmd, status), (cmd, short.hex())
    assert brick.stats["internal_errors"] == 0


def test_short_direct_telegram_has_zero_filled_payload(brick):
    reply = brick.handle(b"\x00\x06")  # GetOutputState without its port
    assert reply == b"\x02\x06\xc0" + bytes(22)
    reply = brick.handle(b"\x00\x07")
    assert reply == b"\x02\x07\xc0" + bytes(13)


class _Boom:
    def __init__(self):
        self.calls = 0

    def __call__(self, msg, ctx):
        self.calls += 1
        raise RuntimeError("bug")


def test_handler_exception_answers_bf_or_8a_and_is_counted(brick, caplog):
    boom = _Boom()
    cmd = BY_NAME["PlayTone"]
    brick.command._fast[(False, cmd.opcode)] = (cmd, boom, REQUESTS[cmd], REPLIES[cmd])
    scmd = BY_NAME["GetFirmwareVersion"]
    brick.command._fast[(True, scmd.opcode)] = (scmd, boom, REQUESTS[scmd], REPLIES[scmd])
    assert brick.handle(codec.encode_request("PlayTone", frequency_hz=440, duration_ms=10)) == b"\x02\x03\xbf"
    assert brick.handle(codec.encode_request("GetFirmwareVersion")) == b"\x02\x88\x8a" + bytes(4)
    assert brick.handle(codec.encode_request("PlayTone", reply=False, frequency_hz=1, duration_ms=1)) is None
    assert brick.stats["internal_errors"] == 3
    assert "internal error in PlayTone" in caplog.text
    assert codec.decode_reply(brick.handle(codec.encode_request("GetBatteryLevel")), "GetBatteryLevel")


def test_result_forms():
    cmd = BY_NAME["LSGetStatus"]
    assert CommandModule._reply(cmd, (0xC0, None)) == b"\x02\x0e\xc0"
    assert CommandModule._reply(cmd, 0xE0) == b"\x02\x0e\xe0\x00"
    assert CommandModule._reply(cmd, None) == b"\x02\x0e\x00\x00"
    assert CommandModule._reply(cmd, codec.LSGetStatusReply(3)) == b"\x02\x0e\x00\x03"
    assert CommandModule._reply(cmd, (0x20, codec.LSGetStatusReply(0))) == b"\x02\x0e\x20\x00"
    assert CommandModule._reply(cmd, b"\x02\x0e\x00\x07") == b"\x02\x0e\x00\x07"


def test_stats_count_in_and_out(brick):
    brick.handle(codec.encode_request("KeepAlive"))
    brick.handle(codec.encode_request("KeepAlive", reply=False))
    assert brick.stats["telegrams_in"] == 2 and brick.stats["replies_out"] == 1


def test_tracer_sees_both_directions(brick):
    seen = []
    brick.tracer = lambda direction, telegram, now_ms: seen.append((direction, telegram, now_ms))
    brick.run_for(5)
    t = codec.encode_request("GetBatteryLevel")
    reply = brick.handle(t)
    assert seen == [("in", t, 5), ("out", reply, 5)]
