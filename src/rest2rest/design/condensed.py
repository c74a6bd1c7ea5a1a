"""The paper's route to a minimum-time design, kept as the benchmark baseline.

The condensed LP eliminates the states: its rows are dense Markov parameters of the sampled
design model, solved by scipy's linprog; the minimal N is found by plain bisection.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.optimize import linprog

from ..errors import Rest2restError
from ..plant import Plant
from .lp import sampled_model, state_index
from .spec import DesignSpec


def condensed_lp(plant: Plant, spec: DesignSpec, N: int) -> dict:
    """The paper's condensed LP in u only, as keyword arguments of scipy's linprog.

    x(j) = sum_{i<j} Ad^(j-1-i) Bd (u(i) - fc): a dense lower-triangular block of Markov
    parameters for the w1 rows and N dense columns for the terminal rows.
    """
    Ad, Bd, target = sampled_model(plant, spec)
    n = Ad.shape[0]
    markov = np.empty((N, n))  # markov[i] = Ad^i Bd
    markov[0] = Bd
    for i in range(1, N):
        markov[i] = Ad @ markov[i - 1]
    lag = np.arange(N)[:, None] - np.arange(N)[None, :]  # row j+1 (state x(j+1)), column i
    w1 = markov[:, state_index(n, "w1")]
    G = np.where(lag >= 0, w1[np.clip(lag, 0, None)], 0.0)  # w1(x(j+1)) = G[j] @ (u - fc)
    terminal = markov[::-1].T  # x(N+1) = terminal @ (u - fc)
    ub_rows = G[: N - 1]  # w1 of x(2..N) >= eps  ->  -G u <= -eps - G fc
    bounds = [(plant.fs + spec.epsilon, spec.umax)] + [(0.0, spec.umax)] * (N - 1)
    return {
        "c": np.zeros(N),
        "A_ub": -ub_rows,
        "b_ub": -spec.epsilon - ub_rows.sum(axis=1) * plant.fc,
        "A_eq": terminal,
        "b_eq": target + terminal.sum(axis=1) * plant.fc,
        "bounds": bounds,
        "method": "highs",
    }


def condensed_feasible(plant: Plant, spec: DesignSpec, N: int) -> bool:
    """Feasibility of the condensed LP through scipy.optimize.linprog (status 0 or 2)."""
    result = linprog(**condensed_lp(plant, spec, N))
    if result.status not in (0, 2):
        raise Rest2restError(f"design: linprog returned status {result.status} ({result.message}) for N = {N}")
    return result.status == 0


def plain_bisection(feasible: Callable[[int], bool], lo: int, hi: int) -> tuple[int, int]:
    """The paper's search: bisection on N between an infeasible lo and a feasible hi.

    Returns (N, number of LPs solved).
    """
    solves = 0
    while hi - lo > 1:
        mid = (lo + hi) // 2
        solves += 1
        if feasible(mid):
            hi = mid
        else:
            lo = mid
    return hi, solves
