"""Transports: one small module per link, chosen by the URL's scheme (pyserial's URL handlers are the model).

``open_transport("usb://")``, ``"usb://001653ABCDEF"``, ``"serial:///dev/rfcomm0"``, ``"serial://COM5"``,
``"bt://00:16:53:AB:CD:EF"``, ``"tcp://127.0.0.1:5555"``, ``"nxt-server://127.0.0.1:2727"``,
``"emu://?link=bluetooth&seed=3"``.  The scheme ``x-y`` is served by the module ``hil.transports.xy``, which
exposes ``transport_class``; a new link is a new module and touches no other.
"""

from __future__ import annotations

import importlib
import re

from ..errors import LinkError
from .base import Transport, WallClock

__all__ = ["open_transport", "Transport", "WallClock", "SCHEMES", "module_for"]

#: The schemes shipped here (others are found by module name).
SCHEMES = ("emu", "usb", "serial", "bt", "tcp", "nxt-server")

_SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]*)://")


def module_for(url: str):
    match = _SCHEME.match(url)
    if not match:
        raise LinkError(f"{url!r} is not a link URL; expected one of "
                        + ", ".join(f"{s}://" for s in SCHEMES), url)
    scheme = match.group(1).lower()
    name = re.sub(r"[^a-z0-9]", "", scheme)
    try:
        module = importlib.import_module(f"{__name__}.{name}")
    except ModuleNotFoundError as exc:
        if exc.name != f"{__name__}.{name}":
            raise
        module = None
    if module is None or not hasattr(module, "transport_class"):
        raise LinkError(f"{url!r}: no transport for scheme {scheme!r}; known: {', '.join(SCHEMES)}", url)
    return module


def open_transport(url: str, **kw) -> Transport:
    """Open the link named by ``url``; keyword arguments go to the link's transport class."""
    return module_for(url).transport_class(url, **kw)
