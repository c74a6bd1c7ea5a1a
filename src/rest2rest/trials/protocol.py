"""The motion controller's ASCII protocol (MicroMo MVP 2001 A01), shared by the rig driver and the emulator.

A command is ``"<node> <CMD>[ <arg>]\\r"`` with a decimal integer argument.  A command with an
argument sets a value and gives no reply; a query (no argument) is answered after a prepended
terminator: ``"\\r\\n" + 4-digit node + " " + hex value + "\\r\\n"``, e.g. ``b"\\r\\n0001 000001F4\\r\\n"``.
Positions are 8 hex digits, two's complement.

What is known comes from the public drivers of the controller (EPICS motor ``MVP2001Driver.cpp``,
Team Overbot ``mvpserver``; ``../shared/mvp2001.md`` collects them, config/README.md tabulates every
assumption with its source).  COMMANDS is the one table of what the driver uses: an operator with
the manual corrects a mnemonic or a reply width here, and only here.  No direct torque command is
documented.  So torque is made by commanding a velocity that the motor can never reach, in the
direction of the torque, and setting the current limit (ANO) to the wanted current each sample:
the velocity loop saturates at the limit, and the motor gives torque = Kt x current.

ANO is not in mA but an analog-output code; CurrentMap is its calibration, a piecewise-linear table
of current (A) to code with a valid range.  The EPICS driver's line, ANO = 0.865909 x mA + 2103.431
"from a graph in the MVP manual", valid for 0.1 to 2.3 A, is the default (EPICS_ANO); Team Overbot's
piecewise map up to 18.2 A (OVERBOT_ANO) is the other published one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..errors import Rest2restError


class Command(NamedTuple):
    mnemonic: str
    reply_digits: int  # hex digits of the reply value; 0 = a set/action command, no reply; -1 = a text reply
    signed: bool  # reply value in two's complement
    meaning: str


COMMANDS = {
    "enable": Command("EN", 0, False, "enable the drive; fails while the status word ends in 8, so AB goes first"),
    "disable": Command("DI", 0, False, "disable the drive (motor off)"),
    "abort": Command("AB", 0, False, "abort motion (EPICS sends it before EN for EN to work)"),
    "velocity": Command("V", 0, False, "velocity mode at <arg> rpm (the saturating velocity)"),
    "current_limit": Command("ANO", 0, False, "current limit: analog-output code <arg> (CurrentMap)"),
    "pwm_limit": Command("SM", 0, False, "PWM limit <arg>, 0-1000 = 0-100 %"),
    "reply_delay": Command("SD", 0, False, "reply delay <arg> x 500 us (Overbot sends SD 0)"),
    "home": Command("HO", 0, False, "set the motor encoder position to <arg> counts"),
    "load_absolute": Command("LA", 0, False, "load an absolute target position, <arg> counts"),
    "move": Command("M", 0, False, "start the position move to the loaded target"),
    "position": Command("POS", 8, True, "query: motor encoder (disk 1) position, counts"),
    "external_position": Command("EP", 8, True, "query: external encoder (disk 2) position, counts"),
    "status": Command("ST", 4, False, "query: status word (STATUS_* bits)"),
    "sample_period": Command("SR", 4, False, "query: the controller's loop sample period, us (default 500)"),
    "firmware": Command("FV", -1, False, "query: firmware version (text; its format is not documented)"),
}

# The status word ST (EPICS MVP2001Driver.cpp poll(), Overbot mvp.cc).
STATUS_MOVING = 0x0001  # a move is in progress
STATUS_IN_POSITION = 0x0002
STATUS_VELOCITY_MODE = 0x0004
STATUS_TRAJECTORY_COMPLETE = 0x0008
STATUS_ERROR = 0x0010
STATUS_DISABLED = 0x0100  # drive not enabled
STATUS_ESTOP = 0x0800  # emergency stop
STATUS_LIMIT_HIGH = 0x2000  # limit switch (EPICS: high limit)
STATUS_LIMIT_LOW = 0x8000  # limit switch (EPICS: low limit)
STATUS_EN_FAILS = 0x8  # EN fails while the low hex digit of ST is 8 ("rather than E", EPICS)
# The bits that end a trial as a fault, with the name the fault reason gives them.
FAULT_BITS = ((STATUS_ESTOP, "e-stop"), (STATUS_ERROR, "error bit"), (STATUS_LIMIT_HIGH, "limit switch (0x2000)"),
              (STATUS_LIMIT_LOW, "limit switch (0x8000)"))
BITS_PER_BYTE = 10  # 8N1 framing: start + 8 data + stop bits
ANO_MAX = 4095  # the largest ANO code either public driver sends (12 bits)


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


# The last word of an FV reply with which this project's emulator says its plant runs a lock-step
# clock (one dt per tick query, whenever it comes): timing then has no physical meaning, and the
# driver records the link's latency and late ticks without failing on them.  A word no controller
# firmware is known to print; any other reply, or none, keeps every timing check.
LOCKSTEP_MARK = "clock=lockstep"


def says_lockstep(firmware: str | None) -> bool:
    """True if an FV reply (its text after the node) ends in the word LOCKSTEP_MARK."""
    return firmware is not None and firmware.split()[-1:] == [LOCKSTEP_MARK]


def text_reply_bytes(text: str, node: int = 1) -> bytes:
    """A text reply (FV) as the emulator sends it: the prepended terminator, node, space, text, CR LF."""
    return f"\r\n{node:04d} {text}\r\n".encode("ascii")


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


def status_faults(status: int) -> list[str]:
    """The fault bits set in a status word, by name (FAULT_BITS)."""
    return [name for bit, name in FAULT_BITS if status & bit]


def exchange_bytes(query, node: int = 1) -> tuple[int, int]:
    """(bytes sent, bytes replied) of one query: a COMMANDS name, or a (sent, reply) pair of byte counts."""
    if isinstance(query, str):
        return len(command_bytes(query, node=node)), reply_size(query)
    sent, reply = query
    return int(sent), int(reply)


def tick_time(baud: int, queries: list, commands: int, latency: float, node: int = 1) -> float:
    """Time (s) one tick's exchange takes on a full-duplex line of `baud` bit/s.

    The driver writes its queries first, then `commands` bytes of set commands, in one burst.  The
    controller answers each query `latency` s after receiving it, and no sooner than the previous
    reply has finished.  The tick ends when the last reply has arrived or the burst is sent.
    queries: COMMANDS names, or (sent, reply) byte counts (the encoder counter's query).
    """
    byte = BITS_PER_BYTE / baud
    sent = done = 0.0
    for query in queries:
        out, back = exchange_bytes(query, node)
        sent += out * byte
        done = max(done, sent + latency) + back * byte
    return max(done, sent + commands * byte)


# --------------------------------------------------------------------------- the ANO calibration


@dataclass(frozen=True)
class CurrentMap:
    """The current-limit calibration: ANO code = piecewise-linear in the current through the points
    (amps[i], codes[i]), valid for amps[0] .. amps[-1]; `zero` is the code sent for zero current (the
    motor-off value).  Between 0 A and amps[0] the map is the straight line from (0, zero) to the first
    point: outside the calibrated range, used only for currents a profile rounds to almost nothing."""

    amps: tuple[float, ...]
    codes: tuple[float, ...]
    zero: int

    def __post_init__(self) -> None:
        amps, codes = np.asarray(self.amps, float), np.asarray(self.codes, float)
        where = "trials.rig.torque.ano"
        if amps.ndim != 1 or amps.size < 2 or amps.size != codes.size:
            raise Rest2restError(f"{where}: amps and codes must be two lists of the same length >= 2, "
                                 f"got {len(self.amps)} and {len(self.codes)}")
        if not (np.all(np.isfinite(amps)) and np.all(np.isfinite(codes))):
            raise Rest2restError(f"{where}: amps and codes must be finite numbers")
        if amps[0] < 0 or np.any(np.diff(amps) <= 0) or np.any(np.diff(codes) <= 0):
            raise Rest2restError(f"{where}: amps (>= 0) and codes must both increase strictly, got amps "
                                 f"{list(self.amps)}, codes {list(self.codes)}")
        if isinstance(self.zero, bool) or not isinstance(self.zero, (int, np.integer)) or not 0 <= self.zero <= codes[0]:
            raise Rest2restError(f"{where}.zero: must be an integer code in [0, {codes[0]:g}] (at most the first "
                                 f"point's), got {self.zero!r}")

    @property
    def lo(self) -> float:
        return float(self.amps[0])

    @property
    def hi(self) -> float:
        return float(self.amps[-1])

    def describe(self) -> str:
        return f"{self.lo:g} .. {self.hi:g} A"

    def code(self, amps) -> np.ndarray:
        """Integer ANO codes of currents (A, >= 0; above hi they are extrapolated on the last segment:
        the driver refuses such currents before it gets here)."""
        a = np.asarray(amps, dtype=float)
        xs = np.concatenate([[0.0], self.amps]) if self.lo > 0 else np.asarray(self.amps, float)
        ys = np.concatenate([[float(self.zero)], self.codes]) if self.lo > 0 else np.asarray(self.codes, float)
        slope = (ys[-1] - ys[-2]) / (xs[-1] - xs[-2])
        out = np.where(a > xs[-1], ys[-1] + slope * (a - xs[-1]), np.interp(a, xs, ys))
        out = np.where(a <= 0, float(self.zero), out)
        return np.rint(out).astype(np.int64)

    def current(self, codes) -> np.ndarray:
        """The current (A) ANO codes give: 0 at or below `zero`, the table's top above its last code."""
        c = np.asarray(codes, dtype=float)
        xs = np.concatenate([[float(self.zero)], self.codes]) if self.lo > 0 else np.asarray(self.codes, float)
        ys = np.concatenate([[0.0], self.amps]) if self.lo > 0 else np.asarray(self.amps, float)
        return np.where(c <= self.zero, 0.0, np.interp(c, xs, ys))

    def as_config(self) -> dict:
        return {"amps": list(self.amps), "codes": list(self.codes), "zero": int(self.zero)}


# EPICS MVP2001Driver.cpp: ANO = NINT(mA x 0.865909 + 2103.431) "from a graph in the MVP manual",
# for 100 to 2300 mA; zero current on that line (extrapolated below 0.1 A) is code 2103.
EPICS_ANO = CurrentMap(amps=(0.1, 2.3), codes=(2190.0219, 4095.0217), zero=2103)
# Team Overbot mvp.cc PowerLimitCurrentSet: seven linear pieces from 0 to 18.2 A ("confirm on HPD
# chart"), each piece's code at its start and the last piece's at 18.2 A; zero current is code 2000.
OVERBOT_ANO = CurrentMap(amps=(0.0, 0.4, 1.7, 3.5, 6.2, 9.7, 14.8, 18.2),
                         codes=(2000.0, 2202.62, 2509.0, 2795.55, 3106.91, 3404.72, 3706.0, 4012.0), zero=2000)
