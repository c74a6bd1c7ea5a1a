"""An emulated MicroMo MVP 2001 controller driving the two-disk rig, for testing the rig driver.

It serves the protocol of protocol.py, over a pty (serve_pty) or TCP (serve_tcp), backed by the
project's exact simulator (simulate_batch).  What the real controller does is only partly
documented, so the following are choices of this emulator, not facts about the controller:

- Trials: trials.draw(nominal, spread, count, seed, dt, 1) gives the true plants.  An HO (the
  driver zeroes the encoders at the start of every trial, and only then) starts the next trial k
  (0-based); it runs on plant k % count and its friction ripple.  So in lock-step, emulator trial k
  has the true plant of sim-backend trial k of the same seed.  Ripple sectors are counted from disk
  1's angle at HO, as the sim backend starts every trial at th1 = 0.  HO commands count attempts,
  not batch trials: after a failed trial is run again (or across runs on one TCP emulator) the
  emulator's trial k is a later batch trial, for the plants and for --fault KIND@TRIAL:TICK.  The spread's clock terms are not used: lock-step holds are exactly dt, and in real
  time the wall clock is the clock.
- Encoders: counts are taken on a fixed grid of C = spread.encoder_counts per revolution.
  POS = round(th1 C / 2 pi) + offset, where HO <arg> (no arg: 0) sets the offset so that POS reads
  arg now.  EP = round(th2 C / 2 pi) + EP_OFFSET (+ any glitch jump): the external encoder has no
  zero command, the driver zeroes it in software.  Counts wrap at 32 bits like a hardware counter.
- Torque: EN enables (refused while an e-stop is active), DI disables, AB is treated as DI.
  V <rpm> selects velocity mode and sets the velocity command, ANO <units> the current limit (>= 0),
  SM <n> is stored only.  The velocity loop is taken as always saturated (the commanded speed is
  never reached), so the applied torque is u = sign(V) (ANO / units_per_amp) kt N m while enabled
  in velocity mode, else 0.
- At rest when off: at DI, AB or e-stop the rig is put at rest at once (w1 = w2 = 0, th2 = th1,
  the spring relaxed).  The real rig rings down; the operator waits before the next trial.
- Position move: LA <counts> loads a target for POS, M moves disk 1 there kinematically and at
  once, both disks at rest (th2 = th1), and selects position mode: the servo holds the disks there,
  no torque model, no ticks, until the next V.  Accepted enabled or not.  ST never reports moving.
- Clock "lockstep": time advances only at ticks.  Every POS while enabled in velocity mode is a tick
  (tick 0 is the first after HO); tick 0 does not advance, each later tick advances the plant by exactly dt
  with the torque commanded last before it.  Results do not depend on wall time.
- Clock "realtime": before every command the plant is advanced from the previous command's
  arrival to this one's, with the torque applied in between, so a new torque takes effect at its
  arrival.  POS still counts ticks (for the faults).
- Bad commands: a command for another node is ignored silently (a shared bus).  An unknown
  mnemonic, a query or action with an argument, a set command without one, or an unparsable line
  gets no reply and one line on stderr: the real controller's handling is undocumented, and a
  silent controller makes the driver fail loudly on a timeout rather than misread an error text.
- Faults (Fault, parse_fault) fire once each, at the POS query of (trial, tick):
  drop: no reply to that tick's POS and EP;  garbage: that tick's POS reply replaced by as many
  garbage bytes;  short: that POS reply cut to half its bytes;  delay: every reply of that tick
  sent `value` s (default 0.05) late;  estop: e-stop from that tick on (drive off, ST has
  STATUS_ESTOP, EN refused) until DI;  disconnect: no more replies, the server closes the link
  (pty: the server stops; TCP: it closes the client and accepts the next, emulator state kept);
  glitch: from that tick on EP reads `value` counts (default 1000) off.
"""

from __future__ import annotations

import argparse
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
from . import protocol
from .spread import Spread, draw

FAULT_KINDS = ("drop", "garbage", "short", "delay", "estop", "disconnect", "glitch")
FAULT_DEFAULTS = {"delay": 0.05, "glitch": 1000.0}  # s per reply; EP counts
EP_OFFSET = 123456  # counts: the external encoder's arbitrary reading at th2 = 0
CLOCKS = ("lockstep", "realtime")
STATE = ("th1", "th2", "w1", "w2")
_GARBAGE = b"\x00\xff#Z"
_NAMES = {command.mnemonic: name for name, command in protocol.COMMANDS.items()}
_SET = {"velocity", "current_limit", "pwm_limit", "load_absolute"}  # need an argument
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
    if name == "current_limit" and arg < 0:
        return f"{mnemonic}: a current limit must be >= 0"
    return None


class Emulator:
    """The controller and rig in memory: feed it received bytes, get the replies (module docstring).

    nominal: the model plant; spread, count, seed: the trial spread (trials.draw); dt: lock-step
    tick period, s; kt: motor torque constant, N m/A; units_per_amp: ANO units per ampere;
    clock: "lockstep" or "realtime"; faults: Fault to inject; node: the controller's node number.

    Inspectable: enabled, estop, disconnected (bool); trial (-1 before the first HO); tick (-1
    before a trial's first POS); transcript, a list of (now s, trial, tick, line) for every command
    line received; state, torque, status, plant.
    """

    def __init__(self, nominal: Plant, spread: Spread, *, count: int, seed: int, dt: float, kt: float,
                 units_per_amp: float, clock: str = "lockstep", faults=(), node: int = 1):
        self.dt = _positive("dt", dt)
        self.kt = _positive("kt", kt)
        self.units_per_amp = _positive("units_per_amp", units_per_amp)
        if clock not in CLOCKS:
            raise Rest2restError(f"clock: must be one of {', '.join(CLOCKS)}, got {clock!r}")
        if isinstance(node, bool) or not isinstance(node, int) or not 0 <= node <= 9999:
            raise Rest2restError(f"node: must be an integer in [0, 9999] (4 reply digits), got {node!r}")
        if not all(isinstance(f, Fault) for f in faults):
            raise Rest2restError("faults: expected Fault items (see parse_fault)")
        self.clock, self.node, self.count = clock, node, count
        self._draw = draw(nominal, spread, count, seed, dt, 1)
        self._count_angle = rad_per_count(spread.encoder_counts)  # rad per count, as encoder.quantise
        self._pending = list(faults)
        self.enabled = self.estop = self.disconnected = False
        self.trial = self.tick = -1
        self.transcript: list[tuple[float, int, int, str]] = []
        self._x = np.zeros(4)  # true absolute [th1, th2, w1, w2], rad, rad/s
        self._th1_ref = 0.0  # th1 at the trial's HO, rad
        self._plant: dict | None = None  # this trial's plant, arrays (1,) for simulate_batch
        self._ripple: np.ndarray | None = None  # (1, S) friction factors, or None
        self._pos_offset = 0  # counts, set by HO
        self._target: int | None = None  # counts, set by LA
        self._velocity = self._current = self._pwm = 0  # rpm, ANO units, SM units
        self._moved = False  # in position mode after a move (M), until the next V
        self._ep_jump = 0  # counts of glitch faults fired
        self._effects: dict[str, float] = {}  # reply faults of the current tick
        self._buffer = b""
        self._last: float | None = None  # arrival of the previous command (realtime), s

    # ------------------------------------------------------------------ inspection

    @property
    def state(self) -> np.ndarray:
        """True absolute [th1, th2, w1, w2], rad and rad/s."""
        return self._x.copy()

    @property
    def torque(self) -> float:
        """Applied motor torque, N m: sign(V) (ANO / units_per_amp) kt while the drive is on."""
        if not self.enabled or self.estop or self._moved:
            return 0.0
        return float(np.sign(self._velocity)) * self._current / self.units_per_amp * self.kt

    @property
    def status(self) -> int:
        """The ST status word."""
        return (0 if self.enabled else protocol.STATUS_DISABLED) | (protocol.STATUS_ESTOP if self.estop else 0)

    @property
    def plant(self) -> Plant | None:
        """The current trial's true plant (None before the first HO)."""
        return None if self._plant is None else Plant(**{p: float(v[0]) for p, v in self._plant.items()})

    # ------------------------------------------------------------------ the link

    def handle(self, data: bytes, now: float) -> list[tuple[float, bytes]]:
        """Feed received bytes (any chunking; commands end in b"\\r") arriving at `now` (s, any
        monotonic clock); return the replies to send, each as (delay s after `now`, bytes)."""
        replies: list[tuple[float, bytes]] = []
        self._buffer += data
        while not self.disconnected and b"\r" in self._buffer:
            line, self._buffer = self._buffer.split(b"\r", 1)
            if line.strip():  # a bare CR (line flush) is no command
                replies += self._command(line, now)
        if self.disconnected:
            self._buffer = b""
        return replies

    def reconnect(self) -> None:
        """A new client: drop any partial command line and clear `disconnected`."""
        self._buffer, self.disconnected = b"", False

    def _command(self, line: bytes, now: float) -> list[tuple[float, bytes]]:
        if self.clock == "realtime":
            if self._last is not None:
                self._advance(now - self._last)
            self._last = now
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
        return replies

    def _apply(self, name: str, arg: int | None, line: bytes) -> list[tuple[float, bytes]]:
        if name == "enable":
            self._enable(line)
        elif name in ("disable", "abort"):
            self.enabled = self.estop = False  # DI is also the operator's e-stop reset
            self._effects = {}
            self._rest()
        elif name == "velocity":
            self._velocity, self._moved = arg, False
        elif name == "current_limit":
            self._current = arg
        elif name == "pwm_limit":
            self._pwm = arg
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
                self._moved = True
        elif name == "position":
            return self._position()
        elif name == "external_position":
            return self._reply(name, self._counts(self._x[1]) + EP_OFFSET + self._ep_jump)
        elif name == "status":
            return self._reply(name, self.status)
        return []

    def _enable(self, line: bytes) -> None:
        if self.estop:
            _warn(line, "e-stop active (DI resets it)")
            return
        self.enabled = True

    def _start_trial(self) -> None:
        """HO: the driver zeroes the encoders at each trial's start; the next true plant takes over."""
        self.trial, self.tick, self._effects = self.trial + 1, -1, {}
        k = self.trial % self.count
        self._plant = {p: self._draw.plants[p][k : k + 1] for p in PARAMETERS}
        self._ripple = None if self._draw.ripples is None else self._draw.ripples[k : k + 1]
        self._th1_ref = float(self._x[0])

    def _position(self) -> list[tuple[float, bytes]]:
        if self.enabled and not self._moved and self._plant is not None:
            self.tick += 1
            self._effects = {}
            if self.clock == "lockstep" and self.tick > 0:
                self._advance(self.dt)
            self._fire()
            if self.disconnected:
                return []
        return self._reply("position", self._counts(self._x[0]) + self._pos_offset)

    def _fire(self) -> None:
        """Start the faults due at this (trial, tick), each once."""
        due = [f for f in self._pending if (f.trial, f.tick) == (self.trial, self.tick)]
        for fault in due:
            self._pending.remove(fault)
            if fault.kind == "estop":
                self.estop, self.enabled = True, False
                self._rest()
            elif fault.kind == "disconnect":
                self.disconnected = True
            elif fault.kind == "glitch":
                self._ep_jump += int(fault.amount)
            else:
                self._effects[fault.kind] = fault.amount

    def _reply(self, name: str, value: int) -> list[tuple[float, bytes]]:
        """The reply to query `name`, with the current tick's reply faults applied."""
        if "drop" in self._effects and name in ("position", "external_position"):
            return []
        data = protocol.reply_bytes(name, _wrap32(value) if protocol.COMMANDS[name].signed else value, self.node)
        if name == "position" and "garbage" in self._effects:
            data = (_GARBAGE * len(data))[: len(data)]
        if name == "position" and "short" in self._effects:
            data = data[: len(data) // 2]
        return [(self._effects.get("delay", 0.0), data)]

    # ------------------------------------------------------------------ the rig

    def _counts(self, th: float) -> int:
        """Encoder counts of angle th (rad) on the fixed grid, rounded as encoder.quantise does."""
        return int(np.round(th / self._count_angle))

    def _rest(self) -> None:
        """Both disks at rest, the spring relaxed (th2 = th1)."""
        self._x[1], self._x[2:] = self._x[0], 0.0

    def _advance(self, h: float) -> None:
        """Advance the plant by h s with the applied torque (off: at rest, nothing moves)."""
        if h <= 0 or not self.enabled or self._moved or self._plant is None:
            return
        shift = np.array([self._th1_ref, self._th1_ref, 0.0, 0.0])  # trial-relative angles for the ripple
        out = simulate_batch(self._plant, [self.torque], h, 0.0, ripples=self._ripple, x0=self._x - shift)
        self._x = np.array([out[name][0, -1] for name in STATE]) + shift


# ---------------------------------------------------------------------- servers


def _announce(line: str) -> None:
    print(line, flush=True)


def _send(write, replies: list[tuple[float, bytes]], start: float) -> None:
    """Write the replies in order, each no sooner than its delay after `start` (s, monotonic)."""
    for delay, data in replies:
        wait = start + delay - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        write(data)


def _write_all(fd: int, data: bytes) -> None:
    while data:
        data = data[os.write(fd, data):]


def serve_pty(emulator: Emulator, announce=_announce, stop: threading.Event | None = None) -> None:
    """Serve `emulator` on a new pty, announcing "rig-emulator: serving on /dev/pts/N".

    The server keeps the slave side open itself, so clients can close and reopen the device
    between runs.  Returns after a disconnect fault (closing the pty) or once `stop` is set.
    """
    master, slave = os.openpty()
    try:
        tty.setraw(slave)  # else the line discipline turns the commands' CR into LF
        announce(f"rig-emulator: serving on {os.ttyname(slave)}")
        while not (stop and stop.is_set()):
            if not select.select([master], [], [], _POLL)[0]:
                continue
            now = time.monotonic()
            _send(lambda data: _write_all(master, data), emulator.handle(os.read(master, 4096), now), now)
            if emulator.disconnected:
                return
    finally:
        os.close(master)
        os.close(slave)


def serve_tcp(emulator: Emulator, host: str, port: int, announce=_announce,
              stop: threading.Event | None = None) -> None:
    """Serve `emulator` on TCP, announcing "rig-emulator: serving on socket://HOST:PORT" (the
    actual port if 0).  One client at a time; after a client leaves, or a disconnect fault closes
    it, the next is accepted, the emulator state kept.  Returns once `stop` is set."""
    with socket.create_server((host, port)) as server:
        server.settimeout(_POLL)
        bound_host, bound_port = server.getsockname()[:2]
        announce(f"rig-emulator: serving on socket://{bound_host}:{bound_port}")
        while not (stop and stop.is_set()):
            try:
                client, _ = server.accept()
            except TimeoutError:
                continue
            with client:
                emulator.reconnect()
                _serve_client(emulator, client, stop)


def _serve_client(emulator: Emulator, client: socket.socket, stop: threading.Event | None) -> None:
    client.settimeout(None)
    client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # a reply is a few bytes: send at once
    while not (stop and stop.is_set()):
        if not select.select([client], [], [], _POLL)[0]:
            continue
        try:
            data = client.recv(4096)
            if not data:
                return
            now = time.monotonic()
            _send(client.sendall, emulator.handle(data, now), now)
        except ConnectionError:
            return
        if emulator.disconnected:
            return


# ---------------------------------------------------------------------- the CLI subcommand


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `rest2rest rig-emulator`."""
    parser.add_argument("--config", default="config/config.yaml",
                        help="workflow config: nominal plant, trials.count/seed/spread, design.dt, "
                        "trials.rig.node, trials.rig.torque.kt/units_per_amp; default config/config.yaml")
    parser.add_argument("--plant", help="override the config's nominal plant: PLANT.yaml or a plant .parquet")
    link = parser.add_mutually_exclusive_group()
    link.add_argument("--pty", action="store_true", help="serve on a new pty, its path announced (the default)")
    link.add_argument("--tcp", metavar="HOST:PORT", help="serve on TCP at HOST:PORT instead (port 0: any free port)")
    parser.add_argument("--clock", choices=CLOCKS, default="lockstep",
                        help="lockstep: each POS while enabled advances the plant by dt (default); "
                        "realtime: the plant follows the wall clock")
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


def from_args(args: argparse.Namespace) -> Emulator:
    """The Emulator that `rest2rest rig-emulator` options describe."""
    source = str(args.config)
    try:
        config = yaml.safe_load(Path(args.config).read_text())
    except FileNotFoundError:
        raise Rest2restError(f"{source}: no such file") from None
    except yaml.YAMLError as exc:
        raise Rest2restError(f"{source}: not valid YAML ({str(exc).splitlines()[0]})") from None
    spread_config = _key(config, "trials.spread", source)
    try:
        spread = Spread.from_config(spread_config)
    except (KeyError, TypeError) as exc:
        raise Rest2restError(f"{source}: trials.spread: missing or malformed key {exc}") from None

    nominal = load_plant(args.plant) if args.plant else Plant.from_mapping(_key(config, "plant", source), source)
    return Emulator(
        nominal, spread,
        count=_key(config, "trials.count", source) if args.count is None else args.count,
        seed=_key(config, "trials.seed", source) if args.seed is None else args.seed,
        dt=_key(config, "design.dt", source),
        kt=_key(config, "trials.rig.torque.kt", source),
        units_per_amp=_key(config, "trials.rig.torque.units_per_amp", source),
        clock=args.clock,
        faults=[parse_fault(text) for text in args.fault],
        node=_key(config, "trials.rig.node", source),
    )


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def run(args: argparse.Namespace) -> None:
    """`rest2rest rig-emulator`: serve until a disconnect fault (pty), Ctrl-C or SIGTERM."""
    emulator = from_args(args)
    address = _address(args.tcp) if args.tcp else None
    signal.signal(signal.SIGTERM, _interrupt)  # stop as on Ctrl-C: the finally blocks close the link
    try:
        if address:
            serve_tcp(emulator, *address)
        else:
            serve_pty(emulator)
    except KeyboardInterrupt:
        pass
