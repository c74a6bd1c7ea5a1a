"""The sensitivity stage: how each design degrades as the true plant departs from the model.

For a design made on the model plant P, the true plant is P with one parameter p scaled by
(1 + e), e on a uniform grid over [-span, +span] (a curve), or two parameters on the same grid
(a map).  Scaling fc scales fs with it (fs/fc kept); scaling fs alone below fc is refused.  Every
grid point is one trial of the exact stick-slip simulator, all points of the designs of one dt in
one batch, from rest, the design's profile then u = 0 through the settle window.  From the true
states:

- th1_final_err_pct: 100 (th1(end) - xf) / xf, disk 1 at the end of the record;
- th2_final_err_pct: the same for disk 2's mean over the record's last ringing period
  2 pi sqrt(J2/k) (it rings about the stuck disk 1);
- residual_vibration_energy (J): E = 1/2 J1 w1^2 + 1/2 J2 w2^2 + 1/2 k (th1 - th2)^2 at the end,
  when disk 1 has stopped for good, else NaN.  Disk 1 stuck with the motor off has stopped for
  good when sqrt(2 k E) <= fs: the spring torque can never again exceed fs, as E cannot grow;
- residual_energy_tf (J): E at the design's tf (the paper's measure);
- time_to_rest (s): when disk 1 stuck for the last time, NaN if it has not stopped for good;
- stick_events: how often disk 1 went from sliding to stuck at the samples 1..N-1 before tf (the
  stop at tf that ends the move is not one);
- reverses: disk 1 slid backwards at any sample (w1 < 0).

With a trials.correction of moves > 0 (`--correction`) each grid point is the corrected trial
instead (trials/correction.py): the design's first move (redesigned for aim xf), then up to
`moves` corrections designed on the model updated from the quantised encoders alone, on the
exact simulator with no other spread; the figures are those of its whole record (tf: the first
move's), and moves = 0 leaves every artefact as it was.

The insensitivity of a design to p is the widest interval of e containing 0 on the grid over
which |th1_final_err_pct| <= the position tolerance (% of xf) and the residual vibration energy
<= the energy tolerance (J): the designer's figure of merit beside tf.  An interval that reaches
the edge of the grid may extend further (flagged).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from . import artefacts
from .checks import Grid, Tolerance, check_box_points
from .design import lp
from .design.minimax import Minimax
from .encoder import COUNTS_PER_REV
from .errors import Rest2restError
from .plant import PARAMETERS, Plant, scaled_plants
from .plant_io import load_plant
from .simulation import simulate_batch
from .statistics import ringing_period
from .trials.batch import read_profile
from .trials.correction import Correction
from .trials.moves import first_move
from .trials.sim import corrected_batch, corrected_samples
from .trials.spread import Draw

CURVE_PARAMETERS = ("k", "fc", "J1", "J2")  # the curves' parameters unless told otherwise
CURVE_COLUMNS = ("design", "parameter", "rel_error", "th1_final_err_pct", "th2_final_err_pct",
                 "residual_vibration_energy", "residual_energy_tf", "time_to_rest", "stick_events", "reverses")
MAP_COLUMNS = ("design", "parameter_x", "rel_error_x", "parameter_y", "rel_error_y", *CURVE_COLUMNS[3:])
INSENSITIVITY_COLUMNS = ("design", "parameter", "N", "tf", "width_low", "width_high", "low_at_edge", "high_at_edge")


def outcome(out: dict, plants: dict[str, np.ndarray], xf: float, N: int, dt: float) -> dict[str, np.ndarray]:
    """The figures of the module docstring from simulate_batch output (T, n), one value per trial."""
    t, th1, th2, w1, mode, E = out["t"], out["th1"], out["th2"], out["w1"], out["mode"], out["E"]
    period = np.array([ringing_period({"J2": J2, "k": k}) for J2, k in zip(plants["J2"], plants["k"])])
    in_last = t[None, :] >= t[-1] - period[:, None] - 1e-12
    th2_mean = (th2 * in_last).sum(axis=1) / in_last.sum(axis=1)
    stopped = (mode[:, -1] == 0) & (np.sqrt(2.0 * plants["k"] * E[:, -1]) <= plants["fs"])
    moving = mode != 0
    # last index at which disk 1 slid; it stuck for good at the next sample
    last_slide = np.where(moving.any(axis=1), moving.shape[1] - 1 - np.argmax(moving[:, ::-1], axis=1), -1)
    rest = t[np.minimum(last_slide + 1, t.size - 1)]
    sticks = (moving[:, :-1] & ~moving[:, 1:])[:, : N - 1]  # stuck at a sample before tf
    return {
        "th1_final_err_pct": 100.0 * (th1[:, -1] - xf) / xf,
        "th2_final_err_pct": 100.0 * (th2_mean - xf) / xf,
        "residual_vibration_energy": np.where(stopped, E[:, -1], np.nan),
        "residual_energy_tf": E[:, N],
        "time_to_rest": np.where(stopped, rest, np.nan),
        "stick_events": sticks.sum(axis=1).astype(np.int32),
        "reverses": (w1 < 0).any(axis=1) | (mode < 0).any(axis=1),
    }


def insensitivity(curves: pd.DataFrame, tol: Tolerance) -> pd.DataFrame:
    """Per (design, parameter): the widest grid interval [width_low, width_high] of e containing 0
    within both tolerances (NaN if e = 0 itself is outside them), and whether it reaches the grid's edge."""
    rows = []
    for (design, parameter), g in curves.groupby(["design", "parameter"], sort=False):
        g = g.sort_values("rel_error")
        e = g["rel_error"].to_numpy()
        ok = ((g["th1_final_err_pct"].abs() <= tol.position_pct)
              & (g["residual_vibration_energy"] <= tol.energy)).to_numpy()  # NaN energy: not ok
        i0 = int(np.argmin(np.abs(e)))
        lo = hi = i0
        while lo > 0 and ok[lo - 1]:
            lo -= 1
        while hi < e.size - 1 and ok[hi + 1]:
            hi += 1
        found = bool(ok[i0])
        rows.append({"design": design, "parameter": parameter,
                     "width_low": float(e[lo]) if found else math.nan, "width_high": float(e[hi]) if found else math.nan,
                     "low_at_edge": found and lo == 0, "high_at_edge": found and hi == e.size - 1})
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------- the stage


@dataclass(frozen=True)
class _Design:
    name: str
    path: Path
    u: np.ndarray
    meta: dict


def _designs(model: Plant, paths) -> list[_Design]:
    """The designs, refused unless all were made on `model` at one dt, with distinct variants."""
    designs = []
    for path in map(Path, paths):
        u, meta = read_profile(path, model)
        designs.append(_Design(name=str(meta.get("variant")), path=path, u=u, meta=meta))
    if len({d.meta["dt"] for d in designs}) > 1:
        raise Rest2restError("designs: of different dt " + ", ".join(f"{d.path}: {d.meta['dt']} s" for d in designs))
    names = [d.name for d in designs]
    if len(set(names)) != len(names):
        raise Rest2restError(f"designs: two of variant {sorted(n for n in names if names.count(n) > 1)[0]}")
    return designs


# The batch simulator and outcome() hold about BYTES_PER_SAMPLE bytes per plant and output sample
# (201 x 201 plants over 315 samples peaked at 1.4 GB): plants are simulated in blocks of at most
# BLOCK_BYTES, so that any grid the bounds accept fits in memory, however many plants it has.
BYTES_PER_SAMPLE = 200
BLOCK_BYTES = 256 * 2**20


def exact_draw(plants: dict[str, np.ndarray]) -> Draw:
    """The plants (arrays (T,)) as a trial draw with no other spread: no ripple, no drift, exact clock."""
    n = next(iter(plants.values())).size
    return Draw(plants=plants, ripples=None, intervals=None, friction_factor=np.ones(n), ripple_phase=np.zeros(n),
                clock_scale=np.zeros(n))


def batch_outcome(plants: dict[str, np.ndarray], u: np.ndarray, meta: dict, settle: float,
                  trial: tuple[Plant, Correction] | None = None) -> dict[str, np.ndarray]:
    """outcome() of u (N,) N m on every plant (arrays (T,)), simulated block by block; meta: the
    design's artefact metadata (dt s, xf rad, N; for a corrected trial all its settings).  trial:
    (the model plant, a trials.correction of moves > 0) for each plant's corrected trial instead."""
    dt = meta["dt"]
    if trial is None:
        samples, N = u.size + math.ceil(settle / dt) + 1, meta["N"]

        def run(part):
            return simulate_batch(part, u, dt, settle)
    else:
        model, corr = trial
        u = first_move(u, meta, corr.aim)
        samples, N = corrected_samples(u.size, corr, dt, settle)[1] + 1, u.size

        def run(part):
            return corrected_batch(exact_draw(part), model, u, meta, settle, COUNTS_PER_REV, corr)[0]
    block = max(1, BLOCK_BYTES // (BYTES_PER_SAMPLE * samples))
    size = next(iter(plants.values())).size
    parts = []
    for start in range(0, size, block):
        part = {p: v[start:start + block] for p, v in plants.items()}
        parts.append(outcome(run(part), part, meta["xf"], N, dt))
    return {k: np.concatenate([part[k] for part in parts]) for k in parts[0]}


def corrected_trial(model: Plant, corr: Correction | None) -> tuple[Plant, Correction] | None:
    """batch_outcome's trial for a trials.correction: None (the design open loop) for none or moves = 0,
    else checked: its observation window long enough on the model."""
    if corr is None or corr.moves == 0:
        return None
    corr.check_window(model)
    return model, corr


def correction_config(corr: Correction | None) -> dict:
    """The correction's entry of a stage's config and metadata: none for moves = 0 (artefacts unchanged)."""
    return {} if corr is None or corr.moves == 0 else {"correction": asdict(corr)}


def open_loop_outcomes(runs: list[tuple[dict, np.ndarray, dict]], settle: float) -> list[dict[str, np.ndarray]]:
    """batch_outcome(plants, u, meta, settle) of each run (plants: arrays (T,); u (N,) N m; meta: dt s,
    xf rad, N), open loop, the runs of one dt simulated as one batch, block by block: a batch's cost is
    mostly per sample, not per plant.  Each row holds its run's u padded with zeros to the longest; the
    simulation is causal and row by row, so a run's outcome is read from the first samples of its rows
    and is its own batch_outcome's, bit for bit."""
    results: list = [None] * len(runs)
    for dt in dict.fromkeys(meta["dt"] for _, _, meta in runs):
        chosen = [i for i, (_, _, meta) in enumerate(runs) if meta["dt"] == dt]
        longest = max(runs[i][1].size for i in chosen)
        profiles = np.stack([np.pad(runs[i][1], (0, longest - runs[i][1].size)) for i in chosen])
        owner = np.concatenate([np.full(runs[i][0]["k"].size, j) for j, i in enumerate(chosen)])
        plants = {p: np.concatenate([runs[i][0][p] for i in chosen]) for p in PARAMETERS}
        block = max(1, BLOCK_BYTES // (BYTES_PER_SAMPLE * (longest + math.ceil(settle / dt) + 1)))
        parts: dict[int, list] = {j: [] for j in range(len(chosen))}
        for start in range(0, owner.size, block):
            part = {p: v[start:start + block] for p, v in plants.items()}
            rows = owner[start:start + block]
            out = simulate_batch(part, profiles[rows], dt, settle)
            for j in np.unique(rows):  # a run's rows are contiguous
                a, b = np.searchsorted(rows, [j, j + 1])
                u, meta = runs[chosen[j]][1:]
                n = out["t"].size - (longest - u.size)  # its own samples: its profile, then the settle window
                own = {k: v[:n] if k == "t" else v[a:b, :n] for k, v in out.items()}
                parts[j].append(outcome(own, {p: v[a:b] for p, v in part.items()}, meta["xf"], meta["N"], dt))
        for j, i in enumerate(chosen):
            results[i] = {k: np.concatenate([part[k] for part in parts[j]]) for k in parts[j][0]}
    return results


def outcomes(runs: list[tuple[dict, np.ndarray, dict]], settle: float, trial=None) -> list[dict[str, np.ndarray]]:
    """batch_outcome of each (plants, u, meta): open loop all in one batch (open_loop_outcomes), a
    corrected trial (trial: batch_outcome's) run by run."""
    if trial is None:
        return open_loop_outcomes(runs, settle)
    return [batch_outcome(plants, u, meta, settle, trial) for plants, u, meta in runs]


def _check_settle(settle, model: Plant, span: float) -> None:
    shortest = ringing_period({"J2": model.J2 * (1 - span), "k": model.k * (1 + span)})
    if isinstance(settle, bool) or not isinstance(settle, (int, float)) or not shortest <= settle <= 60:
        raise Rest2restError(f"settle: must be a number of seconds in [{shortest:.3f}, 60] (one ringing period of "
                             f"disk 2 on the grid at least), got {settle!r}")


def curves(model: Plant, designs: list[_Design], grid: Grid, settle: float, trial=None) -> pd.DataFrame:
    """One row per (design, parameter, rel_error): the outcome on the plant with that one error
    (trial: batch_outcome's)."""
    e = grid.rel_errors
    stacked = {p: np.ones(e.size * len(grid.parameters)) for p in grid.parameters}
    for i, p in enumerate(grid.parameters):
        stacked[p][i * e.size:(i + 1) * e.size] = 1.0 + e
    plants = scaled_plants(model, stacked)
    results = outcomes([(plants, d.u, d.meta) for d in designs], settle, trial)
    frames = [pd.DataFrame({"design": d.name, "parameter": np.repeat(grid.parameters, e.size),
                            "rel_error": np.tile(e, len(grid.parameters)), **result})
              for d, result in zip(designs, results)]
    return pd.concat(frames, ignore_index=True)[list(CURVE_COLUMNS)]


def surface(model: Plant, designs: list[_Design], grid: Grid, settle: float, trial=None) -> pd.DataFrame:
    """One row per (design, e_x, e_y): the outcome with both parameters of the grid in error (trial:
    batch_outcome's)."""
    if len(grid.parameters) != 2:
        raise Rest2restError(f"grid: a map needs two parameters, got {', '.join(grid.parameters)}")
    px, py = grid.parameters
    ex, ey = (a.ravel() for a in np.meshgrid(grid.rel_errors, grid.rel_errors, indexing="ij"))
    plants = scaled_plants(model, {px: 1.0 + ex, py: 1.0 + ey})
    results = outcomes([(plants, d.u, d.meta) for d in designs], settle, trial)
    frames = [pd.DataFrame({"design": d.name, "parameter_x": px, "rel_error_x": ex, "parameter_y": py,
                            "rel_error_y": ey, **result}) for d, result in zip(designs, results)]
    return pd.concat(frames, ignore_index=True)[list(MAP_COLUMNS)]


def run_sensitivity(plant_path, design_paths, grid: Grid, settle: float, tol: Tolerance, out, pair: bool = False,
                    insensitivity_out=None, correction: Correction | None = None) -> pd.DataFrame:
    """`rest2rest sensitivity`: the curves artefact over grid.parameters (the insensitivity widths
    in its metadata and, with insensitivity_out, as their own table), or with pair the map artefact
    over the two parameters of the grid; with a correction of moves > 0, of the corrected trials.
    Returns the widths (curves) or the map's table."""
    model = load_plant(plant_path)
    _check_settle(settle, model, grid.span)
    trial = corrected_trial(model, correction)
    designs = _designs(model, design_paths)
    inputs = {f"design:{d.name}": d.path for d in designs} | {"plant": plant_path}
    config = {"grid": asdict(grid), "settle": settle, "tolerance": asdict(tol), **correction_config(correction)}
    meta = {"model_plant": model.as_dict(), "xf": designs[0].meta["xf"], "dt": designs[0].meta["dt"],
            "designs": {d.name: {"N": d.meta["N"], "tf": d.meta["tf"]} for d in designs}, **config}
    prov = artefacts.provenance({"sensitivity": config}, inputs)
    if pair:
        if insensitivity_out is not None:
            raise Rest2restError("--insensitivity: the widths come from the curves, not from a map (--grid)")
        table = surface(model, designs, grid, settle, trial)
        artefacts.write(out, "sensitivity_map", table, meta, prov)
        return table
    table = curves(model, designs, grid, settle, trial)
    widths = insensitivity(table, tol)
    widths.insert(2, "N", [meta["designs"][n]["N"] for n in widths["design"]])
    widths.insert(3, "tf", [meta["designs"][n]["tf"] for n in widths["design"]])
    widths = widths[list(INSENSITIVITY_COLUMNS)]
    with artefacts.together():  # both or neither, on two paths
        artefacts.write(out, "sensitivity_curves", table, {**meta, "insensitivity": widths.to_dict(orient="records")},
                        prov)
        if insensitivity_out is not None:
            artefacts.write(insensitivity_out, "insensitivity", widths, meta, prov)
    return widths


def read_table(path, kind: str) -> artefacts.Artefact:
    """A sensitivity_curves, sensitivity_map or pareto artefact, checked for what its figure reads:
    every column (text where named, numeric elsewhere), at least one row, a square grid per design
    (map), and its metadata (tolerance; pareto: the minimax box and check_points)."""
    art = artefacts.read(path, kind)
    columns = {"sensitivity_curves": CURVE_COLUMNS, "sensitivity_map": MAP_COLUMNS, "pareto": PARETO_COLUMNS}[kind]
    f = art.frame
    missing = [c for c in columns if c not in f.columns]
    if missing:
        raise Rest2restError(f"{path}: {kind!r} artefact lacks column(s) {', '.join(missing)}")
    if f.empty:
        raise Rest2restError(f"{path}: {kind!r} artefact has no rows")
    for column in columns:
        text = column in ("design", "parameter", "parameter_x", "parameter_y")
        if text != (pd.api.types.is_object_dtype(f[column]) or pd.api.types.is_string_dtype(f[column])):
            raise Rest2restError(f"{path}: column {column!r} is not {'text' if text else 'numeric'} ({f[column].dtype})")
    if kind == "pareto":
        artefacts.require_meta(art, path, {"minimax": dict, "check_points": int})
        if not isinstance(art.meta["minimax"].get("box"), dict):
            raise Rest2restError(f"{path}: 'pareto' metadata minimax.box must be a mapping")
        return art
    artefacts.require_meta(art, path, {"tolerance": dict})
    tol = art.meta["tolerance"]
    if not all(isinstance(tol.get(k), (int, float)) and not isinstance(tol.get(k), bool) for k in ("position_pct", "energy")):
        raise Rest2restError(f"{path}: {kind!r} metadata tolerance must hold position_pct and energy, got {tol!r}")
    if kind == "sensitivity_map":
        for design, n in f.groupby("design").size().items():
            if round(math.sqrt(n)) ** 2 != n:
                raise Rest2restError(f"{path}: the map of {design} has {n} points, not a square grid")
    return art


# --------------------------------------------------------------------------- the time-robustness trade-off


PARETO_COLUMNS = ("design", "tf_factor", "N", "tf", "bound_rad", "worst_th1_err_pct", "worst_residual_energy",
                  "not_stopped", "check_points")


def box_outcomes(model: Plant, designs: list[tuple[np.ndarray, dict]], box: dict, points: int, settle: float,
                 trial=None) -> list[dict]:
    """The worst of each design's outcome (u N m, meta as batch_outcome's; trial: its corrected
    trial's) over a dense grid (points per axis) of the box, all designs open loop in one batch
    (outcomes): the largest |final error of disk 1| (% of xf), the largest residual vibration
    energy (J) among the points where disk 1 stopped for good, and how many points it did not."""
    axes = [np.linspace(-box[p], box[p], points) for p in sorted(box)]
    grid = np.array(np.meshgrid(*axes, indexing="ij")).reshape(len(box), -1)
    plants = scaled_plants(model, {p: 1.0 + grid[i] for i, p in enumerate(sorted(box))})
    worst = []
    for result in outcomes([(plants, u, meta) for u, meta in designs], settle, trial):
        energy = result["residual_vibration_energy"]
        worst.append({"worst_th1_err_pct": float(np.abs(result["th1_final_err_pct"]).max()),
                      "worst_residual_energy": float(np.nanmax(energy)) if np.isfinite(energy).any() else math.nan,
                      "not_stopped": int(np.isnan(energy).sum()), "check_points": int(grid.shape[1])})
    return worst


def box_outcome(model: Plant, u: np.ndarray, meta: dict, box: dict, points: int, settle: float, trial=None) -> dict:
    """box_outcomes of one design."""
    return box_outcomes(model, [(u, meta)], box, points, settle, trial)[0]


def run_pareto(plant_path, spec, mm, factors, points: int, settle: float, design_paths, out,
               correction: Correction | None = None) -> pd.DataFrame:
    """`rest2rest pareto`: per tf_factor the minimax design's LP bound and its worst case measured
    by the exact simulator on a dense grid over the box (with a correction of moves > 0: of its
    corrected trial); the given designs measured alike."""
    model = load_plant(plant_path)
    _check_settle(settle, model, max(mm.box.values()))
    check_box_points(points, mm.box)
    trial = corrected_trial(model, correction)
    factors = sorted({float(f) for f in factors})
    given = _designs(model, design_paths)
    rows, measured = [], [(d.u, d.meta) for d in given]
    for d in given:
        rows.append({"design": d.name, "tf_factor": math.nan, "N": d.meta["N"], "tf": d.meta["tf"], "bound_rad": math.nan})
    for factor in factors:
        made = lp.design(model, spec, Minimax(box=mm.box, scenarios=mm.scenarios, points=mm.points, tf_factor=factor))
        # The corrected trial redesigns the first move from the design's own settings (first_move).
        measured.append((made.u, {"dt": spec.dt, "xf": spec.xf, "N": made.N} if trial is None else lp.design_table(made)[1]))
        rows.append({"design": "minimax", "tf_factor": factor, "N": made.N, "tf": made.tf, "bound_rad": made.objective_value})
    worst = box_outcomes(model, measured, mm.box, points, settle, trial)  # every design in one batch
    table = pd.DataFrame([{**row, **w} for row, w in zip(rows, worst)])[list(PARETO_COLUMNS)]
    config = {"spec": asdict(spec), "minimax": asdict(mm), "factors": factors, "check_points": points, "settle": settle,
              **correction_config(correction)}
    artefacts.write(out, "pareto", table, {"model_plant": model.as_dict(), **config},
                    artefacts.provenance({"pareto": config}, {f"design:{d.name}": d.path for d in given} | {"plant": plant_path}))
    return table
