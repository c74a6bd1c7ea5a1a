"""Benchmark of the correction LP's solve (`rest2rest bench correction`): the online part of a
corrected trial, from the stuck, ringing states first moves leave over the default box, against
the design stage's first-move design from rest in the same run."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from ..design.lp import design, design_table
from ..design.spec import DesignSpec
from ..encoder import COUNTS_PER_REV, quantise
from ..errors import Rest2restError
from ..plant import TABLE1
from ..simulation import simulate_batch
from ..trials.correction import SOLVE_BUDGET, Correction
from ..trials.moves import (FC_ROWS, correction_move, correction_spec, correction_variant, estimate_fc, first_move,
                            landing_stop, next_move, stick_sample, window_estimate)
from . import timed, write_benchmark


def start_states(points: int, dt: float, corr: Correction) -> tuple[list, dict, np.ndarray]:
    """The true states (th1, th2, w2) at the start of a first correction on the points x points grid
    of the default box (k +-10 %, fc +-5 %, fs scaled) of Table 1 (beta 1e-3), with the true plants."""
    d = design(TABLE1, DesignSpec(variant="nonrobust", dt=dt, umax=0.6, xf=1.0))
    _, meta = design_table(d)
    u0 = first_move(d.u, meta, corr.aim)
    e_fc, e_k = (g.ravel() for g in np.meshgrid(np.linspace(-0.05, 0.05, points), np.linspace(-0.1, 0.1, points)))
    plants = {p: np.full(e_fc.size, getattr(TABLE1, p)) for p in ("J1", "J2", "k", "fc", "fs", "beta")}
    plants["fc"], plants["fs"], plants["k"] = plants["fc"] * (1 + e_fc), plants["fs"] * (1 + e_fc), plants["k"] * (1 + e_k)
    n_obs, n_budget = corr.samples(dt)
    out = simulate_batch(plants, u0, dt, 1.0 + corr.observe + SOLVE_BUDGET)
    starts = []
    for i in range(e_fc.size):
        j = stick_sample(quantise(out["th1"][i]), u0.size, n_obs, round(1.0 / dt))
        if j is not None and 1.0 - out["th1"][i, j] > 2e-3:
            b = j + n_obs + n_budget
            starts.append((i, (out["th1"][i, b], out["th2"][i, b], out["w2"][i, b])))
    return starts, meta, plants


def _move_or_none(plant, spec, tf_factor):
    """The correction, or None when its LP has no move (timed all the same: the trial waits for it)."""
    try:
        return correction_move(plant, spec, tf_factor)
    except Rest2restError:
        return None


def correction_benchmark(points: int = 10, dt: float = 0.005, baseline_runs: int = 5) -> pd.DataFrame:
    """Solve time of each first correction (its minimum-time search and its velocity-margin LP at
    tf_factor) over the grid, median and max, against the first move's design from rest."""
    corr = Correction(moves=1)
    starts, meta, plants = start_states(points, dt, corr)
    times, cpu, samples = [], [], []
    for i, start in starts:
        plant = replace(TABLE1, **{p: float(plants[p][i]) for p in ("k", "fc", "fs")})
        c0 = time.process_time()
        spec = correction_spec(meta, corr, start, meta["N"], correction_variant(corr, k_updated=True))
        move, t = timed(lambda: _move_or_none(plant, spec, corr.tf_factor))
        cpu.append(time.process_time() - c0)
        times.append(t)
        samples.append(math.nan if move is None else move.N)
    runs, base_cpu = [], []
    for _ in range(baseline_runs):
        c0 = time.process_time()
        runs.append(timed(lambda: design(TABLE1, DesignSpec(variant="nonrobust", dt=dt, umax=0.6, xf=corr.aim))))
        base_cpu.append(time.process_time() - c0)
    base, base_N = [t for _, t in runs], runs[0][0].N
    return pd.DataFrame([
        {"what": "correction LP (search + margin LP)", "dt_s": dt, "solves": len(times),
         "no_move": int(np.isnan(samples).sum()), "N_median": np.nanmedian(samples),
         "median_ms": 1e3 * np.median(times), "max_ms": 1e3 * max(times), "cpu_median_ms": 1e3 * np.median(cpu),
         "cpu_max_ms": 1e3 * max(cpu), "budget_ms": 1e3 * SOLVE_BUDGET},
        {"what": "baseline: first move from rest (design stage)", "dt_s": dt, "solves": baseline_runs, "no_move": 0,
         "N_median": base_N, "median_ms": 1e3 * np.median(base), "max_ms": 1e3 * max(base),
         "cpu_median_ms": 1e3 * np.median(base_cpu), "cpu_max_ms": 1e3 * max(base_cpu),
         "budget_ms": math.nan},
    ])


def online_step_benchmark(points: int = 5, dt: float = 0.005, baseline: int = 3,
                          counts_per_rev: int = COUNTS_PER_REV) -> pd.DataFrame:
    """The whole online step of the rig path (rig/corrected.py) for the first correction of each
    plant on the grid: the window's ringing and k, fc from the landing of one trial, the next move;
    baseline: the same step with fc by one simulation per halving (estimate_fc, max_rows 1), on
    the first `baseline` plants."""
    corr = Correction(moves=1)
    model = replace(TABLE1, beta=1e-3)
    d = design(model, DesignSpec(variant="nonrobust", dt=dt, umax=0.6, xf=1.0))
    _, meta = design_table(d)
    u0 = first_move(d.u, meta, corr.aim)
    e_fc, e_k = (g.ravel() for g in np.meshgrid(np.linspace(-0.05, 0.05, points), np.linspace(-0.1, 0.1, points)))
    plants = [replace(model, fc=model.fc * (1 + a), fs=model.fs * (1 + a), k=model.k * (1 + b)) for a, b in zip(e_fc, e_k)]
    n_obs, n_budget = corr.samples(dt)
    out = simulate_batch(plants, u0, dt, 1.0 + corr.observe)
    enc1, enc2 = quantise(out["th1"], counts_per_rev), quantise(out["th2"], counts_per_rev)

    def step(i: int, max_rows: int) -> bool:
        stuck = stick_sample(enc1[i], u0.size, n_obs, round(1.0 / dt))
        t = out["t"][:stuck + n_obs + 1]
        ringing, k = window_estimate(t, enc1[i], enc2[i], stuck, n_obs, model, corr, counts_per_rev)
        if landing_stop(ringing, meta, corr, counts_per_rev) is not None:
            return False
        fc = estimate_fc([replace(model, k=k)], u0[None, :], np.zeros((1, 4)), np.array([stuck + n_obs]),
                         np.array([ringing.th1]), dt, max_rows)[0]
        move, _ = next_move(model, float(fc), k, ringing, (stuck + n_obs + n_budget) * dt, 1, meta, corr, u0.size,
                            counts_per_rev)
        return move is not None

    rows = []
    for what, trials, max_rows in (("online step, rig path (window fit + fc in rounds + next move)", len(plants), FC_ROWS),
                                   ("baseline: the same, fc by 16 sequential simulations", baseline, 1)):
        times, cpu, moved = [], [], []
        for i in range(trials):
            c0 = time.process_time()
            made, t = timed(lambda: step(i, max_rows))
            cpu.append(time.process_time() - c0)
            times.append(t)
            moved.append(made)
        rows.append({"what": what, "dt_s": dt, "solves": trials, "no_move": trials - sum(moved), "N_median": math.nan,
                     "median_ms": 1e3 * np.median(times), "max_ms": 1e3 * max(times),
                     "cpu_median_ms": 1e3 * np.median(cpu), "cpu_max_ms": 1e3 * max(cpu), "budget_ms": 1e3 * SOLVE_BUDGET})
    return pd.DataFrame(rows)


def write_correction_benchmark(table: pd.DataFrame, out: str | Path) -> None:
    write_benchmark(table, out, "Correction LP solve time",
                    "Plant: Table 1 (beta 1e-3) as the model, the nonrobust design aimed at 0.85 rad; the first "
                    "correction of each true plant on a grid of the default box (k +-10 %, fc +-5 %, fs scaled) "
                    "from its true stuck, ringing state 0.55 s after disk 1 stuck, on the model updated to the "
                    "true k and fc.  Each solve: the minimum-time search from that state and the velocity-margin "
                    "LP at ceil(1.1 N_min) (trials.correction.tf_factor); no_move: solves that proved no move "
                    "within the first move's length (the trial stops correcting), timed all the same.  budget: the wait a corrected trial "
                    "allows the solve (trials.correction.SOLVE_BUDGET).  baseline: the design stage's first move "
                    "from rest, in the same run.  median_ms, max_ms: wall time, what the waiting structure sees; "
                    "cpu_*: the process's CPU time (both search threads), which a busy machine inflates less.  online step: "
                    "what the rig's structure waits for between the observation window and a correction (rig/"
                    "corrected.py): the ringing fit and k, fc from the landing (estimate_fc in rounds), the next "
                    "move, per plant of a grid of the box; its baseline: fc by one simulation per halving.")
