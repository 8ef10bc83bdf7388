"""nxt_proto.status: the Status enum is derived from STATUS_CODES, one definition per code."""

from __future__ import annotations

from nxt_proto import status
from nxt_proto.status import STATUS_CODES, SUCCESS, Status


def test_status_has_exactly_the_table_codes_plus_success():
    assert {int(s) for s in Status} == set(STATUS_CODES) | {SUCCESS}
    assert Status.SUCCESS == SUCCESS == 0


def test_status_names_are_the_table_names_in_upper_snake_case():
    for code, entry in STATUS_CODES.items():
        assert Status(code).name == entry.constant
    assert (Status.OUT_OF_RANGE, Status.NO_ACTIVE_PROGRAM, Status.MAILBOX_EMPTY) == (0xC0, 0xEC, 0x40)
    assert (Status.FILE_NOT_FOUND, Status.END_OF_FILE, Status.UNDEFINED_ERROR) == (0x87, 0x85, 0x8A)
    assert Status.NOT_A_LINEAR_FILE == 0x86 and Status.ILLEGAL_FILE_NAME == 0x92


def test_a_status_member_raises_the_class_of_its_code():
    err = status.error_for(Status.MAILBOX_EMPTY, 0x13, "MessageRead")
    assert isinstance(err, status.MailboxEmpty) and err.code == 0x40
    assert "0x40" in str(err) and "mailbox queue is empty" in str(err)
