"""One abstract suite over every transport (python-can's back2back style): each case opens the same brick through
a different link — in process, through pyusb's core and our virtual backend, a pty, TCP, the nxt-server dialect."""

from __future__ import annotations

import contextlib

from emulator.serve import Server
from emulator.usb import backend_for, plug
from hil.transports import open_transport

CASES = ["emu-none", "emu-usb", "emu-bluetooth", "usb-backend", "usb-plug", "serial-pty", "tcp", "nxt-server"]
SERVED = {"serial-pty", "tcp", "nxt-server"}


class Wrapped:
    """A brick seen through a filter: ``mute`` opcodes are never answered; on_disconnect calls are recorded."""

    def __init__(self, brick, mute: set[int] = frozenset()):
        self._brick = brick
        self.mute = set(mute)
        self.disconnects: list[str] = []

    def handle(self, telegram: bytes, link: str = "usb"):
        reply = self._brick.handle(telegram, link)
        if len(telegram) > 1 and telegram[1] in self.mute:
            return None
        return reply

    def on_disconnect(self, link: str) -> None:
        self.disconnects.append(link)
        self._brick.on_disconnect(link)

    def __getattr__(self, name):
        return getattr(self._brick, name)


@contextlib.contextmanager
def open_case(case: str, brick):
    if case.startswith("emu-"):
        with open_transport(f"emu://?link={case[4:]}", brick=brick) as t:
            yield t
    elif case == "usb-backend":
        with open_transport("usb://", backend=backend_for(brick)) as t:
            yield t
    elif case == "usb-plug":
        with plug(brick), open_transport("usb://") as t:
            yield t
    else:
        kind = {"serial-pty": "pty", "tcp": "tcp", "nxt-server": "nxt_server"}[case]
        kw = {"pty": True} if kind == "pty" else {kind: ("127.0.0.1", 0)}
        # tcp and nxt-server at their wire's default model (bluetooth, usb); the pty has the same framing as tcp,
        # so it runs without latency to keep the suite quick (its Bluetooth default is tested in test_serve.py)
        with Server(brick, link={"pty": "none"}, **kw) as server:
            where = server.endpoints[kind]
            url = {"pty": f"serial://{where}", "tcp": f"tcp://{where}", "nxt_server": f"nxt-server://{where}"}[kind]
            with open_transport(url) as t:
                yield t


