"""One trial's real-time loop: the safety checks, zeroing and enabling, one tick per dt against
absolute deadlines (read both encoders, command the next torque), then the motor off."""

from __future__ import annotations

import gc
import time
from contextlib import contextmanager

import numpy as np
import pandas as pd

from ...encoder import rad_per_count
from ..protocol import STATUS_DISABLED, STATUS_ESTOP, STATUS_LIMIT_HIGH, STATUS_LIMIT_LOW, command_bytes, status_faults
from .corrected import CorrectedTrial
from .link import CounterLink, Link, RigFault
from .settings import ENCODERS, RigSettings, tick_queries

STILL_COUNTS = 2  # counts an encoder may flicker by while the rig is at rest
AB_WAIT = 0.033  # s between AB and EN, as the EPICS driver waits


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


def drive_fault(status: int) -> str | None:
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


def run_trial(link: Link, plan: np.ndarray | CorrectedTrial, dt: float, s: RigSettings, clock=time.monotonic, sleep=time.sleep,
              counter: CounterLink | None = None, state=None, lockstep: bool = False) -> pd.DataFrame:
    """One trial: plan (n,) signed ANO codes per tick, or a trial with corrections (its moves
    designed between ticks, corrected.py); dt s.  Returns one row per tick: tick, counts1, counts2
    (raw), units, t_send, t_reply (s from tick 0's deadline), late (bool), and move if corrected.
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
            raise RigFault(f"the drive did not enable: {drive_fault(status)}")
        if status & STATUS_DISABLED:
            raise RigFault(f"the drive did not enable (status 0x{status:04X})")
        with _no_gc():
            ticks = Ticks(link, counter, dt, s, clock, sleep, zero, rows, state, lockstep)
            if isinstance(plan, CorrectedTrial):
                plan.run(ticks)
            else:
                for j, units in enumerate(plan):
                    ticks.tick(j, int(units))
        status, = link.query("status")  # before DI: DI resets a latched e-stop
        if why := drive_fault(status):
            raise RigFault(f"{why} during the trial", len(rows))
        link.command("current_limit", s.zero_code)
        link.command("disable")
    except (RigFault, KeyboardInterrupt) as exc:
        fault = motor_off(link, exc, len(rows) if rows else None)
        fault.rows = _frame(rows, plan)
        raise fault from None
    except BaseException:
        link.disable()  # whatever went wrong, the motor goes off first
        raise
    return _frame(rows, plan)


def _frame(rows: list, plan) -> pd.DataFrame:
    """The rows of a trial, with the move column of a corrected one."""
    frame = rows_frame(rows)
    if isinstance(plan, CorrectedTrial):
        frame["move"] = plan.move_column(frame["tick"].to_numpy())
    return frame


def motor_off(link: Link, exc: BaseException, tick: int | None) -> RigFault:
    """Disable the motor and return the fault to raise for exc (a RigFault, or an interrupt at `tick`:
    Ctrl-C, SIGTERM, or the watchdog's death)."""
    off = link.disable()
    fault = exc if isinstance(exc, RigFault) else RigFault(getattr(exc, "reason", "interrupted by the operator"), tick)
    fault.disabled = off
    return fault


@contextmanager
def _no_gc():
    """No collector pause in the middle of a tick."""
    collecting = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if collecting:
            gc.enable()


class Ticks:
    """The ticks of one trial: tick j goes out at the deadline start + j dt of the monotonic clock
    (start: when this is made), reads both encoders and commands its torque; its row is appended
    to `rows`.  Faults as RigFault at the tick."""

    def __init__(self, link: Link, counter: CounterLink | None, dt: float, s: RigSettings, clock, sleep, zero,
                 rows: list, state, lockstep: bool):
        self.link, self.counter, self.dt, self.s, self.clock, self.sleep = link, counter, dt, s, clock, sleep
        self.rows, self.state, self.lockstep = rows, state, lockstep
        self.jump = max(s.max_speed * dt / rad_per_count(s.counts_per_rev), 4 * STILL_COUNTS)
        self.previous, self.direction, self.last, self.late = 0, 1, list(zero), 0  # enabled at zero current, velocity +
        self.start = clock()

    def tick(self, j: int, units: int, late_ok: bool = False) -> None:
        """Tick j commanding units (signed ANO codes).  late_ok: a tick of zero torque that may go out
        late without counting towards max_late_ticks (it commands nothing new; it is still flagged)."""
        link, s, dt = self.link, self.s, self.dt
        deadline = self.start + j * dt
        wait = deadline - self.clock()
        if wait > 0:
            self.sleep(wait)
        queries = tick_queries(j, s)
        commands, self.direction = _tick_commands(units, self.previous, self.direction, link.node, s)
        payload = b"".join(command_bytes(q, None, link.node) for q in queries) + commands
        t_send = self.clock()
        try:
            if self.counter is not None:
                self.counter.send_query()
            if payload:
                link.send(payload)
            counts = self.counter.read_reply() if self.counter is not None else None
            values = link.replies(queries) if queries else []
        except RigFault as exc:
            raise RigFault(f"tick {j}: {exc.reason}", j) from None
        t_reply = self.clock()
        if counts is None:
            counts, values = values[:2], values[2:]
        is_late = t_send - deadline > s.late_tolerance * dt
        self.late += is_late and not late_ok
        self.rows.append((j, counts[0], counts[1], units, t_send - self.start, t_reply - self.start, is_late))
        if self.state is not None:
            self.state.tick(j)
        self.previous = units
        if values and (why := drive_fault(values[0])):
            raise RigFault(f"tick {j}: {why}", j)
        for disk in (0, 1):
            if abs(counts[disk] - self.last[disk]) > self.jump:
                raise RigFault(f"tick {j}: encoder {disk + 1} jumped {counts[disk] - self.last[disk]} counts in one "
                               f"tick (more than max_speed x dt = {self.jump:.0f} counts)", j)
        self.last = list(counts)
        if self.late > s.max_late_ticks and not self.lockstep:
            raise RigFault(f"tick {j}: {self.late} late ticks, more than max_late_ticks = {s.max_late_ticks}", j)


def rows_frame(rows: list) -> pd.DataFrame:
    return pd.DataFrame(rows, columns=["tick", "counts1", "counts2", "units", "t_send", "t_reply", "late"]).astype(
        {"tick": np.int32, "counts1": np.int64, "counts2": np.int64, "units": np.int64, "late": bool})


