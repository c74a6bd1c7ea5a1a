"""The motion controller's ASCII protocol (MicroMo MVP 2001 A01), shared by the rig driver and the emulator.

A command is ``"<node> <CMD>[ <arg>]\\r"`` with a decimal integer argument.  A command with an
argument sets a value and gives no reply; a query (no argument) is answered with
``"\\r\\n" + 4-digit node + " " + hex value + "\\r\\n"``, e.g. ``b"\\r\\n0001 000001F4\\r\\n"``.
Positions are 8 hex digits, two's complement.

COMMANDS is the one table of what the driver uses, from public drivers of the controller.  An
operator with the manual corrects a mnemonic or a reply width here, and only here.  No direct
torque command is documented.  So torque is made by commanding a velocity that the motor can
never reach, in the direction of the torque, and setting the current limit to the wanted current
each sample: the velocity loop saturates at the limit, and the motor gives torque = Kt x current.
"""

from __future__ import annotations

from typing import NamedTuple

from ..errors import Rest2restError


class Command(NamedTuple):
    mnemonic: str
    reply_digits: int  # hex digits of the reply value; 0 = a set/action command, no reply
    signed: bool  # reply value in two's complement
    meaning: str


COMMANDS = {
    "enable": Command("EN", 0, False, "enable the drive"),
    "disable": Command("DI", 0, False, "disable the drive (motor off)"),
    "abort": Command("AB", 0, False, "abort motion"),
    "velocity": Command("V", 0, False, "velocity mode at <arg> rpm (the saturating velocity)"),
    "current_limit": Command("ANO", 0, False, "current limit <arg>, in the controller's units (see torque)"),
    "pwm_limit": Command("SM", 0, False, "PWM limit <arg>"),
    "home": Command("HO", 0, False, "set the motor encoder position to <arg> counts"),
    "load_absolute": Command("LA", 0, False, "load an absolute target position, <arg> counts"),
    "move": Command("M", 0, False, "start the position move to the loaded target"),
    "position": Command("POS", 8, True, "query: motor encoder (disk 1) position, counts"),
    "external_position": Command("EP", 8, True, "query: external encoder (disk 2) position, counts"),
    "status": Command("ST", 4, False, "query: status word"),
}
STATUS_DISABLED = 0x100  # drive not enabled
STATUS_ESTOP = 0x800  # emergency stop
STATUS_MOVING = 0x010  # a position move is in progress (LA/M)
BITS_PER_BYTE = 10  # 8N1 framing: start + 8 data + stop bits


class ProtocolError(Rest2restError):
    """A reply that is not what the protocol says."""


def command_bytes(name: str, arg: int | None = None, node: int = 1) -> bytes:
    """The bytes of COMMANDS[name] for `node`, with an integer argument (a set command) or none."""
    text = f"{node} {COMMANDS[name].mnemonic}" + ("" if arg is None else f" {int(arg)}")
    return (text + "\r").encode("ascii")


def reply_size(name: str) -> int:
    """Bytes of the reply to query `name`: CR LF, 4-digit node, space, value, CR LF."""
    return 2 + 4 + 1 + COMMANDS[name].reply_digits + 2


def reply_bytes(name: str, value: int, node: int = 1) -> bytes:
    """The controller's reply to query `name` (the emulator's side)."""
    spec = COMMANDS[name]
    width = 4 * spec.reply_digits
    if spec.signed and not -(1 << (width - 1)) <= value < (1 << (width - 1)):
        raise ProtocolError(f"{name}: value {value} does not fit {spec.reply_digits} hex digits")
    return f"\r\n{node:04d} {value % (1 << width):0{spec.reply_digits}X}\r\n".encode("ascii")


def parse_reply(data: bytes, name: str, node: int = 1) -> int:
    """The integer value of a reply to query `name`; ProtocolError saying what is wrong."""
    spec = COMMANDS[name]
    if len(data) < reply_size(name):
        raise ProtocolError(f"{spec.mnemonic}: short reply {data!r} ({len(data)} of {reply_size(name)} bytes)")
    text = data.decode("ascii", errors="replace")
    head, value = text[2:6], text[7:-2]
    if not (text.startswith("\r\n") and text.endswith("\r\n") and text[6] == " " and head.isdigit()):
        raise ProtocolError(f"{spec.mnemonic}: garbled reply {data!r}")
    if int(head) != node:
        raise ProtocolError(f"{spec.mnemonic}: reply from node {int(head)}, expected node {node}")
    try:
        number = int(value, 16)
    except ValueError:
        raise ProtocolError(f"{spec.mnemonic}: reply value {value!r} is not hexadecimal") from None
    width = 4 * spec.reply_digits
    return number - (1 << width) if spec.signed and number >= 1 << (width - 1) else number


def parse_command(line: bytes) -> tuple[int, str, int | None]:
    """(node, mnemonic, argument or None) of one command line without its CR (the emulator's side).
    ValueError if the line is not '<node> <CMD>[ <arg>]'."""
    parts = line.decode("ascii").split()
    if len(parts) not in (2, 3) or not parts[0].isdigit():
        raise ValueError(f"not a command: {line!r}")
    return int(parts[0]), parts[1].upper(), int(parts[2]) if len(parts) == 3 else None


def tick_time(baud: int, queries: list[str], commands: int, latency: float, node: int = 1) -> float:
    """Time (s) one tick's exchange takes on a full-duplex line of `baud` bit/s.

    The driver writes its queries first, then `commands` bytes of set commands, in one burst.  The
    controller answers each query `latency` s after receiving it, and no sooner than the previous
    reply has finished.  The tick ends when the last reply has arrived or the burst is sent.
    """
    byte = BITS_PER_BYTE / baud
    sent = done = 0.0
    for name in queries:
        sent += len(command_bytes(name, node=node)) * byte
        done = max(done, sent + latency) + reply_size(name) * byte
    return max(done, sent + commands * byte)
