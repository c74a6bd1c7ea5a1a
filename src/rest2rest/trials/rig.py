"""The rig backend: a trial batch on the test bed, over the motion controller's serial port.

Per trial (`run_trial`): safety checks (no e-stop, rig at rest), zero the encoders (HO for disk 1;
the external encoder of disk 2 has no zero command, so its start count is subtracted in software),
enable, then one tick per dt against absolute deadlines of the monotonic clock: read both encoders,
then command the profile's torque for the next hold interval; zero torque through the settle
window while logging; then disable.  Torque u (N m) becomes a saturating velocity command in the
direction of u and a current limit of |u| / Kt (protocol.py), so the logged u is the torque the
controller's integer current limit actually gives.

A tick is late when its burst goes out more than late_tolerance x dt after its deadline.  Faults
(no reply, garbled or short reply, e-stop, the port failing, too many late ticks, an encoder jump)
disable the motor at once and end the batch; finished trials are journalled one file each
(`results/trials/rig/raw/{variant}/{key}/`), so the next run resumes at the failed trial.  The
journal key hashes the profile and the settings that shape a trial, so a new design starts a new
journal and never mixes with an old one.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import pandas as pd

from .. import artefacts
from ..encoder import COUNTS_PER_REV, rad_per_count
from ..errors import Rest2restError
from ..plant_io import load_plant
from .batch import TIMING_COLUMNS, TRIAL_COLUMNS, check_batch, read_profile, write_batch
from .protocol import STATUS_DISABLED, STATUS_ESTOP, STATUS_MOVING, ProtocolError, command_bytes, parse_reply, \
    reply_size, tick_time

ENCODERS = ("position", "external_position")  # disk 1, disk 2
BUDGET = 0.9  # a tick's exchange may use this fraction of dt; the rest is the OS's scheduling slack
STANDARD_BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)
STILL_COUNTS = 2  # counts an encoder may flicker by while the rig is at rest
HOME_POLL, HOME_TIMEOUT = 0.05, 10.0  # s: status polls while homing, and the most a homing move may take
INTERRUPTS = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}
BETWEEN = ("prompt", "home", "none")


@dataclass(frozen=True)
class RigSettings:
    """The rig's serial link, torque calibration and fault limits (config trials.rig, config/README.md).

    port: pyserial URL (/dev/ttyUSB0, socket://host:port, the emulator's pty).  baud: bit/s.
    node: controller node number.  timeout: s, on every read and write.  reply_latency: s, the
    controller's turnaround per query (bandwidth budget).  status_every: read the status word every
    this many ticks (0: only before each trial and at its end).  late_tolerance: fraction of dt a burst
    may go out after its deadline.  max_late_ticks: late ticks a trial may have.  max_speed: rad/s;
    an encoder step above max_speed x dt in one tick is a jump.  between: prompt (the operator returns
    the rig, then presses Enter), home (a position move back to the previous trial's start) or none.
    kt: N m/A.  units_per_amp: current-limit units per A.  max_current: A, refused above.
    home_current: A, the current limit of the homing move.
    velocity: rpm of the saturating velocity command.  pwm_limit: SM value.  counts_per_rev: encoder counts/rev.
    """

    port: str
    baud: int = 115200
    node: int = 1
    timeout: float = 0.01
    reply_latency: float = 1e-4
    status_every: int = 0
    late_tolerance: float = 0.2
    max_late_ticks: int = 3
    max_speed: float = 100.0
    between: str = "prompt"
    kt: float = 0.0375
    units_per_amp: float = 1000.0
    max_current: float = 20.0
    home_current: float = 2.0
    velocity: int = 10000
    pwm_limit: int = 1000
    counts_per_rev: int = COUNTS_PER_REV

    def __post_init__(self) -> None:
        for name in ("timeout", "kt", "units_per_amp", "max_current", "home_current", "max_speed", "late_tolerance"):
            if not getattr(self, name) > 0:
                raise Rest2restError(f"trials.rig.{name}: must be > 0, got {getattr(self, name)!r}")
        if self.home_current > self.max_current:
            raise Rest2restError(f"trials.rig.torque.home_current: {self.home_current:g} A is above max_current = "
                                 f"{self.max_current:g} A")
        if self.between not in BETWEEN:
            raise Rest2restError(f"trials.rig.between: must be one of {', '.join(BETWEEN)}, got {self.between!r}")

    @classmethod
    def from_config(cls, rig: dict, counts_per_rev: int) -> "RigSettings":
        """From the config's trials.rig mapping (torque nested) and identification.counts_per_rev."""
        flat = {k: v for k, v in rig.items() if k != "torque"}
        return cls(**flat, **rig["torque"], counts_per_rev=counts_per_rev)

    @classmethod
    def from_pairs(cls, items: list[str]) -> "RigSettings":
        """From KEY=VALUE strings (the CLI's --rig), each value converted to its field's type."""
        types = {f.name: f.type for f in fields(cls)}
        values = {}
        for item in items:
            name, sep, text = item.partition("=")
            if not sep or name not in types:
                raise Rest2restError(f"--rig: expected KEY=VALUE with KEY one of {', '.join(types)}, got {item!r}")
            try:
                values[name] = {"int": int, "float": float}.get(types[name], str)(text)
            except ValueError:
                raise Rest2restError(f"--rig: {name}: expected {types[name]}, got {text!r}") from None
        if "port" not in values:
            raise Rest2restError("--rig: port=URL is required")
        return cls(**values)

    @property
    def journal_settings(self) -> dict:
        """What shapes a trial's data: a change starts a new journal instead of resuming an old one."""
        return {k: getattr(self, k) for k in ("kt", "units_per_amp", "velocity", "pwm_limit", "counts_per_rev")}


class RigFault(Rest2restError):
    """A fault during a trial: `reason`, at `tick` (None before the first tick)."""

    def __init__(self, reason: str, tick: int | None = None):
        super().__init__(reason)
        self.reason, self.tick = reason, tick
        self.rows: pd.DataFrame | None = None  # the ticks logged before the fault
        self.disabled = True  # False: the disable command could not be sent (the port is gone)


# --------------------------------------------------------------------------- torque and budget


def current_units(u, s: RigSettings) -> np.ndarray:
    """Signed current-limit units for torques u (N m): round(u / kt x units_per_amp)."""
    return np.rint(np.asarray(u, dtype=float) / s.kt * s.units_per_amp).astype(np.int64)


def units_torque(units, s: RigSettings) -> np.ndarray:
    """The torque (N m) signed current-limit units give: kt x units / units_per_amp."""
    return s.kt * np.asarray(units, dtype=float) / s.units_per_amp


def tick_queries(j: int, s: RigSettings) -> list[str]:
    """The queries of tick j: both encoders, and the status word every status_every ticks."""
    return list(ENCODERS) + (["status"] if s.status_every and j % s.status_every == 0 else [])


def check_budget(s: RigSettings, dt: float) -> None:
    """Refuse a link that cannot exchange one tick within BUDGET x dt, and say what would."""
    def worst(baud: int, status_every: int) -> float:
        queries = list(ENCODERS) + (["status"] if status_every else [])
        most = int(s.max_current * s.units_per_amp)  # the longest current limit a profile may send
        torque = len(command_bytes("velocity", -abs(s.velocity), s.node)) + len(command_bytes("current_limit", most, s.node))
        return tick_time(baud, queries, torque, s.reply_latency, s.node)

    def fits(t: float) -> bool:  # in the budget, and the replies come within the timeout
        return t <= min(BUDGET * dt, s.timeout)

    need = worst(s.baud, s.status_every)
    if need <= BUDGET * dt:
        if s.timeout < need:
            raise Rest2restError(f"trials.rig.timeout: {s.timeout * 1e3:g} ms is shorter than a tick's exchange, "
                                 f"{need * 1e3:.2f} ms at {s.baud} baud")
        return
    fixes = [f"{b} baud" for b in STANDARD_BAUDS if b > s.baud and fits(worst(b, s.status_every))][:1]
    if s.status_every and fits(worst(s.baud, 0)):
        fixes.append("status_every: 0 (status only before each trial and at its end)")
    fixes.append(f"dt >= {need / BUDGET * 1e3:.2f} ms" + (f" with timeout >= {need * 1e3:.2f} ms" if s.timeout < need else ""))
    raise Rest2restError(
        f"trials.rig.baud: a tick needs {need * 1e3:.2f} ms at {s.baud} baud, more than "
        f"{BUDGET:.0%} of dt = {dt * 1e3:g} ms; would work: {' or '.join(fixes)}"
    )


# --------------------------------------------------------------------------- the link


class Link:
    """Commands and queries over an open serial port (a pyserial Serial or anything with its
    write/read/reset_input_buffer).  Port errors become RigFault('port failed: ...')."""

    def __init__(self, port, node: int = 1):
        self.port, self.node = port, node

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

    def disable(self) -> bool:
        """Motor off: zero current limit and disable; False if the port no longer takes it.

        Ctrl-C, SIGTERM and SIGHUP are held off meanwhile (a second Ctrl-C, or Snakemake's SIGTERM
        after it, must not cut this short; they arrive once it is sent).  The leading CR ends any
        command line an interrupted write left half sent."""
        held = signal.pthread_sigmask(signal.SIG_BLOCK, INTERRUPTS)
        try:
            self.send(b"\r" + command_bytes("current_limit", 0, self.node) + command_bytes("disable", None, self.node))
            return True
        except RigFault:
            return False
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)


def open_port(url: str, s: RigSettings):
    """The serial port at url (serial_for_url: device, socket://, loop://), timeouts on read and write."""
    import serial

    try:
        return serial.serial_for_url(url, baudrate=s.baud, timeout=s.timeout, write_timeout=s.timeout)
    except (OSError, ValueError) as exc:
        raise Rest2restError(f"trials.rig.port: cannot open {url!r}: {exc}") from None


# --------------------------------------------------------------------------- one trial


def torque_plan(u, n_ticks: int, s: RigSettings) -> np.ndarray:
    """Signed current-limit units of every tick: the profile u (N m), then 0 through the settle window."""
    units = current_units(u, s)
    if np.abs(units).max(initial=0) > s.max_current * s.units_per_amp:
        raise Rest2restError(f"profile: |u| up to {np.abs(u).max():.4g} N m needs more than "
                             f"trials.rig.max_current = {s.max_current:g} A at kt = {s.kt:g} N m/A")
    return np.concatenate([units, np.zeros(n_ticks - units.size, np.int64)])


def _still(link: Link, dt: float, sleep) -> None:
    """Refuse a rig whose encoders move by more than STILL_COUNTS over one dt."""
    first = link.query(*ENCODERS)
    sleep(dt)
    second = link.query(*ENCODERS)
    for disk, (a, b) in enumerate(zip(first, second), start=1):
        if abs(b - a) > STILL_COUNTS:
            raise RigFault(f"the rig is not at rest: disk {disk} moved {b - a} counts in {dt * 1e3:g} ms")


def _tick_commands(units: int, previous: int, direction: int, node: int, s: RigSettings) -> tuple[bytes, int]:
    """The set commands for tick units (signed current-limit units) after `previous`, and the new
    direction of the velocity command (+-1): V only when the torque reverses, ANO only on a change."""
    out = b""
    if units and np.sign(units) != direction:
        direction = int(np.sign(units))
        out += command_bytes("velocity", direction * abs(s.velocity), node)
    if units != previous:
        out += command_bytes("current_limit", abs(units), node)
    return out, direction


def run_trial(link: Link, plan: np.ndarray, dt: float, s: RigSettings, clock=time.monotonic, sleep=time.sleep) -> pd.DataFrame:
    """One trial: plan (n,) signed current-limit units per tick; dt s.  Returns one row per tick:
    tick, counts1, counts2 (raw), units, t_send, t_reply (s from tick 0's deadline), late (bool).

    RigFault on any fault, with the motor disabled and the rows so far as `.rows`.
    """
    rows: list[tuple] = []
    try:
        link.flush()  # a reply that came after an earlier timeout must not be read as this trial's
        status, = link.query("status")
        if status & STATUS_ESTOP:
            raise RigFault("e-stop is active")
        _still(link, dt, sleep)
        link.command("home", 0)
        zero = link.query(*ENCODERS)
        if abs(zero[0]) > STILL_COUNTS:
            raise RigFault(f"HO did not zero disk 1: position reads {zero[0]} counts")
        link.send(command_bytes("pwm_limit", s.pwm_limit, link.node) + command_bytes("current_limit", 0, link.node)
                  + command_bytes("velocity", abs(s.velocity), link.node) + command_bytes("enable", None, link.node))
        status, = link.query("status")
        if status & (STATUS_DISABLED | STATUS_ESTOP):
            raise RigFault(f"the drive did not enable (status 0x{status:04X})")
        _stream(link, plan, dt, s, clock, sleep, zero, rows)
        status, = link.query("status")  # before DI: DI resets a latched e-stop
        if why := _drive_fault(status):
            raise RigFault(f"{why} during the trial", len(rows))
        link.command("current_limit", 0)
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
    """Disable the motor and return the fault to raise for exc (a RigFault, or Ctrl-C at `tick`)."""
    off = link.disable()
    fault = exc if isinstance(exc, RigFault) else RigFault("interrupted by the operator", tick)
    fault.disabled = off
    return fault


def _drive_fault(status: int) -> str | None:
    """What is wrong with an enabled drive's status word: the e-stop, or the drive off by itself."""
    if status & STATUS_ESTOP:
        return "e-stop"
    if status & STATUS_DISABLED:
        return f"the drive turned off (status 0x{status:04X})"
    return None


def _stream(link: Link, plan, dt, s: RigSettings, clock, sleep, zero, rows: list) -> None:
    jump = max(s.max_speed * dt / rad_per_count(s.counts_per_rev), 4 * STILL_COUNTS)
    previous, direction, last, late = 0, 1, list(zero), 0  # enabled at zero current, velocity +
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
            link.send(payload)
            values = link.replies(queries)
        except RigFault as exc:
            raise RigFault(f"tick {j}: {exc.reason}", j) from None
        t_reply = clock()
        is_late = t_send - deadline > s.late_tolerance * dt
        late += is_late
        rows.append((j, values[0], values[1], int(units), t_send - start, t_reply - start, is_late))
        previous = int(units)
        if len(values) > 2 and (why := _drive_fault(values[2])):
            raise RigFault(f"tick {j}: {why}", j)
        for disk in (0, 1):
            if abs(values[disk] - last[disk]) > jump:
                raise RigFault(f"tick {j}: encoder {disk + 1} jumped {values[disk] - last[disk]} counts in one tick "
                               f"(more than max_speed x dt = {jump:.0f} counts)", j)
        last = values[:2]
        if late > s.max_late_ticks:
            raise RigFault(f"tick {j}: {late} late ticks, more than max_late_ticks = {s.max_late_ticks}", j)


def _rows_frame(rows: list) -> pd.DataFrame:
    return pd.DataFrame(rows, columns=["tick", "counts1", "counts2", "units", "t_send", "t_reply", "late"]).astype(
        {"tick": np.int32, "counts1": np.int64, "counts2": np.int64, "units": np.int64, "late": bool})


def home(link: Link, s: RigSettings, sleep=time.sleep, clock=time.monotonic) -> None:
    """A position move of disk 1 back to count 0 (the previous trial's start) at the homing current
    limit, waited for up to HOME_TIMEOUT s; the motor is off afterwards whatever happens."""
    units = int(round(s.home_current * s.units_per_amp))
    try:
        link.flush()
        link.send(command_bytes("pwm_limit", s.pwm_limit, link.node) + command_bytes("current_limit", units, link.node)
                  + command_bytes("load_absolute", 0, link.node) + command_bytes("enable", None, link.node)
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
    except BaseException:
        link.disable()
        raise
    link.disable()


# --------------------------------------------------------------------------- the batch and its journal


def journal_key(profile_path, settle: float, dt: float, s: RigSettings) -> str:
    """12 hex digits naming the journal of one profile and the settings that shape its trials."""
    import hashlib
    import json

    ident = {"profile": artefacts.file_hash(profile_path), "settle": settle, "dt": dt, **s.journal_settings}
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:12]


def _trial_path(journal: Path, i: int) -> Path:
    return journal / f"trial_{i:03d}.parquet"


def _failures(journal: Path, i: int) -> list[Path]:
    """The failed attempts of trial i, in order (trial_NNN.failed-K.parquet)."""
    attempts = {}
    for path in journal.glob(f"trial_{i:03d}.failed-*.parquet"):
        if path.stem.rsplit("-", 1)[1].isdigit():
            attempts[int(path.stem.rsplit("-", 1)[1])] = path
    return [attempts[k] for k in sorted(attempts)]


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


def run_batch(profile_path, u: np.ndarray, meta: dict, settle: float, count: int, s: RigSettings, journal_root,
              progress=sys.stderr, opener=open_port, prompt=_prompt) -> tuple[list[pd.DataFrame], list[dict], Path]:
    """Run (or resume) the batch of the design at profile_path (profile u N m, design metadata meta)
    on the rig; returns every trial's rows, the failure records and the journal directory.  Raises
    Rest2restError naming the failed trial."""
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
    if todo:
        with _signals_interrupt():
            try:
                port = opener(s.port, s)
            except KeyboardInterrupt:
                raise Rest2restError("rig: interrupted while opening the port") from None
            link, current = Link(port, s.node), todo[0]
            try:
                for current in todo:
                    _one(link, current, count, plan, dt, s, journal, key, prov, progress, prompt)
            except KeyboardInterrupt:
                raise Rest2restError(f"rig: interrupted at trial {current + 1} of {count}, which is not kept; "
                                     f"{_kept(journal, count)}") from None
            finally:
                link.disable()  # on every way out; a second DI does no harm
                port.close()
    trials = [artefacts.read(_trial_path(journal, i), "rig_trial").frame for i in range(count)]
    failures = [artefacts.read(p, "rig_trial").meta["failure"] for i in range(count) for p in _failures(journal, i)]
    return trials, failures, journal


def _one(link: Link, i: int, count: int, plan, dt: float, s: RigSettings, journal: Path, key: str, prov: dict,
         progress, prompt) -> None:
    """Trial i: return the rig (between), run, journal; on a fault journal the failure and raise."""
    meta = {"key": key, "trial": i, "dt": dt, "counts_per_rev": s.counts_per_rev}
    try:
        if i > 0 or _failures(journal, i):  # the rig stands where the last trial (or attempt) left it
            if s.between == "prompt":
                prompt(i, count)
            elif s.between == "home":
                home(link, s)
        rows = run_trial(link, plan, dt, s)
    except RigFault as fault:
        attempt = len(_failures(journal, i)) + 1
        record = {"trial": i, "attempt": attempt, "tick": fault.tick, "reason": fault.reason}
        rows = fault.rows if fault.rows is not None else _rows_frame([])
        _journal(journal / f"trial_{i:03d}.failed-{attempt}.parquet", rows, {**meta, "failure": record}, prov)
        off = "motor disabled" if fault.disabled else "the disable command could not be sent (port gone): use the e-stop"
        raise Rest2restError(f"rig: trial {i + 1} of {count} failed: {fault.reason}; {off}; "
                             f"{_kept(journal, count)}") from None
    late = int(rows["late"].sum())
    lateness = float(np.max(rows["t_send"].to_numpy() - rows["tick"].to_numpy() * dt))
    stem = f"trial_{i:03d}"
    write_encoder_log(journal / f"{stem}.csv", rows, dt, s,
                      f"rest2rest rig: trial {i} of {count}, journal {key}, {late} late tick(s)")
    _journal(_trial_path(journal, i), rows, {**meta, "late_ticks": late}, prov)
    print(f"rig: trial {i + 1} of {count} done: {late} late tick(s), worst lateness {lateness * 1e3:.2f} ms",
          file=progress, flush=True)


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
                   progress=sys.stderr, opener=open_port, prompt=_prompt) -> pd.DataFrame:
    """`rest2rest trials --backend rig`: run or resume the batch; writes the 'trials' artefact once all are done."""
    check_batch(count, 0)
    if isinstance(settle, bool) or not isinstance(settle, (int, float)) or not 0 <= settle <= 60:
        raise Rest2restError(f"settle: must be a number of seconds in [0, 60], got {settle!r}")
    nominal = load_plant(plant_path)
    u, design_meta = read_profile(profile_path)
    trials, failures, journal = run_batch(profile_path, u, design_meta, settle, count, s, journal_root, progress,
                                          opener, prompt)
    dt = design_meta["dt"]
    frame = batch_frame(trials, dt, s)
    settings = {"backend": "rig", "count": count, "settle": settle, "rig": asdict(s)}
    table = [{"trial": i, "late_ticks": int(rows["late"].sum()),
              "attempts": 1 + sum(f["trial"] == i for f in failures)} for i, rows in enumerate(trials)]
    write_batch(out_path, frame, settings, design_meta, nominal, len(trials[0]), table,
                {"plant": plant_path, "profile": profile_path}, failures=failures, journal=journal.name)
    return frame
