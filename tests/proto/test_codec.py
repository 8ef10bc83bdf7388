"""The command table, encoders and decoders against hand-written golden vectors and properties."""

from __future__ import annotations

import construct as cs
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nxt_proto import codec, status
from nxt_proto.commands import BY_NAME, COMMANDS
from nxt_proto.fields import AsciiZ, natural_range
from tests.proto.golden import GOLDEN


def _hex(s: str) -> bytes:
    return bytes.fromhex(s.replace(" ", ""))


def test_golden_covers_every_command_of_the_table():
    assert set(GOLDEN) == {c.name for c in COMMANDS.values()}
    direct = sorted(op for (system, op) in COMMANDS if not system)
    assert direct == [*range(0x00, 0x14), *range(0x19, 0x22)]
    system = sorted(op for (s, op) in COMMANDS if s)
    assert system == [0x80, 0x81, 0x82, 0x83, 0x84, 0x85, 0x86, 0x87, 0x88, 0x89, 0x8A, 0x8B, 0x8C, 0x8D,
                      0x90, 0x91, 0x92, 0x94, 0x95, 0x97, 0x98, 0x9A, 0x9B, 0xA0, 0xA1, 0xA2, 0xA3, 0xA4]


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_request_encodes_to_golden_bytes(name):
    fields, req_hex, _, _ = GOLDEN[name]
    assert codec.request_class(name)(**fields).encode() == _hex(req_hex)


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_request_decodes_from_golden_bytes(name):
    fields, req_hex, _, _ = GOLDEN[name]
    decoded = codec.decode_request(_hex(req_hex))
    assert decoded.command.name == name
    assert decoded.reply_wanted
    for key, value in fields.items():
        assert getattr(decoded.message, key) == value


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_reply_round_trips_golden_bytes(name):
    _, _, fields, rep_hex = GOLDEN[name]
    data = _hex(rep_hex)
    assert codec.reply_class(name)(**fields).encode() == data
    reply = codec.decode_reply(data, name)
    for key, value in fields.items():
        assert getattr(reply, key) == value


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_fast_path_agrees_with_construct(name):
    """construct is the reference layout: the struct-derived fast path must produce the same bytes."""
    cmd = BY_NAME[name]
    fields, req_hex, rfields, rep_hex = GOLDEN[name]
    req = codec.request_class(name)(**fields)
    assert _hex(req_hex)[2:] == cmd.request.build(dict(zip(req._fields, req)))
    rep = codec.reply_class(name)(**rfields)
    assert _hex(rep_hex)[3:] == cmd.reply.build(dict(zip(rep._fields, rep)))
    parsed = cmd.reply.parse(_hex(rep_hex)[3:])
    assert tuple(parsed[k] for k in rep._fields) == tuple(codec.decode_reply(_hex(rep_hex), name))


def test_no_reply_bit():
    tel = codec.PlayTone(frequency_hz=440, duration_ms=100).encode(reply=False)
    assert tel[0] == 0x80
    assert not codec.reply_wanted(tel)
    assert codec.decode_request(tel).reply_wanted is False
    assert codec.GetFirmwareVersion().encode(reply=False)[0] == 0x81


@pytest.mark.parametrize(
    "name, fields, message",
    [
        ("SetOutputState", dict(port=3, power=0, mode=0, regulation_mode=0, turn_ratio=0, run_state=0,
                                tacho_limit_deg=0), "SetOutputState.port=3 is out of range; allowed: 0..2, 255"),
        ("SetOutputState", dict(port=0, power=101, mode=0, regulation_mode=0, turn_ratio=0, run_state=0,
                                tacho_limit_deg=0), "SetOutputState.power=101 is out of range; allowed: -100..100"),
        ("SetOutputState", dict(port=0, power=0, mode=0, regulation_mode=0, turn_ratio=0, run_state=0x30,
                                tacho_limit_deg=0), "SetOutputState.run_state=48 is out of range"),
        ("GetInputValues", dict(port=4), "GetInputValues.port=4 is out of range; allowed: 0..3"),
        ("OpenRead", dict(filename="a" * 20), "OpenRead.filename='aaaaaaaaaaaaaaaaaaaa' is 20 characters; "
                                              "allowed: 0..19"),
        ("OpenRead", dict(filename="caf\u00e9.txt"), "must be printable ASCII"),
        ("OpenRead", dict(filename="*.rxe"), "may not contain '*'"),
        ("MessageWrite", dict(inbox=0, message=b"x" * 59 + b"\0"), "MessageWrite.message is 60 bytes; allowed: 0..59"),
        ("MessageWrite", dict(inbox=0, message=b"abc"), "MessageWrite.message must end with a NUL byte"),
        ("MessageWrite", dict(inbox=20, message=b"a\0"), "MessageWrite.inbox=20 is out of range; allowed: 0..19"),
        ("LSWrite", dict(port=0, rx_len=17, tx_data=b"\x02"), "LSWrite.rx_len=17 is out of range; allowed: 0..16"),
        ("LSWrite", dict(port=0, rx_len=1, tx_data=bytes(17)), "LSWrite.tx_data is 17 bytes; allowed: 0..16"),
        ("PlayTone", dict(frequency_hz=70000, duration_ms=1), "PlayTone.frequency_hz=70000 is out of range"),
        ("SetBrickName", dict(name="x" * 16), "allowed: 0..15"),
    ],
)
def test_building_validates_before_any_byte(name, fields, message):
    with pytest.raises(ValueError) as info:
        codec.request_class(name)(**fields).encode()
    assert message in str(info.value)


def test_invalid_values_can_still_be_sent_for_conformance_checks():
    tel = codec.GetInputValues(port=9).encode(validate=False)
    assert tel == bytes([0x00, 0x07, 9])


def test_missing_fields_are_a_type_error_naming_them():
    with pytest.raises(TypeError, match="missing .*power"):
        codec.SetOutputState(port=0)


# -- replies --------------------------------------------------------------------------------------------------

def test_status_raises_fresh_exception_with_code_meaning_opcode_and_name():
    data = bytes([0x02, 0x06, 0xC0]) + bytes(22)
    errors = []
    for _ in range(2):
        with pytest.raises(status.OutOfRange) as info:
            codec.decode_reply(data, "GetOutputState")
        errors.append(info.value)
    assert errors[0] is not errors[1]
    err = errors[0]
    assert isinstance(err, status.DirectCommandError)
    assert (err.code, err.opcode, err.command) == (0xC0, 0x06, "GetOutputState")
    assert str(err) == "NXT status 0xC0 to GetOutputState (opcode 0x06): data contains out-of-range values"
    assert err.reply.port == 0


def test_loader_family_and_eof_payload():
    data = bytes.fromhex("02 82 85 01 0400 61620000".replace(" ", ""))
    with pytest.raises(status.EndOfFile) as info:
        codec.decode_reply(data, "Read")
    assert isinstance(info.value, status.LoaderError)
    assert info.value.reply.data == b"ab\0\0"


def test_unknown_status_code_still_raises_with_its_number():
    with pytest.raises(status.UndefinedStatusError, match="0x77"):
        codec.decode_reply(bytes([0x02, 0x0B, 0x77]), "GetBatteryLevel")


def test_reply_without_payload_on_error_raises_the_status():
    # LSGetStatus on a bad port answers without its payload byte (§2)
    with pytest.raises(status.OutOfRange) as info:
        codec.decode_reply(bytes([0x02, 0x0E, 0xC0]), "LSGetStatus")
    assert info.value.reply is None


@pytest.mark.parametrize("data, match", [
    (b"\x02\x0b", "needs at least 3"),
    (b"\x03\x0b\x00\x00\x00", "not the reply type 0x02"),
    (b"\x02\x0c\x00\x00\x00", "carries opcode 0x0C"),
    (b"\x02\x0b\x00\x00", "1 payload bytes, need 2"),
])
def test_malformed_replies_raise_protocol_error(data, match):
    with pytest.raises(status.ProtocolError, match=match):
        codec.decode_reply(data, "GetBatteryLevel")


def test_every_status_code_of_the_reference_has_a_class():
    assert len(status.STATUS_CODES) == 22 + 27
    for code, entry in status.STATUS_CODES.items():
        cls = status.ERRORS[code]
        assert cls.__name__ == entry.name
        assert issubclass(cls, status.LoaderError if 0x81 <= code <= 0x9B else status.DirectCommandError)


def test_request_decode_errors():
    with pytest.raises(codec.ShortTelegramError):
        codec.decode_request(b"\x00")
    with pytest.raises(codec.UnknownCommandError, match="direct command opcode 0x14"):
        codec.decode_request(b"\x00\x14")
    with pytest.raises(codec.UnknownCommandError, match="system command opcode 0x93"):
        codec.decode_request(b"\x01\x93")
    with pytest.raises(status.ProtocolError, match="not a request type"):
        codec.decode_request(b"\x02\x00\x00")
    with pytest.raises(codec.ShortTelegramError, match="SetOutputState"):
        codec.decode_request(b"\x00\x04\x00\x10")
    with pytest.raises(codec.ShortTelegramError, match="size=5 but only 2"):
        codec.decode_request(b"\x00\x09\x00\x05ab")


# -- properties -----------------------------------------------------------------------------------------------

def _strategy_for(spec):
    con = spec.con
    if spec.computed:
        return st.none()
    nat = natural_range(con)
    if nat is not None:
        ranges = spec.allowed or (nat,)
        return st.one_of(*(st.integers(lo, hi) for lo, hi in ranges))
    if isinstance(con, AsciiZ):
        alphabet = st.characters(min_codepoint=0x21, max_codepoint=0x7E, blacklist_characters="*")
        return st.text(alphabet, max_size=con.max_chars)
    if isinstance(con, cs.Switch):
        return st.integers(0, 0xFF)
    if isinstance(con, cs.Array):
        return st.lists(st.integers(0, 255), min_size=con.count, max_size=con.count)
    if isinstance(con, cs.Bytes) and isinstance(con.length, int):
        return st.binary(min_size=con.length, max_size=con.length)
    if spec.nul_terminated:
        return st.binary(max_size=(spec.max_len or 60) - 1).map(lambda b: b + b"\0")
    return st.binary(max_size=spec.max_len or 60)


def _message_strategy(cls):
    fields = cls._layout.fields
    return st.fixed_dictionaries({s.name: _strategy_for(s) for s in fields}).map(lambda d: cls(**d))


_ALL_REQUESTS = st.one_of(*(_message_strategy(cls) for cls in codec.REQUESTS.values()))
_ALL_REPLIES = st.one_of(*(_message_strategy(cls) for cls in codec.REPLIES.values()))


@settings(max_examples=400, deadline=None)
@given(_ALL_REQUESTS)
def test_request_build_parse_is_identity(msg):
    decoded = codec.decode_request(msg.encode())
    assert decoded.message == msg
    assert type(decoded.message) is type(msg)


@settings(max_examples=400, deadline=None)
@given(_ALL_REPLIES)
def test_reply_build_parse_is_identity(msg):
    if msg.command.name == "GetProperty":
        pass  # greedy value: identity holds too
    assert codec.decode_reply(msg.encode(), msg.command) == msg


@settings(max_examples=2000, deadline=None)
@given(st.binary(max_size=80))
def test_random_bytes_only_give_messages_or_protocol_errors(data):
    try:
        codec.decode_request(data)
    except status.ProtocolError:
        pass
    for cmd in (BY_NAME["GetOutputState"], BY_NAME["Read"], BY_NAME["GetDeviceInfo"], BY_NAME["SetProperty"]):
        try:
            codec.decode_reply(data, cmd)
        except (status.ProtocolError, status.StatusError):
            pass


@settings(max_examples=1000, deadline=None)
@given(st.sampled_from(sorted(COMMANDS.values(), key=lambda c: (c.system, c.opcode))), st.binary(max_size=70))
def test_random_payloads_for_every_opcode(cmd, payload):
    head = bytes([0x01 if cmd.system else 0x00, cmd.opcode])
    try:
        codec.decode_request(head + payload)
    except status.ProtocolError:
        pass
    try:
        codec.decode_reply(bytes([0x02, cmd.opcode, 0]) + payload, cmd)
    except status.ProtocolError:
        pass
