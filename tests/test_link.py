"""magfuse.link without a board: pyserial's loop:// hands back what the host writes, so a test puts the
board's frames on the line itself, and a board that never answers costs a short injected timeout."""

from __future__ import annotations

import pytest

from magfuse.errors import UserError
from magfuse.fw import wire
from magfuse.link import BoardLink, BoardRefused, NoAnswer

HELLO = {"fw_version": "magfuse-fw test", "role": "mobile", "board_id": 7, "mac": b"\x02" * 6}


@pytest.fixture
def loop():
    with BoardLink("loop://") as link:
        yield link


def test_a_hello_on_the_line_is_taken_and_the_hosts_own_frames_are_not(loop):
    loop.send(wire.HELLO, HELLO)  # looped back after the host's own COMMAND frames, which it ignores
    assert loop.hello(timeout_s=1.0) == HELLO
    assert loop.hello_msg == HELLO


def test_a_board_of_another_role_is_one_sentence(loop):
    loop.send(wire.HELLO, dict(HELLO, role="anchor"))
    with pytest.raises(
        UserError, match=r"^the board on loop:// is a anchor \(board 7\); this needs a mobile$"
    ):
        loop.hello(timeout_s=1.0)


def test_silence_is_a_user_error_after_the_timeout_given(loop):
    with pytest.raises(UserError, match="no board said HELLO on loop:// within 0 s"):
        loop.hello(timeout_s=0.2)
    with pytest.raises(NoAnswer, match="no answer from the board on loop:// within 0 s"):
        loop.request({"cmd": wire.CMD_HELLO_REQUEST}, timeout_s=0.2)


def test_an_error_quoting_the_command_is_a_refusal(loop):
    ref = loop.seq  # the seq request() is about to send: the board's answer is on the line first
    loop.port.write(wire.encode(wire.ERROR, 0, {"ref_seq": ref, "code": wire.BUSY, "text": "sampling"}))
    with pytest.raises(BoardRefused, match="the board refused the command: BUSY: sampling") as e:
        loop.request({"cmd": wire.CMD_HELLO_REQUEST}, timeout_s=1.0)
    assert e.value.code == wire.BUSY


def test_a_frame_of_another_protocol_version_is_one_sentence(loop):
    frame = wire.frame_bytes(wire.HELLO, 0, wire.pack(wire.HELLO, HELLO), version=wire.VERSION + 1)
    loop.port.write(frame)
    with pytest.raises(UserError, match=r"^loop://: .*version"):
        loop.hello(timeout_s=1.0)
