"""Transports: one small module per link, chosen by the URL's scheme (pyserial's URL handlers are the model).

``open_transport("usb://")``, ``"usb://001653ABCDEF"``, ``"serial:///dev/rfcomm0"``, ``"serial://COM5"``,
``"bt://00:16:53:AB:CD:EF"``, ``"tcp://127.0.0.1:5555"``, ``"nxt-server://127.0.0.1:2727"``,
``"emu://?link=bluetooth&seed=3"``.  The scheme ``x-y`` is served by the module ``hil.transports.xy``, which
exposes ``transport_class`` (and optionally ``check_url(url)``, which rejects a malformed URL without opening
anything); a new link is a new module and touches no other.
"""

from __future__ import annotations

import importlib
import re

from ..errors import LinkError
from .base import Transport, WallClock

__all__ = ["open_transport", "check_url", "link_info", "Transport", "WallClock", "SCHEMES", "module_for"]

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


def check_url(url: str) -> None:
    """Raise :class:`~hil.errors.LinkError` if ``url`` names no known scheme or its link module finds it malformed
    (opens nothing: safe to call once up front, e.g. for a command-line option)."""
    check = getattr(module_for(url), "check_url", None)
    if check is not None:
        check(url)


def open_transport(url: str, **kw) -> Transport:
    """Open the link named by ``url``; keyword arguments go to the link's transport class."""
    return module_for(url).transport_class(url, **kw)


def link_info(transport) -> tuple[str, str]:
    """What a transport can honestly say about its link: ``(name, kind)``.

    On ``emu://`` the kind is ``"link model"`` and the name the latency model in use (``none``, ``usb``,
    ``bluetooth``).  Elsewhere the kind is ``"framing"``: the transport knows how it frames telegrams (and the
    Read/Write sizes that go with it), not what lies behind the wire — a ``tcp://`` emulator speaks Bluetooth framing
    whatever latency model its server applies.
    """
    model = getattr(transport, "model", None)
    name = getattr(model, "name", None)
    if isinstance(name, str):
        return name, "link model"
    return str(getattr(transport, "link", "?")), "framing"
