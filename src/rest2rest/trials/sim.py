"""The simulated trial batch: each trial is the design's profile on a drawn true plant (spread.py),
simulated exactly, its positions reported as the encoders would."""

from __future__ import annotations

import math
from dataclasses import asdict, replace

import numpy as np
import pandas as pd

from .. import artefacts
from ..encoder import quantise
from ..errors import Rest2restError
from ..plant import PARAMETERS, Plant
from ..plant_io import load_plant
from ..simulation import simulate, simulate_batch
from .batch import check_batch, check_settle, read_profile, write_batch
from .correction import Correction
from .moves import (correction_move, correction_spec, correction_variant, estimate_fc, first_move, fit_ringing, k_told,
                    predicted_error, stick_sample, stop_reason, updated_k, updated_plant)
from .spread import Draw, Spread, draw

def simulate_trials(nominal: Plant, u, dt: float, settle: float, spread: Spread, count: int, seed: int):
    """Draw and simulate a batch: (simulate_batch output plus encoder th1, th2 as "th1_enc", "th2_enc"; Draw)."""
    u = np.asarray(u, dtype=float)
    n_steps = u.size + (math.ceil(settle / dt - 1e-9) if 0 < settle < math.inf else 0)  # bad settle: simulate_batch says so
    d = draw(nominal, spread, count, seed, dt, n_steps)
    out = simulate_batch(d.plants, u, dt, settle, ripples=d.ripples, intervals=d.intervals)
    out.setdefault("t_true", np.broadcast_to(out["t"], out["th1"].shape))
    out["th1_enc"] = quantise(out["th1"], spread.encoder_counts)
    out["th2_enc"] = quantise(out["th2"], spread.encoder_counts)
    return out, d


# --------------------------------------------------------------------------- artefacts


SIMULATION_COLUMNS = ("t", "u", "th1", "th2", "w1", "w2", "mode", "friction", "spring", "energy",
                      "W_in", "W_friction", "W_damping")
_RENAME = {"f": "friction", "E": "energy"}


def _profile_column(u: np.ndarray, n: int) -> np.ndarray:
    """u at every output sample: the profile, then 0 through the settle window."""
    return np.concatenate([u, np.zeros(n - u.size)])


def simulation_frame(df: pd.DataFrame, u: np.ndarray) -> pd.DataFrame:
    """The 'simulation' artefact table from a simulate() frame."""
    df = df.rename(columns=_RENAME)
    df.insert(1, "u", _profile_column(u, len(df)))
    return df[list(SIMULATION_COLUMNS)]


def trials_frame(out: dict, u: np.ndarray) -> pd.DataFrame:
    """Long format, one row per (trial, sample), trial-major; th1, th2 as the encoders report them.
    A corrected batch (out with "u" (T, n - 1) and "move" (T, n)) has each trial's own u and a move column."""
    n_trials, n = out["th1"].shape
    if "u" in out:
        u_column = np.concatenate([out["u"], np.zeros((n_trials, 1))], axis=1).ravel()
    else:
        u_column = np.tile(_profile_column(u, n), n_trials)
    frame = pd.DataFrame(
        {
            "trial": np.repeat(np.arange(n_trials, dtype=np.int32), n),
            "t": np.tile(out["t"], n_trials),
            "t_true": out["t_true"].ravel(),
            "u": u_column,
            "th1": out["th1_enc"].ravel(),
            "th2": out["th2_enc"].ravel(),
            "th1_true": out["th1"].ravel(),
            "th2_true": out["th2"].ravel(),
            "w1": out["w1"].ravel(),
            "w2": out["w2"].ravel(),
            "mode": out["mode"].ravel(),
            "friction": out["f"].ravel(),
            "spring": out["spring"].ravel(),
            "energy": out["E"].ravel(),
        }
    )
    if "move" in out:
        frame["move"] = out["move"].ravel()
    return frame


def trial_records(d: Draw) -> list[dict]:
    """The per-trial side table: the true plant and the draws that made it, one record per trial."""
    rows = []
    for i in range(d.friction_factor.size):
        row = {"trial": i, **{p: float(d.plants[p][i]) for p in PARAMETERS}}
        row.update(friction_factor=float(d.friction_factor[i]), ripple_phase=float(d.ripple_phase[i]),
                   clock_scale=float(d.clock_scale[i]))
        rows.append(row)
    return rows


def run_simulation(plant_path, profile_path, settle: float, out_path) -> pd.DataFrame:
    """`rest2rest simulate`: one noiseless simulation of a design profile; writes a 'simulation' artefact."""
    check_settle(settle)
    plant = load_plant(plant_path)
    u, design_meta = read_profile(profile_path)
    frame = simulation_frame(simulate(plant, u, design_meta["dt"], settle), u)
    meta = {"variant": design_meta.get("variant"), "N": design_meta["N"], "tf": design_meta["tf"],
            "dt": design_meta["dt"], "settle": settle, "plant": plant.as_dict()}
    prov = artefacts.provenance({"simulate": {"settle": settle}}, {"plant": plant_path, "profile": profile_path})
    artefacts.write(out_path, "simulation", frame, meta, prov)
    return frame


def run_trials(plant_path, profile_path, settle: float, spread: Spread, count: int, seed: int, out_path,
               correction: Correction | None = None) -> pd.DataFrame:
    """`rest2rest trials --backend sim`: the simulated batch of one design; writes a 'trials' artefact.
    With correction.moves > 0 each trial is a first move and its corrections (simulate_corrected_trials)."""
    check_batch(count, seed)
    check_settle(settle)
    nominal = load_plant(plant_path)
    u, design_meta = read_profile(profile_path, nominal)
    dt = design_meta["dt"]
    settings = {"backend": "sim", "count": count, "seed": seed, "settle": settle, "spread": asdict(spread)}
    if correction is None or correction.moves == 0:
        out, d = simulate_trials(nominal, u, dt, settle, spread, count, seed)
        table = trial_records(d)
    else:
        correction.check_window(nominal)
        u = first_move(u, design_meta, correction.aim)
        out, d, moves, stopped = simulate_corrected_trials(nominal, u, design_meta, settle, spread, count, seed,
                                                           correction)
        table = [{**row, "moves": m, "stopped": why} for row, m, why in zip(trial_records(d), moves, stopped)]
        settings["correction"] = asdict(correction)
    frame = trials_frame(out, u)
    write_batch(out_path, frame, settings, design_meta, nominal, out["t"].size, table,
                {"plant": plant_path, "profile": profile_path})
    return frame


# --------------------------------------------------------------------------- corrected trials

_RECORD = ("th1", "th2", "w1", "w2", "mode", "f", "spring", "E")


def _segment(d: Draw, trials: np.ndarray, starts: np.ndarray, x0: np.ndarray, u: np.ndarray, dt: float) -> dict:
    """Trials `trials` simulated from their own sample `starts` and states x0 (T, 4) under their own
    profiles u (T, n), on their own true plants, ripples and clocks; outputs (T, n + 1)."""
    n = u.shape[1]
    plants = {p: d.plants[p][trials] for p in PARAMETERS}
    ripples = None if d.ripples is None else d.ripples[trials]
    intervals = None if d.intervals is None else np.stack([d.intervals[i, s:s + n] for i, s in zip(trials, starts)])
    return simulate_batch(plants, u, dt, 0.0, ripples=ripples, x0=x0, intervals=intervals)


def corrected_samples(n0: int, corr: Correction, dt: float, settle: float) -> tuple[int, int, int]:
    """(S, total, wait) samples of a corrected trial of first move n0 samples: the record holds
    (moves + 1) segments of S = n0 (the longest a correction may be) + wait (settle: the most
    disk 1 may take to stick) + the window + the solve wait, then the settle window."""
    n_obs, n_budget = corr.samples(dt)
    n_wait = math.ceil(settle / dt - 1e-9)
    seg = n0 + n_wait + n_obs + n_budget
    return seg, (corr.moves + 1) * seg + n_wait, n_wait


def simulate_corrected_trials(nominal: Plant, u0, design_meta: dict, settle: float, spread: Spread, count: int,
                              seed: int, corr: Correction):
    """Draw and simulate a batch of trials with corrections (corrected_batch)."""
    seg, total, _ = corrected_samples(len(u0), corr, design_meta["dt"], settle)
    d = draw(nominal, spread, count, seed, design_meta["dt"], total + seg)
    return corrected_batch(d, nominal, u0, design_meta, settle, spread.encoder_counts, corr)


def corrected_batch(d: Draw, nominal: Plant, u0, design_meta: dict, settle: float, encoder_counts: int,
                    corr: Correction):
    """The trials of draw d with corrections (trials/correction.py): the first move u0 (N m),
    then up to corr.moves correction moves, each designed on the model `nominal` updated from
    the encoders only (encoder_counts per revolution); the true states are kept beside.

    Returns (the simulate_trials dict plus "u" and "move", (T, n); d; the per-trial move
    records; the per-trial stop reasons).
    """
    dt, xf = design_meta["dt"], design_meta["xf"]
    u0 = np.asarray(u0, dtype=float)
    n0 = u0.size
    n_obs, n_budget = corr.samples(dt)
    seg, total, n_wait = corrected_samples(n0, corr, dt, settle)
    count = d.friction_factor.size
    count_rad = 2 * math.pi / encoder_counts
    rec = {name: np.zeros((count, total + 1)) for name in (*_RECORD, "u", "move")}
    starts = np.zeros(count, int)
    x = np.zeros((count, 4))
    profiles = [u0] * count
    x0_est = np.zeros((count, 4))  # the start state each move was designed from (the first: rest)
    models = [nominal] * count
    moves = [[{"move": 0, "N": n0, "start": 0.0, "fc": nominal.fc, "k": nominal.k, "target": xf * corr.aim}]
             for _ in range(count)]
    stopped = [""] * count
    active = np.arange(count)
    for m in range(corr.moves + 1):
        if active.size == 0:
            break
        u = np.zeros((active.size, seg))
        for a, i in enumerate(active):
            u[a, :profiles[i].size] = profiles[i]
        out = _segment(d, active, starts[active], x[active], u, dt)
        enc1 = quantise(out["th1"], encoder_counts)
        enc2 = quantise(out["th2"], encoder_counts)
        sticks = {}
        for a, i in enumerate(active):
            s = starts[i]
            for name in _RECORD:
                rec[name][i, s:s + seg + 1] = out[name][a]
            rec["u"][i, s:s + seg] = u[a]
            rec["u"][i, s + seg:] = 0.0
            rec["move"][i, s:] = m
            j = stick_sample(enc1[a], profiles[i].size, n_obs, n_wait)
            if j is None:
                stopped[i] = f"disk 1 did not stick within {settle} s after move {m}"
                continue
            moves[i][-1].update(landing=float(enc1[a, j]), landing_true=float(out["th1"][a, j + n_obs]),
                                stuck=float((s + j) * dt))
            sticks[a] = j
        if m == corr.moves:
            for a, i in enumerate(active):
                stopped[i] = stopped[i] or f"all {corr.moves} correction move(s) made"
            break
        # The estimate: disk 2's ringing over the window, then fc from the landing, all trials at once.
        rows = [a for a in sticks]
        ringing, ks = {}, {}
        for a in rows:
            i, j = active[a], sticks[a]
            window = slice(j, j + n_obs + 1)
            t = (starts[i] + np.arange(j, j + n_obs + 1)) * dt
            ringing[a] = fit_ringing(t, enc1[a, window], enc2[a, window], models[active[a]], corr.estimator == "fc_k",
                                     encoder_counts)
            ks[a] = updated_k(models[i], ringing[a], corr.estimator)
        nxt = []
        if rows:
            trial_models = [replace(models[active[a]], k=ks[a]) for a in rows]
            longest = max(profiles[active[a]].size for a in rows)
            prof = np.stack([np.pad(profiles[active[a]], (0, longest - profiles[active[a]].size)) for a in rows])
            read = np.array([sticks[a] + n_obs for a in rows])
            landing = np.array([ringing[a].th1 for a in rows])
            fcs = estimate_fc(trial_models, prof, x0_est[active[rows]], read, landing, dt)
            for a, fc in zip(rows, fcs):
                i, j = active[a], sticks[a]
                plant = updated_plant(models[i], float(fc), ks[a])
                remaining = xf - ringing[a].th1
                why = stop_reason(remaining, count_rad, corr.stop_counts)
                if why is None:
                    begin = j + n_obs + n_budget
                    y, dy = ringing[a].at((starts[i] + begin) * dt)
                    th1 = ringing[a].th1
                    start = (th1, th1 + y, dy)
                    try:
                        variant = correction_variant(corr, k_told(ringing[a], corr.estimator, encoder_counts))
                        dsg = correction_move(plant, correction_spec(design_meta, corr, start, n0, variant),
                                              corr.tf_factor)
                    except Rest2restError as exc:
                        why = f"no correction move: {exc}"
                    else:
                        err = predicted_error(plant, dsg.tf, corr.fc_tolerance)
                        if err >= remaining:
                            why = f"predicted error {err:.4g} rad is not below the remaining {remaining:.4g} rad"
                if why is not None:
                    stopped[i] = why
                    continue
                moves[i].append({"move": m + 1, "N": dsg.N, "variant": dsg.spec.variant,
                                 "start": float((starts[i] + begin) * dt),
                                 "fc": plant.fc, "k": plant.k, "start_state": list(start),
                                 "ringing_amplitude": ringing[a].amplitude, "predicted_error": err})
                x[i] = [out[name][a, begin] for name in ("th1", "th2", "w1", "w2")]
                x0_est[i] = [start[0], start[1], 0.0, start[2]]
                starts[i] += begin
                profiles[i] = dsg.u
                models[i] = plant
                nxt.append(i)
        active = np.array(nxt, dtype=int)
    # The tail: every trial from the end of its last segment to the end of the record, motor off.
    ends = starts + seg
    tail_n = total - ends.min()
    if tail_n > 0:
        state = np.stack([rec[name][np.arange(count), ends] for name in ("th1", "th2", "w1", "w2")], axis=1)
        out = _segment(d, np.arange(count), ends, state, np.zeros((count, tail_n)), dt)
        for i in range(count):
            n = total - ends[i]
            for name in _RECORD:
                rec[name][i, ends[i]:] = out[name][i, :n + 1]
    out = {name: rec[name] for name in _RECORD}
    out["mode"] = out["mode"].astype(np.int8)
    out["u"], out["move"] = rec["u"][:, :-1], rec["move"].astype(np.int8)
    out["t"] = np.arange(total + 1) * dt
    out["t_true"] = (np.broadcast_to(out["t"], out["th1"].shape) if d.intervals is None else
                     np.concatenate([np.zeros((count, 1)), np.cumsum(d.intervals[:, :total], axis=1)], axis=1))
    out["th1_enc"] = quantise(out["th1"], encoder_counts)
    out["th2_enc"] = quantise(out["th2"], encoder_counts)
    return out, d, moves, stopped
