"""Status codes of replies (reference §5) and the exceptions they raise.

There is one exception class per code family (:class:`DirectCommandError`, :class:`LoaderError`) and, under it,
one class per code, generated from :data:`STATUS_CODES`, so callers can catch ``status.MailboxEmpty`` or a whole
family.  Every raise builds a fresh instance that carries the code, its meaning, the opcode and the command name.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import IntEnum
from typing import Final

SUCCESS: Final = 0x00


@dataclass(frozen=True)
class StatusCode:
    code: int
    name: str  #: CamelCase, also the exception class name
    meaning: str
    family: str  #: "direct" or "loader"

    @property
    def constant(self) -> str:
        """UPPER_SNAKE form of :attr:`name`, the member name in :class:`Status` (``OutOfRange`` → ``OUT_OF_RANGE``)."""
        return re.sub(r"(?<!^)(?=[A-Z])", "_", self.name).upper()


def _table(family: str, rows: str) -> dict[int, StatusCode]:
    out: dict[int, StatusCode] = {}
    for line in rows.strip().splitlines():
        code, name, meaning = (part.strip() for part in line.split("|"))
        out[int(code, 16)] = StatusCode(int(code, 16), name, meaning, family)
    return out


#: Every code the reference defines (§5).
STATUS_CODES: Final[dict[int, StatusCode]] = {
    **_table(
        "direct",
        """
        10 | DatalogBufferWrapped | datalog buffer wrapped
        20 | PendingCommunication | pending communication transaction in progress
        40 | MailboxEmpty | specified mailbox queue is empty
        BD | RequestFailed | request failed (i.e. specified file not found)
        BE | UnknownOpcode | unknown command opcode
        BF | InsanePacket | insane packet
        C0 | OutOfRange | data contains out-of-range values
        DD | CommunicationBusError | communication bus error
        DE | NoFreeCommBuffer | no free memory in communication buffer
        DF | InvalidChannel | specified channel/connection is not valid
        E0 | ChannelNotConfigured | specified channel/connection not configured or busy
        EC | NoActiveProgram | no active program
        ED | IllegalSize | illegal size specified
        EE | IllegalMailbox | illegal mailbox queue ID specified
        EF | InvalidField | attempted to access invalid field of a structure
        F0 | BadInputOutput | bad input or output specified
        FA | BadPointer | bad pointer
        FB | InsufficientMemory | insufficient memory available
        FC | VersionMismatch | version mismatch
        FD | MalformedFile | malformed file contents
        FE | IllegalInstruction | illegal instruction
        FF | BadArguments | bad arguments
        """,
    ),
    **_table(
        "loader",
        """
        81 | NoMoreHandles | no more handles
        82 | NoSpace | no space
        83 | NoMoreFiles | no more files
        84 | EndOfFileExpected | end of file expected
        85 | EndOfFile | end of file
        86 | NotALinearFile | not a linear file
        87 | FileNotFound | file not found
        88 | HandleAlreadyClosed | handle already closed
        89 | NoLinearSpace | no linear space
        8A | UndefinedError | undefined error
        8B | FileIsBusy | file is busy
        8C | NoWriteBuffers | no write buffers
        8D | AppendNotPossible | append not possible
        8E | FileIsFull | file is full
        8F | FileExists | file exists
        90 | ModuleNotFound | module not found
        91 | OutOfBoundary | out of boundary
        92 | IllegalFileName | illegal file name
        93 | IllegalHandle | illegal handle
        94 | BluetoothBusy | Bluetooth busy
        95 | BluetoothConnectFailed | Bluetooth connect failed
        96 | BluetoothTimeout | Bluetooth timeout
        97 | FileTransferTimeout | file transfer timeout
        98 | DestinationExists | destination already exists
        99 | SourceMissing | source missing
        9A | StreamError | stream error
        9B | CloseError | close error
        """,
    ),
}


#: Every code as an ``IntEnum`` derived from :data:`STATUS_CODES` (plus ``SUCCESS``), so code compares and sends
#: ``Status.OUT_OF_RANGE`` instead of restating 0xC0.
Status = IntEnum("Status", {"SUCCESS": SUCCESS, **{e.constant: c for c, e in STATUS_CODES.items()}},
                 module=__name__)
Status.__doc__ = "Status byte of a reply (reference §5); generated from STATUS_CODES."


def meaning(code: int) -> str:
    entry = STATUS_CODES.get(code)
    if code == SUCCESS:
        return "success"
    return entry.meaning if entry else f"undefined status code 0x{code:02X}"


class NXTError(Exception):
    """Base of every error this project raises about the NXT protocol."""


class ProtocolError(NXTError, ValueError):
    """Bytes that do not form a valid telegram: too short, wrong type, wrong opcode, bad framing."""


class FramingError(ProtocolError):
    """The byte stream could not be split into telegrams (bad length prefix, unknown leading byte)."""


class StatusError(NXTError):
    """The brick answered with a non-zero status."""

    code: int = -1

    def __init__(self, code: int, opcode: int | None = None, command: str | None = None, reply=None):
        self.code = code
        self.opcode = opcode
        self.command = command
        self.meaning = meaning(code)
        #: The decoded reply (when it carried a payload), e.g. the zero-padded data of Read at end of file.
        self.reply = reply
        where = ""
        if command is not None and opcode is not None:
            where = f" to {command} (opcode 0x{opcode:02X})"
        elif opcode is not None:
            where = f" to opcode 0x{opcode:02X}"
        super().__init__(f"NXT status 0x{code:02X}{where}: {self.meaning}")


class DirectCommandError(StatusError):
    """A status of the direct-command / VM family (§5, 0x10–0xFF outside the loader range)."""


class LoaderError(StatusError):
    """A status of the loader / system-command family (§5, 0x81–0x9B)."""


class UndefinedStatusError(StatusError):
    """A status code the reference does not define (still raised, with its number)."""


_FAMILY_BASE: dict[str, type[StatusError]] = {"direct": DirectCommandError, "loader": LoaderError}

#: code → exception class, one per code.
ERRORS: Final[dict[int, type[StatusError]]] = {}
for _code, _entry in STATUS_CODES.items():
    _cls = type(_entry.name, (_FAMILY_BASE[_entry.family],), {"code": _code, "__doc__": _entry.meaning + "."})
    _cls.__module__ = __name__
    ERRORS[_code] = _cls
    globals()[_entry.name] = _cls
del _code, _entry, _cls


def error_for(code: int, opcode: int | None = None, command: str | None = None, reply=None) -> StatusError:
    """A fresh exception instance for ``code``."""
    cls = ERRORS.get(code, UndefinedStatusError)
    return cls(code, opcode, command, reply)


def raise_for_status(code: int, opcode: int | None = None, command: str | None = None, reply=None) -> None:
    if code != SUCCESS:
        raise error_for(code, opcode, command, reply)

