"""Golden byte vectors for every command of the reference (§2, §3), written by hand from its tables.

Each entry: command name → (request fields, request hex, reply fields, reply hex).  Hex strings are spaced by
field so a reader can check them against the reference row.  Names are NUL-padded to their field sizes.
"""

from __future__ import annotations


def _name(s: str, size: int = 20) -> str:
    raw = s.encode("ascii").ljust(size, b"\0")
    return raw.hex()


N_FOO = _name("foo.rxe")
N_LOG = _name("data.log")
N_PAT = _name("*.*")

GOLDEN: dict[str, tuple[dict, str, dict, str]] = {
    # direct commands (§2): request 00 op …, reply 02 op 00 …
    "StartProgram": ({"filename": "foo.rxe"}, "00 00" + N_FOO, {}, "02 00 00"),
    "StopProgram": ({}, "00 01", {}, "02 01 00"),
    "PlaySoundFile": ({"loop": 1, "filename": "foo.rxe"}, "00 02 01" + N_FOO, {}, "02 02 00"),
    "PlayTone": ({"frequency_hz": 440, "duration_ms": 200}, "00 03 b801 c800", {}, "02 03 00"),
    "SetOutputState": (
        {"port": 1, "power": -75, "mode": 5, "regulation_mode": 1, "turn_ratio": -50, "run_state": 0x20,
         "tacho_limit_deg": 720},
        "00 04 01 b5 05 01 ce 20 d0020000", {}, "02 04 00"),
    "SetInputMode": ({"port": 3, "sensor_type": 0x0B, "sensor_mode": 0x00}, "00 05 03 0b 00", {}, "02 05 00"),
    "GetOutputState": (
        {"port": 2}, "00 06 02",
        {"port": 2, "power": 50, "mode": 7, "regulation_mode": 1, "turn_ratio": 0, "run_state": 0x20,
         "tacho_limit_deg": 360, "tacho_count_deg": 100, "block_tacho_count_deg": -1, "rotation_count_deg": 65536},
        "02 06 00 02 32 07 01 00 20 68010000 64000000 ffffffff 00000100"),
    "GetInputValues": (
        {"port": 0}, "00 07 00",
        {"port": 0, "valid": 1, "calibrated": 0, "sensor_type": 5, "sensor_mode": 0x80, "raw_adc": 500,
         "normalized": 600, "scaled": -5, "calibrated_value": 0},
        "02 07 00 00 01 00 05 80 f401 5802 fbff 0000"),
    "ResetInputScaledValue": ({"port": 1}, "00 08 01", {}, "02 08 00"),
    "MessageWrite": ({"inbox": 2, "message": b"hi\0"}, "00 09 02 03 686900", {}, "02 09 00"),
    "ResetMotorPosition": ({"port": 0, "relative": 1}, "00 0a 00 01", {}, "02 0a 00"),
    "GetBatteryLevel": ({}, "00 0b", {"voltage_mv": 8200}, "02 0b 00 0820"),
    "StopSoundPlayback": ({}, "00 0c", {}, "02 0c 00"),
    "KeepAlive": ({}, "00 0d", {"sleep_limit_ms": 600000}, "02 0d 00 c0270900"),
    "LSGetStatus": ({"port": 3}, "00 0e 03", {"bytes_ready": 1}, "02 0e 00 01"),
    "LSWrite": ({"port": 3, "rx_len": 1, "tx_data": b"\x02\x42"}, "00 0f 03 02 01 0242", {}, "02 0f 00"),
    "LSRead": ({"port": 3}, "00 10 03", {"count": 1, "data": b"\x19" + bytes(15)},
               "02 10 00 01 19" + "00" * 15),
    "GetCurrentProgramName": ({}, "00 11", {"filename": "foo.rxe"}, "02 11 00" + N_FOO),
    "GetButtonState": ({}, "00 12", {}, "02 12 00"),
    "MessageRead": ({"remote_inbox": 10, "local_inbox": 0, "remove": 1}, "00 13 0a 00 01",
                    {"local_inbox": 0, "size": 3, "message": b"ok\0" + bytes(56)},
                    "02 13 00 00 03 6f6b00" + "00" * 56),
    "DatalogRead": ({"remove": 1}, "00 19 01", {"size": 2, "data": b"\x01\x02" + bytes(58)},
                    "02 19 00 02 0102" + "00" * 58),
    "DatalogSetTimes": ({"sync_time_ms": 1000}, "00 1a e8030000", {}, "02 1a 00"),
    "BTGetContactCount": ({}, "00 1b", {"count": 0}, "02 1b 00 00"),
    "BTGetContactName": ({"index": 0}, "00 1c 00", {"device_type": 0, "name": "PC"},
                         "02 1c 00 00 " + _name("PC", 17)),
    "BTGetConnCount": ({}, "00 1d", {"count": 4}, "02 1d 00 04"),
    "BTGetConnName": ({"index": 1}, "00 1e 01", {"device_type": 0, "name": ""}, "02 1e 00 00 " + "00" * 17),
    "SetProperty": ({"property": 2, "value": 60000}, "00 1f 02 60ea0000", {}, "02 1f 00"),
    "GetProperty": ({"property": 1}, "00 20 01", {"value": b"\x03"}, "02 20 00 03"),
    "UpdateResetCount": ({"port": 2}, "00 21 02", {}, "02 21 00"),
    # system commands (§3): request 01 op …, reply 02 op 00 …
    "OpenRead": ({"filename": "foo.rxe"}, "01 80" + N_FOO, {"handle": 3, "size_bytes": 1000}, "02 80 00 03 e8030000"),
    "OpenWrite": ({"filename": "foo.rxe", "size_bytes": 1000}, "01 81" + N_FOO + "e8030000", {"handle": 0},
                  "02 81 00 00"),
    "Read": ({"handle": 3, "count": 4}, "01 82 03 0400", {"handle": 3, "data": b"abcd"},
             "02 82 00 03 0400 61626364"),
    "Write": ({"handle": 0, "data": b"xyz"}, "01 83 00 78797a", {"handle": 0, "written": 3}, "02 83 00 00 0300"),
    "Close": ({"handle": 5}, "01 84 05", {"handle": 5}, "02 84 00 05"),
    "Delete": ({"filename": "foo.rxe"}, "01 85" + N_FOO, {"filename": "foo.rxe"}, "02 85 00" + N_FOO),
    "FindFirst": ({"pattern": "*.*"}, "01 86" + N_PAT, {"handle": 1, "filename": "data.log", "size_bytes": 12},
                  "02 86 00 01" + N_LOG + "0c000000"),
    "FindNext": ({"handle": 1}, "01 87 01", {"handle": 1, "filename": "foo.rxe", "size_bytes": 256},
                 "02 87 00 01" + N_FOO + "00010000"),
    "GetFirmwareVersion": ({}, "01 88", {"protocol_minor": 0x7C, "protocol_major": 1, "firmware_minor": 0x1D,
                                         "firmware_major": 1}, "02 88 00 7c 01 1d 01"),
    "OpenWriteLinear": ({"filename": "foo.rxe", "size_bytes": 16}, "01 89" + N_FOO + "10000000", {"handle": 2},
                        "02 89 00 02"),
    "OpenReadLinear": ({"filename": "foo.rxe"}, "01 8a" + N_FOO, {}, "02 8a 00"),
    "OpenWriteData": ({"filename": "data.log", "size_bytes": 100}, "01 8b" + N_LOG + "64000000", {"handle": 4},
                      "02 8b 00 04"),
    "OpenAppendData": ({"filename": "data.log"}, "01 8c" + N_LOG, {"handle": 4, "available_bytes": 88},
                       "02 8c 00 04 58000000"),
    "CropDataFile": ({"handle": 4}, "01 8d 04", {"handle": 4}, "02 8d 00 04"),
    "RequestFirstModule": ({"pattern": "*.mod"}, "01 90" + _name("*.mod"),
                           {"handle": 0, "module_name": "Output.mod", "module_id": 0x00020001,
                            "module_size_bytes": 0, "iomap_size_bytes": 97},
                           "02 90 00 00" + _name("Output.mod") + "01000200 00000000 6100"),
    "RequestNextModule": ({"handle": 0}, "01 91 00",
                          {"handle": 0, "module_name": "Input.mod", "module_id": 0x00030001,
                           "module_size_bytes": 0, "iomap_size_bytes": 80},
                          "02 91 00 00" + _name("Input.mod") + "01000300 00000000 5000"),
    "CloseModuleHandle": ({"handle": 0}, "01 92 00", {"handle": 0}, "02 92 00 00"),
    "ReadIOMap": ({"module_id": 0x000A0001, "offset": 119, "count": 2}, "01 94 01000a00 7700 0200",
                  {"module_id": 0x000A0001, "data": b"\x00\xff"}, "02 94 00 01000a00 0200 00ff"),
    "WriteIOMap": ({"module_id": 0x00020001, "offset": 0, "data": b"\x01"}, "01 95 01000200 0000 0100 01",
                   {"module_id": 0x00020001, "written": 1}, "02 95 00 01000200 0100"),
    "Boot": ({"magic": "Let's dance: SAMBA"}, "01 97" + _name("Let's dance: SAMBA", 19), {"answer": "Yes"},
             "02 97 00 59657300"),
    "SetBrickName": ({"name": "NXT"}, "01 98" + _name("NXT", 16), {}, "02 98 00"),
    "BTGetAddress": ({}, "01 9a", {"address": bytes.fromhex("00165301020300")}, "02 9a 00 00165301020300"),
    "GetDeviceInfo": ({}, "01 9b", {"name": "NXT", "bt_address": bytes.fromhex("00165301020300"),
                                    "link_quality": [0, 0, 0, 0], "free_flash_bytes": 122112},
                      "02 9b 00" + _name("NXT", 15) + "00165301020300 00000000 00dd0100"),
    "DeleteUserFlash": ({}, "01 a0", {}, "02 a0 00"),
    "PollCommandLength": ({"buffer": 0}, "01 a1 00", {"buffer": 0, "length": 0}, "02 a1 00 00 00"),
    "PollCommand": ({"buffer": 0, "count": 2}, "01 a2 00 02", {"buffer": 0, "data": b"\x07\x08"},
                    "02 a2 00 00 02 0708"),
    "RenameFile": ({"old_filename": "foo.rxe", "new_filename": "data.log"}, "01 a3" + N_FOO + N_LOG, {},
                   "02 a3 00"),
    "BluetoothFactoryReset": ({}, "01 a4", {}, "02 a4 00"),
}
