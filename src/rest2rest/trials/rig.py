"""The rig backend: a trial batch on the test bed, over the motion controller's serial port.

Per batch (`run_batch`): the profile's currents are checked against the ANO calibration and the
bandwidth budget against the configured link before any port is opened; then the real-time loop
runs in a child process under a watchdog parent (watchdog.py) that turns the motor off if the loop
dies, under SCHED_FIFO with its memory locked where permitted (realtime.py).  The loop first probes
the link (`probe_link`: a few hundred POS, EP and ST round trips, FV and SR) and checks the budget
again with the measured reply latency; a link that cannot serve one tick per dt is refused before
the motor is ever enabled.  Only a controller whose FV reply says its plant runs a lock-step clock
(the emulator's default, protocol.says_lockstep) has its latency and late ticks recorded without
failing on them: there a tick's timing has no physical meaning.

Per trial (`run_trial`): safety checks (no e-stop or limit switch, rig at rest), zero the encoders
(HO for disk 1; the external encoder of disk 2, and both counts of a separate encoder counter, have
no zero command, so their start counts are subtracted in software), AB then EN (EN fails while the
status word ends in 8), a status check that the drive is on, then one tick per dt against absolute
deadlines of the monotonic clock: read both encoders (from the controller, or from the separate
counter, counter.py), then command the profile's torque for the next hold interval; zero torque
through the settle window while logging; then disable.  Torque u (N m) becomes a saturating
velocity command in the direction of u and a current limit (ANO code, protocol.CurrentMap) for
|u| / Kt, so the logged u is the torque the integer code actually gives.

A tick is late when its burst goes out more than late_tolerance x dt after its deadline.  Faults
(no reply, garbled or short reply, e-stop, the error bit, a limit switch, the port failing, too many
late ticks, an encoder jump) disable the motor at once and end the batch; finished trials are
journalled one file each (`results/trials/rig/raw/{variant}/{key}/`), so the next run resumes at the
failed trial.  The journal key hashes the profile and the settings that shape a trial, so a new
design starts a new journal and never mixes with an old one.
"""

from __future__ import annotations

import gc
import json
import math
import signal
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
import pandas as pd

from .. import artefacts
from ..encoder import COUNTS_PER_REV, MIN_COUNTS_PER_REV, rad_per_count
from ..errors import Rest2restError
from ..pairs import parse_pairs
from ..plant_io import load_plant
from . import counter as counter_protocol
from . import realtime, watchdog
from .batch import TIMING_COLUMNS, TRIAL_COLUMNS, check_batch, check_settle, read_profile, write_batch
from .protocol import BITS_PER_BYTE, COMMANDS, EPICS_ANO, STATUS_DISABLED, STATUS_ESTOP, STATUS_LIMIT_HIGH, STATUS_LIMIT_LOW, \
    STATUS_MOVING, CurrentMap, ProtocolError, command_bytes, exchange_bytes, parse_reply, reply_size, says_lockstep, \
    status_faults, tick_time

ENCODERS = ("position", "external_position")  # disk 1, disk 2 through the controller
BUDGET = 0.9  # a tick's exchange may use this fraction of dt; the rest is the OS's scheduling slack
STANDARD_BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)
SEEN_BAUDS = (9600, 19200)  # the controller baud rates the public drivers show
STILL_COUNTS = 2  # counts an encoder may flicker by while the rig is at rest
HOME_POLL, HOME_TIMEOUT = 0.05, 10.0  # s: status polls while homing, and the most a homing move may take
AB_WAIT = 0.033  # s between AB and EN, as the EPICS driver waits
INTERRUPTS = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP, watchdog.PDEATHSIG}
BETWEEN = ("prompt", "home", "none")
SOURCES = ("controller", "counter")
PROBE_QUERIES = ("position", "external_position", "status")
TEXT_REPLY_MAX = 80  # bytes read at most for a text reply (FV)


@dataclass(frozen=True)
class RigSettings:
    """The rig's serial links, torque calibration and fault limits (config trials.rig, config/README.md).

    port: pyserial URL of the controller (/dev/ttyUSB0, socket://host:port, the emulator's pty).
    baud: bit/s.  node: controller node number.  timeout: s, on every read and write.
    reply_latency: s, the controller's turnaround per query, for the budget at load (the link probe
    measures it before each batch).  sd: SD value sent before the probe (reply delay in 500 us
    units), None: left as the controller has it.  status_every: read the status word every this many
    ticks (0: only before each trial and at its end).  late_tolerance: fraction of dt a burst may go
    out after its deadline.  max_late_ticks: late ticks a trial may have.  max_speed: rad/s; an
    encoder step above max_speed x dt in one tick is a jump.  between: prompt (the operator returns
    the rig, then presses Enter), home (a position move back to the previous trial's start) or none.
    probe_rounds: rounds of the link probe (each a POS, an EP and an ST round trip).  rt_priority:
    SCHED_FIFO priority of the loop where permitted (0: none).  encoder_source: controller (POS, EP)
    or counter (a separate quadrature counter on counter_port at counter_baud, whose turnaround is
    counter_latency s).  kt: N m/A.  ano_amps, ano_codes, ano_zero: the ANO calibration (CurrentMap).
    max_current: A, refused above.  home_current: A, the current limit of the homing move.
    velocity: rpm of the saturating velocity command.  pwm_limit: SM value.  counts_per_rev: encoder counts/rev.
    """

    port: str
    baud: int = 19200
    node: int = 1
    timeout: float = 0.1
    reply_latency: float = 0.033
    sd: int | None = None
    status_every: int = 0
    late_tolerance: float = 0.2
    max_late_ticks: int = 3
    max_speed: float = 100.0
    between: str = "prompt"
    probe_rounds: int = 100
    rt_priority: int = 50
    encoder_source: str = "controller"
    counter_port: str = "/dev/ttyUSB1"
    counter_baud: int = 115200
    counter_latency: float = 1e-4
    kt: float = 0.0375
    ano_amps: tuple[float, ...] = EPICS_ANO.amps
    ano_codes: tuple[float, ...] = EPICS_ANO.codes
    ano_zero: int = EPICS_ANO.zero
    max_current: float = 2.3
    home_current: float = 2.0
    velocity: int = 10000
    pwm_limit: int = 1000
    counts_per_rev: int = COUNTS_PER_REV

    def __post_init__(self) -> None:
        object.__setattr__(self, "ano_amps", tuple(float(a) for a in self.ano_amps))
        object.__setattr__(self, "ano_codes", tuple(float(c) for c in self.ano_codes))
        for name in ("timeout", "kt", "max_current", "home_current", "max_speed", "late_tolerance"):
            if not getattr(self, name) > 0:
                raise Rest2restError(f"trials.rig.{name}: must be > 0, got {getattr(self, name)!r}")
        for name, (lo, hi) in _BOUNDS.items():  # the schema's bounds, for the CLI's --rig as for the config
            if not lo <= getattr(self, name) <= hi:
                bounds = f">= {lo}" if hi == math.inf else f"in [{lo}, {hi}]"
                raise Rest2restError(f"trials.rig.{name}: must be {bounds}, got {getattr(self, name)!r}")
        if self.sd is not None and self.sd < 0:
            raise Rest2restError(f"trials.rig.sd: must be >= 0 or null, got {self.sd!r}")
        if self.between not in BETWEEN:
            raise Rest2restError(f"trials.rig.between: must be one of {', '.join(BETWEEN)}, got {self.between!r}")
        if self.encoder_source not in SOURCES:
            raise Rest2restError(f"trials.rig.encoders.source: must be one of {', '.join(SOURCES)}, "
                                 f"got {self.encoder_source!r}")
        if self.encoder_source == "counter" and not self.counter_port:
            raise Rest2restError("trials.rig.encoders.port: the counter's pyserial URL is required with source: counter")
        ano = self.current_map  # checks the table
        if self.home_current > min(self.max_current, ano.hi) or self.home_current < ano.lo:
            raise Rest2restError(f"trials.rig.torque.home_current: {self.home_current:g} A is outside "
                                 f"{ano.lo:g} .. {min(self.max_current, ano.hi):g} A (the ANO table's range, "
                                 f"at most max_current = {self.max_current:g} A)")

    @property
    def current_map(self) -> CurrentMap:
        return CurrentMap(amps=self.ano_amps, codes=self.ano_codes, zero=self.ano_zero)

    @property
    def zero_code(self) -> int:
        """The ANO code of zero current: the motor-off value, sent before every DI."""
        return int(self.ano_zero)

    @classmethod
    def from_config(cls, rig: dict, counts_per_rev: int) -> "RigSettings":
        """From the config's trials.rig mapping (encoders and torque nested) and identification.counts_per_rev."""
        flat = {k: v for k, v in rig.items() if k not in ("torque", "encoders")}
        enc = rig["encoders"]
        torque = {k: v for k, v in rig["torque"].items() if k != "ano"}
        ano = rig["torque"]["ano"]
        return cls(**flat, encoder_source=enc["source"], counter_port=enc["port"], counter_baud=enc["baud"],
                   counter_latency=enc["reply_latency"], **torque, ano_amps=tuple(ano["amps"]),
                   ano_codes=tuple(ano["codes"]), ano_zero=ano["zero"], counts_per_rev=counts_per_rev)

    @classmethod
    def from_pairs(cls, items: list[str]) -> "RigSettings":
        """From KEY=VALUE strings (the CLI's --rig), each value converted to its field's type
        (a tuple as comma-separated numbers, an optional integer as None or a number)."""
        types = {f.name: f.type for f in fields(cls)}
        convert = {"int": int, "float": float, "str": str, "int | None": _optional_int,
                   "tuple[float, ...]": lambda text: tuple(float(x) for x in text.split(","))}
        values = parse_pairs(items, "--rig", {name: convert[t] for name, t in types.items()}, expected=types)
        if "port" not in values:
            raise Rest2restError("--rig: port=URL is required")
        return cls(**values)

    def as_pairs(self) -> list[str]:
        """The KEY=VALUE strings from_pairs reads back to these settings, sorted by key."""
        out = []
        for name, value in sorted(asdict(self).items()):
            if value is None:
                continue
            text = ",".join(repr(float(x)) for x in value) if isinstance(value, tuple) else str(value)
            out.append(f"{name}={text}")
        return out

    @property
    def journal_settings(self) -> dict:
        """What shapes a trial's data: a change starts a new journal instead of resuming an old one."""
        return {k: getattr(self, k) for k in ("kt", "ano_amps", "ano_codes", "ano_zero", "velocity", "pwm_limit",
                                              "counts_per_rev")}


# Closed bounds of RigSettings fields (config/README.md; the schema states the same).
_BOUNDS = {"baud": (300, math.inf), "counter_baud": (300, math.inf), "node": (0, 9999), "timeout": (0, 10),
           "reply_latency": (0, 1), "counter_latency": (0, 1), "status_every": (0, math.inf),
           "late_tolerance": (0, 1), "max_late_ticks": (0, math.inf), "probe_rounds": (1, 10000),
           "rt_priority": (0, 99), "ano_zero": (0, math.inf), "velocity": (1, math.inf), "pwm_limit": (0, math.inf),
           "counts_per_rev": (MIN_COUNTS_PER_REV, math.inf)}


def _optional_int(text: str) -> int | None:
    return None if text in ("", "None", "null") else int(text)


class RigFault(Rest2restError):
    """A fault during a trial: `reason`, at `tick` (None before the first tick)."""

    def __init__(self, reason: str, tick: int | None = None):
        super().__init__(reason)
        self.reason, self.tick = reason, tick
        self.rows: pd.DataFrame | None = None  # the ticks logged before the fault
        self.disabled = True  # False: the disable command could not be sent (the port is gone)


# --------------------------------------------------------------------------- torque


def current_units(u, s: RigSettings) -> np.ndarray:
    """Signed ANO codes for torques u (N m): sign(u) x the code of |u| / kt, and 0 for a torque whose
    code is the zero-current code (the tick sends that code)."""
    u = np.asarray(u, dtype=float)
    codes = s.current_map.code(np.abs(u) / s.kt)
    return np.where(codes <= s.zero_code, 0, np.where(u < 0, -codes, codes)).astype(np.int64)


def units_torque(units, s: RigSettings) -> np.ndarray:
    """The torque (N m) signed ANO codes give: sign x kt x the current of the code (0 for 0)."""
    units = np.asarray(units, dtype=np.int64)
    return np.sign(units) * s.kt * s.current_map.current(np.abs(units))


def check_current(s: RigSettings, peak: float, what: str) -> None:
    """Refuse a peak current (A) outside the ANO table's range or above max_current, saying which
    current is needed and which range the table covers."""
    ano = s.current_map
    need = f"{what} needs {peak:.4g} A at kt = {s.kt:g} N m/A"
    if peak > ano.hi:
        raise Rest2restError(f"{need}; the ANO table (trials.rig.torque.ano) covers {ano.describe()} only: "
                             f"calibrate it further, or use a motor or gearing with a larger kt")
    if peak > s.max_current:
        raise Rest2restError(f"{need}, more than trials.rig.torque.max_current = {s.max_current:g} A")
    if 0 < peak < ano.lo:
        raise Rest2restError(f"{need}, below the ANO table's range {ano.describe()}")


def torque_plan(u, n_ticks: int, s: RigSettings) -> np.ndarray:
    """Signed ANO codes of every tick: the profile u (N m), then 0 through the settle window.
    A profile whose peak current is outside the ANO table's range is refused (before any port opens)."""
    u = np.asarray(u, dtype=float)
    check_current(s, float(np.abs(u).max(initial=0.0)) / s.kt, f"profile: |u| up to {np.abs(u).max(initial=0):.4g} N m")
    units = current_units(u, s)
    return np.concatenate([units, np.zeros(n_ticks - units.size, np.int64)])


# --------------------------------------------------------------------------- the bandwidth budget


def tick_queries(j: int, s: RigSettings) -> list[str]:
    """The controller queries of tick j: both encoders (source controller), and the status word
    every status_every ticks."""
    return (list(ENCODERS) if s.encoder_source == "controller" else []) + \
        (["status"] if s.status_every and j % s.status_every == 0 else [])


COUNTER_EXCHANGE = (len(counter_protocol.QUERY), counter_protocol.REPLY_SIZE)


def tick_needs(s: RigSettings) -> dict[str, float]:
    """Seconds the worst tick takes on each link: the controller's (its queries, and the torque
    commands with the longest current limit and a reversal), and the counter's if it is used."""
    most = int(s.current_map.code(min(s.max_current, s.current_map.hi)))
    torque = len(command_bytes("velocity", -abs(s.velocity), s.node)) + len(command_bytes("current_limit", most, s.node))
    queries = (list(ENCODERS) if s.encoder_source == "controller" else []) + (["status"] if s.status_every else [])
    need = {"controller": tick_time(s.baud, queries, torque, s.reply_latency, s.node)}
    if s.encoder_source == "counter":
        need["counter"] = tick_time(s.counter_baud, [COUNTER_EXCHANGE], 0, s.counter_latency)
    return need


def _fits(s: RigSettings, dt: float) -> bool:
    return all(t <= min(BUDGET * dt, s.timeout) for t in tick_needs(s).values())


def _latency_that_fits(s: RigSettings, dt: float) -> float | None:
    """The largest controller reply latency (s) with which every link fits, None if none does."""
    if not _fits(replace(s, reply_latency=0.0), dt):
        return None
    lo, hi = 0.0, s.reply_latency
    for _ in range(40):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if _fits(replace(s, reply_latency=mid), dt) else (lo, mid)
    return lo


def check_budget(s: RigSettings, dt: float, measured: bool = False) -> dict:
    """Refuse links that cannot exchange one tick within BUDGET x dt (each link on its own), and say
    what would work; returns each link's need (ms) and the limit.  measured: the latencies in s come
    from the link probe (the message says so)."""
    need = tick_needs(s)
    limit = BUDGET * dt
    for link, t in need.items():
        baud = s.baud if link == "controller" else s.counter_baud
        if t <= limit:
            if s.timeout < t:
                raise Rest2restError(f"trials.rig.timeout: {s.timeout * 1e3:g} ms is shorter than a tick's exchange, "
                                     f"{t * 1e3:.2f} ms on the {link} link at {baud} baud")
            continue
        latency = s.reply_latency if link == "controller" else s.counter_latency
        how = f"{'measured' if measured else 'assumed'} reply latency {latency * 1e3:.3g} ms"
        key = "trials.rig.baud" if link == "controller" else "trials.rig.encoders.baud"
        raise Rest2restError(
            f"{key}: a tick needs {t * 1e3:.2f} ms on the {link} link at {baud} baud ({how}), more than "
            f"{BUDGET:.0%} of dt = {dt * 1e3:g} ms; would work: {' or '.join(_fixes(s, dt, link, t))}")
    return {"dt_ms": dt * 1e3, "limit_ms": limit * 1e3, **{f"{k}_ms": v * 1e3 for k, v in need.items()}}


def _fixes(s: RigSettings, dt: float, link: str, need: float) -> list[str]:
    fixes = []
    if link == "controller":
        for b in STANDARD_BAUDS:
            if b > s.baud and _fits(replace(s, baud=b), dt):
                fixes.append(f"{b} baud" + ("" if b in SEEN_BAUDS else " (no public source shows the controller "
                                                                      f"above {max(SEEN_BAUDS)})"))
                break
        if s.status_every and _fits(replace(s, status_every=0), dt):
            fixes.append("status_every: 0 (status only before each trial and at its end)")
        if s.encoder_source == "controller" and _fits(replace(s, encoder_source="counter"), dt):
            fixes.append("encoders.source: counter (a separate encoder counter; the controller link then carries "
                         "only the torque commands)")
        fitting = _latency_that_fits(s, dt) if s.reply_latency > 0 else None
        if fitting is not None:
            fixes.append(f"a reply latency <= {fitting * 1e3:.2f} ms (SD sets the controller's reply delay)")
    else:
        for b in STANDARD_BAUDS:
            if b > s.counter_baud and _fits(replace(s, counter_baud=b), dt):
                fixes.append(f"encoders.baud: {b}")
                break
    fixes.append(f"dt >= {need / BUDGET * 1e3:.2f} ms" + (f" with timeout >= {need * 1e3:.2f} ms" if s.timeout < need else ""))
    return fixes


def check_config(rig: dict, counts_per_rev: int, dt: float, umax: float) -> None:
    """The config's trials.rig at load: its settings, design.umax within the ANO table's range (the
    largest torque any design may ask for), and the bandwidth budget with the configured latencies."""
    s = RigSettings.from_config(rig, counts_per_rev)
    try:
        check_current(s, umax / s.kt, f"design.umax = {umax:g} N m")
    except Rest2restError as exc:
        raise Rest2restError(f"trials.rig.torque: {exc}") from None
    check_budget(s, dt)


# --------------------------------------------------------------------------- the links


class Link:
    """Commands and queries over the controller's open serial port (a pyserial Serial or anything
    with its write/read/reset_input_buffer).  Port errors become RigFault('port failed: ...').
    zero: the ANO code of zero current, sent before every DI."""

    def __init__(self, port, node: int = 1, zero: int = EPICS_ANO.zero):
        self.port, self.node, self.zero = port, node, int(zero)

    def send(self, payload: bytes) -> None:
        try:
            self.port.write(payload)
        except (OSError, ValueError) as exc:  # SerialException is an OSError; ValueError: closed port
            raise RigFault(f"port failed on write: {exc}") from None

    def replies(self, names: list[str]) -> list[int]:
        """The values of the replies to `names`, read as one block: a reply carries no name, so a
        missing one would shift the others onto the wrong queries; counting the bytes cannot."""
        sizes = [reply_size(n) for n in names]
        try:
            data = self.port.read(sum(sizes))
        except (OSError, ValueError) as exc:
            raise RigFault(f"port failed on read: {exc}") from None
        what = ", ".join(names)
        if not data:
            raise RigFault(f"no reply to {what} (timeout)")
        if len(data) < sum(sizes):
            raise RigFault(f"short reply to {what}: {len(data)} of {sum(sizes)} bytes (a reply missing or cut)")
        values, start = [], 0
        for name, size in zip(names, sizes):
            try:
                values.append(parse_reply(data[start:start + size], name, self.node))
            except ProtocolError as exc:
                raise RigFault(str(exc)) from None
            start += size
        return values

    def flush(self) -> None:
        """Drop whatever the port has received and not been read."""
        try:
            self.port.reset_input_buffer()
        except (OSError, ValueError) as exc:
            raise RigFault(f"port failed: {exc}") from None

    def command(self, name: str, arg: int | None = None) -> None:
        self.send(command_bytes(name, arg, self.node))

    def query(self, *names: str) -> list[int]:
        self.send(b"".join(command_bytes(n, None, self.node) for n in names))
        return self.replies(list(names))

    def optional_query(self, name: str) -> int | None:
        """A query whose answer is informative only (SR): None, not a fault, if it gets no valid reply."""
        try:
            return self.query(name)[0]
        except RigFault:
            self.flush()
            return None

    def text_query(self, name: str) -> str | None:
        """A query with a text reply (FV): the reply's text after the node number, None without a reply.
        Read byte by byte up to the closing CR LF (its length is not documented)."""
        try:
            self.send(command_bytes(name, None, self.node))
            data = b""
            while len(data) < TEXT_REPLY_MAX:
                chunk = self.port.read(1)
                if not chunk:
                    break
                data += chunk
                if len(data) > 2 and data.endswith(b"\r\n"):
                    break
        except (OSError, ValueError, RigFault):
            return None
        text = data.decode("ascii", errors="replace").strip()
        head, _, rest = text.partition(" ")
        return (rest if head.isdigit() and rest else text) or None

    def disable(self) -> bool:
        """Motor off: zero-current limit and disable; False if the port no longer takes it.

        Ctrl-C, SIGTERM, SIGHUP and the watchdog's PDEATHSIG are held off meanwhile (a second
        Ctrl-C, or Snakemake's SIGTERM after it, must not cut this short; they arrive once it is
        sent).  The leading CR ends any command line an interrupted write left half sent."""
        held = signal.pthread_sigmask(signal.SIG_BLOCK, INTERRUPTS)
        try:
            self.send(b"\r" + command_bytes("current_limit", self.zero, self.node) + command_bytes("disable", None, self.node))
            return True
        except RigFault:
            return False
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)


class CounterLink:
    """The separate encoder counter (counter.py) over its own open port; faults name the counter."""

    def __init__(self, port):
        self.port = port

    def send_query(self) -> None:
        try:
            self.port.write(counter_protocol.QUERY)
        except (OSError, ValueError) as exc:
            raise RigFault(f"counter: port failed on write: {exc}") from None

    def read_reply(self) -> tuple[int, int]:
        try:
            data = self.port.read(counter_protocol.REPLY_SIZE)
        except (OSError, ValueError) as exc:
            raise RigFault(f"counter: port failed on read: {exc}") from None
        if not data:
            raise RigFault("counter: no reply (timeout)")
        try:
            return counter_protocol.parse_reply(data)
        except ProtocolError as exc:
            raise RigFault(str(exc)) from None

    def query(self) -> list[int]:
        self.send_query()
        return list(self.read_reply())

    def flush(self) -> None:
        try:
            self.port.reset_input_buffer()
        except (OSError, ValueError) as exc:
            raise RigFault(f"counter: port failed: {exc}") from None


def open_port(url: str, baud: int, timeout: float):
    """The serial port at url (serial_for_url: device, socket://, loop://), timeouts on read and write."""
    import serial

    try:
        return serial.serial_for_url(url, baudrate=baud, timeout=timeout, write_timeout=timeout)
    except (OSError, ValueError) as exc:
        raise Rest2restError(f"cannot open {url!r}: {exc}") from None


# --------------------------------------------------------------------------- the link probe


def _quantiles(seconds) -> dict:
    ms = np.asarray(seconds, dtype=float) * 1e3
    return {"median_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max())}


def probe_link(link: Link, s: RigSettings, counter: CounterLink | None = None, clock=time.perf_counter) -> dict:
    """Measure the links with the motor off: probe_rounds rounds of POS, EP and ST round trips on the
    controller (and as many counter queries), the firmware reply (FV) and the sample period (SR).
    The reply latency of each round trip is its time less the wire time of its bytes at the baud
    rate (the pty of the emulator has no wire time, so that difference is clipped at 0).  RigFault if
    a probe query fails."""
    link.flush()
    link.disable()  # whatever a previous session left on
    if s.sd is not None:
        link.command("reply_delay", s.sd)
    byte = BITS_PER_BYTE / s.baud
    trips = {q: [] for q in PROBE_QUERIES}
    excess = []
    for _ in range(s.probe_rounds):
        for q in PROBE_QUERIES:
            t0 = clock()
            try:
                link.query(q)
            except RigFault as exc:
                raise RigFault(f"link probe: {exc.reason}") from None
            trip = clock() - t0
            trips[q].append(trip)
            excess.append(trip - sum(exchange_bytes(q, s.node)) * byte)
    every = [t for q in PROBE_QUERIES for t in trips[q]]
    controller = {"baud": s.baud, "round_trips": len(every), **_quantiles(every),
                  "latency_p99_ms": max(0.0, float(np.percentile(excess, 99))) * 1e3,
                  "per_query": {COMMANDS[q].mnemonic: _quantiles(trips[q]) for q in PROBE_QUERIES}}
    out = {"controller": controller, "firmware": link.text_query("firmware"),
           "sample_period_us": link.optional_query("sample_period"), "counter": None}
    link.flush()
    if counter is not None:
        counter.flush()
        cbyte = BITS_PER_BYTE / s.counter_baud
        ctrips = []
        for _ in range(s.probe_rounds):
            t0 = clock()
            try:
                counter.query()
            except RigFault as exc:
                raise RigFault(f"link probe: {exc.reason}") from None
            ctrips.append(clock() - t0)
        cexcess = np.asarray(ctrips) - sum(COUNTER_EXCHANGE) * cbyte
        out["counter"] = {"baud": s.counter_baud, "round_trips": len(ctrips), **_quantiles(ctrips),
                          "latency_p99_ms": max(0.0, float(np.percentile(cexcess, 99))) * 1e3}
    return out


def measured_settings(s: RigSettings, probe: dict) -> RigSettings:
    """The settings with the probe's p99 reply latencies in place of the configured ones."""
    changes = {"reply_latency": probe["controller"]["latency_p99_ms"] / 1e3}
    if probe.get("counter"):
        changes["counter_latency"] = probe["counter"]["latency_p99_ms"] / 1e3
    return replace(s, **changes)


def link_summary(meta: dict) -> dict:
    """One row about a rig batch's links and scheduling, for the report: the last run's probe."""
    probe, rt = meta.get("link_probe") or {}, meta.get("realtime") or {}
    c, k = probe.get("controller") or {}, probe.get("counter") or {}
    row = {"encoders": (meta.get("rig") or {}).get("encoder_source"), "baud": c.get("baud"),
            "round trips": c.get("round_trips"), "round trip median (ms)": c.get("median_ms"),
            "round trip p99 (ms)": c.get("p99_ms"), "reply latency p99 (ms)": c.get("latency_p99_ms"),
            "FV": probe.get("firmware"), "SR (us)": probe.get("sample_period_us"),
            "counter p99 (ms)": k.get("p99_ms"), "SCHED_FIFO": rt.get("sched_fifo"), "memory locked": rt.get("mlock"),
            "timing": "recorded, not enforced (lock-step clock)" if probe.get("lockstep") else "enforced"}
    return {name: "n/a" if value is None else value for name, value in row.items()}


# --------------------------------------------------------------------------- one trial


def _still(link: Link, counter: CounterLink | None, dt: float, sleep) -> None:
    """Refuse a rig whose encoders move by more than STILL_COUNTS over one dt."""
    read = counter.query if counter is not None else (lambda: link.query(*ENCODERS))
    first = read()
    sleep(dt)
    second = read()
    for disk, (a, b) in enumerate(zip(first, second), start=1):
        if abs(b - a) > STILL_COUNTS:
            raise RigFault(f"the rig is not at rest: disk {disk} moved {b - a} counts in {dt * 1e3:g} ms")


def _tick_commands(units: int, previous: int, direction: int, node: int, s: RigSettings) -> tuple[bytes, int]:
    """The set commands for tick units (signed ANO codes, 0: zero current) after `previous`, and the
    new direction of the velocity command (+-1): V only when the torque reverses, ANO only on a change."""
    out = b""
    if units and np.sign(units) != direction:
        direction = int(np.sign(units))
        out += command_bytes("velocity", direction * abs(s.velocity), node)
    if units != previous:
        out += command_bytes("current_limit", abs(units) if units else s.zero_code, node)
    return out, direction


def _drive_fault(status: int) -> str | None:
    """What is wrong with an enabled drive's status word: the e-stop, the error bit, a limit switch,
    or the drive off by itself."""
    names = status_faults(status)
    if names == ["e-stop"]:
        return "e-stop"
    if names:
        return f"{' and '.join(names)} (status 0x{status:04X})"
    if status & STATUS_DISABLED:
        return f"the drive turned off (status 0x{status:04X})"
    return None


def run_trial(link: Link, plan: np.ndarray, dt: float, s: RigSettings, clock=time.monotonic, sleep=time.sleep,
              counter: CounterLink | None = None, state=None, lockstep: bool = False) -> pd.DataFrame:
    """One trial: plan (n,) signed ANO codes per tick; dt s.  Returns one row per tick: tick,
    counts1, counts2 (raw), units, t_send, t_reply (s from tick 0's deadline), late (bool).
    counter: the separate encoder counter (encoders.source counter), else the controller's POS, EP.
    state: a watchdog.LoopState told of every tick.  lockstep: the controller said its plant runs a
    lock-step clock (protocol.says_lockstep): late ticks are recorded, max_late_ticks not enforced.

    RigFault on any fault, with the motor disabled and the rows so far as `.rows`.
    """
    rows: list[tuple] = []
    try:
        link.flush()  # a reply that came after an earlier timeout must not be read as this trial's
        if counter is not None:
            counter.flush()
        status, = link.query("status")
        if status & STATUS_ESTOP:
            raise RigFault("e-stop is active")
        if status & (STATUS_LIMIT_HIGH | STATUS_LIMIT_LOW):
            raise RigFault(f"{' and '.join(status_faults(status))} active before the trial (status 0x{status:04X})")
        _still(link, counter, dt, sleep)
        link.command("home", 0)
        if counter is None:
            zero = link.query(*ENCODERS)
        else:
            zero = [link.query("position")[0]]
        if abs(zero[0]) > STILL_COUNTS:
            raise RigFault(f"HO did not zero disk 1: position reads {zero[0]} counts")
        if counter is not None:
            zero = counter.query()
        link.send(command_bytes("pwm_limit", s.pwm_limit, link.node) + command_bytes("current_limit", s.zero_code, link.node)
                  + command_bytes("abort", None, link.node))
        sleep(AB_WAIT)  # EN fails while the status ends in 8: AB first, and the EPICS driver's wait
        link.send(command_bytes("enable", None, link.node) + command_bytes("velocity", abs(s.velocity), link.node))
        status, = link.query("status")
        if status_faults(status):
            raise RigFault(f"the drive did not enable: {_drive_fault(status)}")
        if status & STATUS_DISABLED:
            raise RigFault(f"the drive did not enable (status 0x{status:04X})")
        _stream(link, plan, dt, s, clock, sleep, zero, rows, counter, state, lockstep)
        status, = link.query("status")  # before DI: DI resets a latched e-stop
        if why := _drive_fault(status):
            raise RigFault(f"{why} during the trial", len(rows))
        link.command("current_limit", s.zero_code)
        link.command("disable")
    except (RigFault, KeyboardInterrupt) as exc:
        fault = _motor_off(link, exc, len(rows) if rows else None)
        fault.rows = _rows_frame(rows)
        raise fault from None
    except BaseException:
        link.disable()  # whatever went wrong, the motor goes off first
        raise
    return _rows_frame(rows)


def _motor_off(link: Link, exc: BaseException, tick: int | None) -> RigFault:
    """Disable the motor and return the fault to raise for exc (a RigFault, or an interrupt at `tick`:
    Ctrl-C, SIGTERM, or the watchdog's death)."""
    off = link.disable()
    fault = exc if isinstance(exc, RigFault) else RigFault(getattr(exc, "reason", "interrupted by the operator"), tick)
    fault.disabled = off
    return fault


def _stream(link: Link, plan, dt, s: RigSettings, clock, sleep, zero, rows: list, counter, state, lockstep) -> None:
    jump = max(s.max_speed * dt / rad_per_count(s.counts_per_rev), 4 * STILL_COUNTS)
    previous, direction, last, late = 0, 1, list(zero), 0  # enabled at zero current, velocity +
    collecting = gc.isenabled()
    gc.disable()  # no collector pause in the middle of a tick
    try:
        start = clock()
        for j, units in enumerate(plan):
            deadline = start + j * dt
            wait = deadline - clock()
            if wait > 0:
                sleep(wait)
            queries = tick_queries(j, s)
            commands, direction = _tick_commands(int(units), previous, direction, link.node, s)
            payload = b"".join(command_bytes(q, None, link.node) for q in queries) + commands
            t_send = clock()
            try:
                if counter is not None:
                    counter.send_query()
                if payload:
                    link.send(payload)
                counts = counter.read_reply() if counter is not None else None
                values = link.replies(queries) if queries else []
            except RigFault as exc:
                raise RigFault(f"tick {j}: {exc.reason}", j) from None
            t_reply = clock()
            if counts is None:
                counts, values = values[:2], values[2:]
            is_late = t_send - deadline > s.late_tolerance * dt
            late += is_late
            rows.append((j, counts[0], counts[1], int(units), t_send - start, t_reply - start, is_late))
            if state is not None:
                state.tick(j)
            previous = int(units)
            if values and (why := _drive_fault(values[0])):
                raise RigFault(f"tick {j}: {why}", j)
            for disk in (0, 1):
                if abs(counts[disk] - last[disk]) > jump:
                    raise RigFault(f"tick {j}: encoder {disk + 1} jumped {counts[disk] - last[disk]} counts in one tick "
                                   f"(more than max_speed x dt = {jump:.0f} counts)", j)
            last = list(counts)
            if late > s.max_late_ticks and not lockstep:
                raise RigFault(f"tick {j}: {late} late ticks, more than max_late_ticks = {s.max_late_ticks}", j)
    finally:
        if collecting:
            gc.enable()


def _rows_frame(rows: list) -> pd.DataFrame:
    return pd.DataFrame(rows, columns=["tick", "counts1", "counts2", "units", "t_send", "t_reply", "late"]).astype(
        {"tick": np.int32, "counts1": np.int64, "counts2": np.int64, "units": np.int64, "late": bool})


def home(link: Link, s: RigSettings, sleep=time.sleep, clock=time.monotonic) -> None:
    """A position move of disk 1 back to count 0 (the previous trial's start) at the homing current
    limit, waited for up to HOME_TIMEOUT s; the motor is off afterwards whatever happens."""
    units = int(s.current_map.code(s.home_current))
    try:
        link.flush()
        link.send(command_bytes("pwm_limit", s.pwm_limit, link.node) + command_bytes("current_limit", units, link.node)
                  + command_bytes("abort", None, link.node))
        sleep(AB_WAIT)
        link.send(command_bytes("enable", None, link.node) + command_bytes("load_absolute", 0, link.node)
                  + command_bytes("move", None, link.node))
        end = clock() + HOME_TIMEOUT
        while True:
            status, position = link.query("status", "position")
            if why := _drive_fault(status):
                raise RigFault(f"{why} while homing")
            if not status & STATUS_MOVING and abs(position) <= STILL_COUNTS:
                break
            if clock() > end:
                raise RigFault(f"homing did not reach the start within {HOME_TIMEOUT:g} s (position {position} counts)")
            sleep(HOME_POLL)
    except RigFault as exc:
        raise _motor_off(link, exc, None) from None
    except BaseException:  # Ctrl-C while homing ends the batch (the trial about to run is not kept)
        link.disable()
        raise
    link.disable()


# --------------------------------------------------------------------------- the batch and its journal


def journal_key(profile_path, settle: float, dt: float, s: RigSettings) -> str:
    """12 hex digits naming the journal of one profile and the settings that shape its trials."""
    import hashlib

    ident = {"profile": artefacts.file_hash(profile_path), "settle": settle, "dt": dt, **s.journal_settings}
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:12]


def _trial_path(journal: Path, i: int) -> Path:
    return journal / f"trial_{i:03d}.parquet"


def _failed_path(journal: Path, i: int, attempt: int) -> Path:
    return journal / f"trial_{i:03d}.failed-{attempt}.parquet"


def _failures(journal: Path, i: int) -> list[Path]:
    """The failed attempts of trial i, in order (trial_NNN.failed-K.parquet)."""
    attempts = {}
    for path in journal.glob(f"trial_{i:03d}.failed-*.parquet"):
        if path.stem.rsplit("-", 1)[1].isdigit():
            attempts[int(path.stem.rsplit("-", 1)[1])] = path
    return [attempts[k] for k in sorted(attempts)]


def _runs(journal: Path) -> list[dict]:
    """The run records of the journal (run_NNN.json: each run's link probe and scheduling), in order."""
    records = []
    for path in sorted(journal.glob("run_*.json")):
        try:
            records.append(json.loads(path.read_text()))
        except (OSError, ValueError):
            continue
    return sorted(records, key=lambda r: r.get("run", 0))


def _write_run(journal: Path, record: dict) -> None:
    journal.mkdir(parents=True, exist_ok=True)
    with artefacts.atomic_path(journal / f"run_{record['run']:03d}.json") as tmp:
        Path(tmp).write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")


def _kept(journal: Path, count: int) -> str:
    done = sum(_trial_path(journal, i).exists() for i in range(count))
    return f"{done} finished trial(s) kept in {journal}, run again to resume"


def _finished(journal: Path, count: int, key: str) -> list[bool]:
    """Which of trials 0..count-1 the journal holds as finished (a damaged or foreign file is refused)."""
    done = []
    for i in range(count):
        path = _trial_path(journal, i)
        if path.exists() and artefacts.read(path, "rig_trial").meta.get("key") != key:
            raise Rest2restError(f"{path}: journalled with another profile or settings than the journal {journal}")
        done.append(path.exists())
    return done


def write_encoder_log(path: Path, rows: pd.DataFrame, dt: float, s: RigSettings, header: str) -> None:
    """One trial in the encoder-log format of data/README.md (raw counts), so identification can read it."""
    u = units_torque(rows["units"].to_numpy(), s)
    lines = [f"# {header}", "time_s,torque_Nm,encoder1_counts,encoder2_counts"]
    lines += [f"{j * dt:.6f},{torque:.10g},{c1},{c2}" for j, torque, c1, c2 in
              zip(rows["tick"], u, rows["counts1"], rows["counts2"])]
    with artefacts.atomic_path(path) as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n")


def _journal(path: Path, rows: pd.DataFrame, meta: dict, prov: dict) -> None:
    artefacts.write(path, "rig_trial", rows, meta, prov)


def _prompt(i: int, count: int) -> None:
    """Wait for the operator to return the rig to its start (on the terminal, not stdin, which Snakemake owns)."""
    try:
        with open("/dev/tty", "r+") as tty:
            tty.write(f"rig: before trial {i + 1} of {count}: return both disks near the start, at rest, then press Enter ")
            tty.flush()
            tty.readline()
    except OSError as exc:
        raise Rest2restError(f"trials.rig.between: prompt needs a terminal ({exc}); use home or none") from None


def _open(opener, url: str, baud: int, timeout: float, what: str):
    try:
        return opener(url, baud, timeout)
    except KeyboardInterrupt:
        raise Rest2restError("rig: interrupted while opening the port") from None
    except Rest2restError as exc:
        raise Rest2restError(f"{what}: {exc}") from None


def _port_opener(url: str, baud: int, timeout: float):
    return open_port(url, baud, timeout)


@dataclass
class _Batch:
    """What every trial of one batch run shares."""

    count: int
    plan: np.ndarray
    dt: float
    s: RigSettings
    journal: Path
    key: str
    prov: dict
    progress: object
    prompt: object
    refuse_slow: bool = True


def run_batch(profile_path, u: np.ndarray, meta: dict, settle: float, count: int, s: RigSettings, journal_root,
              progress=sys.stderr, opener=_port_opener, prompt=_prompt, isolate: bool = True,
              refuse_slow: bool = True) -> tuple[list[pd.DataFrame], list[dict], Path]:
    """Run (or resume) the batch of the design at profile_path (profile u N m, design metadata meta)
    on the rig; returns every trial's rows, the failure records and the journal directory.  Raises
    Rest2restError naming the failed trial.

    opener(url, baud, timeout) opens a port.  isolate: run the loop in a watched child process
    (watchdog.py) under real-time scheduling where permitted; False runs it in this process (the
    in-memory ports of the unit tests, which a child's writes would not reach).  refuse_slow: refuse
    a link the probe finds too slow for dt (False only for the timing benchmark, which measures a
    loaded machine's stalls rather than fail on them; the refusal is still recorded)."""
    dt = meta["dt"]
    check_budget(s, dt)
    n_ticks = u.size + (math.ceil(settle / dt - 1e-9) if settle > 0 else 0) + 1
    plan = torque_plan(u, n_ticks, s)
    key = journal_key(profile_path, settle, dt, s)
    journal = Path(journal_root) / str(meta.get("variant")) / key
    done = _finished(journal, count, key)
    todo = [i for i in range(count) if not done[i]]
    print(f"rig: {meta.get('variant')}: {count - len(todo)} of {count} trials already in {journal}", file=progress)
    prov = artefacts.provenance({"key": key, "settle": settle, **s.journal_settings}, {"profile": profile_path})
    batch = _Batch(count, plan, dt, s, journal, key, prov, progress, prompt, refuse_slow)
    if todo:
        with _signals_interrupt():
            port = _open(opener, s.port, s.baud, s.timeout, "trials.rig.port")
            link, counter, counter_port = Link(port, s.node, s.zero_code), None, None
            try:
                if s.encoder_source == "counter":
                    counter_port = _open(opener, s.counter_port, s.counter_baud, s.timeout, "trials.rig.encoders.port")
                    counter = CounterLink(counter_port)
                if isolate:
                    saved = realtime.save_scheduler()
                    watcher_fifo = realtime.raise_priority(s.rt_priority)  # the watchdog reacts at once, too
                    try:
                        ending = watchdog.run(lambda state: _loop(link, counter, todo, batch, state, True, watcher_fifo),
                                              link.disable)
                    finally:
                        realtime.restore_scheduler(saved)
                    _after_child(ending, batch)
                else:
                    _loop(link, counter, todo, batch, None, False, False)
            finally:
                link.disable()  # on every way out; a second DI does no harm
                for p in (port, counter_port):
                    if p is not None:
                        p.close()
    trials = [artefacts.read(_trial_path(journal, i), "rig_trial").frame for i in range(count)]
    failures = [artefacts.read(p, "rig_trial").meta["failure"] for i in range(count) for p in _failures(journal, i)]
    return trials, failures, journal


def _loop(link: Link, counter: CounterLink | None, todo: list[int], b: _Batch, state, isolated: bool,
          watcher_fifo: bool) -> None:
    """The real-time loop (in the watched child when isolated): scheduling, the link probe and its
    budget check, then the trials still to run."""
    rt = realtime.enter(b.s.rt_priority) if isolated else \
        {"sched_fifo": False, "priority": None, "mlock": False, "detail": "not run in a child process"}
    rt["watchdog"] = isolated
    rt["watchdog_sched_fifo"] = watcher_fifo
    current = None
    try:
        try:
            probe = probe_link(link, b.s, counter)
        except RigFault as fault:
            link.disable()
            raise Rest2restError(f"rig: {fault.reason}; the motor was not enabled") from None
        run = 1 + max((r.get("run", 0) for r in _runs(b.journal)), default=0)
        try:
            probe["budget"] = check_budget(measured_settings(b.s, probe), b.dt, measured=True)
            refusal = None
        except Rest2restError as exc:
            probe["budget"], refusal = {"refused": str(exc)}, exc
        probe["lockstep"] = lockstep = says_lockstep(probe["firmware"])
        _write_run(b.journal, {"run": run, "probe": probe, "realtime": rt})
        c = probe["controller"]
        print(f"rig: link probe: {c['round_trips']} round trips at {c['baud']} baud, median {c['median_ms']:.2f} ms, "
              f"p99 {c['p99_ms']:.2f} ms; FV {probe['firmware']!r}, SR {probe['sample_period_us']} us; "
              f"SCHED_FIFO {'on' if rt['sched_fifo'] else 'off'}, memory {'locked' if rt['mlock'] else 'not locked'}"
              + (f" ({rt['detail']})" if rt["detail"] else ""), file=b.progress, flush=True)
        if lockstep:
            print("rig: the controller runs a lock-step clock (its FV reply says so): link latency and late ticks "
                  "are recorded, not enforced" + (f"; the probe found: {refusal}" if refusal else ""),
                  file=b.progress, flush=True)
        elif refusal is not None and b.refuse_slow:
            raise Rest2restError(f"rig: link probe: {refusal}; the motor was not enabled")
        for current in todo:
            _one(link, counter, current, b, state, run, rt, lockstep)
    except KeyboardInterrupt as exc:
        what = exc.reason if isinstance(exc, watchdog.WatcherGone) else "interrupted"
        where = "during the link probe, the motor not enabled" if current is None else \
            f"at trial {current + 1} of {b.count}, which is not kept"
        raise Rest2restError(f"rig: {what} {where}; {_kept(b.journal, b.count)}") from None


def _one(link: Link, counter, i: int, b: _Batch, state, run: int, rt: dict, lockstep: bool) -> None:
    """Trial i: return the rig (between), run, journal; on a fault journal the failure and raise."""
    meta = {"key": b.key, "trial": i, "dt": b.dt, "counts_per_rev": b.s.counts_per_rev, "run": run,
            "sched_fifo": bool(rt["sched_fifo"]), "lockstep": lockstep}
    attempt = len(_failures(b.journal, i)) + 1
    if state is not None:
        state.begin(i, attempt)
    try:
        if i > 0 or attempt > 1:  # the rig stands where the last trial (or attempt) left it
            if b.s.between == "prompt":
                b.prompt(i, b.count)
            elif b.s.between == "home":
                home(link, b.s)
        rows = run_trial(link, b.plan, b.dt, b.s, counter=counter, state=state, lockstep=lockstep)
    except RigFault as fault:
        record = {"trial": i, "attempt": attempt, "tick": fault.tick, "reason": fault.reason}
        rows = fault.rows if fault.rows is not None else _rows_frame([])
        held = signal.pthread_sigmask(signal.SIG_BLOCK, INTERRUPTS)  # the record is written whole
        try:
            _journal(_failed_path(b.journal, i, attempt), rows, {**meta, "failure": record}, b.prov)
        finally:
            if state is not None:
                state.end()
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
        off = "motor disabled" if fault.disabled else "the disable command could not be sent (port gone): use the e-stop"
        raise Rest2restError(f"rig: trial {i + 1} of {b.count} failed: {fault.reason}; {off}; "
                             f"{_kept(b.journal, b.count)}") from None
    except BaseException:
        if state is not None:
            state.end()  # between trials (prompt, homing): the motor is off, nothing to journal
        raise
    late = int(rows["late"].sum())
    lateness = float(np.max(rows["t_send"].to_numpy() - rows["tick"].to_numpy() * b.dt))
    stem = f"trial_{i:03d}"
    write_encoder_log(b.journal / f"{stem}.csv", rows, b.dt, b.s,
                      f"rest2rest rig: trial {i} of {b.count}, journal {b.key}, {late} late tick(s)")
    _journal(_trial_path(b.journal, i), rows, {**meta, "late_ticks": late}, b.prov)
    if state is not None:
        state.end()
    print(f"rig: trial {i + 1} of {b.count} done: {late} late tick(s), worst lateness {lateness * 1e3:.2f} ms"
          + (" (lock-step clock: not enforced)" if lockstep else ""), file=b.progress, flush=True)


def _after_child(ending: watchdog.Ending, b: _Batch) -> None:
    """After the watched loop ended: its own error, or, if it died, the attempt journalled here."""
    message = ending.message or {}
    if "error" in message:
        raise Rest2restError(message["error"])
    if ending.clean and "ok" in message:
        return
    off = "motor disabled by the watchdog (ANO zero, DI)" if ending.off else \
        "the watchdog could not send DI (port gone): use the e-stop"
    reason = f"the trial loop died ({ending.how})"
    st = ending.state
    if not st["active"] or _trial_path(b.journal, st["trial"]).exists():  # between trials, or just after one
        raise Rest2restError(f"rig: {reason} between trials; {off}; {_kept(b.journal, b.count)}")
    i, attempt, tick = st["trial"], st["attempt"], st["tick"]
    reason += f" after tick {tick}" if tick is not None else " before its first tick"
    path = _failed_path(b.journal, i, attempt)
    if not path.exists():  # the loop may have journalled it just before it died
        record = {"trial": i, "attempt": attempt, "tick": tick, "reason": reason}
        meta = {"key": b.key, "trial": i, "dt": b.dt, "counts_per_rev": b.s.counts_per_rev, "failure": record}
        _journal(path, _rows_frame([]), meta, b.prov)
    raise Rest2restError(f"rig: trial {i + 1} of {b.count} failed: {reason}; {off}; {_kept(b.journal, b.count)}")


@contextmanager
def _signals_interrupt():
    """SIGTERM and SIGHUP (Snakemake stopping, the terminal closing) act as Ctrl-C while the rig runs,
    so the motor is disabled on the way out.  Only the main thread may set handlers."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    saved = {sig: signal.signal(sig, interrupt) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)


def batch_frame(trials: list[pd.DataFrame], dt: float, s: RigSettings) -> pd.DataFrame:
    """The trials artefact table (trials.TRIAL_COLUMNS plus TIMING_COLUMNS): encoder angles from the
    tick-0 counts, the states a rig cannot see as NaN (mode as a missing integer)."""
    step = rad_per_count(s.counts_per_rev)
    parts = []
    for i, rows in enumerate(trials):
        n = len(rows)
        part = pd.DataFrame({c: np.full(n, np.nan) for c in TRIAL_COLUMNS})
        part["trial"] = np.full(n, i, np.int32)
        part["t"] = rows["tick"].to_numpy() * dt
        part["t_true"] = rows["t_send"].to_numpy()  # the measured time the tick's torque went out
        part["u"] = units_torque(rows["units"].to_numpy(), s)
        for disk in (1, 2):
            counts = rows[f"counts{disk}"].to_numpy()
            part[f"th{disk}"] = (counts - counts[0]) * step
        part["mode"] = pd.array([pd.NA] * n, dtype="Int8")
        for c in TIMING_COLUMNS:
            part[c] = rows[c].to_numpy()
        parts.append(part)
    return pd.concat(parts, ignore_index=True)


def run_rig_trials(plant_path, profile_path, settle: float, count: int, s: RigSettings, out_path, journal_root,
                   progress=sys.stderr, opener=_port_opener, prompt=_prompt, isolate: bool = True,
                   refuse_slow: bool = True) -> pd.DataFrame:
    """`rest2rest trials --backend rig`: run or resume the batch; writes the 'trials' artefact once all
    are done, with the link probe and the scheduling of its last run (and of every run) in the metadata."""
    check_batch(count, 0)
    check_settle(settle)
    nominal = load_plant(plant_path)
    u, design_meta = read_profile(profile_path, nominal)
    trials, failures, journal = run_batch(profile_path, u, design_meta, settle, count, s, journal_root, progress,
                                          opener, prompt, isolate, refuse_slow)
    dt = design_meta["dt"]
    frame = batch_frame(trials, dt, s)
    settings = {"backend": "rig", "count": count, "settle": settle, "rig": asdict(s)}
    journalled = [artefacts.read(_trial_path(journal, i), "rig_trial").meta for i in range(count)]
    table = [{"trial": i, "late_ticks": int(rows["late"].sum()),
              "attempts": 1 + sum(f["trial"] == i for f in failures),
              "run": journalled[i].get("run"), "sched_fifo": journalled[i].get("sched_fifo"),
              "lockstep": journalled[i].get("lockstep")}
             for i, rows in enumerate(trials)]
    runs = _runs(journal)
    last = runs[-1] if runs else {}
    write_batch(out_path, frame, settings, design_meta, nominal, len(trials[0]), table,
                {"plant": plant_path, "profile": profile_path}, failures=failures, journal=journal.name,
                link_probe=last.get("probe"), realtime=last.get("realtime"), runs=runs)
    return frame
