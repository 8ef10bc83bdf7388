"""THE command table: every direct (§2) and system (§3) command of the NXT protocol.

Each row gives the opcode, the name, whether it is a system command, the request fields (after ``type op``) and
the reply fields (after ``02 op status``).  Encoding, decoding, the emulator's dispatch, the docs and the tests
all read this table; nothing else in the project restates a layout.
"""

from __future__ import annotations

from dataclasses import dataclass

import construct as cs

from .constants import (
    BRICK_NAME_FIELD,
    BT_CONNECTIONS,
    DATALOG_ENTRY_BYTES,
    FILENAME_FIELD,
    INPUT_PORTS,
    LS_BUFFER,
    MAILBOX_COUNT,
    MESSAGE_MAX_BYTES,
    OUTPUT_PORTS,
    RegulationMode,
    RunState,
    SensorType,
)
from .fields import AsciiZ, FieldSpec, computed_length, counted_bytes, f

u8, s8, u16, s16, u32, s32 = cs.Int8ul, cs.Int8sl, cs.Int16ul, cs.Int16sl, cs.Int32ul, cs.Int32sl


@dataclass(frozen=True, eq=False)
class Command:
    """One row of the table; compared and hashed by identity (each command exists once)."""

    opcode: int
    name: str
    system: bool
    request_fields: tuple[FieldSpec, ...]
    reply_fields: tuple[FieldSpec, ...]
    doc: str

    def __repr__(self) -> str:
        return f"<Command 0x{self.opcode:02X} {self.name}>"

    @property
    def request(self) -> cs.Struct:
        return _struct(self.request_fields)

    @property
    def reply(self) -> cs.Struct:
        return _struct(self.reply_fields)


_STRUCTS: dict[tuple[FieldSpec, ...], cs.Struct] = {}


def _struct(fields: tuple[FieldSpec, ...]) -> cs.Struct:
    got = _STRUCTS.get(fields)
    if got is None:
        got = _STRUCTS[fields] = cs.Struct(*(spec.name / spec.con for spec in fields))
    return got


def _filename(name: str = "filename", pattern: bool = False) -> FieldSpec:
    what = "find pattern (*.*, name.*, *.ext or a name)" if pattern else "file name, ≤ 19 ASCII characters"
    return f(name, AsciiZ(FILENAME_FIELD), what, pattern=pattern)


_OUT_PORT = f("port", u8, "output port 0–2 (A–C)", lo=0, hi=OUTPUT_PORTS - 1)
_OUT_PORT_ALL = f("port", u8, "output port 0–2 (A–C), 0xFF = all", allowed=((0, OUTPUT_PORTS - 1), 0xFF))
_IN_PORT = f("port", u8, "input port 0–3 (sensor 1–4)", lo=0, hi=INPUT_PORTS - 1)
_HANDLE = f("handle", u8, "file or search handle")
_SIZE = f("size_bytes", u32, "file size in bytes")
_MODULE_REPLY = (
    _HANDLE,
    f("module_name", AsciiZ(FILENAME_FIELD), "module name, e.g. Output.mod"),
    f("module_id", u32, "module id (ModuleId)"),
    f("module_size_bytes", u32, "module size in bytes"),
    f("iomap_size_bytes", u16, "IO-map size in bytes"),
)
_FIND_REPLY = (_HANDLE, _filename(), _SIZE)
_BT_NAME_REPLY = (f("device_type", u8, "device class"), f("name", AsciiZ(17, terminated=False), "device name"))


def _c(opcode: int, name: str, request=(), reply=(), doc: str = "", system: bool = False) -> Command:
    return Command(opcode, name, system, tuple(request), tuple(reply), doc)


DIRECT_COMMANDS: tuple[Command, ...] = (
    _c(0x00, "StartProgram", [_filename()], doc="Start an executable file in flash; missing file → 0xC0."),
    _c(0x01, "StopProgram", doc="Stop the running program; none running → 0xEC."),
    _c(0x02, "PlaySoundFile", [f("loop", u8, "1 = repeat until stopped", lo=0, hi=1), _filename()],
       doc="Play a .rso sound file; missing file → 0xC0."),
    _c(0x03, "PlayTone", [f("frequency_hz", u16, "tone frequency in Hz (driver clamps to 220–14080)"),
                          f("duration_ms", u16, "duration in ms")], doc="Play a tone."),
    _c(0x04, "SetOutputState", [
        _OUT_PORT_ALL,
        f("power", s8, "power set point in percent (speed when regulated)", lo=-100, hi=100),
        f("mode", u8, "OutputMode bits: MOTORON 1, BRAKE 2, REGULATED 4", lo=0, hi=7),
        f("regulation_mode", u8, "RegulationMode: IDLE 0, SPEED 1, SYNC 2", lo=0, hi=max(RegulationMode)),
        f("turn_ratio", s8, "turn ratio in percent for synchronised motors", lo=-100, hi=100),
        f("run_state", u8, "RunState: IDLE 0, RAMPUP 0x10, RUNNING 0x20, RAMPDOWN 0x40",
          allowed=tuple(int(s) for s in RunState)),
        f("tacho_limit_deg", u32, "rotation limit in degrees, 0 = run forever"),
    ], doc="Set an output port's power, mode, regulation, turn ratio, run state and tacho limit."),
    _c(0x05, "SetInputMode", [
        _IN_PORT,
        f("sensor_type", u8, "SensorType", lo=0, hi=max(SensorType)),
        f("sensor_mode", u8, "SensorMode | slope (low 5 bits)"),
    ], doc="Configure a sensor port; readings are invalid for a while after a type change."),
    _c(0x06, "GetOutputState", [_OUT_PORT], [
        f("port", u8, "output port"),
        f("power", s8, "power set point in percent, as last written"),
        f("mode", u8, "OutputMode bits, as last written"),
        f("regulation_mode", u8, "RegulationMode, as last written"),
        f("turn_ratio", s8, "turn ratio in percent, as last written"),
        f("run_state", u8, "RunState (live)"),
        f("tacho_limit_deg", u32, "tacho limit in degrees, as last written"),
        f("tacho_count_deg", s32, "TachoCount: degrees since the last UpdateResetCount (live)"),
        f("block_tacho_count_deg", s32, "BlockTachoCount: degrees since the last relative reset (live)"),
        f("rotation_count_deg", s32, "RotationCount: degrees since the last absolute reset (live)"),
    ], doc="Read an output port's settings and counters."),
    _c(0x07, "GetInputValues", [_IN_PORT], [
        f("port", u8, "input port"),
        f("valid", u8, "1 when the reading is valid (not just after a type change)"),
        f("calibrated", u8, "1 when calibrated (always 0)"),
        f("sensor_type", u8, "SensorType"),
        f("sensor_mode", u8, "SensorMode | slope"),
        f("raw_adc", u16, "10-bit A/D value 0–1023"),
        f("normalized", u16, "normalised value 0–1023"),
        f("scaled", s16, "value scaled by the mode (percent, tenths °C, counts, …)"),
        f("calibrated_value", s16, "calibrated value (unused)"),
    ], doc="Read a sensor port."),
    _c(0x08, "ResetInputScaledValue", [_IN_PORT], doc="Reset a sensor's scaled value (counters) to 0."),
    _c(0x09, "MessageWrite", [
        f("inbox", u8, "mailbox queue 0–19", lo=0, hi=MAILBOX_COUNT - 1),
        f("size", computed_length("message"), "message length including its NUL"),
        f("message", counted_bytes("size"), "message bytes ending with NUL, ≤ 59 bytes",
          max_len=MESSAGE_MAX_BYTES, nul_terminated=True),
    ], doc="Put a message into a running program's inbox."),
    _c(0x0A, "ResetMotorPosition", [_OUT_PORT, f("relative", u8, "1 resets BlockTachoCount, 0 RotationCount",
                                                   lo=0, hi=1)],
       doc="Reset a motor's block or rotation counter."),
    _c(0x0B, "GetBatteryLevel", [], [f("voltage_mv", u16, "battery voltage in millivolts")],
       doc="Read the battery voltage."),
    _c(0x0C, "StopSoundPlayback", doc="Stop the sound playing."),
    _c(0x0D, "KeepAlive", [], [f("sleep_limit_ms", u32, "sleep time-out in ms, 0 = never")],
       doc="Reset the sleep timer."),
    _c(0x0E, "LSGetStatus", [_IN_PORT], [f("bytes_ready", u8, "bytes ready to read")],
       doc="Status of the low-speed (I²C) port; 0x20 while a transaction is pending."),
    _c(0x0F, "LSWrite", [
        _IN_PORT,
        f("tx_len", computed_length("tx_data"), "bytes to send"),
        f("rx_len", u8, "bytes to read back", lo=0, hi=LS_BUFFER),
        f("tx_data", counted_bytes("tx_len"), "bytes to send (address first), ≤ 16", max_len=LS_BUFFER),
    ], doc="Start a low-speed (I²C) transaction."),
    _c(0x10, "LSRead", [_IN_PORT], [
        f("count", u8, "bytes read"),
        f("data", cs.Bytes(LS_BUFFER), "bytes read, zero-padded to 16"),
    ], doc="Read the answer of the last low-speed transaction."),
    _c(0x11, "GetCurrentProgramName", [], [_filename()], doc="Name of the running program; none → 0xEC."),
    _c(0x12, "GetButtonState", doc="Not implemented by the firmware (0xBE)."),
    _c(0x13, "MessageRead", [
        f("remote_inbox", u8, "queue to read, 0–19", lo=0, hi=MAILBOX_COUNT - 1),
        f("local_inbox", u8, "queue number echoed in the reply, 0–19", lo=0, hi=MAILBOX_COUNT - 1),
        f("remove", u8, "1 removes the message from the queue", lo=0, hi=1),
    ], [
        f("local_inbox", u8, "queue number"),
        f("size", u8, "message size including its NUL"),
        f("message", cs.Bytes(MESSAGE_MAX_BYTES), "message, zero-padded to 59 bytes"),
    ], doc="Read a message a running program left in a queue."),
    _c(0x19, "DatalogRead", [f("remove", u8, "1 removes the entry", lo=0, hi=1)], [
        f("size", u8, "entry size"),
        f("data", cs.Bytes(DATALOG_ENTRY_BYTES), "entry, zero-padded to 60 bytes"),
    ], doc="Read the datalog queue."),
    _c(0x1A, "DatalogSetTimes", [f("sync_time_ms", u32, "synchronisation time in ms")],
       doc="Set the datalog time base."),
    _c(0x1B, "BTGetContactCount", [], [f("count", u8, "known Bluetooth contacts")]),
    _c(0x1C, "BTGetContactName", [f("index", u8, "contact index")], _BT_NAME_REPLY),
    _c(0x1D, "BTGetConnCount", [], [f("count", u8, "connection slots (4)")]),
    _c(0x1E, "BTGetConnName", [f("index", u8, "connection slot")], _BT_NAME_REPLY),
    _c(0x1F, "SetProperty", [
        f("property", u8, "Property: 0 BT on/off, 1 volume 0–4, 2 sleep time-out (ms, u32)", lo=0, hi=2),
        f("value", cs.Switch(cs.this.property, {2: u32}, default=u8), "the property's value"),
    ], doc="Set a brick property."),
    _c(0x20, "GetProperty", [f("property", u8, "Property", lo=0, hi=2)],
       [f("value", cs.GreedyBytes, "u8, or u32 for the sleep time-out")], doc="Read a brick property."),
    _c(0x21, "UpdateResetCount", [_OUT_PORT], doc="Reset TachoCount (stops a motor running unlimited)."),
)

SYSTEM_COMMANDS: tuple[Command, ...] = tuple(
    Command(c.opcode, c.name, True, c.request_fields, c.reply_fields, c.doc) for c in (
        _c(0x80, "OpenRead", [_filename()], [_HANDLE, _SIZE], "Open a file for reading."),
        _c(0x81, "OpenWrite", [_filename(), _SIZE], [_HANDLE],
           "Create a system file; it appears only on a Close after exactly size bytes."),
        _c(0x82, "Read", [_HANDLE, f("count", u16, "bytes wanted")], [
            _HANDLE,
            f("count", computed_length("data", u16), "bytes in data (the requested count)"),
            f("data", counted_bytes("count"), "data, zero-padded at end of file"),
        ], "Read from an open file; end of file → 0x85."),
        _c(0x83, "Write", [_HANDLE, f("data", cs.GreedyBytes, "bytes to write")],
           [_HANDLE, f("written", u16, "bytes written")], "Write to an open file."),
        _c(0x84, "Close", [_HANDLE], [_HANDLE], "Close a file or search handle."),
        _c(0x85, "Delete", [_filename()], [_filename()], "Delete a file."),
        _c(0x86, "FindFirst", [_filename("pattern", pattern=True)], _FIND_REPLY,
           "Start a file search; the handle stays open until Close."),
        _c(0x87, "FindNext", [_HANDLE], _FIND_REPLY, "Next file of a search."),
        _c(0x88, "GetFirmwareVersion", [], [
            f("protocol_minor", u8, "protocol version, minor"),
            f("protocol_major", u8, "protocol version, major"),
            f("firmware_minor", u8, "firmware version, minor"),
            f("firmware_major", u8, "firmware version, major"),
        ], "Protocol and firmware versions."),
        _c(0x89, "OpenWriteLinear", [_filename(), _SIZE], [_HANDLE], "Create a linear system file."),
        _c(0x8A, "OpenReadLinear", [_filename()], [], "Internal to the firmware."),
        _c(0x8B, "OpenWriteData", [_filename(), _SIZE], [_HANDLE], "Create a data file (visible at once)."),
        _c(0x8C, "OpenAppendData", [_filename()], [_HANDLE, f("available_bytes", u32, "bytes still free")],
           "Open a data file to append."),
        _c(0x8D, "CropDataFile", [_HANDLE], [_HANDLE], "Fix a data file's size at what was written."),
        _c(0x90, "RequestFirstModule", [_filename("pattern", pattern=True)], _MODULE_REPLY,
           "Start a module search (one at a time)."),
        _c(0x91, "RequestNextModule", [_HANDLE], _MODULE_REPLY, "Next module of a search."),
        _c(0x92, "CloseModuleHandle", [_HANDLE], [_HANDLE], "End a module search."),
        _c(0x94, "ReadIOMap", [
            f("module_id", u32, "module id"),
            f("offset", u16, "byte offset into the IO map"),
            f("count", u16, "bytes wanted"),
        ], [
            f("module_id", u32, "module id"),
            f("count", computed_length("data", u16), "bytes in data"),
            f("data", counted_bytes("count"), "IO-map bytes"),
        ], "Read a module's IO map."),
        _c(0x95, "WriteIOMap", [
            f("module_id", u32, "module id"),
            f("offset", u16, "byte offset into the IO map"),
            f("count", computed_length("data", u16), "bytes in data"),
            f("data", counted_bytes("count"), "bytes to write"),
        ], [f("module_id", u32, "module id"), f("written", u16, "bytes written")], "Write a module's IO map."),
        _c(0x97, "Boot", [f("magic", AsciiZ(19), "must be \"Let's dance: SAMBA\"")],
           [f("answer", AsciiZ(4), "\"Yes\"")], "Enter the SAM-BA bootloader (USB only)."),
        _c(0x98, "SetBrickName", [f("name", AsciiZ(BRICK_NAME_FIELD), "brick name, ≤ 15 characters")], [],
           "Rename the brick."),
        _c(0x9A, "BTGetAddress", [], [f("address", cs.Bytes(7), "Bluetooth address (6 bytes + 0)")],
           "The brick's Bluetooth address."),
        _c(0x9B, "GetDeviceInfo", [], [
            f("name", AsciiZ(15, terminated=False), "brick name"),
            f("bt_address", cs.Bytes(7), "Bluetooth address (6 bytes + 0)"),
            f("link_quality", cs.Array(BT_CONNECTIONS, u8), "signal strength of the four Bluetooth links"),
            f("free_flash_bytes", u32, "free user flash in bytes"),
        ], "Name, address, link quality and free flash."),
        _c(0xA0, "DeleteUserFlash", [], [], "Delete every user file."),
        _c(0xA1, "PollCommandLength", [f("buffer", u8, "0 = USB poll buffer, 1 = high-speed buffer", lo=0, hi=1)],
           [f("buffer", u8, "buffer"), f("length", u8, "bytes waiting")], "Bytes waiting in a poll buffer."),
        _c(0xA2, "PollCommand", [f("buffer", u8, "buffer", lo=0, hi=1), f("count", u8, "bytes wanted")], [
            f("buffer", u8, "buffer"),
            f("count", computed_length("data"), "bytes in data"),
            f("data", counted_bytes("count"), "bytes read"),
        ], "Read a poll buffer."),
        _c(0xA3, "RenameFile", [_filename("old_filename"), _filename("new_filename")], [],
           "Defined but not handled by the firmware."),
        _c(0xA4, "BluetoothFactoryReset", [], [], "Reset Bluetooth settings (USB only)."),
    )
)

#: (system?, opcode) → Command
COMMANDS: dict[tuple[bool, int], Command] = {(c.system, c.opcode): c for c in DIRECT_COMMANDS + SYSTEM_COMMANDS}
#: name → Command
BY_NAME: dict[str, Command] = {c.name: c for c in DIRECT_COMMANDS + SYSTEM_COMMANDS}


def lookup(system: bool, opcode: int) -> Command | None:
    return COMMANDS.get((system, opcode))
