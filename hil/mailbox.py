"""Mailboxes of a running program (§8): 0–9 are the program's inboxes, 10–19 the outboxes it leaves for the PC."""

from __future__ import annotations

from nxt_proto import status
from nxt_proto.constants import MAILBOX_COUNT, MAILBOX_INBOXES

from .brick import Brick

__all__ = ["Mailbox"]


class Mailbox:
    """One queue. ``send`` writes into it; ``receive`` reads from it (``None`` when it is empty)."""

    def __init__(self, brick: Brick, queue: int):
        if not 0 <= queue < MAILBOX_COUNT:
            raise ValueError(f"mailbox queue {queue} is out of range; allowed: 0..{MAILBOX_COUNT - 1}")
        self.brick = brick
        self.queue = queue

    @property
    def is_outbox(self) -> bool:
        return self.queue >= MAILBOX_INBOXES

    def send(self, data: bytes | str) -> None:
        """≤ 58 bytes; the NUL terminator is added."""
        self.brick.message_write(self.queue, data)

    def receive(self, remove: bool = True) -> bytes | None:
        try:
            return self.brick.message_read(self.queue, self.queue, remove)
        except status.MailboxEmpty:
            return None

    def __repr__(self) -> str:
        return f"<Mailbox {self.queue}{' (outbox)' if self.is_outbox else ''}>"
