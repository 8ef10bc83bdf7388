"""Small helpers of the reliability suite (bounded waits only)."""

from __future__ import annotations

import time

from hil.brick import Brick
from hil.errors import LinkClosed, LinkError
from hil.transports import open_transport


def connect_when_free(url: str, attempts: int = 100, pause_s: float = 0.01, **kw) -> Brick:
    """Connect to a served endpoint that may still be finishing its previous client (it refuses while busy).

    Bounded: at most ``attempts`` tries, ``pause_s`` apart."""
    last: Exception | None = None
    for _ in range(attempts):
        try:
            t = open_transport(url)
        except LinkError as exc:  # nxt-server: the refusal arrives as the answer to the link-type query
            if "busy" not in str(exc):
                raise
            last = exc
            time.sleep(pause_s)
            continue
        b = Brick(t, **kw)
        try:
            b.keep_alive()
            return b
        except LinkClosed as exc:
            last = exc
            t.close()
            time.sleep(pause_s)
    raise AssertionError(f"{url} still busy after {attempts} attempts: {last}")
