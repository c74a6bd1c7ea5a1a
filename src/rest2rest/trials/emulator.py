"""An emulated MicroMo MVP 2001 controller driving the two-disk rig, for testing the rig driver.

It serves the protocol of protocol.py, over a pty (serve_pty) or TCP (serve_tcp), backed by the
project's exact simulator (simulate_batch), and optionally a separate encoder counter (counter.py)
on a second pty or port.  What the real controller does is only partly documented (config/README.md
lists what the public drivers show), so the following are choices of this emulator, not facts:

- Trials: trials.draw(nominal, spread, count, seed, dt, 1) gives the true plants.  An HO (the
  driver zeroes the encoders at the start of every trial, and only then) starts the next trial k
  (0-based); it runs on plant k % count and its friction ripple.  So in lock-step, emulator trial k
  has the true plant of sim-backend trial k of the same seed.  Ripple sectors are counted from disk
  1's angle at HO, as the sim backend starts every trial at th1 = 0.  HO commands count attempts,
  not batch trials: after a failed trial is run again (or across runs on one TCP emulator) the
  emulator's trial k is a later batch trial, for the plants and for --fault KIND@TRIAL:TICK.  The
  spread's clock terms are not used: lock-step holds are exactly dt, and in real time the wall
  clock is the clock.
- Encoders: counts are taken on a fixed grid of C = spread.encoder_counts per revolution.
  POS = round(th1 C / 2 pi) + offset, where HO <arg> (no arg: 0) sets the offset so that POS reads
  arg now.  EP = round(th2 C / 2 pi) + EP_OFFSET (+ any glitch jump): the external encoder has no
  zero command, the driver zeroes it in software.  The counter reads round(th C / 2 pi) plus
  COUNTER_OFFSETS (no zero command either).  Counts wrap at 32 bits like a hardware counter.
- Status word: the bits of protocol.STATUS_*.  At power-up and after DI its low hex digit is 8
  (trajectory complete only), and EN is refused while it is (the EPICS driver: "EN fails if status
  ends in 8, rather than E"); AB clears it.  V selects velocity mode (0x4); a move (M) ends in
  position with its trajectory complete (0x2 | 0x8).  ST never reports moving (moves are instant).
- Torque: EN enables (refused while an e-stop is active, or while the status ends in 8), DI
  disables (and resets an e-stop, the error bit and a limit switch), AB aborts motion (velocity mode
  off, the drive stays as it is).  V <rpm> selects velocity mode and sets the velocity command,
  ANO <code> the current limit (>= 0) through the same CurrentMap the driver uses, SM <n> is stored
  only.  The velocity loop is taken as always saturated (the commanded speed is never reached), so
  the applied torque is u = sign(V) x kt x current(ANO) N m while enabled in velocity mode, else 0.
- At rest when off: at DI, AB, e-stop or the drive turning off the rig is put at rest at once
  (w1 = w2 = 0, th2 = th1, the spring relaxed).  The real rig rings down; the operator waits
  before the next trial.
- Position move: LA <counts> loads a target for POS, M moves disk 1 there kinematically and at
  once, both disks at rest (th2 = th1), and leaves velocity mode: the servo holds the disks there,
  no torque model, no ticks, until the next V.  Accepted enabled or not.
- The link: FV answers the text FIRMWARE, followed by protocol.LOCKSTEP_MARK with the lock-step
  clock (so the driver records timing without enforcing it), SR the sample period (500 us), SD <n> sets the reply
  delay to n x 500 us (`reply_delay` at power-up, default 0).  With `baud` set, the line is modelled
  at that rate, 10 bits a byte each way: a command takes effect when its last byte has arrived,
  a reply starts `reply_delay` after that, once the previous reply has gone out, and is handed over
  when its last byte has arrived; without it (the default) bytes take no time.  No OK (acknowledged
  set commands) or CK (checksums) mode: the driver uses neither.
- Clock "lockstep": time advances only at ticks.  Every tick query (POS, or the counter's query
  with encoders="counter") while enabled in velocity mode is a tick (tick 0 is the first after HO);
  tick 0 does not advance, each later tick advances the plant by exactly dt with the torque
  commanded last before it.  Results do not depend on wall time.  With a counter the servers read
  its link first when both links have data, since the driver sends a tick's counter query before
  the tick's torque command.
- Clock "realtime": before every command the plant is advanced from the previous command's
  arrival to this one's, with the torque applied in between, so a new torque takes effect at its
  arrival.  The tick query still counts ticks (for the faults).
- Bad commands: a command for another node is ignored silently (a shared bus).  An unknown
  mnemonic, a query or action with an argument, a set command without one, or an unparsable line
  gets no reply and one line on stderr: the real controller's handling is undocumented, and a
  silent controller makes the driver fail loudly on a timeout rather than misread an error text.
- Faults (Fault, parse_fault) fire once each, at the tick query of (trial, tick):
  drop: no reply to that tick's encoder queries (POS and EP, or the counter's);  garbage: that
  tick's POS (or counter) reply replaced by as many garbage bytes;  short: that reply cut to half
  its bytes;  delay: every reply of that tick sent `value` s (default 0.05) late;  estop: e-stop
  from that tick on (drive off, ST has STATUS_ESTOP, EN refused) until DI;  error: the error bit
  from that tick on until DI (the drive stays on);  limit: a limit switch (0x2000) from that tick on
  until DI;  off: the drive turns itself off at that tick, as on a supply dip or a trip that clears
  itself (what the real controller reports then is undocumented): disabled (ST has STATUS_DISABLED,
  no fault bit, its mode bits kept), no torque, no more ticks, until the next EN;  disconnect: no
  more replies, the server closes the link (pty: the server stops; TCP: it closes the client and
  accepts the next, emulator state kept);  glitch: from that tick on disk 2's encoder reads `value`
  counts (default 1000) off.
"""

from __future__ import annotations

import argparse
import heapq
import math
import os
import re
import select
import signal
import socket
import sys
import threading
import time
import tty
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ..encoder import rad_per_count
from ..errors import Rest2restError
from ..plant import PARAMETERS, Plant
from ..plant_io import load_plant
from ..simulation import simulate_batch
from . import counter as counter_protocol
from . import protocol, realtime
from .protocol import EPICS_ANO, CurrentMap
from .spread import Spread, draw

FAULT_KINDS = ("drop", "garbage", "short", "delay", "estop", "error", "limit", "off", "disconnect", "glitch")
FAULT_DEFAULTS = {"delay": 0.05, "glitch": 1000.0}  # s per reply; counts of disk 2
EP_OFFSET = 123456  # counts: the external encoder's arbitrary reading at th2 = 0
COUNTER_OFFSETS = (-7000, 98765)  # counts: the separate counter's arbitrary readings at th = 0
CLOCKS = ("lockstep", "realtime")
SOURCES = ("controller", "counter")
STATE = ("th1", "th2", "w1", "w2")
SAMPLE_PERIOD_US = 500  # SR: the controller's default loop period (EPICS falls back to it)
SD_UNIT = 500e-6  # s per SD unit
FIRMWARE = "rest2rest MVP 2001 emulator"
PRIORITY = 40  # SCHED_FIFO where permitted, below the trial loop's default rt_priority 50
_GARBAGE = b"\x00\xff#Z"
_NAMES = {command.mnemonic: name for name, command in protocol.COMMANDS.items()}
_SET = {"velocity", "current_limit", "pwm_limit", "load_absolute", "reply_delay"}  # need an argument
_HOME = "home"  # argument optional (0)
_POLL = 0.1  # s: how often the servers look at `stop`
_FAULT = re.compile(r"([a-z]+)@(\d+):(\d+)(?:=(.+))?")


@dataclass(frozen=True)
class Fault:
    """One injected fault: kind (FAULT_KINDS) at the POS query of tick `tick` of emulator trial
    `trial` (both 0-based); value: delay s per reply, or glitch jump in counts (None: the default)."""

    kind: str
    trial: int
    tick: int
    value: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise Rest2restError(f"fault kind: {self.kind!r} is not one of {', '.join(FAULT_KINDS)}")
        for name in ("trial", "tick"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise Rest2restError(f"fault {name}: must be an integer >= 0, got {value!r}")
        if self.value is None:
            return
        if self.kind not in FAULT_DEFAULTS:
            raise Rest2restError(f"fault value: a {self.kind} fault takes no value, got {self.value!r}")
        if not math.isfinite(self.value) or (self.kind == "delay" and self.value <= 0):
            raise Rest2restError(f"fault value: a delay must be a number of seconds > 0, got {self.value!r}")
        if self.kind == "glitch" and self.value != round(self.value):
            raise Rest2restError(f"fault value: a glitch is a whole number of counts, got {self.value!r}")

    @property
    def amount(self) -> float:
        """The value in effect: the given one or the kind's default (s or counts)."""
        return FAULT_DEFAULTS.get(self.kind, 0.0) if self.value is None else self.value


def parse_fault(text: str) -> Fault:
    """A Fault from "kind@trial:tick" or "kind@trial:tick=value"."""
    match = _FAULT.fullmatch(text.strip())
    if not match:
        raise Rest2restError(f"fault {text!r}: expected KIND@TRIAL:TICK[=VALUE], KIND one of {', '.join(FAULT_KINDS)}")
    kind, trial, tick, value = match.groups()
    try:
        number = None if value is None else float(value)
    except ValueError:
        raise Rest2restError(f"fault {text!r}: value {value!r} is not a number") from None
    try:
        return Fault(kind=kind, trial=int(trial), tick=int(tick), value=number)
    except Rest2restError as exc:
        raise Rest2restError(f"fault {text!r}: {exc}") from None


def _positive(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise Rest2restError(f"{name}: must be a finite number > 0, got {value!r}")
    return float(value)


def _wrap32(counts: int) -> int:
    """A count as a 32-bit two's-complement counter holds it."""
    return (counts + (1 << 31)) % (1 << 32) - (1 << 31)


def _warn(line: bytes, problem: str) -> None:
    print(f"rig-emulator: ignored {line!r}: {problem}", file=sys.stderr)


def _problem(mnemonic: str | None, name: str | None, arg: int | None) -> str | None:
    """Why a parsed command for this node is refused, or None if it is well formed."""
    if mnemonic is None:
        return "not '<node> <CMD>[ <arg>]'"
    if name is None:
        return f"unknown command {mnemonic}"
    if name in _SET and arg is None:
        return f"{mnemonic} needs an argument"
    if name not in _SET and name != _HOME and arg is not None:
        return f"{mnemonic} takes no argument"
    if name in ("current_limit", "reply_delay") and arg < 0:
        return f"{mnemonic}: must be >= 0"
    return None


class _Line:
    """One direction pair of a serial line at `baud` bit/s (None: bytes take no time), and the
    partial command line received on it so far."""

    def __init__(self, baud: int | None):
        if baud is not None and (isinstance(baud, bool) or not isinstance(baud, int) or baud < 1):
            raise Rest2restError(f"baud: must be an integer >= 1 or None, got {baud!r}")
        self.byte = 0.0 if baud is None else protocol.BITS_PER_BYTE / baud
        self.baud = baud
        self.reset()

    def reset(self) -> None:
        self.rx_free = self.tx_free = -math.inf
        self.partial = b""

    def arrivals(self, data: bytes, now: float) -> float:
        """The arrival of the data's first byte's start; byte k has arrived at start + (k + 1) byte."""
        start = max(now, self.rx_free) if self.byte else now
        self.rx_free = start + len(data) * self.byte
        return start

    def deliver(self, ready: float, size: int) -> float:
        """When a reply of `size` bytes, ready to go at `ready`, has arrived at the driver."""
        if not self.byte:
            return ready
        start = max(ready, self.tx_free)
        self.tx_free = start + size * self.byte
        return self.tx_free


class Emulator:
    """The controller and rig in memory: feed it received bytes, get the replies (module docstring).

    nominal: the model plant; spread, count, seed: the trial spread (trials.draw); dt: lock-step
    tick period, s; kt: motor torque constant, N m/A; current_map: the ANO calibration
    (protocol.CurrentMap, the driver's); clock: "lockstep" or "realtime"; faults: Fault to inject;
    node: the controller's node number; encoders: "controller" (POS is the tick query) or "counter"
    (the separate counter's query is); baud: the controller line's modelled rate (None: none);
    reply_delay: s before each reply (SD changes it); counter_baud: the counter line's rate.

    Inspectable: enabled, estop, disconnected (bool); trial (-1 before the first HO); tick (-1
    before a trial's first tick query); transcript, a list of (arrival s, trial, tick, line) for every
    controller command line received; counter_log, (arrival s, trial, tick) of every counter query;
    state, torque, status, plant, reply_delay.
    """

    def __init__(self, nominal: Plant, spread: Spread, *, count: int, seed: int, dt: float, kt: float,
                 current_map: CurrentMap = EPICS_ANO, clock: str = "lockstep", faults=(), node: int = 1,
                 encoders: str = "controller", baud: int | None = None, reply_delay: float = 0.0,
                 counter_baud: int | None = None):
        self.dt = _positive("dt", dt)
        self.kt = _positive("kt", kt)
        if not isinstance(current_map, CurrentMap):
            raise Rest2restError("current_map: expected a protocol.CurrentMap")
        self.current_map = current_map
        if clock not in CLOCKS:
            raise Rest2restError(f"clock: must be one of {', '.join(CLOCKS)}, got {clock!r}")
        if encoders not in SOURCES:
            raise Rest2restError(f"encoders: must be one of {', '.join(SOURCES)}, got {encoders!r}")
        if isinstance(node, bool) or not isinstance(node, int) or not 0 <= node <= 9999:
            raise Rest2restError(f"node: must be an integer in [0, 9999] (4 reply digits), got {node!r}")
        if not all(isinstance(f, Fault) for f in faults):
            raise Rest2restError("faults: expected Fault items (see parse_fault)")
        if isinstance(reply_delay, bool) or not isinstance(reply_delay, (int, float)) or not 0 <= reply_delay < 10:
            raise Rest2restError(f"reply_delay: must be a number of seconds in [0, 10), got {reply_delay!r}")
        self.clock, self.node, self.count, self.encoders = clock, node, count, encoders
        self.reply_delay = float(reply_delay)
        self._line, self._counter_line = _Line(baud), _Line(counter_baud)
        self._draw = draw(nominal, spread, count, seed, dt, 1)
        self._count_angle = rad_per_count(spread.encoder_counts)  # rad per count, as encoder.quantise
        self._pending = list(faults)
        self.enabled = self.estop = self.disconnected = False
        self._error = self._limit = False
        self.trial = self.tick = -1
        self.transcript: list[tuple[float, int, int, str]] = []
        self.counter_log: list[tuple[float, int, int]] = []
        self._x = np.zeros(4)  # true absolute [th1, th2, w1, w2], rad, rad/s
        self._th1_ref = 0.0  # th1 at the trial's HO, rad
        self._plant: dict | None = None  # this trial's plant, arrays (1,) for simulate_batch
        self._ripple: np.ndarray | None = None  # (1, S) friction factors, or None
        self._pos_offset = 0  # counts, set by HO
        self._target: int | None = None  # counts, set by LA
        self._velocity = self._current = self._pwm = 0  # rpm, ANO code, SM units
        self._velocity_mode = False
        self._motion = protocol.STATUS_TRAJECTORY_COMPLETE  # the low status digit's motion bits: 8 at power-up
        self._ep_jump = 0  # counts of glitch faults fired
        self._effects: dict[str, float] = {}  # reply faults of the current tick
        self._last: float | None = None  # arrival of the previous command (realtime), s

    # ------------------------------------------------------------------ inspection

    @property
    def state(self) -> np.ndarray:
        """True absolute [th1, th2, w1, w2], rad and rad/s."""
        return self._x.copy()

    @property
    def torque(self) -> float:
        """Applied motor torque, N m: sign(V) x kt x current(ANO) while the drive is on in velocity mode."""
        if not self.enabled or self.estop or not self._velocity_mode:
            return 0.0
        return float(np.sign(self._velocity)) * float(self.current_map.current(self._current)) * self.kt

    @property
    def status(self) -> int:
        """The ST status word."""
        word = (0 if self.enabled else protocol.STATUS_DISABLED) | (protocol.STATUS_ESTOP if self.estop else 0)
        word |= self._motion | (protocol.STATUS_VELOCITY_MODE if self._velocity_mode else 0)
        word |= (protocol.STATUS_ERROR if self._error else 0) | (protocol.STATUS_LIMIT_HIGH if self._limit else 0)
        return word

    @property
    def firmware(self) -> str:
        """The FV reply's text: FIRMWARE, and with the lock-step clock protocol.LOCKSTEP_MARK."""
        return f"{FIRMWARE} {protocol.LOCKSTEP_MARK}" if self.clock == "lockstep" else FIRMWARE

    @property
    def plant(self) -> Plant | None:
        """The current trial's true plant (None before the first HO)."""
        return None if self._plant is None else Plant(**{p: float(v[0]) for p, v in self._plant.items()})

    # ------------------------------------------------------------------ the links

    def handle(self, data: bytes, now: float) -> list[tuple[float, bytes]]:
        """Feed bytes received on the controller link (any chunking; commands end in b"\\r") read at
        `now` (s, any monotonic clock); return the replies to send, each as (delay s after `now`, bytes)."""
        return self._serve(self._line, data, now, self._controller_command)

    def handle_counter(self, data: bytes, now: float) -> list[tuple[float, bytes]]:
        """Feed bytes received on the encoder counter's link; return its replies as handle() does."""
        return self._serve(self._counter_line, data, now, self._counter_command)

    def _serve(self, line: _Line, data: bytes, now: float, respond) -> list[tuple[float, bytes]]:
        """Split the bytes received on `line` into commands (a partial one kept for the next chunk)
        and return respond(command, arrival s)'s replies as (delay s after `now`, bytes)."""
        replies: list[tuple[float, bytes]] = []
        start = line.arrivals(data, now)
        pos = 0
        while not self.disconnected:
            end = data.find(b"\r", pos)
            if end < 0:
                line.partial += data[pos:]
                break
            command, line.partial, pos = line.partial + data[pos:end], b"", end + 1
            for ready, reply in respond(command, start + (end + 1) * line.byte):
                replies.append((line.deliver(ready, len(reply)) - now, reply))
        if self.disconnected:
            line.partial = b""
        return replies

    def _controller_command(self, line: bytes, arrival: float) -> list[tuple[float, bytes]]:
        return self._command(line, arrival) if line.strip() else []  # a bare CR (line flush) is no command

    def _counter_command(self, line: bytes, arrival: float) -> list[tuple[float, bytes]]:
        if line + b"\r" != counter_protocol.QUERY:
            if line.strip():
                _warn(line, "the counter knows only its query E")
            return []
        if self.clock == "realtime":
            self._catch_up(arrival)
        return self._counter_reply(arrival)

    def reconnect(self) -> None:
        """A new client: drop any partial command line and clear `disconnected`."""
        self.disconnected = False
        self._line.reset()
        self._counter_line.reset()

    def _catch_up(self, now: float) -> None:
        if self._last is not None:
            self._advance(now - self._last)
        self._last = now if self._last is None else max(self._last, now)

    def _command(self, line: bytes, now: float) -> list[tuple[float, bytes]]:
        """Apply one command line arriving at `now`; its replies as (ready time, bytes)."""
        if self.clock == "realtime":
            self._catch_up(now)
        try:
            node, mnemonic, arg = protocol.parse_command(line)
        except ValueError:
            node, mnemonic, arg = self.node, None, None
        replies: list[tuple[float, bytes]] = []
        if node == self.node:
            name = _NAMES.get(mnemonic)
            problem = _problem(mnemonic, name, arg)
            if problem:
                _warn(line, problem)
            else:
                replies = self._apply(name, arg, line)
        self.transcript.append((now, self.trial, self.tick, line.decode("ascii", errors="replace")))
        return [(now + self.reply_delay + self._effects.get("delay", 0.0), data) for data in replies]

    def _apply(self, name: str, arg: int | None, line: bytes) -> list[bytes]:
        if name == "enable":
            self._enable(line)
        elif name == "disable":
            self.enabled = self.estop = self._error = self._limit = False  # DI also resets the e-stop and faults
            self._velocity_mode, self._motion = False, protocol.STATUS_TRAJECTORY_COMPLETE
            self._effects = {}
            self._rest()
        elif name == "abort":
            self._velocity_mode, self._motion = False, 0
            self._effects = {}
            self._rest()
        elif name == "velocity":
            self._velocity, self._velocity_mode, self._motion = arg, True, 0
        elif name == "current_limit":
            self._current = arg
        elif name == "pwm_limit":
            self._pwm = arg
        elif name == "reply_delay":
            self.reply_delay = arg * SD_UNIT
        elif name == _HOME:
            self._start_trial()
            self._pos_offset = (arg or 0) - self._counts(self._x[0])
        elif name == "load_absolute":
            self._target = arg
        elif name == "move":
            if self._target is None:
                _warn(line, "no target loaded (LA)")
            else:
                self._x[:] = 0.0
                self._x[:2] = (self._target - self._pos_offset) * self._count_angle
                self._velocity_mode = False
                self._motion = protocol.STATUS_IN_POSITION | protocol.STATUS_TRAJECTORY_COMPLETE
        elif name == "position":
            return self._position()
        elif name == "external_position":
            return self._reply(name, self._counts(self._x[1]) + EP_OFFSET + self._ep_jump)
        elif name == "status":
            return self._reply(name, self.status)
        elif name == "sample_period":
            return self._reply(name, SAMPLE_PERIOD_US)
        elif name == "firmware":
            return [protocol.text_reply_bytes(self.firmware, self.node)]
        return []

    def _enable(self, line: bytes) -> None:
        if self.estop:
            _warn(line, "e-stop active (DI resets it)")
            return
        if self.status & 0xF == protocol.STATUS_EN_FAILS:
            _warn(line, "EN refused: the status word ends in 8 (send AB first)")
            return
        self.enabled = True

    def _start_trial(self) -> None:
        """HO: the driver zeroes the encoders at each trial's start; the next true plant takes over."""
        self.trial, self.tick, self._effects = self.trial + 1, -1, {}
        k = self.trial % self.count
        self._plant = {p: self._draw.plants[p][k : k + 1] for p in PARAMETERS}
        self._ripple = None if self._draw.ripples is None else self._draw.ripples[k : k + 1]
        self._th1_ref = float(self._x[0])

    def _ticking(self) -> bool:
        """A tick query now is a tick: enabled in velocity mode within a trial.  Advances the
        lock-step clock and fires the faults due."""
        if not (self.enabled and self._velocity_mode and self._plant is not None):
            return False
        self.tick += 1
        self._effects = {}
        if self.clock == "lockstep" and self.tick > 0:
            self._advance(self.dt)
        self._fire()
        return True

    def _position(self) -> list[bytes]:
        if self.encoders == "controller":
            self._ticking()
            if self.disconnected:
                return []
        return self._reply("position", self._counts(self._x[0]) + self._pos_offset)

    def _counter_reply(self, now: float) -> list[tuple[float, bytes]]:
        if self.encoders == "counter":
            self._ticking()
            if self.disconnected:
                return []
        self.counter_log.append((now, self.trial, self.tick))
        if "drop" in self._effects:
            return []
        data = counter_protocol.reply_bytes(self._counts(self._x[0]) + COUNTER_OFFSETS[0],
                                            self._counts(self._x[1]) + COUNTER_OFFSETS[1] + self._ep_jump)
        if "garbage" in self._effects:
            data = (_GARBAGE * len(data))[: len(data)]
        if "short" in self._effects:
            data = data[: len(data) // 2]
        return [(now + self._effects.get("delay", 0.0), data)]

    def _fire(self) -> None:
        """Start the faults due at this (trial, tick), each once."""
        due = [f for f in self._pending if (f.trial, f.tick) == (self.trial, self.tick)]
        for fault in due:
            self._pending.remove(fault)
            if fault.kind == "estop":
                self.estop, self.enabled = True, False
                self._rest()
            elif fault.kind == "error":
                self._error = True
            elif fault.kind == "limit":
                self._limit = True
            elif fault.kind == "off":
                self.enabled = False
                self._rest()
            elif fault.kind == "disconnect":
                self.disconnected = True
            elif fault.kind == "glitch":
                self._ep_jump += int(fault.amount)
            else:
                self._effects[fault.kind] = fault.amount

    def _reply(self, name: str, value: int) -> list[bytes]:
        """The reply to query `name`, with the current tick's reply faults applied (on the encoders
        the controller serves: those of a counter are the counter's)."""
        encoder_fault = self.encoders == "controller"
        if encoder_fault and "drop" in self._effects and name in ("position", "external_position"):
            return []
        data = protocol.reply_bytes(name, _wrap32(value) if protocol.COMMANDS[name].signed else value, self.node)
        if encoder_fault and name == "position" and "garbage" in self._effects:
            data = (_GARBAGE * len(data))[: len(data)]
        if encoder_fault and name == "position" and "short" in self._effects:
            data = data[: len(data) // 2]
        return [data]

    # ------------------------------------------------------------------ the rig

    def _counts(self, th: float) -> int:
        """Encoder counts of angle th (rad) on the fixed grid, rounded as encoder.quantise does."""
        return int(np.round(th / self._count_angle))

    def _rest(self) -> None:
        """Both disks at rest, the spring relaxed (th2 = th1)."""
        self._x[1], self._x[2:] = self._x[0], 0.0

    def _advance(self, h: float) -> None:
        """Advance the plant by h s with the applied torque (off: at rest, nothing moves)."""
        if h <= 0 or not self.enabled or not self._velocity_mode or self._plant is None:
            return
        shift = np.array([self._th1_ref, self._th1_ref, 0.0, 0.0])  # trial-relative angles for the ripple
        out = simulate_batch(self._plant, [self.torque], h, 0.0, ripples=self._ripple, x0=self._x - shift)
        self._x = np.array([out[name][0, -1] for name in STATE]) + shift


# ---------------------------------------------------------------------- servers


def _announce(line: str) -> None:
    print(line, flush=True)


# The file descriptors (pty ends, as ints) and sockets the servers hold open.  A process forked while
# a server runs in one of its threads (the rig's watched loop, when the tests serve the emulator in
# their own process) must not keep them: closing a pty or a client would then not hang up the link.
_SERVER_HANDLES: set = set()


def _close_server_handles_in_child() -> None:
    for handle in list(_SERVER_HANDLES):
        try:
            handle.close() if isinstance(handle, socket.socket) else os.close(handle)
        except OSError:
            pass
    _SERVER_HANDLES.clear()


os.register_at_fork(after_in_child=_close_server_handles_in_child)


def _hold(handle):
    _SERVER_HANDLES.add(handle)
    return handle


def _release(handle) -> None:
    _SERVER_HANDLES.discard(handle)
    handle.close() if isinstance(handle, socket.socket) else os.close(handle)


def _write_all(fd: int, data: bytes) -> None:
    while data:
        data = data[os.write(fd, data):]


class _Outbox:
    """Replies due at given monotonic times, written in order while the server keeps reading."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, object, bytes]] = []
        self._seq = 0

    def add(self, now: float, replies: list[tuple[float, bytes]], sink) -> None:
        for delay, data in replies:
            heapq.heappush(self._heap, (now + delay, self._seq, sink, data))
            self._seq += 1

    def timeout(self) -> float:
        if not self._heap:
            return _POLL
        return min(max(self._heap[0][0] - time.monotonic(), 0.0), _POLL)

    def flush(self, write) -> None:
        """write(sink, data) for every reply that is due."""
        now = time.monotonic()
        while self._heap and self._heap[0][0] <= now:
            _, _, sink, data = heapq.heappop(self._heap)
            write(sink, data)

    def drop(self, sink) -> None:
        self._heap = [item for item in self._heap if item[2] is not sink]
        heapq.heapify(self._heap)


def serve_pty(emulator: Emulator, announce=_announce, stop: threading.Event | None = None,
              counter: bool = False) -> None:
    """Serve `emulator` on a new pty, announcing "rig-emulator: serving on /dev/pts/N" (and with
    counter, the encoder counter on a second one, "rig-emulator: counter on /dev/pts/M").

    The server keeps the slave sides open itself, so clients can close and reopen the devices
    between runs.  Returns after a disconnect fault (closing the ptys) or once `stop` is set.
    """
    opened, handlers = [], {}
    try:
        for kind, handler in (("serving", emulator.handle), ("counter", emulator.handle_counter))[: 1 + counter]:
            master, slave = os.openpty()
            opened += [_hold(master), _hold(slave)]
            tty.setraw(slave)  # else the line discipline turns the commands' CR into LF
            handlers[master] = handler
            announce(f"rig-emulator: {kind} on {os.ttyname(slave)}")
        outbox = _Outbox()
        order = list(handlers)[::-1]  # the counter first: the driver sends a tick's counter query before its torque
        while not (stop and stop.is_set()):
            ready = select.select(order, [], [], outbox.timeout())[0]
            for fd in (fd for fd in order if fd in ready):
                now = time.monotonic()
                outbox.add(now, handlers[fd](os.read(fd, 4096), now), fd)
            if emulator.disconnected:
                return
            outbox.flush(_write_all)
    finally:
        for fd in opened:
            _release(fd)


def serve_tcp(emulator: Emulator, host: str, port: int, announce=_announce,
              stop: threading.Event | None = None, counter: bool = False) -> None:
    """Serve `emulator` on TCP, announcing "rig-emulator: serving on socket://HOST:PORT" (the
    actual port if 0), and with counter the encoder counter on any free port of the same host
    ("rig-emulator: counter on socket://HOST:PORT").  One client per link at a time; after a client
    leaves, or a disconnect fault closes it, the next is accepted, the emulator state kept.  Returns
    once `stop` is set."""
    servers = [_hold(socket.create_server((host, port)))]
    if counter:
        servers.append(_hold(socket.create_server((host, 0))))
    handlers = {servers[0]: emulator.handle}
    if counter:
        handlers[servers[1]] = emulator.handle_counter
    clients: dict[socket.socket, socket.socket] = {}  # server -> its client
    outbox = _Outbox()

    def close(server) -> None:
        client = clients.pop(server, None)
        if client is not None:
            outbox.drop(client)
            _release(client)

    def write(client, data) -> None:
        try:
            client.sendall(data)
        except OSError:
            pass

    try:
        for kind, server in zip(("serving", "counter"), servers):
            bound_host, bound_port = server.getsockname()[:2]
            announce(f"rig-emulator: {kind} on socket://{bound_host}:{bound_port}")
        while not (stop and stop.is_set()):
            waiting = [s for s in servers if s not in clients] + list(clients.values())
            ready = select.select(waiting, [], [], outbox.timeout())[0]
            for sock in sorted(ready, key=lambda s: s is clients.get(servers[0])):  # the counter's client first
                if sock in handlers:
                    client, _ = sock.accept()
                    _hold(client)
                    client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # a reply is a few bytes: at once
                    clients[sock] = client
                    if sock is servers[0]:
                        emulator.reconnect()
                    continue
                server = next(s for s, c in clients.items() if c is sock)
                try:
                    data = sock.recv(4096)
                except ConnectionError:
                    data = b""
                if not data:
                    close(server)
                    continue
                now = time.monotonic()
                outbox.add(now, handlers[server](data, now), sock)
            if emulator.disconnected and servers[0] in clients:
                close(servers[0])
            outbox.flush(write)
    finally:
        for server in list(clients):
            close(server)
        for server in servers:
            _release(server)


# ---------------------------------------------------------------------- the CLI subcommand


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `rest2rest rig-emulator`."""
    parser.add_argument("--config", nargs="+", default=["config/config.yaml"], metavar="FILE",
                        help="workflow config: nominal plant, trials.count/seed/spread, design.dt, "
                        "trials.rig.node, trials.rig.torque.kt and .ano; later files override earlier ones key by "
                        "key, as Snakemake's --configfile does; default config/config.yaml")
    parser.add_argument("--plant", help="override the config's nominal plant: PLANT.yaml or a plant .parquet")
    link = parser.add_mutually_exclusive_group()
    link.add_argument("--pty", action="store_true", help="serve on a new pty, its path announced (the default)")
    link.add_argument("--tcp", metavar="HOST:PORT", help="serve on TCP at HOST:PORT instead (port 0: any free port)")
    parser.add_argument("--counter", action="store_true",
                        help="also serve a separate encoder counter (trials.rig.encoders.source: counter) on a "
                        "second pty or port, announced after the controller's; its query is then the tick")
    parser.add_argument("--clock", choices=CLOCKS, default="lockstep",
                        help="lockstep: each tick query while enabled advances the plant by dt (default); "
                        "realtime: the plant follows the wall clock")
    parser.add_argument("--baud", type=int,
                        help="model the controller's serial line at this rate (10 bits a byte each way); "
                        "default: bytes take no time")
    parser.add_argument("--reply-delay", type=float, default=0.0,
                        help="s from a query's arrival to its reply, at power-up (SD changes it); default %(default)g")
    parser.add_argument("--fault", action="append", default=[], metavar="KIND@TRIAL:TICK[=VALUE]",
                        help=f"inject a fault (repeatable); KIND one of {', '.join(FAULT_KINDS)}; VALUE: "
                        "delay s (default 0.05), glitch counts (default 1000)")
    parser.add_argument("--seed", type=int, help="seed of the trial-spread draws; default trials.seed")
    parser.add_argument("--count", type=int, help="number of distinct true plants, cycled; default trials.count")


def _key(config, dotted: str, source: str):
    """config[a][b]... for the key "a.b..."; a one-line error naming the key if it is missing."""
    value = config
    for part in dotted.split("."):
        if not isinstance(value, dict) or part not in value:
            raise Rest2restError(f"{source}: {dotted} is missing")
        value = value[part]
    return value


def _address(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or int(port) > 65535:
        raise Rest2restError(f"--tcp: expected HOST:PORT with PORT in [0, 65535], got {text!r}")
    return host, int(port)


def _merged(base, override):
    """override merged into base: mappings key by key, anything else (lists too) replaced."""
    if isinstance(base, dict) and isinstance(override, dict):
        return {**base, **{k: _merged(base.get(k), v) if k in base else v for k, v in override.items()}}
    return override


def _read_config(paths) -> dict:
    config: dict = {}
    for path in [paths] if isinstance(paths, (str, Path)) else paths:
        try:
            loaded = yaml.safe_load(Path(path).read_text())
        except FileNotFoundError:
            raise Rest2restError(f"{path}: no such file") from None
        except yaml.YAMLError as exc:
            raise Rest2restError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
        config = _merged(config, loaded or {})
    return config


def from_args(args: argparse.Namespace) -> Emulator:
    """The Emulator that `rest2rest rig-emulator` options describe."""
    paths = [args.config] if isinstance(args.config, (str, Path)) else list(args.config)
    source = " + ".join(map(str, paths))
    config = _read_config(paths)
    spread_config = _key(config, "trials.spread", source)
    try:
        spread = Spread.from_config(spread_config)
    except (KeyError, TypeError) as exc:
        raise Rest2restError(f"{source}: trials.spread: missing or malformed key {exc}") from None
    ano = _key(config, "trials.rig.torque.ano", source)
    try:
        current_map = CurrentMap(amps=tuple(ano["amps"]), codes=tuple(ano["codes"]), zero=ano["zero"])
    except (KeyError, TypeError) as exc:
        raise Rest2restError(f"{source}: trials.rig.torque.ano: missing or malformed key {exc}") from None

    nominal = load_plant(args.plant) if args.plant else Plant.from_mapping(_key(config, "plant", source), source)
    return Emulator(
        nominal, spread,
        count=_key(config, "trials.count", source) if args.count is None else args.count,
        seed=_key(config, "trials.seed", source) if args.seed is None else args.seed,
        dt=_key(config, "design.dt", source),
        kt=_key(config, "trials.rig.torque.kt", source),
        current_map=current_map,
        clock=args.clock,
        faults=[parse_fault(text) for text in args.fault],
        node=_key(config, "trials.rig.node", source),
        encoders="counter" if args.counter else "controller",
        baud=args.baud,
        reply_delay=args.reply_delay,
    )


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def run(args: argparse.Namespace) -> None:
    """`rest2rest rig-emulator`: serve until a disconnect fault (pty), Ctrl-C or SIGTERM."""
    emulator = from_args(args)
    address = _address(args.tcp) if args.tcp else None
    realtime.raise_priority(PRIORITY)  # it stands in for hardware: a load on the PC must not stall its replies
    signal.signal(signal.SIGTERM, _interrupt)  # stop as on Ctrl-C: the finally blocks close the link
    try:
        if address:
            serve_tcp(emulator, *address, counter=args.counter)
        else:
            serve_pty(emulator, counter=args.counter)
    except KeyboardInterrupt:
        pass
