"""Benchmark of the minimax LP: its size and solve time per N for 5, 9 and 17 scenarios at dt 5 and
1 ms, against the nonrobust LP at the same N (`rest2rest bench minimax`)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pandas as pd

from ..design.lp import _solve, min_samples, sparse_lp
from ..design.minimax import Minimax, minimax_lp, scenario_plants
from ..design.spec import DesignSpec
from ..plant import TABLE1
from . import timed, write_benchmark

# 5: the default box's vertices and the nominal; 9: its 3 x 3 grid; 17: all four boxed, vertices.
CASES = (("k, fc vertices", Minimax(box={"k": 0.1, "fc": 0.05}, scenarios="vertices")),
         ("k, fc grid 3 x 3", Minimax(box={"k": 0.1, "fc": 0.05}, scenarios="grid")),
         ("k, fc, J1, J2 vertices", Minimax(box={"k": 0.1, "fc": 0.05, "J1": 0.05, "J2": 0.05}, scenarios="vertices")))


def minimax_benchmark(dts=(0.005, 0.001)) -> pd.DataFrame:
    """One row per (dt, scenario set): the LP's rows, columns, nonzeros and solve time at the
    nonrobust minimal N, beside the nonrobust objective LP's at that N."""
    rows = []
    for dt in dts:
        spec = DesignSpec(variant="minimax", dt=dt, umax=0.6, xf=1.0)
        N, _, _ = min_samples(TABLE1, replace(spec, variant="nonrobust"))
        base = sparse_lp(TABLE1, replace(spec, variant="nonrobust"), N, objective=True)
        (status, _), base_s = timed(lambda: _solve(base))
        for name, mm in CASES:
            lp = minimax_lp(TABLE1, scenario_plants(TABLE1, mm), spec, N)
            (status, _), lp_s = timed(lambda: _solve(lp))
            rows.append({"dt_s": dt, "scenarios": name, "S": len(scenario_plants(TABLE1, mm)), "N": N,
                         "rows": lp.num_row_, "cols": lp.num_col_, "nonzeros": len(lp.a_matrix_.value_),
                         "status": status, "solve_s": lp_s, "nonrobust_solve_s": base_s, "ratio": lp_s / base_s})
    return pd.DataFrame(rows)


def write_minimax_benchmark(table: pd.DataFrame, out: str | Path) -> None:
    write_benchmark(table, out, "Minimax LP benchmark",
                    "Plant: Table 1, Umax 0.6 N m, xf 1 rad, eps 1e-3; N: the nonrobust design's minimal N at that dt.  "
                    "The scenario LP (every scenario's states as variables, sparse, highspy interior point) "
                    "against the nonrobust objective LP at the same N, solved in the same run.  ratio = solve_s / "
                    "nonrobust_solve_s.")
