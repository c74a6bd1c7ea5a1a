"""Benchmark of the minimum-time design: our sparse LP and guided search against the paper's
condensed LP and plain bisection (`rest2rest bench design`)."""

from __future__ import annotations

import statistics
from pathlib import Path

import pandas as pd

from ..design.condensed import condensed_feasible, plain_bisection
from ..design.lp import design, lower_bound_samples
from ..design.spec import LP_VARIANTS, DesignSpec
from ..plant import TABLE1, Plant
from . import timed, write_benchmark


def baseline_search(plant: Plant, spec: DesignSpec) -> tuple[int, int]:
    """The paper's route: the condensed LP through scipy linprog, plain bisection on N.

    Bisection runs between the rigid-body bound (infeasible) and the first of twice, four
    times ... that bound which is feasible.  Returns (N, number of LPs solved).
    """
    feasible = lambda n: condensed_feasible(plant, spec, n)  # noqa: E731
    lo = lower_bound_samples(plant, spec)
    hi, solves = 2 * lo, 1
    while not feasible(hi):
        lo, hi, solves = hi, 2 * hi, solves + 1
    N, more = plain_bisection(feasible, lo, hi)
    return N, solves + more


# Repeats of a timing while their total stays under REPEAT_BUDGET s: the median of a few runs of a
# 50 ms design, one run of a minute's.
REPEATS, REPEAT_BUDGET = 5, 2.0


def median_timed(fn):
    """(fn(), the median seconds of up to REPEATS runs of it, the runs): runs are added while their
    total stays under REPEAT_BUDGET s, so a busy machine's one slow run does not make the figure."""
    result, seconds = timed(fn)
    times = [seconds]
    while len(times) < REPEATS and sum(times) * (len(times) + 1) / len(times) < REPEAT_BUDGET:
        times.append(timed(fn)[1])
    return result, statistics.median(times), len(times)


def design_benchmark(dts=(0.005, 0.001, 0.0005), fine_dts=(0.0001,), umax=0.6) -> pd.DataFrame:
    """Full min-time search of both LP variants (the condensed baseline knows no other): ours
    (sparse LP, highspy, guided parallel search, plus the secondary-objective solve) against the
    baseline, and ours alone at fine_dts, where the dense baseline does not fit in time or memory."""
    rows = []
    for dt in (*dts, *fine_dts):
        for variant in LP_VARIANTS:
            spec = DesignSpec(variant=variant, dt=dt, umax=umax, xf=1.0, epsilon=1e-3)
            ours, t_ours, runs = median_timed(lambda: design(TABLE1, spec))
            row = {
                "dt_s": dt,
                "variant": variant,
                "N": ours.N,
                "tf_s": ours.tf,
                "ours_s": t_ours,
                "ours_lp_solves": ours.lp_solves,
                "runs": runs,
                "baseline_N": None,
                "baseline_s": None,
                "baseline_lp_solves": None,
                "speedup": None,
            }
            if dt in dts:
                (n_base, solves), t_base, _ = median_timed(lambda: baseline_search(TABLE1, spec))
                row.update(baseline_N=n_base, baseline_s=t_base, baseline_lp_solves=solves, speedup=t_base / t_ours)
            rows.append(row)
    return pd.DataFrame(rows)


def write_design_benchmark(table: pd.DataFrame, out: str | Path) -> None:
    write_benchmark(table, out, "Minimum-time LP design benchmark",
                    "Plant: Table 1, Umax 0.6 N m, xf 1 rad, eps 1e-3.\n\n"
                    "ours: highspy; up to 400 samples the LPs with the states eliminated (the search's phase-1 LPs "
                    "one dense model per capacity shared by the two slots, each slot its own solver, the horizon set by "
                    "bounds, hot-started dual simplex; the objective LP "
                    "by primal simplex), above that banded (states as variables) by interior point.  The search two "
                    "phase-1 LPs at a time, opened at the minimal tf extrapolated from the phase-1 violations at "
                    "5 x dt (2 x dt at 5 ms), with the secondary-objective LP at that guess solved beside the first "
                    "round in place of its phase-1 LP there.  baseline: the paper's condensed LP through "
                    "scipy.optimize.linprog(method='highs'), plain bisection on N from the rigid-body bound.  "
                    "ours_s, baseline_s: wall time in-process, each the median of up to 5 runs while they total "
                    "under 2 s (runs: ours').  speedup = baseline_s / ours_s.  Empty baseline cells: not run "
                    "(dense N x N too large).")
