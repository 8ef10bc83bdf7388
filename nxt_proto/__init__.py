"""The NXT direct-command and system-command protocol, sans-IO.

``nxt_proto.commands`` is the table, ``nxt_proto.codec`` turns it into message classes and encoders/decoders,
``nxt_proto.framing`` splits byte streams of the USB, Bluetooth and nxt-server links, ``nxt_proto.status`` holds
the status codes and their exceptions.
"""

from . import codec, commands, constants, framing, status
from .codec import (
    REPLIES,
    REQUESTS,
    DecodedRequest,
    ShortTelegramError,
    UnknownCommandError,
    decode_reply,
    decode_request,
    encode_request,
    error_reply,
    reply_class,
    reply_wanted,
    request_class,
)
from .commands import BY_NAME, COMMANDS, Command, lookup
from .describe import describe
from .status import FramingError, NXTError, ProtocolError, StatusError

__all__ = [
    "codec", "commands", "constants", "framing", "status", "REPLIES", "REQUESTS", "DecodedRequest",
    "ShortTelegramError", "UnknownCommandError", "decode_reply", "decode_request", "encode_request",
    "error_reply", "reply_class", "request_class", "reply_wanted", "BY_NAME", "COMMANDS", "Command", "lookup",
    "describe", "FramingError", "NXTError", "ProtocolError", "StatusError",
]
