"""What measurement buys (`rest2rest corrections`): a design's worst final error of disk 1 over a
grid of the box of model errors, with 0, 1, ... trials.correction.moves corrections, against the
total time to disk 1's last stick, beside the open-loop floor tf^2 dfc / (2 Jt) (docs/method.md,
sections 10 and 11).

Each grid plant is the model with k and fc scaled (fs with fc), run on the exact simulator with
quantised encoders and no other spread: 0 corrections is the design as it is, open loop; m
corrections is the corrected trial (aim, estimator, window of trials.correction) stopped after at
most m correction moves, read from one run with the most moves.
"""

from __future__ import annotations

import math
import re
from collections import Counter

import numpy as np
import pandas as pd

from . import artefacts
from .encoder import COUNTS_PER_REV, quantise
from .errors import Rest2restError
from .plant import PARAMETERS
from .plant_io import load_plant
from .robustness import exact_draw
from .simulation import simulate_batch
from .trials.batch import read_profile
from .trials.correction import Correction
from .trials.moves import first_move
from .trials.sim import corrected_batch

COLUMNS = ("e_k", "e_fc", "corrections", "th1_err_pct", "total_time")


def box_grid(model, box: dict, points: int) -> tuple[dict, np.ndarray, np.ndarray]:
    """The points x points grid of relative errors e_k, e_fc over +-box["k"], +-box["fc"] (fs scaled
    with fc), as parameter arrays (T,) of the scaled model, and the errors themselves."""
    if set(box) != {"k", "fc"}:
        raise Rest2restError(f"--box: the corrections grid spans k and fc, got {', '.join(sorted(box))}")
    e_k, e_fc = (g.ravel() for g in np.meshgrid(np.linspace(-box["k"], box["k"], points),
                                                np.linspace(-box["fc"], box["fc"], points), indexing="ij"))
    plants = {p: np.full(e_k.size, getattr(model, p)) for p in PARAMETERS}
    plants["k"] = plants["k"] * (1 + e_k)
    plants["fc"], plants["fs"] = plants["fc"] * (1 + e_fc), plants["fs"] * (1 + e_fc)
    return plants, e_k, e_fc


def last_stick(t: np.ndarray, th1_enc: np.ndarray) -> np.ndarray:
    """Time (s) of disk 1's last encoder step, per row."""
    moved = np.diff(th1_enc, axis=1) != 0
    return np.where(moved.any(axis=1), t[moved.shape[1] - np.argmax(moved[:, ::-1], axis=1)], 0.0)


def stop_kind(reason: str) -> str:
    """A stop reason of a corrected trial without its figures: its words up to the first number or colon."""
    return re.split(r"[:(\d]", reason, maxsplit=1)[0].strip()


def corrections_table(model, u, design_meta: dict, corr: Correction, box: dict, points: int,
                      settle: float) -> tuple[pd.DataFrame, list[str]]:
    """One row per (grid plant, number of corrections 0..corr.moves): th1_err_pct, disk 1's final
    error (true state, % of xf), and total_time (s), when disk 1 last stuck; and per grid plant
    why its trial stopped correcting."""
    if corr.moves < 1:
        raise Rest2restError("--correction: moves must be at least 1 for the corrections grid")
    corr.check_window(model)
    plants, e_k, e_fc = box_grid(model, box, points)
    xf, dt = design_meta["xf"], design_meta["dt"]
    open_loop = simulate_batch(plants, u, dt, settle)
    frames = [pd.DataFrame({"e_k": e_k, "e_fc": e_fc, "corrections": 0,
                            "th1_err_pct": 100 * (open_loop["th1"][:, -1] - xf) / xf,
                            "total_time": last_stick(open_loop["t"], quantise(open_loop["th1"], COUNTS_PER_REV))})]
    _, _, moves, stopped = corrected_batch(exact_draw(plants), model, first_move(u, design_meta, corr.aim), design_meta,
                                           settle, COUNTS_PER_REV, corr, record=False)  # the move records only
    for m in range(1, corr.moves + 1):
        last = [mv[min(m, len(mv) - 1)] for mv in moves]
        frames.append(pd.DataFrame({"e_k": e_k, "e_fc": e_fc, "corrections": m,
                                    "th1_err_pct": [100 * (r.get("landing_true", math.nan) - xf) / xf for r in last],
                                    "total_time": [r.get("stuck", math.nan) for r in last]}))
    return pd.concat(frames, ignore_index=True)[list(COLUMNS)], stopped


def floor_pct(model, tf: float, dfc: float, xf: float) -> float:
    """The open-loop floor (% of xf): tf^2 dfc / (2 Jt), dfc the box's fc error (N m)."""
    return 100 * tf**2 * dfc / (2 * (model.J1 + model.J2)) / xf


def run_corrections(plant_path, design_path, corr: Correction, box: dict, points: int, settle: float,
                    out_path) -> pd.DataFrame:
    """`rest2rest corrections`: the grid of one design, written as a 'corrections' artefact with
    the worst case per number of corrections, the floor, and how many grid plants stopped
    correcting for each kind of reason (stop_kind) in its metadata."""
    model = load_plant(plant_path)
    u, design_meta = read_profile(design_path)
    table, stopped = corrections_table(model, u, design_meta, corr, box, points, settle)
    worst = table.groupby("corrections").agg(worst_pct=("th1_err_pct", lambda x: float(np.abs(x).max())),
                                             max_time=("total_time", "max"))
    meta = {"variant": design_meta["variant"], "tf": design_meta["tf"], "xf": design_meta["xf"], "box": box,
            "points": points, "settle": settle, "correction": {f: getattr(corr, f) for f in corr.__dataclass_fields__},
            "floor_pct": floor_pct(model, design_meta["tf"], box["fc"] * model.fc, design_meta["xf"]),
            "worst_pct": [float(v) for v in worst["worst_pct"]], "max_time": [float(v) for v in worst["max_time"]],
            "stopped": dict(sorted(Counter(map(stop_kind, stopped)).items()))}
    prov = artefacts.provenance({"corrections": {k: meta[k] for k in ("box", "points", "settle", "correction")}},
                                {"plant": plant_path, "design": design_path})
    artefacts.write(out_path, "corrections", table, meta, prov)
    return table
