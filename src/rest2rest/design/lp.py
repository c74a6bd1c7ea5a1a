"""Minimum-time rest-to-rest pulse designs by linear programming (HiGHS through highspy).

The design model (method.md) is the plant with beta = 0 and disk 1 sliding forward, so
friction is the constant fc and x(j+1) = Ad x(j) + Bd (u(j) - fc) exactly (ZOH, period dt).

Constraints, with x(1) = 0 and samples numbered from 1 as in method.md:
  terminal  x(N+1) = [xf, xf, 0, 0] (robust: also s2(N+1) = s2'(N+1) = 0),
  breakaway u(1) >= fs + eps,   no reversal w1(j) >= eps for j = 2..N,   0 <= u(j) <= Umax.
A correction move (DesignSpec.start) starts instead from disk 1 stuck and disk 2 ringing,
x(1) = [th1_0, th2_0, 0, w2_0], and breaks away against the spring: u(1) >= fs + eps + k (th1_0 - th2_0).

The LP keeps the states as variables ("sparse" form), in modal coordinates: its
constraint matrix is banded and block sparse and scales to fine dt.  Up to SIMPLEX_SAMPLES
samples the same LP has its states eliminated (`markov_form`: dense rows, which the simplex
solves faster at that size).  Feasibility of an N is decided by a phase-1 LP; the minimal N
by a guided search (`min_samples`); the profile at that N by a secondary objective.  The
paper's condensed form (states eliminated, scipy's linprog, plain bisection) is kept in
`rest2rest.design.condensed` as the benchmark baseline.
"""


from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache

import highspy
import numpy as np

from ..errors import Rest2restError
from ..plant import SENSITIVE, Plant, design_matrices, sensitivity_names, state_names, zoh
from ..simulation import simulate_batch
from .minimax import Minimax, minimax_design, nonrobust_spec, sliding_matrices
from .shaping import shaped_design
from .spec import BASELINES, LP_VARIANTS, MINIMAX, DesignSpec

# The search is guided by the minimal tf at GUIDE_FACTOR times dt, recursively, down to about
# _GUIDE_SAMPLES samples (Table 1: 0.5 ms <- 2.5 ms <- 12.5 ms; 5 ms <- 10 ms: `guide_factor`).
GUIDE_FACTOR = 5
_GUIDE_SAMPLES = 40
# A dip of w1 below -REVERSAL_TOL, rad/s, counts as disk 1 reversing; smaller dips are round-off.
# An LP design that imposes w1(tf) = 0 (LP_VARIANTS) is allowed |w1(tf)| more, the round-off of that
# constraint; a baseline's or minimax design's w1(tf) is what its input leaves, not round-off.
REVERSAL_TOL = 1e-9
# Output points per sample on which a baseline's w1 is searched for its minimum where disk 1
# does not slide forward throughout the sample (`baseline_min_w1`).
BASELINE_SUBSTEPS = 20
# Newton steps that take the undamped stationary points of w1 to the damped ones (s dt << 1).
NEWTON_STEPS = 3
# Relative size below which a transformed LP coefficient is round-off of an exact zero.
_ROUND_OFF = 1e-13
# Largest total terminal violation (scaled states, rad) of a phase-1 LP counted as feasible.
FEASIBILITY_TOL = 1e-9
# LPs of up to this many samples: the states eliminated, by simplex (phase-1 LPs hot-started across N,
# `Phase1`); above: banded, by interior point, whose work grows linearly in N where the dense simplex's
# grows as N^2 to N^3.
SIMPLEX_SAMPLES = 400
# The solver's version in a design's solver note: highspy is versioned with the HiGHS it wraps, and this
# needs no importlib.metadata (some 40 ms of a design job's imports).
_HIGHS_VERSION = f"{highspy.HIGHS_VERSION_MAJOR}.{highspy.HIGHS_VERSION_MINOR}.{highspy.HIGHS_VERSION_PATCH}"
# A phase-1 model's capacity, N + N/4 samples, rounds up to a multiple of this: the N of one round
# (some per cent apart) then share one model (`Phase1Models`).
CAPACITY_STEP = 8
# Rounds of a search that may test the secant's estimate of the minimal N (`bracket_search`).
PREDICTED_ROUNDS = 2



@dataclass(frozen=True)
class Design:
    """A minimum-time design and its validation figures.

    u: (N,) input samples, N m, u[j] held over [j dt, (j+1) dt).
    states: (N+1, n) design-model states at t = j dt, recomputed from u by the exact recursion.
    trail: every N the search solved at dt, with its feasibility, in solve order.
    lp_solves: LPs solved in all, guides at coarser dt and the objective LP included (and a
        speculative objective LP at an N the search then rejected).
    """

    spec: DesignSpec
    plant: Plant
    u: np.ndarray
    states: np.ndarray
    status: str
    objective_value: float
    trail: tuple[tuple[int, bool], ...]
    lp_solves: int
    extra: dict = field(default_factory=dict)  # the variant's own metadata (minimax: box, bound)

    @property
    def N(self) -> int:
        return len(self.u)

    @property
    def tf(self) -> float:
        return self.N * self.spec.dt

    def validation(self) -> dict[str, float | bool]:
        """Terminal residuals, velocity margins at and between samples, peak spring torque."""
        names = state_names(self.spec.sensitive)
        final = dict(zip(names, self.states[-1]))
        xf = self.spec.xf
        w1_min, t_min = self._min_w1_between()
        figures: dict[str, float | bool] = {
            "terminal_position_residual": max(abs(final["th1"] - xf), abs(final["th2"] - xf)),
            "terminal_velocity_residual": max(abs(final["w1"]), abs(final["w2"])),
            "min_w1_samples": float(self.states[1:-1, names.index("w1")].min()),
            "min_w1_between": w1_min,
            "t_min_w1_between": t_min,
            "reverses_between_samples": bool(w1_min < -(REVERSAL_TOL + self._terminal_slack(final["w1"]))),
            "max_spring_torque": float(
                self.plant.k * np.abs(self.states[:, 0] - self.states[:, 1]).max()
            ),
        }
        sens = sensitivity_names(self.spec.sensitive)
        if sens:
            figures["terminal_sensitivity_residual"] = max(max(abs(final[s]), abs(final[f"{s}d"])) for s in sens)
        return figures

    def _terminal_slack(self, w1_tf: float) -> float:
        """|w1(tf)| (rad/s) for a design whose LP imposes w1(tf) = 0, else 0 (REVERSAL_TOL)."""
        return abs(w1_tf) if self.spec.variant in LP_VARIANTS else 0.0

    def _min_w1_between(self) -> tuple[float, float]:
        """Minimum of w1 (rad/s) over the profile and when: in closed form on the LP's sliding model
        (the paper's design model, beta = 0; minimax's and a damped design's with the plant's beta);
        for a baseline, whose states are the exact simulator's, `baseline_min_w1`."""
        if self.spec.variant == MINIMAX or self.spec.damped:
            return min_w1_between_samples(self.plant, self.u, self.states, self.spec.dt)
        if self.spec.variant not in BASELINES:
            return min_w1_between_samples(replace(self.plant, beta=0.0), self.u, self.states, self.spec.dt)
        return baseline_min_w1(self.plant, self.u, self.states, self.spec.dt)


def rigid_body_min_time(plant: Plant, umax: float, xf: float) -> float:
    """Lower bound on tf, s: the rigid body (J1 + J2) moved xf rad rest to rest.

    The centre of mass obeys (J1 + J2) thc'' = u - fc while disk 1 slides forward, whatever
    the spring does; with 0 <= u <= Umax the fastest move accelerates at (Umax - fc)/Jt and
    coasts to rest at fc/Jt, giving tf^2 = 2 xf (1/a + 1/d).
    """
    Jt = plant.J1 + plant.J2
    a = (umax - plant.fc) / Jt
    d = plant.fc / Jt
    return math.sqrt(2.0 * xf * (1.0 / a + 1.0 / d))


def rigid_body_min_time_from(plant: Plant, umax: float, distance: float, v0: float) -> float:
    """Lower bound on tf, s, from a start with disk 1 stuck: the rigid body moved `distance` rad
    (centre of mass) to rest from a centre-of-mass velocity v0 rad/s (disk 2's momentum J2 w2_0 / Jt).

    Accelerate at a = (Umax - fc)/Jt to a peak v_p, then coast at d = fc/Jt:
    (v_p^2 - v0^2)/(2 a) + v_p^2/(2 d) = distance.  Infinite when coasting from v0 already passes
    the target (positive torque cannot brake harder than fc); 0 when the target is not ahead.
    """
    Jt = plant.J1 + plant.J2
    a = (umax - plant.fc) / Jt
    d = plant.fc / Jt
    if distance <= 0:
        return 0.0
    if v0 > 0 and v0**2 / (2 * d) > distance:
        return math.inf
    vp = math.sqrt((distance + v0**2 / (2 * a)) / (1 / (2 * a) + 1 / (2 * d)))
    return (vp - v0) / a + vp / d


def start_state(spec: DesignSpec, n: int) -> np.ndarray:
    """x(1) of a design model of size n: 0, or spec.start with disk 1 stuck (w1 = 0, sensitivities 0)."""
    x0 = np.zeros(n)
    if spec.start is not None:
        th1, th2, w2 = spec.start
        x0[[0, 1, state_index(n, "w2")]] = th1, th2, w2
    return x0


def breakaway_bound(plant: Plant, spec: DesignSpec, x0: np.ndarray) -> float:
    """Least u(1) - fc, N m: u(1) - k (th1 - th2) >= fs + eps at the start (the spring relaxed from
    rest), the damped model's damping torque beta (w2 - w1) beside it."""
    n = len(x0)
    spring = plant.k * (x0[0] - x0[1])
    if spec.damped:
        spring += plant.beta * (x0[state_index(n, "w1")] - x0[state_index(n, "w2")])
    return max(plant.fs + spec.epsilon + spring, 0.0) - plant.fc


@lru_cache(maxsize=16)
def _sampled(plant: Plant, dt: float, sensitive: tuple, damped: bool) -> tuple[np.ndarray, np.ndarray]:
    """(Ad, Bd), read-only: a correction's search, its margin LP and its states share one exponential."""
    Ad, Bd = zoh(*(sliding_matrices(plant) if damped else design_matrices(plant, sensitive)), dt)
    Ad.setflags(write=False)
    Bd.setflags(write=False)
    return Ad, Bd


def sampled_model(plant: Plant, spec: DesignSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Ad, Bd, target) of the variant's design model at period spec.dt (damped: beta kept)."""
    Ad, Bd = _sampled(plant, spec.dt, tuple(spec.sensitive), spec.damped)
    target = np.zeros(Ad.shape[0])
    target[:2] = spec.xf
    return Ad, Bd, target


def simulate_design_model(Ad: np.ndarray, Bd: np.ndarray, u: np.ndarray, fc: float,
                          x0: np.ndarray | None = None) -> np.ndarray:
    """States (N+1, n) of x(j+1) = Ad x(j) + Bd (u(j) - fc) from x0 (default 0)."""
    x = np.zeros((len(u) + 1, Ad.shape[0]))
    if x0 is not None:
        x[0] = x0
    drive = np.multiply.outer(np.asarray(u) - fc, Bd)  # Bd (u(j) - fc), the same products as one by one
    for j in range(len(u)):
        np.add(Ad @ x[j], drive[j], out=x[j + 1])
    return x


def min_w1_between_samples(plant: Plant, u: np.ndarray, states: np.ndarray, dt: float) -> tuple[float, float]:
    """Smallest w1 (rad/s) of the sliding model of `plant` (its spring damping beta N m s/rad
    included: 0 for the paper's design model) on (0, tf), and when (s).

    The two ends of the move, where w1 = 0 by construction, are excluded; a dip below zero
    anywhere else is disk 1 reversing (`sliding_w1_minima` per hold interval).
    """
    values, taus = sliding_w1_minima(plant, u - plant.fc, states, dt)
    values[-1][taus[-1] >= dt] = np.inf  # t = tf: w1 = 0 by the terminal constraint
    j, i = np.unravel_index(np.argmin(values), values.shape)
    return float(values[j, i]), float(j * dt + taus[j, i])


def sliding_w1_minima(plant: Plant, v: np.ndarray, states: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """w1 (rad/s) of disk 1 sliding on the model of `plant` (its beta included) with v(j) = u(j) - f
    (N m) held over hold interval j from states[j], at the candidates for its minimum on (0, dt]:
    values and local times tau (s), (N, K).

    Within a hold interval w1(tau) = a + b tau + e^(-s tau) (alpha cos(wd tau) + beta sin(wd tau)):
    the rigid-body velocity plus the flexible mode, which decays at s = beta (1/J1 + 1/J2) / 2
    and rings at wd = sqrt(omega^2 - s^2).  Its minimum is at an interval end or where w1' = 0:
    in closed form when s = 0; for s > 0 the undamped roots (s dt << 1) are polished by Newton
    steps on the damped w1'.  Absent roots stand in as the interval's end.
    """
    J1, J2 = plant.J1, plant.J2
    Jt, omega = J1 + J2, plant.omega
    decay = plant.beta * (1.0 / J1 + 1.0 / J2) / 2.0
    if decay >= omega:
        raise Rest2restError(f"design: the spring's damping beta = {plant.beta:.4g} N m s/rad leaves no flexible mode "
                             "to check disk 1's velocity between samples on")
    wd = omega * math.sqrt(1.0 - (decay / omega) ** 2)
    th1, th2, w1, w2 = (states[:-1, state_index(states.shape[1], name)] for name in ("th1", "th2", "w1", "w2"))
    b = v / Jt
    a = (J1 * w1 + J2 * w2) / Jt
    r_ss = v / (J1 * omega**2)
    alpha = J2 / Jt * (w1 - w2)
    # the twist r - r_ss = e^(-s tau) (C cos + D sin) with C = r(0) - r_ss, r'(0) = wd D - s C
    beta = -J2 / Jt * (th1 - th2 - r_ss + decay * (w1 - w2 + decay * (th1 - th2 - r_ss)) / wd**2) * wd

    def derivative(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(p, q) of d/dtau of e^(-s tau) (p cos(wd tau) + q sin(wd tau))."""
        return wd * q - decay * p, -wd * p - decay * q

    def mode(p, q, tau):
        return np.exp(-decay * tau) * (p * np.cos(wd * tau) + q * np.sin(wd * tau))

    def w1_at(tau: np.ndarray) -> np.ndarray:
        if decay:
            return a + b * tau + mode(alpha, beta, tau)
        return a + b * tau + alpha * np.cos(wd * tau) + beta * np.sin(wd * tau)

    # w1' = 0 undamped  <=>  R sin(wd tau - psi) = b / wd, R = hypot(alpha, beta).
    R = np.hypot(alpha, beta)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = b / (wd * R)
    has_root = np.abs(c) <= 1.0
    base = np.arctan2(beta, alpha)
    s = np.arcsin(np.clip(c, -1.0, 1.0))
    turns = np.arange(-1, math.ceil(wd * dt / (2 * math.pi)) + 2)
    phases = np.concatenate([base[:, None] + s[:, None], base[:, None] + math.pi - s[:, None]], axis=1)
    taus = (phases[:, :, None] + 2 * math.pi * turns[None, None, :]).reshape(len(v), -1) / wd
    if decay:
        p1, q1 = derivative(alpha, beta)
        p2, q2 = derivative(p1, q1)
        for _ in range(NEWTON_STEPS):
            with np.errstate(divide="ignore", invalid="ignore"):
                step = (b[:, None] + mode(p1[:, None], q1[:, None], taus)) / mode(p2[:, None], q2[:, None], taus)
            taus = np.clip(taus - np.nan_to_num(step), -dt, 2 * dt)  # outside the interval: no candidate
    interior = has_root[:, None] & (taus > 0.0) & (taus < dt)
    taus = np.where(interior, taus, dt)  # interval end stands in for absent roots
    candidates = np.concatenate([taus, np.full((len(v), 1), dt)], axis=1)
    return w1_at(candidates.T).T, candidates


def baseline_min_w1(plant: Plant, u: np.ndarray, states: np.ndarray, dt: float) -> tuple[float, float]:
    """Smallest w1 (rad/s) of a baseline on its exact stick-slip simulation (beta = 0) over [0, tf], and when (s).

    states: the simulation at the samples.  A hold interval in which disk 1 slides forward and
    the closed form of `sliding_w1_minima` stays above zero has its exact minimum there.  The
    others (disk 1 stuck, sliding backward, or stopping within the interval) start the exact
    simulator from their first sample, one trial per interval, and take the minimum over
    BASELINE_SUBSTEPS points of it.  Ties go to the earliest time, t = 0 (w1 = 0) first.
    """
    model = replace(plant, beta=0.0)
    w1 = states[:-1, 2]
    u_sum = u - model.k * (states[:-1, 0] - states[:-1, 1])
    forward = (w1 > 0) | ((w1 == 0) & (u_sum > model.fs))  # the simulator's mode just after the sample
    values, taus = sliding_w1_minima(model, u - model.fc, states, dt)
    i = values.argmin(axis=1)
    lowest, when = values[np.arange(len(u)), i], taus[np.arange(len(u)), i]
    j = np.flatnonzero(~(forward & (lowest > 0)))
    if len(j):  # one batch, a trial per interval with its own input: the simulator's loop runs once
        sim = simulate_batch([model] * len(j), u[j, None], dt, 0.0, x0=states[j], substeps=BASELINE_SUBSTEPS,
                             energy=False)
        k = sim["w1"][:, 1:].argmin(axis=1)
        lowest[j] = sim["w1"][np.arange(len(j)), 1 + k]
        when[j] = sim["t"][1 + k]
    first = np.argmin(lowest)
    if lowest[first] >= 0.0:
        return 0.0, 0.0  # at rest at the start
    return float(lowest[first]), float(first * dt + when[first])


def state_index(n: int, name: str) -> int:
    """Column of th1, th2, w1 or w2 in a design-model state vector of size n (positions, then rates)."""
    return {"th1": 0, "th2": 1, "w1": n // 2, "w2": n // 2 + 1}[name]


# --------------------------------------------------------------------------- sparse LP


def lp_coordinates(plant: Plant, spec: DesignSpec) -> np.ndarray:
    """M of the LP's states z = M x: modal, then scaled.

    The centre-of-mass angle thc = (J1 th1 + J2 th2)/Jt and the spring twist r = th1 - th2
    split the design model into a double integrator and an oscillator (plus, for robust, the
    sensitivities driven by r), so the sampled transition matrix is block sparse.  Rates are
    scaled by dt (increments per sample) and each sensitivity by its parameter (d . / d ln p):
    every state is O(1) rad and HiGHS's interior point stays accurate near the minimal N.
    """
    Jt = plant.J1 + plant.J2
    modal = np.array([[plant.J1 / Jt, plant.J2 / Jt], [1.0, -1.0]])
    scale = np.diag([getattr(plant, p) for p in SENSITIVE if p in spec.sensitive])  # d . / d ln p
    blocks = (modal, scale, modal * spec.dt, scale * spec.dt)
    M = np.zeros((2 * len(modal) + 2 * len(scale),) * 2)
    at = 0
    for b in blocks:
        M[at:at + len(b), at:at + len(b)] = b
        at += len(b)
    return M


@dataclass(frozen=True)
class LPModel:
    """The design model in the LP's coordinates z = M x (`lp_coordinates`), computed once per design:
    z(j+1) = Az z(j) + Bz v(j) with v = u - fc (N m); target: z at rest at xf; M_inv: x = M_inv z."""

    Az: np.ndarray
    Bz: np.ndarray
    target: np.ndarray
    M_inv: np.ndarray
    x0: np.ndarray  # x(1): the start state (0 from rest, DesignSpec.start for a correction)

    @property
    def n(self) -> int:
        return len(self.target)


def lp_model(plant: Plant, spec: DesignSpec) -> LPModel:
    """The LPModel of the variant's design model at period spec.dt."""
    Ad, Bd, target = sampled_model(plant, spec)
    M = lp_coordinates(plant, spec)
    M_inv = np.linalg.inv(M)
    Az, Bz, target = M @ Ad @ M_inv, M @ Bd, M @ target
    Az[np.abs(Az) < _ROUND_OFF] = 0.0  # the modal blocks' exact zeros, up to round-off
    return LPModel(Az=Az, Bz=Bz, target=target, M_inv=M_inv, x0=start_state(spec, len(target)))


class _Rows:
    """Triplets (row, column, value) and row bounds of a banded LP, gathered group by group."""

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []
        self.vals: list[np.ndarray] = []
        self.lower: list[np.ndarray] = []
        self.upper: list[np.ndarray] = []
        self.count = 0

    def entries(self, rows, cols, vals) -> None:
        self.rows.append(np.ravel(rows))
        self.cols.append(np.ravel(cols))
        self.vals.append(np.ravel(vals))

    def bounds(self, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """Append rows with these bounds; returns their indices."""
        first = self.count
        self.lower.append(lower)
        self.upper.append(upper)
        self.count += len(lower)
        return first + np.arange(len(lower))

    def functional(self, model: LPModel, c: np.ndarray, z_cols: np.ndarray, extra_col: int | None,
                   lo: float, hi: float) -> np.ndarray:
        """Rows lo <= (c x) [- m] <= hi, one per row of z_cols (the z columns of x), c in physical state units."""
        coef = c @ model.M_inv
        (nz,) = np.nonzero(np.abs(coef) > _ROUND_OFF * np.abs(coef).max())
        r = self.bounds(np.full(len(z_cols), lo), np.full(len(z_cols), hi))
        self.entries(np.repeat(r, len(nz)), z_cols[:, nz], np.tile(coef[nz], len(z_cols)))
        if extra_col is not None:
            self.entries(r, np.full(len(r), extra_col), -np.ones(len(r)))
        return r

    def lp(self, cost, lower, upper, sense) -> highspy.HighsLp:
        lp = highspy.HighsLp()
        lp.num_col_, lp.num_row_ = len(cost), self.count
        lp.col_cost_, lp.col_lower_, lp.col_upper_ = cost, lower, upper
        lp.row_lower_, lp.row_upper_ = np.concatenate(self.lower), np.concatenate(self.upper)
        lp.sense_ = sense
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        start, index, value = compressed_columns(np.concatenate(self.rows), np.concatenate(self.cols),
                                                 np.concatenate(self.vals), len(cost))
        lp.a_matrix_.start_, lp.a_matrix_.index_, lp.a_matrix_.value_ = start, index, value
        return lp


def compressed_columns(rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, ncol: int):
    """(start, index, value) of the matrix with entries vals at (rows, cols), column-wise, rows
    ascending within a column: what scipy's csc_matrix gives, without importing scipy.sparse
    (most of a small design's start-up).  The LPs here have no repeated (row, col)."""
    order = np.lexsort((rows, cols))
    start = np.zeros(ncol + 1, dtype=np.int32)
    np.cumsum(np.bincount(cols, minlength=ncol), out=start[1:])
    return start, rows[order].astype(np.int32), vals[order]


def _dynamics(rows: _Rows, model: LPModel, N: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows z(j+1) - Az z(j) - Bz v(j) = 0 of blocks j = 1..N of w columns [v(j), z(j+1), ...];
    returns the v and z columns.  x(1) = 0 drops the Az term of block 1; a non-zero start is
    its rows' right-hand side, Az z(1)."""
    n = model.n
    v_cols = np.arange(N) * w
    z_col = v_cols[:, None] + 1 + np.arange(n)  # z(j+1) of block j
    i, l = np.nonzero(model.Az)
    block = np.arange(N)[:, None]
    rhs = np.zeros(N * n)
    if model.x0.any():
        rhs[:n] = model.Az @ np.linalg.solve(model.M_inv, model.x0)
    rows.bounds(rhs, rhs.copy())
    rows.entries(block * n + np.arange(n), z_col, np.ones((N, n)))
    rows.entries(block * n + np.arange(n), np.broadcast_to(block * w, (N, n)), np.broadcast_to(-model.Bz, (N, n)))
    rows.entries(block[1:] * n + i, z_col[:-1][:, l], np.broadcast_to(-model.Az[i, l], (N - 1, len(i))))
    return v_cols, z_col


def _w1_dt(spec: DesignSpec, n: int) -> np.ndarray:
    """c of c x = w1 dt: rad per sample, the scale of the scaled rates."""
    c = np.zeros(n)
    c[state_index(n, "w1")] = spec.dt
    return c


def sparse_lp(plant: Plant, spec: DesignSpec, N: int, objective: bool, model: LPModel | None = None) -> highspy.HighsLp:
    """The banded LP in v(j) = u(j) - fc and z(j+1) = M x(j+1), columns [v(j), z(j+1)] per sample
    (model: `lp_model(plant, spec)`, computed here if not given).

    With objective=False it is the phase-1 problem: the terminal rows are elastic (slack
    columns s+ - s-) and the cost is the total terminal violation, so the LP is always
    feasible and its optimum is zero exactly when the design LP is feasible.  HiGHS proves
    that more reliably than it proves a zero-cost LP infeasible.  With objective=True the
    terminal state is hard and one more column m carries the secondary objective:
    velocity_margin maximises m <= w1(j) dt, j = 2..N (m in rad per sample);
    spring_torque minimises m >= |k (th1 - th2)| at every sample.
    """
    model = model or lp_model(plant, spec)
    n = model.n
    w = n + 1
    eps, inf, fc = spec.epsilon, highspy.kHighsInf, plant.fc
    ncol = N * w + (1 if objective else 2 * n)
    rows = _Rows()
    v_cols, z_col = _dynamics(rows, model, N, w)

    lower = np.full(ncol, -inf)
    upper = np.full(ncol, inf)
    lower[v_cols], upper[v_cols] = -fc, spec.umax - fc
    lower[0] = breakaway_bound(plant, spec, model.x0)
    lower[z_col[-1]] = upper[z_col[-1]] = model.target

    w1 = _w1_dt(spec, n)
    twist = np.zeros(n)
    twist[:2] = plant.k, -plant.k  # spring torque k (th1 - th2), N m
    inner = z_col[:-1]  # x(2..N)
    cost = np.zeros(ncol)
    sense = highspy.ObjSense.kMinimize
    if not objective:
        rows.functional(model, w1, inner, None, eps * spec.dt, inf)
        final_rows = (N - 1) * n + np.arange(n)
        slacks = N * w + np.arange(2 * n)
        rows.entries(np.concatenate([final_rows, final_rows]), slacks, np.concatenate([np.ones(n), -np.ones(n)]))
        lower[slacks], cost[slacks] = 0.0, 1.0
    elif spec.objective == "velocity_margin":
        m = ncol - 1
        rows.functional(model, w1, inner, m, 0.0, inf)  # w1(j) dt - m >= 0
        lower[m], cost[m], sense = eps * spec.dt, 1.0, highspy.ObjSense.kMaximize
    else:
        m = ncol - 1
        rows.functional(model, w1, inner, None, eps * spec.dt, inf)
        rows.functional(model, twist, z_col, m, -inf, 0.0)  # k (th1 - th2) - m <= 0, x(2..N+1)
        rows.functional(model, -twist, z_col, m, -inf, 0.0)  # -k (th1 - th2) - m <= 0
        lower[m], cost[m] = 0.0, 1.0
    return rows.lp(cost, lower, upper, sense)


def _highs(solver: str) -> highspy.Highs:
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("threads", 1)  # serial HiGHS: identical runs give identical solutions
    h.setOptionValue("solver", solver)
    # Input-to-th2 entries of Bd scale as dt^4; HiGHS's default drops entries below 1e-9,
    # which at dt = 0.1 ms leaves a 1e-4 rad/s terminal error in the design model.
    h.setOptionValue("small_matrix_value", 1e-12)
    return h


def _dense_highs(simplex: str) -> highspy.Highs:
    """HiGHS for a DenseLP by the "dual" (Devex pricing) or "primal" simplex, without presolve: on
    these LPs of some hundred dense rows both halve the time of the defaults (dual, steepest edge,
    presolve), the objective LP's primal from its all-slack start, the phase-1 dual across hot starts."""
    h = _highs("simplex")
    h.setOptionValue("presolve", "off")
    if simplex == "primal":
        h.setOptionValue("simplex_strategy", 4)
    else:
        h.setOptionValue("simplex_dual_edge_weight_strategy", 1)
    return h


def _solve(lp: highspy.HighsLp) -> tuple[str, highspy.Highs]:
    # Interior point without crossover: the banded LP solves in O(N) per iteration, and the
    # crossover to a vertex is both the slow part and, near the minimal N, the fragile one.
    h = _highs("ipm")
    h.setOptionValue("run_crossover", "off")
    h.passModel(lp)
    h.run()
    return h.modelStatusToString(h.getModelStatus()), h


def markov_form(model: LPModel, C: int) -> tuple[np.ndarray, np.ndarray]:
    """The LP's states eliminated over C samples: z(j+1) = free[j] + sum_{i<=j} markov[j-i] v(i),
    markov[i] = Az^i Bz (C, n), free[j] = Az^j z(1) (C+1, n)."""
    both = np.empty((C + 1, model.n, 2))  # [Az^i Bz, Az^i z(1)]
    both[0] = np.column_stack([model.Bz, np.linalg.solve(model.M_inv, model.x0)])
    for i in range(C):
        both[i + 1] = model.Az @ both[i]
    return both[:C, :, 0], both[:, :, 1]


def eliminated_rows(model: LPModel, markov: np.ndarray, free: np.ndarray, c: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(H, h0) with c x(j+1) = H[j-1] v + h0[j-1], j = 1..C, for c in physical state units:
    H (C, C) lower triangular (a Toeplitz matrix of the functional's Markov parameters)."""
    g = markov @ (c @ model.M_inv)
    C = len(g)
    lag = np.arange(C)[:, None] - np.arange(C)[None, :]
    return np.where(lag >= 0, g[np.clip(lag, 0, None)], 0.0), free[1:] @ (c @ model.M_inv)


def dense_columns(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(start, index, value) of a dense matrix column-wise, its round-off zeros dropped (per row)."""
    keep = np.abs(A) > _ROUND_OFF * np.abs(A).max(axis=1, keepdims=True)
    cols, rows = np.nonzero(keep.T)
    start = np.zeros(A.shape[1] + 1, dtype=np.int32)
    np.cumsum(np.bincount(cols, minlength=A.shape[1]), out=start[1:])
    return start, rows.astype(np.int32), A[rows, cols]


@dataclass(frozen=True)
class DenseLP:
    """An LP with a dense constraint matrix A: row_lower <= A x <= row_upper, lower <= x <= upper."""

    A: np.ndarray
    cost: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    row_lower: np.ndarray
    row_upper: np.ndarray
    sense: highspy.ObjSense

    def pass_to(self, h: highspy.Highs) -> None:
        """Pass it to h through the arrays interface (a HighsLp's attributes copy element by element)."""
        start, index, value = dense_columns(self.A)
        rows, cols = self.A.shape
        h.passModel(cols, rows, len(value), int(highspy.MatrixFormat.kColwise), int(self.sense), 0.0,
                    self.cost, self.lower, self.upper, self.row_lower, self.row_upper, start[:-1], index, value,
                    np.zeros(cols, dtype=np.int32))


def eliminated_lp(plant: Plant, spec: DesignSpec, N: int, model: LPModel | None = None) -> DenseLP:
    """The objective LP of `sparse_lp` (objective=True) with the states eliminated (`markov_form`):
    columns v(1..N) and m, dense rows, the terminal rows z(N+1) = target hard.
    velocity_margin: maximise m, w1(j) dt - m >= 0 for x(2..N), m >= eps dt;
    spring_torque: minimise m >= |k (th1 - th2)| at x(2..N+1), w1(j) dt >= eps dt for x(2..N)."""
    model = model or lp_model(plant, spec)
    n, inf = model.n, highspy.kHighsInf
    markov, free = markov_form(model, N)
    H, h0 = eliminated_rows(model, markov, free, _w1_dt(spec, n))
    terminal = markov[::-1].T, model.target - free[N]
    lower, upper, cost = np.full(N + 1, -plant.fc), np.full(N + 1, spec.umax - plant.fc), np.zeros(N + 1)
    lower[0] = breakaway_bound(plant, spec, model.x0)
    cost[N], upper[N] = 1.0, inf
    margin = np.zeros((N - 1, 1))
    if spec.objective == "velocity_margin":
        lower[N], sense = spec.epsilon * spec.dt, highspy.ObjSense.kMaximize
        margin[:] = -1.0
        blocks = [(H[:N - 1], margin, -h0[:N - 1], inf)]
    else:
        lower[N], sense = 0.0, highspy.ObjSense.kMinimize
        twist = np.zeros(n)
        twist[:2] = plant.k, -plant.k  # spring torque k (th1 - th2), N m
        T, t0 = eliminated_rows(model, markov, free, twist)
        blocks = [(H[:N - 1], margin, spec.epsilon * spec.dt - h0[:N - 1], inf),
                  (T, -np.ones((N, 1)), -inf, -t0), (-T, -np.ones((N, 1)), -inf, t0)]
    blocks.append((terminal[0], np.zeros((n, 1)), terminal[1], terminal[1]))
    A = np.vstack([np.hstack(b[:2]) for b in blocks])
    row_lower = np.concatenate([np.broadcast_to(b[2], len(b[0])) for b in blocks])
    row_upper = np.concatenate([np.broadcast_to(b[3], len(b[0])) for b in blocks])
    return DenseLP(A, cost, lower, upper, row_lower, row_upper, sense)


class Phase1Models:
    """The dense phase-1 models of one design by capacity C (`Phase1`), each built once for all the
    Phase1 that share this store: the two slots of a search round ask at once, and the build is numpy
    work under the GIL, twice as long side by side.  C is a function of N alone (CAPACITY_STEP), so
    which slot builds and which waits changes nothing in the solves."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._built: dict[int, tuple[DenseLP, np.ndarray]] = {}

    def get(self, C: int, build: Callable[[int], tuple[DenseLP, np.ndarray]]) -> tuple[DenseLP, np.ndarray]:
        with self._lock:
            if C not in self._built:
                self._built[C] = build(C)
            return self._built[C]


class Phase1:
    """The phase-1 LPs of one design (plant, spec) at any horizon N <= cap (spec.max_samples).

    Up to SIMPLEX_SAMPLES samples they share one HiGHS model of C samples, a few more than asked
    for, with the states eliminated (`markov_form`): columns v(1..C) and the elastic slacks s+, s-
    of the terminal rows; rows w1(j) dt >= eps dt of x(j+1), j = 1..C-1, and the terminal rows
    z(C+1) - P (s+ - s-) = target.  At horizon N, v(j) = 0 beyond N, so z(C+1) - target =
    P (z(N+1) - target) with P = Az^(C-N) (the rest at xf is an equilibrium): setting P's
    2 n^2 coefficients, the bounds of v and the no-reversal rows of x(N+1) on dropped makes the
    LP sparse_lp(objective=False) at N with the states eliminated, the same optimum (the least
    total terminal violation at N + 1).  Every solve after the first is a dual simplex
    hot-started from the last optimal basis, a handful of iterations between neighbouring N,
    on a dense model of C + n rows (at dt 5 ms half the banded model's time).  Larger N:
    sparse_lp afresh by the interior point.  One instance is one solver state: use it from
    one thread at a time.
    """

    def __init__(self, plant: Plant, spec: DesignSpec, model: LPModel | None = None,
                 models: Phase1Models | None = None) -> None:
        self.plant, self.spec = plant, spec
        self.model = model or lp_model(plant, spec)
        self.models = models or Phase1Models()
        self.cap = spec.max_samples
        self.capacity = 0  # samples of the shared model (0: none built yet)

    def violation(self, N: int) -> float:
        """Optimum of the phase-1 LP with N samples: the least total terminal violation (scaled
        states, rad)."""
        if N > SIMPLEX_SAMPLES:
            status, h = _solve(sparse_lp(self.plant, self.spec, N, objective=False, model=self.model))
        else:
            if N > self.capacity:
                C = -(-max(N + N // 4, 2 * self.capacity) // CAPACITY_STEP) * CAPACITY_STEP
                self._build(min(C, max(self.cap, N)))
            self._horizon(N)
            self.highs.run()
            status, h = self.highs.modelStatusToString(self.highs.getModelStatus()), self.highs
        if status != "Optimal":
            raise Rest2restError(f"design: HiGHS returned status {status!r} on the phase-1 LP for N = {N}")
        return h.getInfo().objective_function_value

    def _build(self, C: int) -> None:
        dense, self.reversal_lower = self.models.get(C, self._dense)
        self.lower, self.upper = dense.lower, dense.upper
        self.highs = _dense_highs("dual")
        dense.pass_to(self.highs)
        self.capacity, self.N, self.P = C, C, np.eye(self.model.n)

    def _dense(self, C: int) -> tuple[DenseLP, np.ndarray]:
        """The model of C samples at horizon C (P = I) and the lower bounds of its no-reversal rows."""
        model, spec, plant = self.model, self.spec, self.plant
        n, inf = model.n, highspy.kHighsInf
        markov, free = markov_form(model, C)
        H, h0 = eliminated_rows(model, markov, free, _w1_dt(spec, n))
        A = np.zeros((C - 1 + n, C + 2 * n))
        A[:C - 1, :C] = H[:C - 1]  # x(2..C)
        A[C - 1:, :C] = markov[::-1].T  # z(C+1)
        A[C - 1:, C:C + n], A[C - 1:, C + n:] = -np.eye(n), np.eye(n)  # P = I: horizon C
        lower, upper = np.full(C + 2 * n, 0.0), np.full(C + 2 * n, inf)
        lower[:C], upper[:C] = -plant.fc, spec.umax - plant.fc
        lower[0] = breakaway_bound(plant, spec, model.x0)
        cost = np.zeros(C + 2 * n)
        cost[C:] = 1.0
        reversal_lower = spec.epsilon * spec.dt - h0[:C - 1]
        terminal = model.target - free[C]
        return DenseLP(A, cost, lower, upper, np.concatenate([reversal_lower, terminal]),
                       np.concatenate([np.full(C - 1, inf), terminal]), highspy.ObjSense.kMinimize), reversal_lower

    def _horizon(self, N: int) -> None:
        """Set horizon N: the bounds of v and of the no-reversal rows between it and the last
        horizon's, and P = Az^(C-N) in the slacks' terminal coefficients."""
        if N == self.N:
            return
        C, n, inf = self.capacity, self.model.n, highspy.kHighsInf
        a, b = sorted((N, self.N))
        cols = np.arange(a, b, dtype=np.int32)
        lower, upper = (self.lower[cols], self.upper[cols]) if N > self.N else (np.zeros(b - a),) * 2
        self.highs.changeColsBounds(b - a, cols, lower, upper)
        rows = np.arange(a - 1, b - 1, dtype=np.int32)  # x(a+1..b)
        row_lower = self.reversal_lower[rows] if N > self.N else np.full(b - a, -inf)
        self.highs.changeRowsBounds(b - a, rows, row_lower, np.full(b - a, inf))
        P = np.linalg.matrix_power(self.model.Az, C - N)
        for i, j in zip(*np.nonzero((P != 0) | (self.P != 0))):  # the modal blocks' zeros stay
            self.highs.changeCoeff(C - 1 + i, C + j, -P[i, j])
            self.highs.changeCoeff(C - 1 + i, C + n + j, P[i, j])
        self.N, self.P = N, P


def phase1_violation(plant: Plant, spec: DesignSpec, N: int) -> float:
    """Optimum of the phase-1 LP with N samples: the least total terminal violation."""
    return Phase1(plant, spec).violation(N)


def sparse_feasible(plant: Plant, spec: DesignSpec, N: int) -> bool:
    """Is the sparse LP with N samples feasible (phase-1 optimum <= FEASIBILITY_TOL)?"""
    return phase1_violation(plant, spec, N) <= FEASIBILITY_TOL


# ------------------------------------------------------------------------ min-time search


def bracket_search(
    feasible: Callable[[int, int], bool], lo: int, cap: int, first: Sequence[int] | None = None, workers: int = 2,
    predict: Callable[[], float | None] | None = None,
) -> tuple[int | None, tuple[tuple[int, bool], ...]]:
    """Smallest feasible N in (lo, cap], given N = lo infeasible; None if none is.

    Each round tests `workers` values of N at once (HiGHS releases the GIL), the first
    round the values `first` (default: 4 and 8 % above lo).  feasible(N, slot) is called with the
    rank of N in its round, so that a solver may keep one state per slot: slot i sees the
    i-th smallest N of every round, whichever thread runs it.  Until the minimum is bracketed the
    rounds gallop in doubling steps, up from lo or down from the smallest feasible N; then
    they split the bracket evenly, unless predict() (the solver's estimate of the minimal N from
    what it has seen, or None) lies above lo (and below the cap while none is feasible): then the
    round tests the estimate (at most hi - 1) and the values just below it (above lo), in at most
    PREDICTED_ROUNDS rounds (a poor estimate cannot stall it).
    Returns (N, trail); N - 1 is either lo or in the trail as infeasible.  Feasibility is taken
    to be monotone in N above lo.
    """
    trail: list[tuple[int, bool]] = []
    hi: int | None = None
    predicted = 0
    if first is None:
        step = max(1, lo // 25)  # the minimum lies some per cent above the rigid-body bound
        points = [lo + step * (i + 1) for i in range(workers)]
    else:
        step, points = 1, list(first)
    with ThreadPoolExecutor(workers) as pool:
        while (lo < cap) if hi is None else (hi - lo > 1):
            # Clamp into the open bracket: a gallop past the cap tests the cap itself.
            top = cap if hi is None else hi - 1
            points = sorted({min(max(p, lo + 1), top) for p in points})
            results = list(zip(points, pool.map(feasible, points, range(len(points)))))
            trail += results
            hi = min([p for p, ok in results if ok] + ([hi] if hi is not None else []), default=None)
            lo = max([lo] + [p for p, ok in results if not ok and (hi is None or p < hi)])
            step *= 2
            top = cap if hi is None else hi - 1
            guess = predict() if predict is not None and predicted < PREDICTED_ROUNDS else None
            # An estimate at or above a feasible N tests just below it; one of lo + 1, lo + 1 and above.
            estimate = None if guess is None else min(math.ceil(guess - 1e-9), top)
            if estimate is not None and lo < estimate and (hi is not None or guess <= cap):
                points = [max(estimate, lo + workers) - i for i in range(workers)]
                predicted += 1
            # Gallops probe the nearest neighbour first: the minimum is often right there.
            elif hi is None:
                points = [lo + 1 + step * i for i in range(workers)]
            elif hi - lo > (workers + 1) * step:
                points = [hi - 1 - step * i for i in range(workers)]
            else:
                points = [lo + (hi - lo) * (i + 1) // (workers + 1) for i in range(workers)]
    return hi, tuple(trail)


def lower_bound_samples(plant: Plant, spec: DesignSpec) -> int:
    """Largest N proven infeasible by the rigid-body bound (0 when none is; the cap when the
    start's momentum already carries the centre of mass beyond the target)."""
    if spec.start is None:
        tb = rigid_body_min_time(plant, spec.umax, spec.xf)
    else:
        th1, th2, w2 = spec.start
        Jt = plant.J1 + plant.J2
        thc = (plant.J1 * th1 + plant.J2 * th2) / Jt
        tb = rigid_body_min_time_from(plant, spec.umax, spec.xf - thc, plant.J2 * w2 / Jt)
    if math.isinf(tb):
        return spec.max_samples
    return max(0, math.ceil(tb / spec.dt * (1 - 1e-12)) - 1)


def design(plant: Plant, spec: DesignSpec, minimax: Minimax | None = None) -> Design:
    """The minimum-time design of spec.variant at spec.dt, with the secondary objective (a
    baseline: its closed-form pulse, design/shaping.py; minimax: its scenario LP over the box of
    `minimax`, default Minimax(), design/minimax.py)."""
    spec.check(plant)
    if spec.variant in BASELINES:
        u, states, tau = shaped_design(plant, spec)
        return Design(spec=spec, plant=plant, u=u, states=states, status=f"closed form (pulse {tau:.6f} s)",
                      objective_value=math.nan, trail=(), lp_solves=0)
    if spec.variant == MINIMAX:
        return _minimax(plant, spec, minimax or Minimax())

    def objective_lp(n: int) -> tuple[str, highspy.Highs, int]:
        return _objective_solve(plant, spec, n)

    # Speculation: the objective LP at the guide's candidate N* solves beside the search's
    # first round (N* - 1, N*), which usually proves N* minimal.  Solved, it proves N* feasible
    # itself, so the round solves only the phase-1 LP at N* - 1: two LPs at once on two cores,
    # not three (at dt = 0.1 ms each is most of the design's time).  Not solved, N* goes to its
    # phase-1 LP.  Serial HiGHS: the same LP, the same design in any thread.
    speculative: dict[int, Future] = {}
    with ThreadPoolExecutor(1) as spare:

        def speculate(n: int) -> Callable[[], bool]:
            speculative[n] = spare.submit(objective_lp, n)
            return lambda: speculative[n].result()[0] == "Optimal"

        N, trail, solves, _ = _guided_search(plant, spec, estimate=False, candidate=speculate)
        solved = speculative[N].result() if N in speculative else objective_lp(N)
    solves += len(speculative) + (N not in speculative)
    return _objective_design(plant, spec, N, solved, trail, solves)


def design_at(plant: Plant, spec: DesignSpec, N: int, solver: str | None = None) -> Design:
    """The design of an LP variant at a given N (at least the minimal one, N = design(...).N): the
    secondary objective's profile with N samples, e.g. the velocity margin of a longer move.
    solver: None as `design` (`_objective_solve`), "simplex" the eliminated LP by primal simplex,
    "ipm" the banded LP by interior point."""
    return _objective_design(plant, spec, N, _objective_solve(plant, spec, N, solver), (), 1)


def _objective_solve(plant: Plant, spec: DesignSpec, N: int, solver: str | None = None
                     ) -> tuple[str, highspy.Highs, int]:
    """The objective LP at N solved: up to SIMPLEX_SAMPLES samples (solver None) the states
    eliminated (`eliminated_lp`) by primal simplex, in about a third of the interior point's time
    on the banded LP at dt 5 ms (its vertex is that optimum to about 1e-8 in u); above, the banded
    LP by interior point, whose work grows linearly in N.  Returns its status, the solver and the
    stride of its v columns."""
    if solver == "ipm" or (solver is None and N > SIMPLEX_SAMPLES):
        model = lp_model(plant, spec)
        return *_solve(sparse_lp(plant, spec, N, objective=True, model=model)), model.n + 1
    h = _dense_highs("primal")
    eliminated_lp(plant, spec, N).pass_to(h)
    h.run()
    return h.modelStatusToString(h.getModelStatus()), h, 1


def _objective_design(plant: Plant, spec: DesignSpec, N: int, solved: tuple[str, highspy.Highs, int],
                      trail: tuple, solves: int) -> Design:
    """The Design of the objective LP solved at N (`_objective_solve`: status, HiGHS, v's stride)."""
    status, h, w = solved
    if status != "Optimal":
        raise Rest2restError(f"design: the objective LP at N = {N} returned {status!r}")
    Ad, Bd, _ = sampled_model(plant, spec)
    u = np.clip(np.asarray(h.getSolution().col_value)[: N * w : w] + plant.fc, 0.0, spec.umax)
    states = simulate_design_model(Ad, Bd, u, plant.fc, start_state(spec, Ad.shape[0]))
    objective_value = float(h.getInfo().objective_function_value)
    return Design(spec=spec, plant=plant, u=u, states=states, status=status, objective_value=objective_value,
                  trail=trail, lp_solves=solves)


def _minimax(plant: Plant, spec: DesignSpec, mm: Minimax) -> Design:
    """The minimax design at N = ceil(tf_factor N_min(nonrobust)); its states are the nominal
    scenario's, on the sliding model its LP constrains (the plant's beta included)."""
    n_min, trail, solves = min_samples(plant, nonrobust_spec(spec))
    u, bound, N = minimax_design(plant, spec, mm, n_min, _solve)
    Ad, Bd = zoh(*sliding_matrices(plant), spec.dt)
    states = simulate_design_model(Ad, Bd, u, plant.fc)
    scenarios = len(next(iter(mm.factors().values())))
    extra = {"minimax": {**asdict(mm), "scenario_count": scenarios, "nonrobust_N": n_min, "bound_rad": bound}}
    return Design(spec=spec, plant=plant, u=u, states=states, status="Optimal", objective_value=bound, trail=trail,
                  lp_solves=solves + 1, extra=extra)


def min_samples(plant: Plant, spec: DesignSpec, first: Sequence[int] | None = None
                ) -> tuple[int, tuple[tuple[int, bool], ...], int]:
    """Smallest feasible N at spec.dt, the search trail at this dt, and the LPs solved in all.

    The search starts just above the rigid-body bound.  At fine dt it starts instead from
    the minimal tf estimated at GUIDE_FACTOR times the period (see `_guided_search`), or from
    `first`, a caller's guess of the first round's N (a correction's).
    """
    N, trail, solves, _ = _guided_search(plant, spec, estimate=False, first=first)
    return N, trail, solves


def _guided_search(
    plant: Plant, spec: DesignSpec, estimate: bool, candidate: Callable[[int], Callable[[], bool]] | None = None,
    first: Sequence[int] | None = None,
) -> tuple[int, tuple[tuple[int, bool], ...], int, float | None]:
    """`min_samples`, and (if estimate) the crossing tf* (s) where the phase-1 violation reaches zero.

    Close below the minimum the violation is nearly linear in N, so the secant through the
    two largest infeasible N extrapolates to tf*, and tf* barely moves with dt (Table 1,
    from 2.5 ms: within 0.05 samples of the 0.5 ms crossing).  The finer search then opens
    with N* - 1 and N* = ceil(tf* / dt), which bracket its minimum in one round; it calls
    candidate(N*) first, if given, and takes N* as feasible without its phase-1 LP when the
    function that returns says so.  The LPs counted are the phase-1 LPs solved.
    """
    lo, cap = lower_bound_samples(plant, spec), spec.max_samples
    if lo >= cap:
        raise _no_design(spec)
    guide_solves, proven, factor = 0, {}, guide_factor(lo)
    if factor:
        # The coarse grid may need one coarse sample more than the cap allows the fine one.
        coarse = replace(spec, dt=spec.dt * factor, max_tf=spec.max_tf + spec.dt * factor)
        try:
            _, _, guide_solves, guide_tf = _guided_search(plant, coarse, estimate=True)
        except Rest2restError:  # no guide: search unguided, and report failure at this dt
            guide_tf = None
        if guide_tf is not None:
            # (- 1e-9: a crossing clamped to a coarse sample must not round up past its fine twin)
            guess = min(max(math.ceil(guide_tf / spec.dt - 1e-9), lo + 1), cap)
            first = [guess - 1, guess]
            if candidate is not None:
                proven[guess] = candidate(guess)
    violation: dict[int, float] = {}
    model = lp_model(plant, spec)
    models = Phase1Models()
    slots = [Phase1(plant, spec, model, models) for _ in range(2)]

    def feasible(n: int, slot: int) -> bool:
        if n in proven and proven[n]():
            return True
        violation[n] = slots[slot].violation(n)
        return violation[n] <= FEASIBILITY_TOL

    def secant() -> float | None:
        """The crossing of the secant through the two largest infeasible N, where it falls (else None)."""
        below = sorted(n for n, x in violation.items() if x > FEASIBILITY_TOL)[-2:]
        if len(below) < 2 or violation[below[0]] <= violation[below[1]]:
            return None
        (a, fa), (b, fb) = ((n, violation[n]) for n in below)
        return b + fb * (b - a) / (fa - fb)

    N, trail = bracket_search(feasible, lo, cap, first, predict=secant)
    if N is None:
        raise _no_design(spec)
    if not estimate:
        return N, trail, guide_solves + len(violation), None
    below = sorted(n for n, ok in trail if not ok and n < N)[-2:]
    if len(below) == 1 and below[0] > 1:
        # A guided search often settles in one round, leaving one infeasible N (N - 1):
        # one more, small, LP at N - 2 gives the secant (a missed finer round costs more).
        extra = below[0] - 1
        trail += ((extra, feasible(extra, 0)),)
        below.insert(0, extra)
    # Without two infeasible N to extrapolate from, take the middle of the last sample.
    crossing = N - 0.5
    if len(below) == 2:
        (a, fa), (b, fb) = ((n, violation[n]) for n in below)
        if fa > fb:  # the crossing lies in (b, N]: b is infeasible and N feasible
            crossing = min(b + fb * (b - a) / (fa - fb), N)
    return N, trail, guide_solves + len(violation), crossing * spec.dt


def guide_factor(lo: int) -> int | None:
    """The coarse period of the guide, in periods dt, of a search whose bound is lo samples: GUIDE_FACTOR,
    or the largest factor that leaves the guide _GUIDE_SAMPLES samples (2 at the pipeline's 5 ms, where
    a guide of 2 dt, some ten LPs of 60 samples, saves the search as many of 120); None below 2 of them."""
    factor = min(GUIDE_FACTOR, lo // _GUIDE_SAMPLES)
    return factor if factor >= 2 else None


def _no_design(spec: DesignSpec) -> Rest2restError:
    return Rest2restError(
        f"design: no feasible {spec.variant} design with tf <= design.max_tf = {spec.max_tf} s "
        f"(dt = {spec.dt} s, umax = {spec.umax} N m, xf = {spec.xf} rad, epsilon = {spec.epsilon})"
    )


# ------------------------------------------------------------------------------ artefact


def _solver_note(d: Design) -> str:
    """How the design's profile was solved (`_objective_solve`; minimax: its LP by interior point)."""
    if d.spec.variant in BASELINES:
        return "closed form, no LP"
    if d.spec.variant == MINIMAX or d.N > SIMPLEX_SAMPLES:
        return f"highspy {_HIGHS_VERSION}: interior point (ipx), no crossover"
    return f"highspy {_HIGHS_VERSION}: states eliminated, primal simplex"


def design_table(d: Design) -> tuple[dict[str, np.ndarray], dict]:
    """The design artefact: its columns, one row per sample t = j dt, j = 0..N, and scalar metadata.

    Row j holds u(j) (N m, held over [t, t + dt)) and the design model's predicted states
    at t; row N is the terminal state with the motor off (u = 0).
    """
    names = state_names(d.spec.sensitive)
    frame = {"t": np.arange(d.N + 1) * d.spec.dt, "u": np.append(d.u, 0.0)}
    frame |= {name: d.states[:, i] for i, name in enumerate(names)}
    frame["spring"] = d.plant.k * (frame["th1"] - frame["th2"])
    if "s2" in frame:
        frame["s1"] = -d.plant.J2 / d.plant.J1 * frame["s2"]
    meta = {
        **d.spec.settings(),
        "N": d.N,
        "tf": d.tf,
        "solver": _solver_note(d),
        "status": d.status,
        "objective_value": d.objective_value,
        "rigid_body_tf": rigid_body_min_time(d.plant, d.spec.umax, d.spec.xf),
        "search_trail": [list(step) for step in d.trail],
        "lp_solves": d.lp_solves,
        "plant": d.plant.as_dict(),
        **d.validation(),
        **d.extra,
    }
    return frame, meta
