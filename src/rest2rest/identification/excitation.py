"""The identification experiment: the excitation torque profiles and synthetic encoder logs of
them (the exact simulator with the rig's imperfections), data/README.md."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..encoder import COUNTS_PER_REV
from ..plant import PARAMETERS, Plant
from ..simulation import simulate_batch
from .logs import COUNTER_MODULI, LOG_COLUMNS, PROFILE_COLUMNS, write_csv

DT = 0.005  # s, the rig's real-time loop (method.md)


def excitation_profiles(dt: float = DT) -> dict[str, np.ndarray]:
    """The identification torque profiles u (N m per sample of dt s), by name (data/README.md).

    breakaway_{fwd,bwd}_{1,2}: from rest, |u| ramps from 0.15 to 0.35 N m in steps of 0.0005 N m
    per sample (0.2 % of Table 1's fs: the resolution of fs), then 0 for 0.25 s; every fs within
    +-30 % of Table 1's (and a breakaway below 0.15 N m, i.e. fs < 0.6 x Table 1, is refused).
    pulses_{1,2,3}: forward then backward, each a breakaway pulse of height h (0.45, 0.55, 0.65 N m:
    above any fs in range) for 0.08 s, a sustain of 0.16 N m (near fc) for 0.25 s, a pulse of 0.7 h for
    0.05 s and 0.7 s of rest while disk 1 sticks and disk 2 rings: the accelerations separate J1, J2
    and fc, the ringing k and beta, the two directions fc and the offset u0.
    """
    n = lambda seconds: int(round(seconds / dt))  # noqa: E731
    ramp = np.concatenate([np.arange(0.15, 0.35 + 1e-12, 0.0005), np.zeros(n(0.25))])
    profiles = {}
    for i in (1, 2):
        profiles[f"breakaway_fwd_{i}"] = ramp.copy()
        profiles[f"breakaway_bwd_{i}"] = -ramp
    for i, h in enumerate((0.45, 0.55, 0.65), start=1):
        half = np.concatenate([np.full(n(0.08), h), np.full(n(0.25), 0.16), np.full(n(0.05), 0.7 * h), np.zeros(n(0.7))])
        profiles[f"pulses_{i}"] = np.concatenate([half, -half])
    return profiles


def write_excitation(out_dir: str | Path, dt: float = DT) -> list[Path]:
    """`rest2rest excite`: one CSV (time_s, torque_Nm) per profile in out_dir."""
    paths = []
    for name, u in excitation_profiles(dt).items():
        path = Path(out_dir) / f"{name}.csv"
        rows = [f"{j * dt:.4f},{v:.6f}" for j, v in enumerate(u)]
        write_csv(path, [f"rest2rest excite: torque profile {name}, dt {dt:g} s, hold each value for one sample"],
                   PROFILE_COLUMNS, rows)
        paths.append(path)
    return paths


# --------------------------------------------------------------------------- synthetic logs


@dataclass(frozen=True)
class Imperfections:
    """What the synthetic rig adds to the exact simulation (defaults: data/README.md).

    ripple: relative friction ripple a over `sectors` sectors of one revolution, random start angle per log;
    drift: relative change of fc, fs over the session, linear from +drift/2 (first log) to -drift/2 (last),
        so the session mean is the truth; offset: torque offset u0 of the amplifier, N m;
    counts_per_rev: encoder resolution; the counters start at random values and wrap at 16 or 32 bits.
    """

    ripple: float = 0.01
    sectors: int = 16
    drift: float = -0.02
    offset: float = 0.004
    counts_per_rev: int = COUNTS_PER_REV


def synthetic_logs(truth: Plant, imp: Imperfections, seed: int, dt: float = DT) -> dict[str, pd.DataFrame]:
    """Encoder logs (time_s, torque_Nm, encoder1_counts, encoder2_counts) of every excitation profile,
    simulated exactly on `truth` with the imperfections, seeded."""
    profiles = excitation_profiles(dt)
    rng = np.random.default_rng(seed)
    n = len(profiles)
    logs = {}
    for i, (name, u) in enumerate(profiles.items()):
        factor = 1.0 + imp.drift * (i / (n - 1) - 0.5)
        centres = 2.0 * np.pi * (np.arange(imp.sectors) + 0.5) / imp.sectors
        ripple = 1.0 + imp.ripple * np.cos(rng.uniform(0.0, 2.0 * np.pi) + centres)
        plant = {**truth.as_dict(), "fc": truth.fc * factor, "fs": truth.fs * factor}
        out = simulate_batch({p: [plant[p]] for p in PARAMETERS}, u + imp.offset, dt, 0.0, ripples=ripple)
        modulus = COUNTER_MODULI[i % 2]
        start = rng.integers(0, modulus, size=2)
        counts = [(np.round(out[f"th{d}"][0, :-1] * imp.counts_per_rev / (2 * np.pi)).astype(np.int64) + start[d - 1])
                  % modulus for d in (1, 2)]
        logs[name] = pd.DataFrame({"time_s": np.arange(u.size) * dt, "torque_Nm": u,
                                   "encoder1_counts": counts[0], "encoder2_counts": counts[1]})
    return logs


def write_synthetic_logs(out_dir: str | Path, truth: Plant, imp: Imperfections, seed: int) -> list[Path]:
    """`rest2rest synth-logs`: the synthetic logs as CSV files in out_dir."""
    paths = []
    note = (f"truth J1={truth.J1:g} J2={truth.J2:g} k={truth.k:g} fc={truth.fc:g} fs={truth.fs:g} beta={truth.beta:g}; "
            f"ripple {imp.ripple:g} x {imp.sectors} sectors, drift {imp.drift:g}, offset {imp.offset:g} N m, "
            f"{imp.counts_per_rev} counts/rev, seed {seed}")
    for name, frame in synthetic_logs(truth, imp, seed).items():
        path = Path(out_dir) / f"{name}.csv"
        rows = [f"{t:.4f},{u:.6f},{c1},{c2}" for t, u, c1, c2 in frame.itertuples(index=False)]
        write_csv(path, [f"rest2rest synth-logs: profile {name}", note], LOG_COLUMNS, rows)
        paths.append(path)
    return paths


def session_index(name: str) -> float | None:
    """The place of a log in the session: the position of its profile in the protocol's order
    (data/README.md: breakaway_fwd_1, breakaway_fwd_2, breakaway_bwd_1, breakaway_bwd_2, pulses_1..3);
    None for a log not named after a protocol profile."""
    order = list(excitation_profiles())
    return float(order.index(name)) if name in order else None
