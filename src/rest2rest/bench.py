"""Benchmarks: measured side by side against a baseline in the same run, written to files."""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

import pandas as pd

from . import design as lp
from .plant import Plant

# Table 1 of the paper, beta = 0 (the design model ignores it).
TABLE1 = Plant(J1=0.00214, J2=0.01129, k=1.585, fc=0.1190, fs=0.25, beta=0.0)


def _timed(fn):
    start = time.perf_counter()
    result = fn()
    return result, time.perf_counter() - start


def baseline_search(plant: Plant, spec: lp.DesignSpec) -> tuple[int, int]:
    """The paper's route: the condensed LP through scipy linprog, plain bisection on N.

    Bisection runs between the rigid-body bound (infeasible) and the first of twice, four
    times ... that bound which is feasible.  Returns (N, number of LPs solved).
    """
    feasible = lambda n: lp.condensed_feasible(plant, spec, n)  # noqa: E731
    lo = lp.lower_bound_samples(plant, spec)
    hi, solves = 2 * lo, 1
    while not feasible(hi):
        lo, hi, solves = hi, 2 * hi, solves + 1
    N, more = lp.plain_bisection(feasible, lo, hi)
    return N, solves + more


def design_benchmark(dts=(0.005, 0.001, 0.0005), fine_dts=(0.0001,), umax=0.6) -> pd.DataFrame:
    """Full min-time search, both variants: ours (sparse LP, highspy, guided parallel
    search, plus the secondary-objective solve) against the baseline, and ours alone at
    fine_dts, where the dense baseline does not fit in time or memory."""
    rows = []
    for dt in (*dts, *fine_dts):
        for variant in lp.VARIANTS:
            spec = lp.DesignSpec(variant, dt, umax, 1.0, 1e-3)
            ours, t_ours = _timed(lambda: lp.design(TABLE1, spec))
            row = {
                "dt_s": dt,
                "variant": variant,
                "N": ours.N,
                "tf_s": ours.tf,
                "ours_s": t_ours,
                "ours_lp_solves": ours.lp_solves,
                "baseline_N": None,
                "baseline_s": None,
                "baseline_lp_solves": None,
                "speedup": None,
            }
            if dt in dts:
                (n_base, solves), t_base = _timed(lambda: baseline_search(TABLE1, spec))
                row.update(baseline_N=n_base, baseline_s=t_base, baseline_lp_solves=solves, speedup=t_base / t_ours)
            rows.append(row)
    return pd.DataFrame(rows)


def write_benchmark(table: pd.DataFrame, out: str | Path, title: str, text: str) -> None:
    """A benchmark's markdown file `out`: title, the machine it ran on, text, the table; a CSV copy beside it."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(out.with_suffix(".csv"), index=False, float_format="%.6g")
    machine = (f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
               f"Python {platform.python_version()}.")
    out.write_text(f"# {title}\n\n{machine}  {text}\n\n" + table.to_markdown(index=False, floatfmt=".4g") + "\n")


def write_design_benchmark(table: pd.DataFrame, out: str | Path) -> None:
    write_benchmark(table, out, "Minimum-time LP design benchmark",
                    "Plant: Table 1, Umax 0.6 N m, xf 1 rad, eps 1e-3.\n\n"
                    "ours: sparse LP (states as variables) through highspy; the search two LPs at a time, "
                    "opened at the minimal tf extrapolated from the phase-1 violations at 5 x dt, with the "
                    "secondary-objective LP at that guess solved beside the first round.  baseline: the paper's condensed LP through "
                    "scipy.optimize.linprog(method='highs'), plain bisection on N from the rigid-body bound.  "
                    "speedup = baseline_s / ours_s.  Empty baseline cells: not run (dense N x N too large).")
