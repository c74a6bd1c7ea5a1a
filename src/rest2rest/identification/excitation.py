"""The identification experiment: the excitation torque profiles and synthetic encoder logs of
them (the exact simulator with the rig's imperfections), data/README.md."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd

from .. import artefacts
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
    with artefacts.together(out_dir):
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


def _drift(imp: Imperfections, i: int, n: int) -> float:
    """The friction factor of the i-th of n logs of the session (linear drift, session mean 1)."""
    return 1.0 + imp.drift * (i / (n - 1) - 0.5)


def _ripple(imp: Imperfections, phase: np.ndarray) -> np.ndarray:
    """The ripple factors (len(phase), sectors) on fc, fs for start angles `phase` (rad)."""
    centres = 2.0 * np.pi * (np.arange(imp.sectors) + 0.5) / imp.sectors
    return 1.0 + imp.ripple * np.cos(np.asarray(phase)[:, None] + centres)


def _log_frame(u: np.ndarray, th1: np.ndarray, th2: np.ndarray, dt: float, counts_per_rev: int,
               modulus: int, start) -> pd.DataFrame:
    """An encoder log of torque u (N m) and angles th1, th2 (rad): quantised counts from `start` wrapping at modulus."""
    counts = [(np.round(th * counts_per_rev / (2 * np.pi)).astype(np.int64) + c) % modulus for th, c in zip((th1, th2), start)]
    return pd.DataFrame({"time_s": np.arange(u.size) * dt, "torque_Nm": u,
                         "encoder1_counts": counts[0], "encoder2_counts": counts[1]})


def _rested(name: str, u: np.ndarray, rest: tuple[int, int, int]) -> np.ndarray:
    """Profile u with rest = (before, between, after) samples of zero torque: before it, between the
    halves of a pulse log, after it."""
    before, between, after = rest
    if name.startswith("pulses"):
        u = np.concatenate([u[: u.size // 2], np.zeros(between), u[u.size // 2:]])
    return np.concatenate([np.zeros(before), u, np.zeros(after)])


class Run(NamedTuple):
    """One log to simulate: its plant (PARAMETERS, SI), motor torque u (N m, the offset included) and the
    ripple factors of its sectors."""

    plant: dict
    u: np.ndarray
    ripple: np.ndarray


def simulate_runs(runs: list[Run], dt: float = DT) -> list[tuple[np.ndarray, np.ndarray]]:
    """th1, th2 (rad) of every run at its own u.size samples, all in one batch of the simulator: each run's
    angles are bit for bit those of the run alone (a shorter run's input is 0 past its end), and the batch
    pays the simulator's per-sample work once for all."""
    u = np.zeros((len(runs), max(r.u.size for r in runs)))
    for row, r in zip(u, runs):
        row[: r.u.size] = r.u
    out = simulate_batch({p: np.array([r.plant[p] for r in runs]) for p in PARAMETERS}, u, dt, 0.0,
                         ripples=np.stack([r.ripple for r in runs]))
    return [(out["th1"][i, : r.u.size], out["th2"][i, : r.u.size]) for i, r in enumerate(runs)]


def synthetic_logs(truth: Plant, imp: Imperfections, seed: int, dt: float = DT,
                   rest: tuple[int, int, int] = (0, 0, 0)) -> dict[str, pd.DataFrame]:
    """Encoder logs (time_s, torque_Nm, encoder1_counts, encoder2_counts) of every excitation profile,
    simulated exactly on `truth` with the imperfections, seeded; rest: samples of zero torque before
    each profile, between the halves of a pulse log and after each, simulated too (disk 2 rings on
    through a rest after a stop, as on the rig)."""
    return synthetic_log_sets([(truth, imp, seed, rest)], dt)[0]


def synthetic_log_sets(sessions, dt: float = DT) -> list[dict[str, pd.DataFrame]]:
    """synthetic_logs of each session (truth, imp, seed, rest), every log of every session in one batch
    (simulate_runs): the same logs, bit for bit, as one session at a time."""
    profiles = excitation_profiles(dt)
    n = len(profiles)
    runs, made = [], []
    for truth, imp, seed, rest in sessions:
        rng = np.random.default_rng(seed)
        us = [_rested(name, u, rest) for name, u in profiles.items()]
        # the draws in the order of one log after the other: its ripple phase, then its counters' start
        draws = [(_ripple(imp, [rng.uniform(0.0, 2.0 * np.pi)])[0], rng.integers(0, COUNTER_MODULI[i % 2], size=2))
                 for i in range(n)]
        for i, (u, (ripple, _)) in enumerate(zip(us, draws)):
            factor = _drift(imp, i, n)
            runs.append(Run({**truth.as_dict(), "fc": truth.fc * factor, "fs": truth.fs * factor}, u + imp.offset, ripple))
        made.append((imp, us, [start for _, start in draws]))
    angles = iter(simulate_runs(runs, dt))
    return [{name: _log_frame(u, *next(angles), dt, imp.counts_per_rev, COUNTER_MODULI[i % 2], start)
             for i, (name, u, start) in enumerate(zip(profiles, us, starts))}
            for imp, us, starts in made]


def long_pulse_log(truth: Plant, imp: Imperfections, seed: int, lines: int, stretch: int | None = None,
                   dt: float = DT) -> pd.DataFrame:
    """A pulse log of `lines` samples: the profiles pulses_1, pulses_2, pulses_3 over and over, simulated on
    `truth` with the imperfections, the friction that of pulses_1's place in the session, a 16-bit counter.

    stretch None: one exact simulation (about 0.25 ms per sample).  Otherwise the log is simulated as
    stretches of about `stretch` samples (whole cycles of the three profiles), all in one batch, each
    from rest with its own ripple phase, and joined end to end with the angles continued: many times
    faster, but disk 2's ringing stops at each join (at the start of a pulse: disk 2 jumps by the twist
    left), so such a log is for timing the identification (`bench logs`), not for its accuracy."""
    profiles = excitation_profiles(dt)
    cycle = np.concatenate([profiles[f"pulses_{i}"] for i in (1, 2, 3)])
    per = lines if stretch is None else cycle.size * max(1, round(stretch / cycle.size))
    count = -(-lines // per)
    u = np.resize(cycle, per)
    rng = np.random.default_rng(seed)
    factor = _drift(imp, list(profiles).index("pulses_1"), len(profiles))
    plant = {**truth.as_dict(), "fc": truth.fc * factor, "fs": truth.fs * factor}
    out = simulate_batch({p: np.full(count, plant[p]) for p in PARAMETERS}, u + imp.offset, dt, 0.0,
                         ripples=_ripple(imp, rng.uniform(0.0, 2.0 * np.pi, count)))
    # stretch i starts where disk 1 of stretch i - 1 stopped; both disks shifted alike, the spring relaxed
    shift = np.concatenate([[0.0], np.cumsum(out["th1"][:-1, -1])])[:, None]
    th = [(out[f"th{d}"][:, :-1] + shift).ravel()[:lines] for d in (1, 2)]
    return _log_frame(np.resize(cycle, lines), *th, dt, imp.counts_per_rev, COUNTER_MODULI[0],
                      rng.integers(0, COUNTER_MODULI[0], size=2))


def joined_pulse_logs(sessions, dt: float = DT) -> list[pd.DataFrame]:
    """For each session (truth, imp, seed, rests): one pulse log of the profiles pulses_1, pulses_2, pulses_3
    in turn, rests = samples of zero torque before, between and after them, simulated exactly as one run on
    `truth` with the imperfections (one ripple phase; the friction of the pulse logs' mean place in the
    session), a 16-bit counter; all sessions' logs in one batch (simulate_runs)."""
    profiles = excitation_profiles(dt)
    names = list(profiles)
    runs, made = [], []
    for truth, imp, seed, rests in sessions:
        parts = [np.zeros(rests[0])]
        for i, r in zip((1, 2, 3), rests[1:]):
            parts += [profiles[f"pulses_{i}"], np.zeros(r)]
        u = np.concatenate(parts)
        rng = np.random.default_rng(seed)
        factor = float(np.mean([_drift(imp, names.index(f"pulses_{i}"), len(names)) for i in (1, 2, 3)]))
        plant = {**truth.as_dict(), "fc": truth.fc * factor, "fs": truth.fs * factor}
        runs.append(Run(plant, u + imp.offset, _ripple(imp, [rng.uniform(0.0, 2.0 * np.pi)])[0]))
        made.append((u, imp, rng.integers(0, COUNTER_MODULI[0], size=2)))
    return [_log_frame(u, th1, th2, dt, imp.counts_per_rev, COUNTER_MODULI[0], start)
            for (u, imp, start), (th1, th2) in zip(made, simulate_runs(runs, dt))]


def with_rest(frame: pd.DataFrame, at: list[int], samples: list[int]) -> pd.DataFrame:
    """A log frame with stretches at rest inserted as a rig logs them while nothing moves: samples[i]
    rows of zero torque and the counts of row at[i] - 1 (of row 0 before it) held, before row at[i]
    (len(frame): at the end);
    the time column renumbered at the log's step."""
    index, rest, prev = [], [], 0
    for a, n in zip(at, samples):
        index += [np.arange(prev, a), np.full(n, max(a - 1, 0))]
        rest += [np.zeros(a - prev, bool), np.ones(n, bool)]
        prev = a
    index, rest = np.concatenate([*index, np.arange(prev, len(frame))]), np.concatenate([*rest, np.zeros(len(frame) - prev, bool)])
    out = frame.iloc[index].reset_index(drop=True)
    out.loc[rest, "torque_Nm"] = 0.0
    step = float(frame["time_s"].iloc[1] - frame["time_s"].iloc[0])
    out["time_s"] = frame["time_s"].iloc[0] + np.arange(len(out)) * step
    return out


def write_synthetic_logs(out_dir: str | Path, truth: Plant, imp: Imperfections, seed: int) -> list[Path]:
    """`rest2rest synth-logs`: the synthetic logs as CSV files in out_dir."""
    paths = []
    note = (f"truth J1={truth.J1:g} J2={truth.J2:g} k={truth.k:g} fc={truth.fc:g} fs={truth.fs:g} beta={truth.beta:g}; "
            f"ripple {imp.ripple:g} x {imp.sectors} sectors, drift {imp.drift:g}, offset {imp.offset:g} N m, "
            f"{imp.counts_per_rev} counts/rev, seed {seed}")
    logs = synthetic_logs(truth, imp, seed)
    with artefacts.together(out_dir):
        for name, frame in logs.items():
            path = Path(out_dir) / f"{name}.csv"
            write_log(path, frame, [f"rest2rest synth-logs: profile {name}", note])
            paths.append(path)
    return paths


def write_log(path: Path, frame: pd.DataFrame, comments: list[str]) -> None:
    """An encoder log frame as a CSV log file (data/README.md)."""
    rows = (f"{t:.4f},{u:.6f},{c1},{c2}" for t, u, c1, c2 in frame.itertuples(index=False))
    write_csv(path, comments, LOG_COLUMNS, rows)


def session_index(name: str) -> float | None:
    """The place of a log in the session: the position of its profile in the protocol's order
    (data/README.md: breakaway_fwd_1, breakaway_fwd_2, breakaway_bwd_1, breakaway_bwd_2, pulses_1..3);
    None for a log not named after a protocol profile."""
    order = list(excitation_profiles())
    return float(order.index(name)) if name in order else None
