"""The batch run: the ports, the watched child process, the link probe and its budget, and the
trials still to run, each returned (between), run and journalled."""

from __future__ import annotations

import math
import signal
import sys
import threading
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ... import artefacts
from ...errors import Rest2restError
from .. import realtime, watchdog
from ..protocol import says_lockstep
from .corrected import CorrectedPlan, CorrectedTrial
from .homing import home
from .journal import failed_attempts, failed_path, finished, journal_key, kept, run_records, trial_path, write_encoder_log, \
    write_run, write_trial
from .link import INTERRUPTS, CounterLink, Link, RigFault, measured_settings, open_port, probe_link
from .loop import rows_frame, run_trial
from .settings import RigSettings, check_budget, torque_plan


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
    plan: np.ndarray | CorrectedPlan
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
              refuse_slow: bool = True, corrected: CorrectedPlan | None = None
              ) -> tuple[list[pd.DataFrame], list[dict], Path]:
    """Run (or resume) the batch of the design at profile_path (profile u N m, design metadata meta)
    on the rig; returns every trial's rows, the failure records and the journal directory.  Raises
    Rest2restError naming the failed trial.  corrected: each trial is the first move u and its
    corrections (corrected.py), journalled with its moves and why it stopped correcting.

    opener(url, baud, timeout) opens a port.  isolate: run the loop in a watched child process
    (watchdog.py) under real-time scheduling where permitted; False runs it in this process (the
    in-memory ports of the unit tests, which a child's writes would not reach).  refuse_slow: refuse
    a link the probe finds too slow for dt (False only for the timing benchmark, which measures a
    loaded machine's stalls rather than fail on them; the refusal is still recorded)."""
    dt = meta["dt"]
    check_budget(s, dt)
    n_ticks = u.size + (math.ceil(settle / dt - 1e-9) if settle > 0 else 0) + 1
    plan = torque_plan(u, n_ticks, s)
    correction = None
    if corrected is not None:
        corrected.check()
        plan, correction = corrected, asdict(corrected.corr)
    key = journal_key(profile_path, settle, dt, s, correction)
    journal = Path(journal_root) / str(meta.get("variant")) / key
    done = finished(journal, count, key)
    todo = [i for i in range(count) if not done[i]]
    print(f"rig: {meta.get('variant')}: {count - len(todo)} of {count} trials already in {journal}", file=progress)
    prov = artefacts.provenance({"key": key, "settle": settle, **s.journal_settings,
                                 **({"correction": correction} if correction else {})}, {"profile": profile_path})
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
    trials = [artefacts.read(trial_path(journal, i), "rig_trial").frame for i in range(count)]
    failures = [artefacts.read(p, "rig_trial").meta["failure"] for i in range(count) for p in failed_attempts(journal, i)]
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
        run = 1 + max((r.get("run", 0) for r in run_records(b.journal)), default=0)
        try:
            probe["budget"] = check_budget(measured_settings(b.s, probe), b.dt, measured=True)
            refusal = None
        except Rest2restError as exc:
            probe["budget"], refusal = {"refused": str(exc)}, exc
        probe["lockstep"] = lockstep = says_lockstep(probe["firmware"])
        write_run(b.journal, {"run": run, "probe": probe, "realtime": rt})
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
        raise Rest2restError(f"rig: {what} {where}; {kept(b.journal, b.count)}") from None


def _one(link: Link, counter, i: int, b: _Batch, state, run: int, rt: dict, lockstep: bool) -> None:
    """Trial i: return the rig (between), run, journal; on a fault journal the failure and raise."""
    meta = {"key": b.key, "trial": i, "dt": b.dt, "counts_per_rev": b.s.counts_per_rev, "run": run,
            "sched_fifo": bool(rt["sched_fifo"]), "lockstep": lockstep}
    attempt = len(failed_attempts(b.journal, i)) + 1
    plan = b.plan.trial() if isinstance(b.plan, CorrectedPlan) else b.plan
    if state is not None:
        state.begin(i, attempt)
    try:
        if i > 0 or attempt > 1:  # the rig stands where the last trial (or attempt) left it
            if b.s.between == "prompt":
                b.prompt(i, b.count)
            elif b.s.between == "home":
                home(link, b.s)
        rows = run_trial(link, plan, b.dt, b.s, counter=counter, state=state, lockstep=lockstep)
    except RigFault as fault:
        record = {"trial": i, "attempt": attempt, "tick": fault.tick, "reason": fault.reason}
        if isinstance(plan, CorrectedTrial):
            meta["moves"] = plan.moves  # those designed before the fault
        rows = fault.rows if fault.rows is not None else rows_frame([])
        held = signal.pthread_sigmask(signal.SIG_BLOCK, INTERRUPTS)  # the record is written whole
        try:
            write_trial(failed_path(b.journal, i, attempt), rows, {**meta, "failure": record}, b.prov)
        finally:
            if state is not None:
                state.end()
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
        off = "motor disabled" if fault.disabled else "the disable command could not be sent (port gone): use the e-stop"
        raise Rest2restError(f"rig: trial {i + 1} of {b.count} failed: {fault.reason}; {off}; "
                             f"{kept(b.journal, b.count)}") from None
    except BaseException:
        if state is not None:
            state.end()  # between trials (prompt, homing): the motor is off, nothing to journal
        raise
    late = int(rows["late"].sum())
    lateness = float(np.max(rows["t_send"].to_numpy() - rows["tick"].to_numpy() * b.dt))
    stem = f"trial_{i:03d}"
    write_encoder_log(b.journal / f"{stem}.csv", rows, b.dt, b.s,
                      f"rest2rest rig: trial {i} of {b.count}, journal {b.key}, {late} late tick(s)")
    if isinstance(plan, CorrectedTrial):
        meta.update(moves=plan.moves, stopped=plan.stopped)
    write_trial(trial_path(b.journal, i), rows, {**meta, "late_ticks": late}, b.prov)
    if state is not None:
        state.end()
    print(f"rig: trial {i + 1} of {b.count} done: {late} late tick(s), worst lateness {lateness * 1e3:.2f} ms"
          + (" (lock-step clock: not enforced)" if lockstep else "")
          + (f"; {len(plan.moves) - 1} correction(s), {plan.stopped}" if isinstance(plan, CorrectedTrial) else ""),
          file=b.progress, flush=True)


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
    if not st["active"] or trial_path(b.journal, st["trial"]).exists():  # between trials, or just after one
        raise Rest2restError(f"rig: {reason} between trials; {off}; {kept(b.journal, b.count)}")
    i, attempt, tick = st["trial"], st["attempt"], st["tick"]
    reason += f" after tick {tick}" if tick is not None else " before its first tick"
    path = failed_path(b.journal, i, attempt)
    if not path.exists():  # the loop may have journalled it just before it died
        record = {"trial": i, "attempt": attempt, "tick": tick, "reason": reason}
        meta = {"key": b.key, "trial": i, "dt": b.dt, "counts_per_rev": b.s.counts_per_rev, "failure": record}
        write_trial(path, rows_frame([]), meta, b.prov)
    raise Rest2restError(f"rig: trial {i + 1} of {b.count} failed: {reason}; {off}; {kept(b.journal, b.count)}")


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


