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
|u| / Kt, so the logged u is the torque the integer code actually gives.  With trials.correction
(corrected.py) the trial is a first move and up to `moves` corrections, each designed between
ticks from POS and EP once disk 1 stuck, on the sim backend's sample clock.

A tick is late when its burst goes out more than late_tolerance x dt after its deadline.  Faults
(no reply, garbled or short reply, e-stop, the error bit, a limit switch, the port failing, too many
late ticks, an encoder jump; a correction's solve failing or late, disk 1 not sticking before a
correction) disable the motor at once and end the batch; finished trials are journalled one file
each (`results/trials/rig/raw/{variant}/{key}/`), so the next run resumes at the failed trial,
from its first move.  The journal key hashes the profile and the settings that shape a trial
(trials.correction too), so a new design starts a new journal and never mixes with an old one.
"""

from __future__ import annotations

import sys
from dataclasses import asdict

import numpy as np
import pandas as pd

from ... import artefacts
from ...encoder import rad_per_count
from ...plant_io import load_plant
from ..batch import TIMING_COLUMNS, TRIAL_COLUMNS, check_batch, check_settle, read_profile, write_batch
from ..correction import Correction
from ..moves import first_move
from .corrected import CorrectedPlan
from .homing import home
from .journal import run_records, trial_path, write_encoder_log
from .link import CounterLink, Link, RigFault, link_summary, measured_settings, open_port, probe_link
from .loop import run_trial
from .run import _port_opener, _prompt, run_batch
from .settings import ENCODERS, RigSettings, check_budget, check_config, check_current, current_units, tick_needs, \
    tick_queries, torque_plan, units_torque

__all__ = ["CounterLink", "ENCODERS", "Link", "RigFault", "RigSettings", "batch_frame", "check_budget", "check_config",
           "check_current", "current_units", "home", "link_summary", "measured_settings", "open_port", "probe_link",
           "run_batch", "run_rig_trials", "run_trial", "tick_needs", "tick_queries", "torque_plan", "units_torque",
           "write_encoder_log"]

def batch_frame(trials: list[pd.DataFrame], dt: float, s: RigSettings) -> pd.DataFrame:
    """The trials artefact table (trials.TRIAL_COLUMNS plus TIMING_COLUMNS, and move for a corrected
    batch): encoder angles from the tick-0 counts, the states a rig cannot see as NaN (mode as a
    missing integer)."""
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
        if "move" in rows:
            part["move"] = rows["move"].to_numpy()
        parts.append(part)
    return pd.concat(parts, ignore_index=True)


def run_rig_trials(plant_path, profile_path, settle: float, count: int, s: RigSettings, out_path, journal_root,
                   progress=sys.stderr, opener=_port_opener, prompt=_prompt, isolate: bool = True,
                   refuse_slow: bool = True, correction: Correction | None = None) -> pd.DataFrame:
    """`rest2rest trials --backend rig`: run or resume the batch; writes the 'trials' artefact once all
    are done, with the link probe and the scheduling of its last run (and of every run) in the metadata.
    With correction.moves > 0 each trial is a first move and its corrections (corrected.py)."""
    check_batch(count, 0)
    check_settle(settle)
    nominal = load_plant(plant_path)
    u, design_meta = read_profile(profile_path, nominal)
    settings = {"backend": "rig", "count": count, "settle": settle, "rig": asdict(s)}
    corrected = None
    if correction is not None and correction.moves > 0:
        correction.check_window(nominal)
        u = first_move(u, design_meta, correction.aim)
        corrected = CorrectedPlan(u, design_meta, nominal, correction, settle, s)
        settings["correction"] = asdict(correction)
    trials, failures, journal = run_batch(profile_path, u, design_meta, settle, count, s, journal_root, progress,
                                          opener, prompt, isolate, refuse_slow, corrected)
    dt = design_meta["dt"]
    frame = batch_frame(trials, dt, s)
    journalled = [artefacts.read(trial_path(journal, i), "rig_trial").meta for i in range(count)]
    table = [{"trial": i, "late_ticks": int(rows["late"].sum()),
              "attempts": 1 + sum(f["trial"] == i for f in failures),
              "run": journalled[i].get("run"), "sched_fifo": journalled[i].get("sched_fifo"),
              "lockstep": journalled[i].get("lockstep"),
              **({"moves": journalled[i]["moves"], "stopped": journalled[i]["stopped"]} if corrected else {})}
             for i, rows in enumerate(trials)]
    runs = run_records(journal)
    last = runs[-1] if runs else {}
    write_batch(out_path, frame, settings, design_meta, nominal, len(trials[0]), table,
                {"plant": plant_path, "profile": profile_path}, failures=failures, journal=journal.name,
                link_probe=last.get("probe"), realtime=last.get("realtime"), runs=runs)
    return frame
