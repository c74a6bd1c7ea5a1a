"""Statistics of a trial batch (the paper's Section 3 evidence) and the robust-vs-nonrobust comparison.

Works on any 'trials' artefact, simulated or from the rig: every figure is computed from the
columns a rig batch also has, `trial, t, u, th1, th2` (encoder positions, rad, on the nominal
tick grid t = j dt, s).  Velocities come from the encoder positions by central differences,
w(t_j) = (th(t_{j+1}) - th(t_{j-1})) / (2 dt) (one-sided at the ends), so their resolution is
one count / (2 dt): 0.077 rad/s at the rig's resolution (encoder.COUNTS_PER_REV) and dt = 5 ms.  Where a batch also holds the
true states (the sim backend: TRUE_COLUMNS), the same figures from the true states are added as
`*_true` columns (NaN for a rig batch).  In a simulated batch they decide the paper's claims, with
the encoder figure, what the rig would see, beside them (paper_table); a rig batch is judged on
its encoders alone.

Symbols (method.md): J1, J2 (kg m^2) and k (N m/rad) of the nominal plant the design used; xf
(rad) the target; tf = N dt (s) the design's final time.  Spring torque k |th1 - th2| (N m).
Residual energy E = 1/2 J1 w1^2 + 1/2 J2 w2^2 + 1/2 k (th1 - th2)^2 (J).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from . import artefacts
from .checks import check_samples
from .design.spec import LP_VARIANTS, VARIANTS
from .errors import Rest2restError

DISKS = (1, 2)
WHISKER = 1.5  # whiskers reach the most extreme sample within 1.5 IQR of the box (matplotlib, the paper)
GRID_TOL = 1e-9  # s: tolerance of the tick grid t = j dt
RIG_COLUMNS = ("trial", "t", "u", "th1", "th2")
# The simulator's true states that the sim-only `*_true` figures use (absent or NaN in a rig batch).
TRUE_COLUMNS = ("w1", "energy", "th1_true", "th2_true")
# The artefacts of one batch's statistics, results/stats/{variant}/{table}.parquet.
TABLES = ("positions", "outliers", "trials", "spring")
# "About" in the paper's claims, in percentage points of xf (or of the compared figure).
ABOUT_PP = 2.0


# --------------------------------------------------------------------------- the batch


def batch_matrices(art: artefacts.Artefact, path, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Check a trials batch and return t (n,) s, th1 and th2 (T, n) rad, and the true arrays (T, n)
    of TRUE_COLUMNS that the batch holds, all finite (a sim batch; none for a rig batch).

    Refuses, naming the file and what is wrong: missing columns or non-finite values, trial
    ids that are not 0..T-1, a trial count that differs from the metadata, unequal sample
    counts, and time grids that differ between trials or are not uniform at the design dt.
    Never drops a trial.
    """
    artefacts.require_columns(art, path, RIG_COLUMNS)
    f = art.frame.sort_values(["trial", "t"], kind="stable")
    ids = np.unique(f["trial"].to_numpy())
    if ids.size == 0:
        raise Rest2restError(f"{path}: the batch holds no trials")
    if not np.array_equal(ids, np.arange(ids.size)):
        missing = sorted(set(range(int(ids.max()) + 1)) - set(ids.tolist()))
        raise Rest2restError(f"{path}: trial ids are not 0..{ids.size - 1} (missing {missing[:5]}, ids {ids.min()}..{ids.max()})")
    count = art.meta.get("count")
    if count is not None and count != ids.size:
        raise Rest2restError(f"{path}: metadata count = {count} but the batch holds {ids.size} trials")
    sizes = f.groupby("trial").size().to_numpy()
    if np.any(sizes != sizes[0]):
        odd = int(np.flatnonzero(sizes != sizes[0])[0])
        raise Rest2restError(f"{path}: unequal sample counts: trial 0 has {sizes[0]}, trial {odd} has {sizes[odd]}")
    T, n = ids.size, int(sizes[0])
    t_all = f["t"].to_numpy(dtype=float).reshape(T, n)
    t = t_all[0]
    differ = np.flatnonzero(np.abs(t_all - t).max(axis=1) > GRID_TOL)
    if differ.size:
        raise Rest2restError(f"{path}: trial {differ[0]} has a different time grid from trial 0")
    if n < 3 or abs(t[0]) > GRID_TOL or np.abs(np.diff(t) - dt).max() > GRID_TOL:
        raise Rest2restError(f"{path}: time grid t is not uniform from 0 at the design dt = {dt:g} s")
    # The true states exist only in a simulated batch; a rig batch has the columns, all NaN.
    true = {c: f[c].to_numpy(dtype=float).reshape(T, n) for c in TRUE_COLUMNS
            if c in f.columns and np.isfinite(f[c].to_numpy(dtype=float)).all()}
    return t, f["th1"].to_numpy(dtype=float).reshape(T, n), f["th2"].to_numpy(dtype=float).reshape(T, n), true


def design_context(design: artefacts.Artefact, batch: artefacts.Artefact, design_path, batch_path) -> dict:
    """What the statistics need from the design: variant, dt, N, tf (s), xf (rad), the nominal plant."""
    variant = batch.meta.get("variant")
    if variant not in VARIANTS:
        raise Rest2restError(f"{batch_path}: metadata variant = {variant!r}; expected one of {', '.join(VARIANTS)}")
    if design.meta.get("variant") != variant:
        raise Rest2restError(f"{batch_path}: a {variant} batch, but {design_path} is the {design.meta.get('variant')} design")
    if batch.provenance.get("inputs", {}).get("profile") != artefacts.file_hash(design_path):
        raise Rest2restError(f"{batch_path}: the batch was not run with the profile of {design_path}")
    m = design.meta
    if batch.meta.get("nominal_plant") != m.get("plant"):
        raise Rest2restError(f"{batch_path}: run on another plant ({batch.meta.get('nominal_plant')}) than "
                             f"{design_path} was designed on ({m.get('plant')})")
    return {"variant": variant, "dt": m["dt"], "N": m["N"], "tf": m["tf"], "xf": m["xf"], "plant": m["plant"]}


def ringing_period(plant: dict) -> float:
    """Period (s) of disk 2 ringing on the spring about a stuck disk 1: 2 pi sqrt(J2 / k)."""
    return 2.0 * math.pi * math.sqrt(plant["J2"] / plant["k"])


# --------------------------------------------------------------------------- per sample, across trials


def box_stats(x: np.ndarray) -> dict[str, np.ndarray]:
    """Box-plot five-number summary of each column of x (trials, samples), plus mean, min, max.

    Quartiles by linear interpolation (numpy's default, as matplotlib); whisker ends are the most
    extreme samples within WHISKER IQR of the box; samples beyond them are outliers.
    """
    q1, med, q3 = np.percentile(x, [25, 50, 75], axis=0)
    iqr = q3 - q1
    lo_fence, hi_fence = q1 - WHISKER * iqr, q3 + WHISKER * iqr
    return {
        "q1": q1, "median": med, "q3": q3,
        "whisker_low": np.where(x >= lo_fence, x, np.inf).min(axis=0),
        "whisker_high": np.where(x <= hi_fence, x, -np.inf).max(axis=0),
        "mean": x.mean(axis=0), "min": x.min(axis=0), "max": x.max(axis=0),
        "n_outliers": ((x < lo_fence) | (x > hi_fence)).sum(axis=0),
    }


def outlier_rows(x: np.ndarray, t: np.ndarray, disk: int) -> pd.DataFrame:
    """Every outlier of box_stats(x): one row (disk, t, trial, th) per sample beyond the fences."""
    q1, q3 = np.percentile(x, [25, 75], axis=0)
    iqr = q3 - q1
    trial, j = np.nonzero((x < q1 - WHISKER * iqr) | (x > q3 + WHISKER * iqr))
    order = np.lexsort((trial, j))
    return pd.DataFrame({"disk": np.full(order.size, disk, dtype=np.int8), "t": t[j[order]],
                         "trial": trial[order].astype(np.int32), "th": x[trial[order], j[order]]})


def position_table(t: np.ndarray, th: dict[int, np.ndarray]) -> pd.DataFrame:
    """Per (disk, sample time): the box statistics of the disk's position across trials, rad."""
    parts = [pd.DataFrame({"disk": np.full(t.size, d, dtype=np.int8), "t": t, **box_stats(th[d])}) for d in DISKS]
    return pd.concat(parts, ignore_index=True)


def spring_torque(th1: np.ndarray, th2: np.ndarray, k: float) -> np.ndarray:
    """|spring torque| k |th1 - th2|, N m."""
    return k * np.abs(th1 - th2)


def spring_table(t: np.ndarray, torque: np.ndarray) -> pd.DataFrame:
    """Per sample time: max and mean |spring torque| across trials, N m (the paper's Figs. 9-10)."""
    return pd.DataFrame({"t": t, "max": torque.max(axis=0), "mean": torque.mean(axis=0)})


# --------------------------------------------------------------------------- per trial


def sign_changes(x: np.ndarray) -> np.ndarray:
    """Sign changes of each row's nonzero entries (zeros, e.g. a stuck disk, are skipped)."""
    out = np.zeros(x.shape[0], dtype=np.int64)
    for i, row in enumerate(np.sign(x)):
        nz = row[row != 0]
        out[i] = np.count_nonzero(nz[1:] != nz[:-1])
    return out


def time_to_rest(t: np.ndarray, th: np.ndarray, ss: np.ndarray, band: float, hold: float) -> np.ndarray:
    """Earliest t (s) after which th stays within band (rad) of ss to the record's end, NaN unless that
    stay lasts at least hold (s): a ringing disk passing through ss at the end is not at rest."""
    inside = np.abs(th - ss[:, None]) <= band
    stays = np.flip(np.logical_and.accumulate(np.flip(inside, axis=1), axis=1), axis=1)
    start = t[np.argmax(stays, axis=1)]
    return np.where(stays[:, -1] & (start <= t[-1] - hold + GRID_TOL), start, np.nan)


def time_stopped(t: np.ndarray, th: np.ndarray, hold: float) -> np.ndarray:
    """Earliest t (s) after which the encoder position th no longer changes, NaN unless it stays
    unchanged for at least hold (s) to the record's end."""
    moving = np.diff(th, axis=1) != 0
    last = np.where(moving.any(axis=1), moving.shape[1] - 1 - np.argmax(moving[:, ::-1], axis=1), -1)
    start = t[last + 1]
    return np.where(start <= t[-1] - hold + GRID_TOL, start, np.nan)


def trial_table(t, th1, th2, true: dict, ctx: dict, rest_band: float) -> pd.DataFrame:
    """One row per trial: steady state and its error, residual energy and vibration, rest, reversals.

    - th1_ss, th2_ss (rad): mean position over the record's last ringing period 2 pi sqrt(J2/k),
      which averages disk 2's residual ringing out; err1_pct, err2_pct = 100 (th_ss - xf) / xf.
    - residual_energy (J): E at t = tf from encoder positions and central-difference velocities.
    - residual_vibration (rad): max |th2 - th2_ss| for t >= tf.
    - time_to_rest (s): from t = 0, the earliest time after which disk 1 no longer moves (its
      encoder count is constant) and both disks stay within rest_band (rad) of their steady
      state; NaN if that does not last at least the record's last ringing period (not at rest
      within the record).
    - w1_sign_changes: reversals of disk 1, sign changes of its nonzero encoder steps.
    - max_spring_torque (N m): max over the record of k |th1 - th2|.
    - disk1_last_step (s): the time of disk 1's last encoder step (0 if it never moved), and
      ringing_at_end (rad): max |th2 - th2_ss| over the record's last ringing period; they say why
      a trial is not at rest (disk 1 still moving, or disk 2 still ringing beyond rest_band).
    - Sim only (NaN for a rig batch), the same figures from the simulator's true states:
      residual_energy_true, w1_sign_changes_true (true velocity), th1_ss_true, th2_ss_true,
      err1_pct_true, err2_pct_true, residual_vibration_true, max_spring_torque_true.
    """
    p, dt, xf, tf = ctx["plant"], ctx["dt"], ctx["xf"], ctx["tf"]
    window = t >= t[-1] - ringing_period(p) + GRID_TOL
    if t[-1] - tf < ringing_period(p) - GRID_TOL:
        raise Rest2restError(f"the record ends {t[-1] - tf:.3f} s after tf; the steady state needs one ringing "
                             f"period 2 pi sqrt(J2/k) = {ringing_period(p):.3f} s after it")
    ss1, ss2 = th1[:, window].mean(axis=1), th2[:, window].mean(axis=1)
    j = int(np.searchsorted(t, tf - GRID_TOL))
    w1, w2 = np.gradient(th1, dt, axis=1)[:, j], np.gradient(th2, dt, axis=1)[:, j]
    energy = 0.5 * p["J1"] * w1**2 + 0.5 * p["J2"] * w2**2 + 0.5 * p["k"] * (th1[:, j] - th2[:, j]) ** 2
    hold = ringing_period(p)
    rest = np.maximum.reduce([time_stopped(t, th1, hold), time_to_rest(t, th1, ss1, rest_band, hold),
                              time_to_rest(t, th2, ss2, rest_band, hold)])  # NaN (not at rest) stays NaN
    T = th1.shape[0]
    moved = np.diff(th1, axis=1) != 0
    last_step = np.where(moved.any(axis=1), t[moved.shape[1] - np.argmax(moved[:, ::-1], axis=1)], 0.0)
    nan = np.full(T, np.nan)
    if "th1_true" in true and "th2_true" in true:
        tt1, tt2 = true["th1_true"], true["th2_true"]
        tss1, tss2 = tt1[:, window].mean(axis=1), tt2[:, window].mean(axis=1)
        true_figures = {"th1_ss_true": tss1, "th2_ss_true": tss2,
                        "err1_pct_true": 100.0 * (tss1 - xf) / xf, "err2_pct_true": 100.0 * (tss2 - xf) / xf,
                        "residual_vibration_true": np.abs(tt2[:, j:] - tss2[:, None]).max(axis=1),
                        "max_spring_torque_true": spring_torque(tt1, tt2, p["k"]).max(axis=1)}
    else:
        true_figures = {c: nan for c in ("th1_ss_true", "th2_ss_true", "err1_pct_true", "err2_pct_true",
                                         "residual_vibration_true", "max_spring_torque_true")}
    table = pd.DataFrame({
        "trial": np.arange(T, dtype=np.int32),
        "th1_ss": ss1, "th2_ss": ss2,
        "err1_pct": 100.0 * (ss1 - xf) / xf, "err2_pct": 100.0 * (ss2 - xf) / xf,
        "residual_energy": energy,
        "residual_energy_true": true["energy"][:, j] if "energy" in true else np.full(T, np.nan),
        "residual_vibration": np.abs(th2[:, j:] - ss2[:, None]).max(axis=1),
        "time_to_rest": rest,
        "w1_sign_changes": sign_changes(np.diff(th1, axis=1)),
        "w1_sign_changes_true": sign_changes(true["w1"]).astype(float) if "w1" in true else np.full(T, np.nan),
        "max_spring_torque": spring_torque(th1, th2, p["k"]).max(axis=1),
        "disk1_last_step": last_step,
        "ringing_at_end": np.abs(th2[:, window] - ss2[:, None]).max(axis=1),
        **true_figures,
    })
    infinite = np.argwhere(np.isinf(table.to_numpy(dtype=float)))  # NaN has a meaning here (not at rest); inf none
    if infinite.size:
        row, column = infinite[0]
        raise Rest2restError(f"trial {row}: {table.columns[column]} overflows to infinity (positions off any scale)")
    return table


def correction_table(meta: dict, xf: float) -> pd.DataFrame:
    """A corrected batch's per-trial figures from its trial table (trials.correction): moves_used
    (corrections made); total_time (s), when disk 1 stuck after its last move (NaN if it did not
    stick: the time to rest of the record then says more); for each move m (0 = the first)
    err1_move{m}_pct and err1_move{m}_pct_true, disk 1's landing after it, 100 (th1 - xf) / xf from
    the encoder (refined by the ringing fit's offset only where the next move was designed from
    it) and from the true state (NaN when the move was not made or disk 1 did not stick);
    stopped: why the trial stopped correcting."""
    rows = meta["trial_table"]
    columns: dict = {"moves_used": np.array([len(r["moves"]) - 1 for r in rows], dtype=np.int32),
                     "total_time": np.array([r["moves"][-1].get("stuck", np.nan) for r in rows], dtype=float)}
    for m in range(meta["correction"]["moves"] + 1):
        for key, suffix in (("landing", ""), ("landing_true", "_true")):
            columns[f"err1_move{m}_pct{suffix}"] = np.array(
                [100.0 * (r["moves"][m][key] - xf) / xf if m < len(r["moves"]) and key in r["moves"][m] else np.nan
                 for r in rows])
    columns["stopped"] = [r["stopped"] for r in rows]
    return pd.DataFrame(columns)


def extreme_trials(trials: pd.DataFrame) -> dict:
    """Per disk, the trials with the largest and smallest |steady-state error| (the paper's picks)."""
    out = {}
    for d in DISKS:
        err = trials[f"err{d}_pct"].abs().to_numpy()
        out[f"disk{d}"] = {"worst": int(np.argmax(err)), "best": int(np.argmin(err))}
    return out


def not_at_rest(trials: pd.DataFrame) -> list[int]:
    """Trials left out of the time-to-rest summary: not within the rest band by the record's end."""
    return trials.loc[trials["time_to_rest"].isna(), "trial"].astype(int).tolist()


# --------------------------------------------------------------------------- comparison


def bootstrap_difference(a: np.ndarray, b: np.ndarray, stat, samples: int, seed) -> dict:
    """stat(b) - stat(a) and its 95 % percentile-bootstrap CI, and the same as % of stat(a).

    a and b are independent samples (trials of two batches), each resampled with replacement;
    stat maps an array (B, n) to (B,); seed is an int or a numpy SeedSequence.
    """
    rng = np.random.default_rng(seed)
    ra = a[rng.integers(0, a.size, (samples, a.size))]
    rb = b[rng.integers(0, b.size, (samples, b.size))]
    sa, sb = stat(ra), stat(rb)
    point_a, point_b = stat(a[None, :])[0], stat(b[None, :])[0]
    diff = sb - sa
    with np.errstate(divide="ignore", invalid="ignore"):  # relative to a zero figure: inf/NaN, stated as n/a
        rel, point_rel = 100.0 * (sb / sa - 1.0), 100.0 * (point_b / point_a - 1.0)
    return {
        "nonrobust": float(point_a), "robust": float(point_b), "difference": float(point_b - point_a),
        "ci_low": float(np.percentile(diff, 2.5)), "ci_high": float(np.percentile(diff, 97.5)),
        "relative_pct": float(point_rel),
        "relative_ci_low": float(np.percentile(rel, 2.5)), "relative_ci_high": float(np.percentile(rel, 97.5)),
    }


def _std(x: np.ndarray) -> np.ndarray:
    return x.std(axis=1, ddof=1) if x.shape[1] > 1 else np.zeros(x.shape[0])


def _mean(x: np.ndarray) -> np.ndarray:
    return x.mean(axis=1)


# (name, trial-table column, statistic, unit, what)
COMPARED = (
    ("steady_state_error_spread", "err1_pct", _std, "pp of xf", "std across trials of disk 1's steady-state error"),
    ("max_spring_torque", "max_spring_torque", _mean, "N m", "mean across trials of each trial's max k |th1 - th2|"),
    ("residual_energy", "residual_energy", _mean, "J", "mean across trials of the energy at tf"),
    ("residual_vibration", "residual_vibration", _mean, "rad", "mean across trials of disk 2's max |th2 - th2_ss| after tf"),
)


ENCODER, TRUE_STATES, DESIGN = "encoder", "true states", "design"  # what a figure is measured on


def has_true_states(trials: pd.DataFrame) -> bool:
    """Whether a trial table holds the simulator's true-state figures (a sim batch, not a rig batch)."""
    return all(c in trials.columns and trials[c].notna().all() for c in ("w1_sign_changes_true", "err1_pct_true"))


def comparison_table(trials: dict[str, pd.DataFrame], samples: int, seed: int) -> pd.DataFrame:
    """Robust minus nonrobust for each COMPARED figure, with bootstrap 95 % CIs (each quantity its own stream).

    Every quantity is measured on the encoders (`measured_on` "encoder", what a rig batch has); when
    both batches are simulated it is also measured on the true states ("true states", from the
    `*_true` columns), with the same resamples of the trials, so the two rows differ only in what
    they are measured on.
    """
    rows = []
    streams = np.random.SeedSequence(seed).spawn(len(COMPARED))
    sim = all(has_true_states(trials[v]) for v in LP_VARIANTS)
    for (name, column, stat, unit, what), stream in zip(COMPARED, streams):
        for basis, col in ((ENCODER, column), (TRUE_STATES, f"{column}_true")):
            if basis == TRUE_STATES and not (sim and all(col in trials[v].columns for v in LP_VARIANTS)):
                continue
            a, b = (trials[v][col].to_numpy(dtype=float) for v in LP_VARIANTS)
            rows.append({"quantity": name, "measured_on": basis, "unit": unit, "definition": what,
                         **bootstrap_difference(a, b, stat, samples, stream)})
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------- the paper's claims


def _range(trials: pd.DataFrame, column: str) -> tuple[float, float]:
    return float(trials[column].min()), float(trials[column].max())


def _ci(row, relative: bool) -> str:
    """A compared figure's difference and its 95 % CI, relative (%) or absolute (pp of xf)."""
    if relative:
        return f"{row['relative_pct']:+.1f} % [{row['relative_ci_low']:+.1f}, {row['relative_ci_high']:+.1f}]"
    return f"{row['difference']:+.1f} pp [{row['ci_low']:+.1f}, {row['ci_high']:+.1f}]"


def paper_table(trials: dict[str, pd.DataFrame], comparison: pd.DataFrame, designs: dict[str, dict]) -> pd.DataFrame:
    """Each claim of method.md (section 8, "Numbers the paper reports") next to this run's figure.

    A claim is decided on what its `measured_on` says: in a simulated batch on the simulator's true
    states (the `*_true` figures and the comparison's "true states" rows), with the encoder's
    figure, what a rig would see, beside it in `encoder`; in a rig batch on the encoders alone
    (`encoder` empty); the final time on the design. `holds` applies the stated criterion;
    "about" allows ABOUT_PP percentage points.
    """
    nr, rb = trials["nonrobust"], trials["robust"]
    sim = has_true_states(nr) and has_true_states(rb)
    basis, decide = (TRUE_STATES, "_true") if sim else (ENCODER, "")
    cmp = comparison.set_index(["quantity", "measured_on"])
    xf, dt, tf = designs["nonrobust"]["xf"], designs["nonrobust"]["dt"], designs["nonrobust"]["tf"]
    a = ABOUT_PP

    def shown(figure):
        """figure(suffix) on the deciding basis, and on the encoders beside it (sim batches only)."""
        return figure(decide), figure("") if sim else ""

    def end_range(frame):
        def figure(suffix):
            lo, hi = _range(frame, f"err1_pct{suffix}")
            return f"{xf * (1 + lo / 100):.3f} to {xf * (1 + hi / 100):.3f} rad ({lo:+.1f} % to {hi:+.1f} %)"
        return figure

    def reversing(suffix):
        return int((nr[f"w1_sign_changes{suffix}"] > 0).sum())

    def vibration(suffix):
        v = float(nr[f"residual_vibration{suffix}"].median())
        return f"median amplitude {v * 1e3:.1f} mrad ({100 * v / xf:.1f} % of xf)"

    def compared(name, relative):
        def figure(suffix):
            row = cmp.loc[(name, TRUE_STATES if suffix else ENCODER)]
            if relative:
                return _ci(row, True)
            return f"std of err1 {row['robust']:.1f} vs {row['nonrobust']:.1f} pp, difference {_ci(row, False)}"
        return figure

    lo, hi = _range(nr, f"err1_pct{decide}")
    rlo, rhi = _range(rb, f"err1_pct{decide}")
    vib_nr = float(nr[f"residual_vibration{decide}"].median())
    spread = cmp.loc[("steady_state_error_spread", basis)]
    torque = cmp.loc[("max_spring_torque", basis)]
    vib = cmp.loc[("residual_vibration", basis)]
    rows = [
        ("nonrobust design final time tf = 0.572 s", DESIGN, f"tf = {tf:.3f} s", "",
         "within one sample dt of 0.572 s", abs(tf - 0.572) <= dt + GRID_TOL),  # in floats abs(0.574 - 0.572) > 0.002
        ("nonrobust: steady-state th1 from 0.9 to 1.2 rad (-10 % to +20 %)", basis, *shown(end_range(nr)),
         f"every trial within -10 % to +20 % (±{a:g} pp)", lo >= -10 - a and hi <= 20 + a),
        ("nonrobust: occasional sign changes of w1", basis,
         *shown(lambda suffix: f"{reversing(suffix)} of {len(nr)} trials reverse"),
         "at least one trial, at most half", 1 <= reversing(decide) <= len(nr) / 2),
        ("nonrobust: visible residual vibration after tf", basis, *shown(vibration),
         "median amplitude >= 1 % of xf", vib_nr >= 0.01 * xf),
        ("robust: steady-state error within about ±10 %", basis,
         *shown(lambda suffix: "{:+.1f} % to {:+.1f} %".format(*_range(rb, f"err1_pct{suffix}"))),
         f"every trial within ±10 % (±{a:g} pp)", max(-rlo, rhi) <= 10 + a),
        ("robust: trajectories closer together", basis, *shown(compared("steady_state_error_spread", False)),
         "95 % CI of the spread difference below 0", spread["ci_high"] < 0),
        ("robust: maximum spring torque about 20 % lower", basis, *shown(compared("max_spring_torque", True)),
         f"-20 % ± {5 * a:g} pp", abs(torque["relative_pct"] + 20) <= 5 * a),
        ("robust: less residual vibration after tf", basis, *shown(compared("residual_vibration", True)),
         "95 % CI of the difference below 0", vib["ci_high"] < 0),
    ]
    return pd.DataFrame(rows, columns=["claim", "measured_on", "this_run", "encoder", "criterion", "holds"])


# --------------------------------------------------------------------------- stages


def _prov_config(rest_band: float) -> dict:
    return {"statistics": {"rest_band": rest_band}}


def run_statistics(trials_path, design_path, rest_band: float, out: dict[str, Path]) -> pd.DataFrame:
    """`rest2rest statistics`: the four statistics artefacts of one batch (out maps table -> path).

    Tables: positions (box stats per disk and t), outliers, trials (per trial), spring (over t).
    Everything is computed before anything is written, so bad input leaves no artefact.
    """
    if not (isinstance(rest_band, (int, float)) and 0 < rest_band < math.inf):
        raise Rest2restError(f"--rest-band: must be a positive number of rad, got {rest_band!r}")
    batch = artefacts.read(trials_path, "trials")
    design = artefacts.read(design_path, "design")
    ctx = design_context(design, batch, design_path, trials_path)
    t, th1, th2, true = batch_matrices(batch, trials_path, ctx["dt"])
    try:
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused by trial_table, in one line
            per_trial = trial_table(t, th1, th2, true, ctx, rest_band)
    except Rest2restError as exc:
        raise Rest2restError(f"{trials_path}: {exc}") from None
    if "correction" in batch.meta:
        per_trial = pd.concat([per_trial, correction_table(batch.meta, ctx["xf"])], axis=1)
    th = {1: th1, 2: th2}
    tables = {
        "positions": ("position_stats", position_table(t, th)),
        "outliers": ("outliers", pd.concat([outlier_rows(th[d], t, d) for d in DISKS], ignore_index=True)),
        "trials": ("trial_stats", per_trial),
        "spring": ("spring_stats", spring_table(t, spring_torque(th1, th2, ctx["plant"]["k"]))),
    }
    meta = {**ctx, "count": int(th1.shape[0]), "backend": batch.meta.get("backend"), "rest_band": rest_band,
            "steady_window": ringing_period(ctx["plant"]), "extreme_trials": extreme_trials(per_trial),
            "not_at_rest": not_at_rest(per_trial)}
    prov = artefacts.provenance(_prov_config(rest_band), {"trials": trials_path, "design": design_path})
    with artefacts.together(Path(next(iter(out.values()))).parent):
        for name, (kind, frame) in tables.items():
            artefacts.write(out[name], kind, frame, meta, prov)
    return per_trial


def read_trial_stats(paths) -> dict[str, tuple[artefacts.Artefact, Path]]:
    """trial_stats artefacts by variant; refuses a duplicate or a missing variant."""
    found: dict[str, tuple[artefacts.Artefact, Path]] = {}
    for path in paths:
        art = artefacts.read(path, "trial_stats")
        variant = art.meta.get("variant")
        if variant in found:
            raise Rest2restError(f"{path}: a second {variant} batch (first: {found[variant][1]})")
        found[variant] = (art, Path(path))
    missing = [v for v in LP_VARIANTS if v not in found]
    if missing:
        raise Rest2restError(f"the comparison needs both variants; no trial statistics of {', '.join(missing)} given")
    return found


def run_comparison(stats_paths, samples: int, seed: int, out_comparison, out_paper) -> tuple[pd.DataFrame, pd.DataFrame]:
    """`rest2rest compare`: the comparison and paper-claims artefacts from both variants' trial statistics."""
    try:
        check_samples(samples)
    except Rest2restError as exc:
        raise Rest2restError(f"--{exc}") from None
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise Rest2restError(f"--seed: must be an integer >= 0, got {seed!r}")
    found = read_trial_stats(stats_paths)
    trials = {v: found[v][0].frame for v in LP_VARIANTS}
    comparison = comparison_table(trials, samples, seed)
    paper = paper_table(trials, comparison, {v: found[v][0].meta for v in LP_VARIANTS})
    config = {"statistics": {"bootstrap": {"samples": samples, "seed": seed}}}
    prov = artefacts.provenance(config, {v: found[v][1] for v in LP_VARIANTS})
    meta = {"samples": samples, "seed": seed, "count": {v: len(trials[v]) for v in LP_VARIANTS}}
    with artefacts.together():
        artefacts.write(out_comparison, "comparison", comparison, meta, prov)
        artefacts.write(out_paper, "paper_claims", paper, {**meta, "about_pp": ABOUT_PP}, prov)
    return comparison, paper
