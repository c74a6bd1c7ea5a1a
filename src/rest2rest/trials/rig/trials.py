"""`rest2rest trials --backend rig`: the journalled batch (run.py) run or resumed, and written as
the 'trials' artefact both backends share (trials/batch.py)."""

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
from .journal import run_records, trial_path
from .run import _port_opener, _prompt, run_batch
from .settings import RigSettings, units_torque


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
