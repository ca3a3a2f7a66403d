"""The socketcand server's half of the conversation, without sockets."""

from hypothesis import given
from hypothesis import strategies as st

from protocols.link.socketcand_server import SocketcandParser


def handshake() -> SocketcandParser:
    p = SocketcandParser("can0")
    assert p.feed(b"< open can0 >") == ([], b"< ok >")
    assert p.feed(b"< rawmode >") == ([], b"< ok >")
    return p


def test_python_can_handshake_then_frames():
    p = handshake()
    frames, reply = p.feed(b"< send 123 3 11 22 ab >< send 7ff 0  >")
    assert frames == [(0x123, bytes([0x11, 0x22, 0xAB])), (0x7FF, b"")] and reply == b""
    frames, _ = p.feed(b"< send 12")  # split across TCP segments
    frames2, _ = p.feed(b"3 1 ff >")
    assert frames == [] and frames2 == [(0x123, b"\xff")]
    assert not p.rejected


def test_refusals_are_counted_by_reason():
    p = SocketcandParser("can0")
    assert p.feed(b"< send 123 1 11 >")[1].startswith(b"< error")  # before rawmode
    assert p.feed(b"< open can1 >")[1].startswith(b"< error")  # wrong channel
    p = handshake()
    p.feed(b"< send 12345678 1 11 >< send 123 2 11 >< send xyz 1 11 >< bogus >" + b"<" + b"x" * 300)
    assert dict(p.rejected) == {"extended_id": 1, "socketcand_syntax": 4}


@given(st.binary(max_size=300), st.integers(0, 0x7FF), st.binary(max_size=8))
def test_garbage_never_raises_and_the_next_message_gets_through(garbage, can_id, data):
    p = handshake()
    p.feed(garbage)
    p.feed(b">")  # closes whatever partial message the garbage opened
    line = b"< send %X %X %s >" % (can_id, len(data), b" ".join(b"%x" % b for b in data))
    frames, _ = p.feed(line)
    assert frames == [(can_id, data)]
