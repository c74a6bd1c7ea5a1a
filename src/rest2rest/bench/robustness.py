"""Benchmark of the sensitivity stage: a points x points map of one design, every grid point in one
batch of the simulator, against simulate() called once per point on a subset (`rest2rest bench
robustness`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import Rest2restError
from ..plant import Plant, scaled_plants
from ..robustness import Grid, _Design, surface
from ..simulation import simulate
from ..trials.batch import SETTLE, read_profile
from . import timed, write_benchmark


def robustness_benchmark(design_path, points: int = 61, baseline_points: int = 30) -> pd.DataFrame:
    """Seconds for the k x fc map of the design at points x points, and points/s of the map against
    the one-by-one loop over its first baseline_points grid points."""
    if baseline_points < 1:
        raise Rest2restError(f"bench robustness: need baseline points >= 1, got {baseline_points}")
    u, meta = read_profile(design_path)
    model = Plant(**meta["plant"])
    d = _Design(name=str(meta.get("variant")), path=Path(design_path), u=u, meta=meta)
    grid = Grid(parameters=("k", "fc"), points=points)
    table, map_s = timed(lambda: surface(model, [d], grid, SETTLE))
    e = grid.rel_errors
    plants = scaled_plants(model, {"k": 1.0 + e.repeat(e.size), "fc": 1.0 + np.tile(e, e.size)})  # as the map's grid
    n = min(baseline_points, len(table))

    def loop() -> None:
        for i in range(n):
            simulate(Plant(**{p: float(v[i]) for p, v in plants.items()}), u, meta["dt"], SETTLE)

    _, loop_s = timed(loop)
    result = pd.DataFrame([
        {"method": "map (one batch)", "points": len(table), "seconds": map_s, "points_per_s": len(table) / map_s},
        {"method": "loop (simulate per point)", "points": n, "seconds": loop_s, "points_per_s": n / loop_s},
    ])
    result["speedup"] = result["points_per_s"] / result["points_per_s"].iloc[1]
    result.attrs.update(variant=meta.get("variant"), N=meta["N"], dt=meta["dt"], grid=points)
    return result


def write_robustness_benchmark(table: pd.DataFrame, out: str | Path) -> None:
    a = table.attrs
    write_benchmark(table, out, "Sensitivity map benchmark",
                    f"The k x fc map of the {a['variant']} design (N = {a['N']}, dt = {a['dt']} s) on a "
                    f"{a['grid']} x {a['grid']} grid of +-30 % errors, {SETTLE:g} s settle window: every point one "
                    "trial of the exact simulator, all in one batch (`robustness.surface`), against "
                    "`simulation.simulate` called once per point on the first points.  speedup = points_per_s / "
                    "loop points_per_s.  Target of issue 11: a 61 x 61 map of one design in under 5 s.")
