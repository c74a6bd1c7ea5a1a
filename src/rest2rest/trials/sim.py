"""The simulated trial batch: each trial is the design's profile on a drawn true plant (spread.py),
simulated exactly, its positions reported as the encoders would."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np
import pandas as pd

from .. import artefacts
from ..encoder import quantise
from ..plant import PARAMETERS, Plant
from ..plant_io import load_plant
from ..simulation import simulate, simulate_batch
from .batch import check_batch, check_settle, read_profile, write_batch
from .correction import Correction
from .moves import estimate_fc, first_move, landing_stop, next_move, stick_sample, window_estimate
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
    profiles u (T, n), on their own true plants, ripples and clocks; outputs (T, n + 1).  Samples
    past the drawn clock run at the nominal dt: only the tail of a trial that stopped early reaches
    them, past the end of its record, where they are discarded."""
    n = u.shape[1]
    plants = {p: d.plants[p][trials] for p in PARAMETERS}
    ripples = None if d.ripples is None else d.ripples[trials]
    intervals = None
    if d.intervals is not None:
        intervals = np.full((len(trials), n), dt)
        for row, (i, s) in enumerate(zip(trials, starts)):
            drawn = d.intervals[i, s:s + n]
            intervals[row, :drawn.size] = drawn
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


@dataclass
class _Batch:
    """A corrected batch while it is simulated: each trial's record (rows (T, total + 1)), the
    sample its current move starts at, its true state x there (T, 4) and the state its move was
    designed from (the first: rest), its move's profile and model plant, its move records and
    why it stopped correcting."""

    rec: dict
    starts: np.ndarray
    x: np.ndarray
    x0_est: np.ndarray
    profiles: list
    models: list
    moves: list
    stopped: list


def _start(count: int, total: int, nominal: Plant, u0: np.ndarray, target: float) -> _Batch:
    first = {"move": 0, "N": u0.size, "start": 0.0, "fc": nominal.fc, "k": nominal.k, "target": target}
    return _Batch({name: np.zeros((count, total + 1)) for name in (*_RECORD, "u", "move")}, np.zeros(count, int),
                  np.zeros((count, 4)), np.zeros((count, 4)), [u0] * count, [nominal] * count,
                  [[dict(first)] for _ in range(count)], [""] * count)


def _simulate_move(d: Draw, b: _Batch, active: np.ndarray, m: int, seg: int, dt: float) -> tuple[dict, np.ndarray]:
    """Move m of the active trials (seg samples from their starts, the profile then 0), recorded
    in b; returns the simulation and the profiles (A, seg)."""
    u = np.zeros((active.size, seg))
    for a, i in enumerate(active):
        u[a, :b.profiles[i].size] = b.profiles[i]
    out = _segment(d, active, b.starts[active], b.x[active], u, dt)
    for a, i in enumerate(active):
        s = b.starts[i]
        for name in _RECORD:
            b.rec[name][i, s:s + seg + 1] = out[name][a]
        b.rec["u"][i, s:s + seg] = u[a]
        b.rec["u"][i, s + seg:] = 0.0
        b.rec["move"][i, s:] = m
    return out, u


def _landings(b: _Batch, active: np.ndarray, m: int, out: dict, enc1: np.ndarray, n_obs: int, n_wait: int,
              settle: float, dt: float) -> dict:
    """{row a: the sample disk 1 stuck at} of the active trials whose disk 1 stuck within the
    wait (their landing recorded), the others stopped."""
    sticks = {}
    for a, i in enumerate(active):
        j = stick_sample(enc1[a], b.profiles[i].size, n_obs, n_wait)
        if j is None:
            b.stopped[i] = f"disk 1 did not stick within {settle} s after move {m}"
            continue
        b.moves[i][-1].update(landing=float(enc1[a, j]), landing_true=float(out["th1"][a, j + n_obs]),
                              stuck=float((b.starts[i] + j) * dt))
        sticks[a] = j
    return sticks


def _estimates(b: _Batch, active: np.ndarray, sticks: dict, enc1: np.ndarray, enc2: np.ndarray, n_obs: int,
               design_meta: dict, corr: Correction, encoder_counts: int, dt: float) -> dict:
    """{row a: (ringing, k, fc)} of the stuck trials the stop rule lets through (landing_stop; the
    others stopped, no fc estimated): the window's ringing and k, then fc from the landing, all
    trials at once (estimate_fc)."""
    fits = {}
    for a, j in sticks.items():
        i = active[a]
        t = (b.starts[i] + np.arange(j + n_obs + 1)) * dt
        fits[a] = window_estimate(t, enc1[a], enc2[a], j, n_obs, b.models[i], corr, encoder_counts)
        why = landing_stop(fits[a][0], design_meta, corr, encoder_counts)
        if why is not None:
            b.stopped[i] = why
            del fits[a]
    rows = list(fits)
    if not rows:
        return {}
    trial_models = [replace(b.models[active[a]], k=fits[a][1]) for a in rows]
    longest = max(b.profiles[active[a]].size for a in rows)
    prof = np.stack([np.pad(b.profiles[active[a]], (0, longest - b.profiles[active[a]].size)) for a in rows])
    read = np.array([sticks[a] + n_obs for a in rows])
    landing = np.array([fits[a][0].th1 for a in rows])
    fcs = estimate_fc(trial_models, prof, b.x0_est[active[rows]], read, landing, dt)
    return {a: (*fits[a], float(fc)) for a, fc in zip(rows, fcs)}


def _corrections(b: _Batch, active: np.ndarray, m: int, sticks: dict, estimates: dict, out: dict,
                 design_meta: dict, corr: Correction, n0: int, encoder_counts: int) -> np.ndarray:
    """Design move m + 1 of each estimated trial (next_move) and set it up from the true state at
    its start; returns the trials that move again, the others stopped."""
    dt = design_meta["dt"]
    n_obs, n_budget = corr.samples(dt)
    nxt = []
    for a, (ringing, k, fc) in estimates.items():
        i = active[a]
        begin = sticks[a] + n_obs + n_budget
        move, why = next_move(b.models[i], fc, k, ringing, (b.starts[i] + begin) * dt, m + 1, design_meta, corr, n0,
                              encoder_counts)
        if why is not None:
            b.stopped[i] = why
            continue
        b.moves[i].append(move.record)
        b.x[i] = [out[name][a, begin] for name in ("th1", "th2", "w1", "w2")]
        b.x0_est[i] = move.x0
        b.starts[i] += begin
        b.profiles[i] = move.design.u
        b.models[i] = move.plant
        nxt.append(i)
    return np.array(nxt, dtype=int)


def _tail(d: Draw, b: _Batch, seg: int, total: int, dt: float) -> None:
    """Every trial from the end of its last move's segment to the end of the record, motor off."""
    count = b.starts.size
    ends = b.starts + seg
    tail_n = total - ends.min()
    if tail_n <= 0:
        return
    state = np.stack([b.rec[name][np.arange(count), ends] for name in ("th1", "th2", "w1", "w2")], axis=1)
    out = _segment(d, np.arange(count), ends, state, np.zeros((count, tail_n)), dt)
    for i in range(count):
        n = total - ends[i]
        for name in _RECORD:
            b.rec[name][i, ends[i]:] = out[name][i, :n + 1]


def _outputs(b: _Batch, d: Draw, total: int, dt: float, encoder_counts: int) -> dict:
    """The simulate_trials dict of the record, with "u" (T, total) and "move" (T, total + 1)."""
    out = {name: b.rec[name] for name in _RECORD}
    out["mode"] = out["mode"].astype(np.int8)
    out["u"], out["move"] = b.rec["u"][:, :-1], b.rec["move"].astype(np.int8)
    out["t"] = np.arange(total + 1) * dt
    count = b.starts.size
    out["t_true"] = (np.broadcast_to(out["t"], out["th1"].shape) if d.intervals is None else
                     np.concatenate([np.zeros((count, 1)), np.cumsum(d.intervals[:, :total], axis=1)], axis=1))
    out["th1_enc"] = quantise(out["th1"], encoder_counts)
    out["th2_enc"] = quantise(out["th2"], encoder_counts)
    return out


def corrected_batch(d: Draw, nominal: Plant, u0, design_meta: dict, settle: float, encoder_counts: int,
                    corr: Correction, record: bool = True):
    """The trials of draw d with corrections (trials/correction.py): the first move u0 (N m),
    then up to corr.moves correction moves, each designed on the model `nominal` updated from
    the encoders only (encoder_counts per revolution; trials/moves.py, shared with the rig
    backend); the true states are kept beside.

    Returns (the simulate_trials dict plus "u" and "move", (T, n); d; the per-trial move
    records; the per-trial stop reasons).  record=False: None for the dict, and the record
    after the last move's segment is not simulated (the move records need none of it).
    """
    dt = design_meta["dt"]
    u0 = np.asarray(u0, dtype=float)
    n_obs, _ = corr.samples(dt)
    seg, total, n_wait = corrected_samples(u0.size, corr, dt, settle)
    b = _start(d.friction_factor.size, total, nominal, u0, design_meta["xf"] * corr.aim)
    active = np.arange(d.friction_factor.size)
    for m in range(corr.moves + 1):
        if active.size == 0:
            break
        out, _ = _simulate_move(d, b, active, m, seg, dt)
        enc1, enc2 = quantise(out["th1"], encoder_counts), quantise(out["th2"], encoder_counts)
        sticks = _landings(b, active, m, out, enc1, n_obs, n_wait, settle, dt)
        if m == corr.moves:
            for i in active:
                b.stopped[i] = b.stopped[i] or f"all {corr.moves} correction move(s) made"
            break
        estimates = _estimates(b, active, sticks, enc1, enc2, n_obs, design_meta, corr, encoder_counts, dt)
        active = _corrections(b, active, m, sticks, estimates, out, design_meta, corr, u0.size, encoder_counts)
    if not record:
        return None, d, b.moves, b.stopped
    _tail(d, b, seg, total, dt)
    return _outputs(b, d, total, dt, encoder_counts), d, b.moves, b.stopped
