"""The minimax design: one input that is as good as it can be over a box of model errors.

Given relative errors e_p <= box[p] of some of k, fc, J1, J2 (fs scales with fc), and scenario
plants in the box (its vertices and the nominal, or a grid), the LP finds u, one sample per dt,
that minimises the worst terminal error over the scenarios,

    min t  s.t.  for every scenario s:  |th1_s(N+1) - xf|, |th2_s(N+1) - xf| <= t,
                                        |w1_s(N+1)| / omega, |w2_s(N+1)| / omega <= t,
                 w1_s(j) >= eps, j = 2..N (no reversal while it slides),
                 u(1) >= max_s fs_s + eps (breakaway in every scenario),  0 <= u <= Umax,

each scenario on its own sliding model (with the plant's damping beta, exact ZOH), its states kept as LP
variables in the modal, scaled coordinates of the nominal LP (banded, sparse, HiGHS interior
point).  A velocity error counts as the amplitude w / omega it rings with at the flexible mode's
frequency omega of the model plant: the energy of the mode, 1/2 J w^2 = 1/2 J omega^2 a^2, so
angles and velocities are weighed alike.  t (rad) is the LP's bound; the exact simulator, which
sees a perturbed plant stick, is the judge (`rest2rest pareto`).

Time is a knob: N = ceil(tf_factor N_min), N_min the nonrobust design's minimal N.  The terminal
state of no scenario is imposed, so the LP is feasible unless no-reversal cannot hold in every
scenario at that N (then it says so).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from ..errors import Rest2restError
from ..plant import Plant, design_matrices, scaled_plants, zoh
from .spec import DesignSpec

if TYPE_CHECKING:
    import highspy

BOX_PARAMETERS = ("k", "fc", "J1", "J2")
MEAN_WEIGHT = 0.1  # of the mean scenario error beside the worst, in the LP's cost
SCENARIOS = ("vertices", "grid")
MAX_SCENARIOS = 81  # scenarios of one LP (3 points on 4 parameters, 9 on 2): 17 take 2.6 s at dt 1 ms, growing faster than linearly


@dataclass(frozen=True)
class Minimax:
    """The box (parameter -> largest relative error, in (0, 1)), the scenarios (its vertices plus the
    nominal, or a grid of `points` per axis, odd) and the time factor tf_factor >= 1."""

    box: dict = field(default_factory=lambda: {"k": 0.1, "fc": 0.05})
    scenarios: str = "grid"
    points: int = 3
    tf_factor: float = 1.1

    def __post_init__(self) -> None:
        if not isinstance(self.box, dict) or not self.box:
            raise Rest2restError(f"design.minimax.box: expected parameter: relative error pairs of "
                                 f"{', '.join(BOX_PARAMETERS)}, got {self.box!r}")
        for name, value in self.box.items():
            if name not in BOX_PARAMETERS:
                raise Rest2restError(f"design.minimax.box: {name!r} is not one of {', '.join(BOX_PARAMETERS)}")
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < 1:
                raise Rest2restError(f"design.minimax.box.{name}: must be a relative error in (0, 1), got {value!r}")
        if self.scenarios not in SCENARIOS:
            raise Rest2restError(f"design.minimax.scenarios: must be one of {', '.join(SCENARIOS)}, got {self.scenarios!r}")
        if isinstance(self.points, bool) or not isinstance(self.points, int) or self.points < 3 or self.points % 2 == 0:
            raise Rest2restError(f"design.minimax.points: must be an odd integer >= 3, got {self.points!r}")
        if self.scenarios == "grid" and self.points ** len(self.box) > MAX_SCENARIOS:
            raise Rest2restError(f"design.minimax.points: {self.points} points on each of the {len(self.box)} boxed "
                                 f"parameters make {self.points ** len(self.box)} scenarios, more than the {MAX_SCENARIOS} "
                                 "one LP is solved with in minutes (bench minimax)")
        if isinstance(self.tf_factor, bool) or not isinstance(self.tf_factor, (int, float)) or not 1 <= self.tf_factor <= 10:
            raise Rest2restError(f"design.minimax.tf_factor: must be a number in [1, 10], got {self.tf_factor!r}")

    def factors(self) -> dict[str, np.ndarray]:
        """Each boxed parameter's factor (1 + e) per scenario, shape (S,); the nominal is scenario 0."""
        names = sorted(self.box)
        if self.scenarios == "vertices":
            corners = [(0.0,) * len(names), *itertools.product((-1.0, 1.0), repeat=len(names))]
        else:
            axis = np.linspace(-1.0, 1.0, self.points)
            corners = sorted(itertools.product(axis, repeat=len(names)), key=lambda c: any(c))  # nominal first
        unit = np.array(corners)
        return {p: 1.0 + self.box[p] * unit[:, i] for i, p in enumerate(names)}


def scenario_plants(model: Plant, mm: Minimax) -> list[Plant]:
    """The scenario plants (nominal first); a scenario with fs < fc is refused (scaled_plants)."""
    arrays = scaled_plants(model, mm.factors())
    return [Plant(**{p: float(v[i]) for p, v in arrays.items()}) for i in range(len(arrays["k"]))]


def sliding_matrices(plant: Plant) -> tuple[np.ndarray, np.ndarray]:
    """Continuous (A, B) of x = [th1, th2, w1, w2] with disk 1 sliding forward, the spring's damping
    beta included: x' = A x + B (u - fc).  (The paper's design model is this with beta = 0.)"""
    A, B = design_matrices(plant)
    c = plant.beta * np.array([-1.0, 1.0])  # on (w1, w2): the damping torque beta (w2 - w1) on disk 1
    A[2, 2:] += c / plant.J1
    A[3, 2:] -= c / plant.J2
    return A, B


def _modal(plant: Plant, dt: float) -> np.ndarray:
    """M of z = M x for x = [th1, th2, w1, w2]: centre of mass and twist, rates per sample."""
    Jt = plant.J1 + plant.J2
    modal = np.array([[plant.J1 / Jt, plant.J2 / Jt], [1.0, -1.0]])
    return np.block([[modal, np.zeros((2, 2))], [np.zeros((2, 2)), modal * dt]])


def minimax_lp(model: Plant, scenarios: list[Plant], spec: DesignSpec, N: int, reversal: bool = True) -> highspy.HighsLp:
    """The scenario LP with N samples (module docstring).  Columns: u(0..N-1), then per scenario
    z_s(1..N+1) (N blocks of 4), then e_(s,i) >= |W_i (x_i(N+1) - target_i)| per scenario and
    component, then t >= every e.  Cost t + MEAN_WEIGHT mean(e): among the inputs of least worst
    error, the one with the least error on average, not an arbitrary one.  reversal=False drops
    the no-reversal rows (to find which constraints make it infeasible)."""
    import highspy  # here, not at the top: the config check reads Minimax and must not load the solver
    import scipy.sparse as sp  # here, not at the top: a design of another variant does not pay its import

    n, S, dt = 4, len(scenarios), spec.dt
    inf = highspy.kHighsInf
    M = _modal(model, dt)
    M_inv = np.linalg.inv(M)
    weight = np.array([1.0, 1.0, 1.0 / model.omega, 1.0 / model.omega])  # rad, and rad/s as ringing amplitude
    target = weight * np.array([spec.xf, spec.xf, 0.0, 0.0])
    e0 = N + S * N * n  # first e column (u, then the scenarios' states)
    ncol = e0 + S * n + 1
    t_col = ncol - 1
    shift = sp.eye(N, k=-1, format="csr")  # row j takes z(j) from block j - 1
    last = sp.csr_matrix((np.ones(1), ([0], [N - 1])), shape=(1, N))
    C = np.diag(weight) @ M_inv  # the weighted terminal state from z(N+1)
    w1 = np.array([0.0, 0.0, dt, 0.0]) @ M_inv  # w1 dt from z

    def block(u_part, z_part, e_part, t_part, lo, hi, s):
        """One group of rows over [u | z_0 .. z_(S-1) | e | t], z_part and e_part on scenario s's columns."""
        m = z_part.shape[0]
        zs = sp.hstack([sp.csr_matrix((m, s * N * n)), z_part, sp.csr_matrix((m, (S - 1 - s) * N * n))])
        es = sp.hstack([sp.csr_matrix((m, s * n)), e_part, sp.csr_matrix((m, (S - 1 - s) * n))])
        return sp.hstack([u_part, zs, es, t_part]), lo, hi

    groups = []
    for s, plant in enumerate(scenarios):
        Ad, Bd = zoh(*sliding_matrices(plant), dt)
        Az, Bz = M @ Ad @ M_inv, M @ Bd
        none_e, none_t = sp.csr_matrix((N * n, n)), sp.csr_matrix((N * n, 1))
        rhs = np.tile(-Bz * plant.fc, N)  # z(j+1) - Az z(j) - Bz u(j) = -Bz fc
        groups.append(block(sp.kron(sp.eye(N), -Bz.reshape(n, 1)), sp.kron(sp.eye(N), sp.eye(n)) - sp.kron(shift, Az),
                            none_e, none_t, rhs, rhs, s))
        if reversal:  # w1(x(j+1)) dt >= eps dt for j + 1 = 2..N
            groups.append(block(sp.csr_matrix((N - 1, N)), sp.kron(sp.eye(N, format="csr")[: N - 1], w1.reshape(1, n)),
                                sp.csr_matrix((N - 1, n)), sp.csr_matrix((N - 1, 1)),
                                np.full(N - 1, spec.epsilon * dt), np.full(N - 1, inf), s))
        term = sp.kron(last, C)
        for sign in (1.0, -1.0):  # sign (C z - target) - e <= 0
            groups.append(block(sp.csr_matrix((n, N)), sign * term, -sp.eye(n), sp.csr_matrix((n, 1)),
                                np.full(n, -inf), sign * target, s))
        groups.append(block(sp.csr_matrix((n, N)), sp.csr_matrix((n, N * n)), sp.eye(n), -np.ones((n, 1)),
                            np.full(n, -inf), np.zeros(n), s))  # e - t <= 0
    A = sp.vstack([g[0] for g in groups]).tocsc()
    lower = np.full(ncol, -inf)
    upper = np.full(ncol, inf)
    lower[:N], upper[:N] = 0.0, spec.umax
    lower[0] = max(p.fs for p in scenarios) + spec.epsilon
    lower[e0:] = 0.0
    cost = np.zeros(ncol)
    cost[e0:t_col] = MEAN_WEIGHT / (S * n)
    cost[t_col] = 1.0
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = ncol, A.shape[0]
    lp.col_cost_, lp.col_lower_, lp.col_upper_ = cost, lower, upper
    lp.row_lower_ = np.concatenate([g[1] for g in groups])
    lp.row_upper_ = np.concatenate([g[2] for g in groups])
    lp.sense_ = highspy.ObjSense.kMinimize
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_, lp.a_matrix_.index_, lp.a_matrix_.value_ = A.indptr, A.indices, A.data
    return lp


def minimax_design(model: Plant, spec: DesignSpec, mm: Minimax, n_min: int, solve) -> tuple[np.ndarray, float, int]:
    """u (N,) N m, the LP's bound t (rad) on the worst weighted terminal error and N = ceil(tf_factor
    n_min); solve(lp) -> (status, Highs)."""
    scenarios = scenario_plants(model, mm)
    breakaway = max(p.fs for p in scenarios) + spec.epsilon
    if breakaway >= spec.umax:
        raise Rest2restError(f"design.minimax.box: the largest fs of the box, {breakaway - spec.epsilon:.4g} N m, "
                             f"leaves no breakaway below umax = {spec.umax} N m")
    N = math.ceil(mm.tf_factor * n_min - 1e-9)
    if N > spec.max_samples:
        raise Rest2restError(f"design.minimax.tf_factor: tf = {N * spec.dt:.3f} s exceeds design.max_tf = {spec.max_tf} s")
    status, h = solve(minimax_lp(model, scenarios, spec, N))
    if status != "Optimal":
        relaxed, _ = solve(minimax_lp(model, scenarios, spec, N, reversal=False))
        family = "no reversal (w1 >= epsilon at every sample, in every scenario)" if relaxed == "Optimal" else "the LP"
        raise Rest2restError(f"design: the minimax LP at N = {N} ({len(scenarios)} scenarios) is {status.lower()}: "
                             f"{family} cannot hold; try a smaller box or another tf_factor")
    x = np.asarray(h.getSolution().col_value)
    return np.clip(x[:N], 0.0, spec.umax), float(x[-1]), N


def nonrobust_spec(spec: DesignSpec) -> DesignSpec:
    """The nonrobust design of the same request: its minimal N sets the minimax design's time."""
    return replace(spec, variant="nonrobust")
