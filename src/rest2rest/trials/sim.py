"""The simulated trial batch: each trial is the design's profile on a drawn true plant (spread.py),
simulated exactly, its positions reported as the encoders would."""

from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np
import pandas as pd

from .. import artefacts
from ..encoder import quantise
from ..plant import PARAMETERS, Plant
from ..plant_io import load_plant
from ..simulation import simulate, simulate_batch
from .batch import check_batch, check_settle, read_profile, write_batch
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
    """Long format, one row per (trial, sample), trial-major; th1, th2 as the encoders report them."""
    n_trials, n = out["th1"].shape
    return pd.DataFrame(
        {
            "trial": np.repeat(np.arange(n_trials, dtype=np.int32), n),
            "t": np.tile(out["t"], n_trials),
            "t_true": out["t_true"].ravel(),
            "u": np.tile(_profile_column(u, n), n_trials),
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


def run_trials(plant_path, profile_path, settle: float, spread: Spread, count: int, seed: int, out_path) -> pd.DataFrame:
    """`rest2rest trials --backend sim`: the simulated batch of one design; writes a 'trials' artefact."""
    check_batch(count, seed)
    check_settle(settle)
    nominal = load_plant(plant_path)
    u, design_meta = read_profile(profile_path, nominal)
    dt = design_meta["dt"]
    out, d = simulate_trials(nominal, u, dt, settle, spread, count, seed)
    frame = trials_frame(out, u)
    settings = {"backend": "sim", "count": count, "seed": seed, "settle": settle, "spread": asdict(spread)}
    write_batch(out_path, frame, settings, design_meta, nominal, out["t"].size, trial_records(d),
                {"plant": plant_path, "profile": profile_path})
    return frame
