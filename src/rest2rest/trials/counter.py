"""The separate quadrature counter's ASCII protocol: both encoders in one query, on a link of its own.

At the baud rates the public drivers show for the controller (9600, 19200) reading both encoders
through it every 5 ms does not fit (config/README.md, the bandwidth budget).  With
trials.rig.encoders.source: counter the encoders go to a separate two-channel quadrature counter
(e.g. a small microcontroller board with a USB serial port) and the controller link carries only
the torque commands.  Its protocol is this project's own, kept as simple as a firmware can be:

- query: the two bytes ``b"E\\r"``;
- reply: both counts as 8 hex digits each, two's complement (32-bit counters that wrap), disk 1
  first, one space between, then CR LF: ``b"0000012C FFFFFF9C\\r\\n"`` (disk 1 at +300, disk 2 at
  -100 counts), always REPLY_SIZE = 19 bytes, sent at once (no reply delay of its own needed);
- nothing else: any other byte sequence gets no reply.  The counts are never reset by the driver
  (it subtracts each trial's start counts), so the counter needs no zero command.

The emulator serves it beside the controller (`rest2rest rig-emulator --counter`).
"""

from __future__ import annotations

from .protocol import ProtocolError

QUERY = b"E\r"
REPLY_SIZE = 8 + 1 + 8 + 2
DIGITS = 8


def _signed(text: str) -> int:
    number = int(text, 16)
    return number - (1 << 32) if number >= 1 << 31 else number


def reply_bytes(count1: int, count2: int) -> bytes:
    """The counter's reply to QUERY (the emulator's side): counts wrapped to 32 bits."""
    return f"{count1 % (1 << 32):08X} {count2 % (1 << 32):08X}\r\n".encode("ascii")


def parse_reply(data: bytes) -> tuple[int, int]:
    """(disk 1 counts, disk 2 counts) of one reply; ProtocolError saying what is wrong."""
    if len(data) < REPLY_SIZE:
        raise ProtocolError(f"counter: short reply {data!r} ({len(data)} of {REPLY_SIZE} bytes)")
    text = data.decode("ascii", errors="replace")
    if not (text.endswith("\r\n") and text[DIGITS] == " " and len(text) == REPLY_SIZE):
        raise ProtocolError(f"counter: garbled reply {data!r}")
    try:
        return _signed(text[:DIGITS]), _signed(text[DIGITS + 1:DIGITS * 2 + 1])
    except ValueError:
        raise ProtocolError(f"counter: reply {data!r} is not two hexadecimal counts") from None
