"""Benchmark of the simulated trial batch: batched throughput against a one-trial-at-a-time loop."""

from __future__ import annotations

import time
from pathlib import Path

import pandas as pd

from ..errors import Rest2restError
from ..plant import Plant
from ..simulation import simulate
from ..trials.batch import SETTLE, read_profile
from ..trials.sim import simulate_trials
from ..trials.spread import Spread, draw
from . import write_benchmark



def simulation_benchmark(design_path, n_trials: int = 10_000, n_baseline: int = 200, seed: int = 0) -> pd.DataFrame:
    """Trials/s of simulate_trials (draws + batched simulator + quantisation) on n_trials, and of
    simulate() called once per trial on the first n_baseline of the same draws (same plants, ripples
    and clocks are not supported one by one, so the baseline runs without the clock spread)."""
    if n_trials < 1 or not 1 <= n_baseline <= n_trials:
        raise Rest2restError(f"bench-sim: need 1 <= baseline trials <= trials, got {n_baseline}, {n_trials}")
    u, meta = read_profile(design_path)
    nominal = Plant(**meta["plant"])
    spread = Spread()
    dt = meta["dt"]
    start = time.perf_counter()
    out, _ = simulate_trials(nominal, u, dt, SETTLE, spread, n_trials, seed)
    batch_s = time.perf_counter() - start
    d = draw(nominal, spread, n_baseline, seed, dt, out["t"].size - 1)
    start = time.perf_counter()
    for i in range(n_baseline):
        plant = Plant(**{p: float(v[i]) for p, v in d.plants.items()})
        simulate(plant, u, dt, SETTLE, ripple=None if d.ripples is None else d.ripples[i])
    loop_s = time.perf_counter() - start
    rows = [
        {"method": "batch (simulate_trials)", "trials": n_trials, "seconds": batch_s, "trials_per_s": n_trials / batch_s},
        {"method": "loop (simulate per trial)", "trials": n_baseline, "seconds": loop_s,
         "trials_per_s": n_baseline / loop_s},
    ]
    table = pd.DataFrame(rows)
    table["speedup"] = table["trials_per_s"] / table["trials_per_s"].iloc[1]
    table.attrs.update(variant=meta.get("variant"), N=meta["N"], dt=dt, samples=out["t"].size)
    return table


def write_simulation_benchmark(table: pd.DataFrame, out: str | Path) -> None:
    a = table.attrs
    write_benchmark(table, out, "Simulated trial batch benchmark",
                    f"Profile: the {a['variant']} design (N = {a['N']}, dt = {a['dt']} s) "
                    f"plus a {SETTLE:g} s settle window, {a['samples']} output samples per trial; the default spread "
                    "of config/config.yaml (every trial its own plant, ripple and clock).\n\n"
                    "batch: `trials.simulate_trials` (draws, exact batched simulator, encoder quantisation) on all "
                    "trials at once.  loop: `simulation.simulate` called once per trial on the first trials of the "
                    "same draws (without the clock spread).  speedup = trials_per_s / loop trials_per_s.  Target of "
                    "issue 3: 10 000 trials in under 10 s.")
