"""Tests of the minimum-time LP designs (rest2rest.design) and the sampled models (rest2rest.plant)
against analytic results and independent computations written here: the model matrices are
re-derived from method.md, sampled with scipy's expm / quad_vec / solve_ivp, states are rebuilt
with an own recursion, the sensitivity model is checked by finite differences in k, feasibility
is cross-checked between the banded HiGHS LP and the paper's condensed LP (scipy linprog), and
the between-sample velocity minimum against a dense grid.
"""

from __future__ import annotations

import math
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import highspy
import numpy as np
import pytest
from scipy.integrate import quad_vec, solve_ivp
from scipy.linalg import expm

from rest2rest.design.condensed import condensed_feasible, plain_bisection
from rest2rest.design.lp import (
    Phase1,
    Phase1Models,
    _solve,
    bracket_search,
    design,
    design_at,
    lower_bound_samples,
    min_samples,
    min_w1_between_samples,
    rigid_body_min_time,
    sparse_feasible,
    sparse_lp,
)
from rest2rest.design.spec import OBJECTIVES, DesignSpec
from rest2rest.errors import Rest2restError
from rest2rest.plant import Plant, design_matrices, state_names, zoh

from conftest import TABLE1 as TABLE1_VALUES

TABLE1 = Plant(**TABLE1_VALUES)
DT = 0.005
UMAX = 0.6
XF = 1.0
EPS = 1e-3


def spec(variant: str = "nonrobust", **kw) -> DesignSpec:
    base = dict(variant=variant, dt=DT, umax=UMAX, xf=XF, epsilon=EPS)
    base.update(kw)
    return DesignSpec(**base)


# ------------------------------------------------------------------ independent model (method.md)


def own_matrices(plant: Plant, robust: bool) -> tuple[np.ndarray, np.ndarray]:
    """A, B written out from the equations of motion in method.md, not from plant.py.

    4-state [th1, th2, w1, w2]; 6-state [th1, th2, s2, w1, w2, s2'] with
    s2'' = (th1 - th2)/J2 - k (1/J1 + 1/J2) s2.
    """
    J1, J2, k = plant.J1, plant.J2, plant.k
    if not robust:
        th1, th2, w1, w2 = range(4)
        A = np.zeros((4, 4))
        B = np.zeros(4)
    else:
        th1, th2, s2, w1, w2, s2d = range(6)
        A = np.zeros((6, 6))
        B = np.zeros(6)
        A[s2, s2d] = 1.0
        A[s2d, th1] += 1.0 / J2
        A[s2d, th2] -= 1.0 / J2
        A[s2d, s2] -= k * (1.0 / J1 + 1.0 / J2)
    A[th1, w1] = 1.0
    A[th2, w2] = 1.0
    # J1 w1' = -k (th1 - th2) + (u - fc);  J2 w2' = k (th1 - th2)
    A[w1, th1], A[w1, th2] = -k / J1, k / J1
    A[w2, th1], A[w2, th2] = k / J2, -k / J2
    B[w1] = 1.0 / J1
    return A, B


def own_zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Ad = expm(A dt); Bd = integral_0^dt expm(A s) B ds by adaptive quadrature."""
    Ad = expm(A * dt)
    Bd, _ = quad_vec(lambda s: expm(A * s) @ B, 0.0, dt, epsabs=1e-15, epsrel=1e-13)
    return Ad, Bd


def own_states(plant: Plant, u: np.ndarray, dt: float, robust: bool) -> np.ndarray:
    A, B = own_matrices(plant, robust)
    Ad, Bd = own_zoh(A, B, dt)
    x = np.zeros((len(u) + 1, A.shape[0]))
    for j, uj in enumerate(u):
        x[j + 1] = Ad @ x[j] + Bd * (uj - plant.fc)
    return x


def idx(robust: bool) -> dict[str, int]:
    names = ("th1", "th2", "s2", "w1", "w2", "s2d") if robust else ("th1", "th2", "w1", "w2")
    return {n: i for i, n in enumerate(names)}


def dense_w1(plant: Plant, u: np.ndarray, states: np.ndarray, dt: float, per_interval: int = 2000):
    """w1 of the continuous 4-state design model on a grid of per_interval points in each
    hold interval (tau in (0, dt]), from expm of the block matrix [[A, B], [0, 0]] tau.

    Returns (times (N, P), w1 (N, P)).
    """
    A, B = own_matrices(plant, robust=False)
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4] = A, B
    taus = np.linspace(0.0, dt, per_interval + 1)[1:]
    rows = np.array([expm(M * t)[2] for t in taus])  # w1 row of the flow, (P, 5)
    ii = idx(states.shape[1] == 6)
    x4 = states[:-1][:, [ii["th1"], ii["th2"], ii["w1"], ii["w2"]]]
    w = x4 @ rows[:, :4].T + np.outer(u - plant.fc, rows[:, 4])
    t = np.arange(len(u))[:, None] * dt + taus[None, :]
    return t, w


# ------------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def designs():
    """All four (variant, objective) designs at Table 1, dt = 5 ms."""
    return {(v, o): design(TABLE1, spec(v, objective=o)) for v in ("nonrobust", "robust") for o in OBJECTIVES}


# -------------------------------------------------------------------------- 1. ZOH sampling


@pytest.mark.parametrize("robust", [False, True])
def test_design_matrices_match_method_md(robust):
    A, B = design_matrices(TABLE1, ("k",) if robust else ())
    A0, B0 = own_matrices(TABLE1, robust)
    np.testing.assert_allclose(A, A0, rtol=1e-15, atol=0)
    np.testing.assert_allclose(B, B0, rtol=1e-15, atol=0)


@pytest.mark.parametrize("robust", [False, True])
@pytest.mark.parametrize("dt", [DT, 0.05])
def test_zoh_matches_integration(robust, dt):
    A, B = own_matrices(TABLE1, robust)
    Ad, Bd = zoh(A, B, dt)
    n = A.shape[0]
    # Ad against expm directly and against integrating x' = A x from each unit vector.
    np.testing.assert_allclose(Ad, expm(A * dt), rtol=1e-12, atol=1e-13)
    for i in range(n):
        sol = solve_ivp(lambda t, x: A @ x, (0.0, dt), np.eye(n)[i], method="DOP853", rtol=1e-13, atol=1e-16)
        np.testing.assert_allclose(Ad[:, i], sol.y[:, -1], rtol=1e-9, atol=1e-12 * max(1.0, np.abs(Ad[:, i]).max()))
    # Bd against integrating x' = A x + B from x = 0 (unit held input) over one period.
    sol = solve_ivp(lambda t, x: A @ x + B, (0.0, dt), np.zeros(n), method="DOP853", rtol=1e-13, atol=1e-18)
    np.testing.assert_allclose(Bd, sol.y[:, -1], rtol=1e-9, atol=1e-12 * np.abs(Bd).max())
    # and against the quadrature of expm(A s) B.
    np.testing.assert_allclose(Bd, own_zoh(A, B, dt)[1], rtol=1e-10, atol=1e-14 * np.abs(Bd).max())
    # The th/w block of the 6-state model is the 4-state model.
    if robust:
        Ad4, Bd4 = zoh(*own_matrices(TABLE1, False), dt)
        keep = [0, 1, 3, 4]
        np.testing.assert_allclose(Ad[np.ix_(keep, keep)], Ad4, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(Bd[keep], Bd4, rtol=1e-12, atol=1e-18)


# --------------------------------------------------------------------- 2. sensitivity model


def test_sensitivity_states_match_finite_differences_in_k(designs):
    u = designs[("nonrobust", "velocity_margin")].u
    k, h = TABLE1.k, 1e-4 * TABLE1.k
    plus = own_states(replace(TABLE1, k=k + h), u, DT, robust=False)
    minus = own_states(replace(TABLE1, k=k - h), u, DT, robust=False)
    fd = (plus - minus) / (2 * h)  # d[th1, th2, w1, w2]/dk
    # The package's own 6-state model (design_matrices + zoh) run forward on the same u.
    Ad, Bd = zoh(*design_matrices(TABLE1, ("k",)), DT)
    x = np.zeros((len(u) + 1, 6))
    for j, uj in enumerate(u):
        x[j + 1] = Ad @ x[j] + Bd * (uj - TABLE1.fc)
    s2, s2d = x[:, 2], x[:, 5]
    s1 = -(TABLE1.J2 / TABLE1.J1) * s2
    assert np.abs(s2).max() > 1e-3  # the test is not comparing zeros
    for got, ref in ((s2, fd[:, 1]), (s1, fd[:, 0]), (s2d, fd[:, 3])):
        scale = np.abs(ref).max()
        assert np.abs(got - ref).max() <= 1e-6 * scale
    # s1' = -(J2/J1) s2' against d w1/dk as well
    np.testing.assert_allclose(-(TABLE1.J2 / TABLE1.J1) * s2d, fd[:, 2], rtol=0, atol=1e-6 * np.abs(fd[:, 2]).max())
    # and the th/w part of the 6-state run is the nominal 4-state response.
    nominal = own_states(TABLE1, u, DT, robust=False)
    np.testing.assert_allclose(x[:, [0, 1, 3, 4]], nominal, rtol=0, atol=1e-10)


# -------------------------------------------------------- 3. constraints and minimality


@pytest.mark.parametrize("variant", ["nonrobust", "robust"])
@pytest.mark.parametrize("objective", OBJECTIVES)
def test_design_satisfies_every_constraint(designs, variant, objective):
    d = designs[(variant, objective)]
    robust = variant == "robust"
    u = d.u
    x = own_states(TABLE1, u, DT, robust)
    ii = idx(robust)
    N = len(u)
    assert d.N == N and d.tf == pytest.approx(N * DT)
    # the returned states are the exact recursion of the returned u
    np.testing.assert_allclose(d.states, x, rtol=0, atol=1e-9)
    # terminal state
    final = x[-1]
    assert abs(final[ii["th1"]] - XF) <= 1e-7
    assert abs(final[ii["th2"]] - XF) <= 1e-7
    assert abs(final[ii["w1"]]) <= 1e-7
    assert abs(final[ii["w2"]]) <= 1e-7
    if robust:
        assert abs(final[ii["s2"]]) <= 1e-7
        assert abs(final[ii["s2d"]]) <= 1e-7
    # breakaway, no reversal at samples 2..N, input bounds
    assert u[0] >= TABLE1.fs + EPS - 1e-9
    assert x[1:N, ii["w1"]].min() >= EPS - 1e-9
    assert u.min() >= 0.0 and u.max() <= UMAX
    # momentum balance: sum (u - fc) dt = (J1 + J2) * 0 at rest-to-rest
    assert abs((u - TABLE1.fc).sum()) * DT <= 1e-7


@pytest.mark.parametrize("variant", ["nonrobust", "robust"])
def test_design_is_minimal_time(designs, variant):
    d = designs[(variant, "velocity_margin")]
    s = spec(variant)
    N = d.N
    # N - 1 infeasible, N feasible, in both formulations
    assert sparse_feasible(TABLE1, s, N)
    assert condensed_feasible(TABLE1, s, N)
    assert not sparse_feasible(TABLE1, s, N - 1)
    assert not condensed_feasible(TABLE1, s, N - 1)
    # every N from the rigid-body bound to N - 1 infeasible
    n_rb = math.ceil(rigid_body_min_time(TABLE1, UMAX, XF) / DT)
    assert n_rb < N
    for n in range(n_rb, N):
        assert not sparse_feasible(TABLE1, s, n), n
    # the trail records the bracketing pair
    trail = dict(d.trail)
    assert trail.get(N) is True and trail.get(N - 1) is False
    # both objectives find the same N
    assert designs[(variant, "spring_torque")].N == N


def test_minimum_times_observed():
    """Regression figures at Table 1 / Umax = 0.6 N m: nonrobust tf = 0.575 s (paper: 0.572 s),
    robust longer."""
    nr = design(TABLE1, spec("nonrobust"))
    rb = design(TABLE1, spec("robust"))
    assert (nr.N, rb.N) == (115, 120)  # the table of config/README.md
    assert 0 < nr.tf - 0.572 <= DT  # the first grid time not below the paper's 0.572 s


def test_guided_search_at_fine_dt_and_a_tight_cap():
    """At dt = 1 ms the search is guided by the 5 ms search (minimum N = 115, tf = 0.575 s);
    a cap below the guide's tf must still find the fine minimum (N = 571, tf = 0.571 s)."""
    fine = spec("nonrobust", dt=0.001, max_tf=0.572)
    assert lower_bound_samples(TABLE1, fine) > 5 * 40  # the guide is in play
    d = design(TABLE1, fine)
    assert d.N == 571
    assert dict(d.trail)[570] is False and sparse_feasible(TABLE1, fine, 571)
    assert d.lp_solves > len(d.trail) + 1  # the guide's LPs are counted


def fresh_objective_design(s: DesignSpec, N: int) -> np.ndarray:
    """u of the objective LP at N, solved on its own in this thread."""
    status, h = _solve(sparse_lp(TABLE1, s, N, objective=True))
    assert status == "Optimal"
    w = (6 if s.variant == "robust" else 4) + 1  # columns per sample: v(j), z(j+1)
    return np.clip(np.asarray(h.getSolution().col_value)[: N * w : w] + TABLE1.fc, 0.0, s.umax)


@pytest.mark.parametrize("variant,n_min", [("nonrobust", 571), ("robust", 596)])
def test_guide_estimate_brackets_the_minimum_in_one_round(variant, n_min):
    """At 1 ms the crossing extrapolated at 5 ms gives N* = the minimum: the first round
    (N* - 1, N*) settles the search, and the objective LP solved beside it at N* is the
    design, bit for bit the LP solved afresh, counted once: it proves N* feasible in place
    of the phase-1 LP there that min_samples solves."""
    s = spec(variant, dt=0.001)
    d = design(TABLE1, s)
    assert d.trail == ((n_min - 1, False), (n_min, True))
    assert d.u.tobytes() == fresh_objective_design(s, n_min).tobytes()
    assert d.lp_solves == min_samples(TABLE1, s)[2]


def test_missed_speculation_gives_the_same_design():
    """Umax 0.6 N m, xf 0.5 rad, 1 ms: the guide's N* = 444 is one long (seen), so the speculative
    objective LP there, which proves 444 feasible in place of its phase-1 LP, is wasted, counted,
    and the design is the LP at N = 443."""
    s = spec("nonrobust", dt=0.001, xf=0.5)
    d = design(TABLE1, s)
    assert d.trail[:2] == ((443, True), (444, True)) and d.N == 443
    assert d.u.tobytes() == fresh_objective_design(s, 443).tobytes()
    assert d.lp_solves == min_samples(TABLE1, s)[2] - 1 + 2


def test_no_coulomb_friction_is_refused():
    with pytest.raises(Rest2restError, match="plant.fc: .*fc > 0"):
        design(replace(TABLE1, fc=0.0), spec("nonrobust"))


@pytest.mark.parametrize("objective", OBJECTIVES)
@pytest.mark.parametrize("variant,start", [("nonrobust", None), ("robust", None), ("nonrobust", (0.8, 0.79, 0.3))])
def test_the_eliminated_objective_lp_has_the_banded_lps_optimum(variant, start, objective):
    """Up to SIMPLEX_SAMPLES the objective LP eliminates the states (primal simplex): its optimum is the
    banded LP's by interior point, from rest and from a stuck, ringing start, and its profile ends at
    rest on the design model (the margin of a longer move, the torque bound of the minimal one)."""
    s = spec(variant, objective=objective, start=start, damped=start is not None)
    N = design(TABLE1, s).N + (5 if objective == "velocity_margin" else 0)
    eliminated, banded = design_at(TABLE1, s, N, "simplex"), design_at(TABLE1, s, N, "ipm")
    assert eliminated.objective_value == pytest.approx(banded.objective_value, rel=1e-6)
    v = eliminated.validation()
    assert v["terminal_position_residual"] < 1e-9 and v["terminal_velocity_residual"] < 1e-8
    assert v["min_w1_samples"] >= EPS - 1e-9


def test_the_design_stage_imports_neither_scipy_nor_pandas(tmp_path):
    """`rest2rest design` pays numpy, highspy and pyarrow only: scipy.linalg (zoh's exponential) and
    pandas were most of its start-up."""
    plant = tmp_path / "plant.yaml"
    plant.write_text("".join(f"{k}: {v}\n" for k, v in TABLE1.as_dict().items()))
    argv = ["design", "--plant", str(plant), "--variant", "nonrobust", "--dt", "0.005", "--umax", "0.6", "--xf", "1",
            "--out", str(tmp_path / "d.parquet")]
    code = (f"import sys\nfrom rest2rest.cli import main\ntry:\n    main({argv!r})\nexcept SystemExit as e:\n"
            "    assert not e.code, e.code\nprint(sorted({m.split('.')[0] for m in sys.modules} & {'scipy', 'pandas'}))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[-1] == "[]"


@pytest.mark.parametrize("variant", ["nonrobust", "robust"])
def test_one_phase1_model_across_horizons_solves_each_lp_afresh(variant):
    """The shared, hot-started phase-1 model gives the optimum of the phase-1 LP built and solved
    afresh (by the simplex: the interior point's optimum is good to some 1e-6 only) at every N,
    whichever N it solved before: up, down, past its blocks (rebuilt larger)."""
    s = spec(variant)
    phase1 = Phase1(TABLE1, s)
    for n in (108, 110, 115, 111, 119, 113, 180, 112):
        h = highspy.Highs()
        h.setOptionValue("output_flag", False)
        h.setOptionValue("threads", 1)  # as every solve of the process (HiGHS's scheduler is shared)
        h.setOptionValue("solver", "simplex")
        h.passModel(sparse_lp(TABLE1, s, n, objective=False))
        h.run()
        assert h.modelStatusToString(h.getModelStatus()) == "Optimal"
        assert phase1.violation(n) == pytest.approx(h.getInfo().objective_function_value, rel=1e-9, abs=1e-12), n
    assert phase1.capacity >= 180


def test_the_slots_of_a_round_share_one_phase1_model():
    """Two Phase1 on one Phase1Models, asked N of one capacity block at once from two threads, use
    one model between them and give exactly the optima of a Phase1 of their own at each N."""
    s = spec("robust")
    models = Phase1Models()
    slots = [Phase1(TABLE1, s, models=models) for _ in range(2)]
    with ThreadPoolExecutor(2) as pool:
        shared = list(pool.map(lambda p, n: p.violation(n), slots, (117, 119)))
    assert slots[0].lower is slots[1].lower and slots[0].capacity == slots[1].capacity
    assert shared == [Phase1(TABLE1, s).violation(n) for n in (117, 119)]


# ------------------------------------------------ 4. sparse and condensed agree on feasibility


@pytest.mark.parametrize("variant", ["nonrobust", "robust"])
def test_sparse_and_condensed_agree(designs, variant):
    N = designs[(variant, "velocity_margin")].N
    s = spec(variant)
    for n in range(N - 6, N + 7):
        assert sparse_feasible(TABLE1, s, n) == condensed_feasible(TABLE1, s, n) == (n >= N), n


def test_sparse_and_condensed_agree_other_spec():
    """Different Umax / xf / eps so the agreement is not tuned to the default case."""
    for variant, n_min in (("nonrobust", 88), ("robust", 101)):  # minima seen at this spec
        s = spec(variant, umax=0.9, xf=0.5, epsilon=0.01)
        results = [(n, sparse_feasible(TABLE1, s, n), condensed_feasible(TABLE1, s, n)) for n in range(n_min - 5, n_min + 6)]
        assert all(a == b for _, a, b in results), results
        assert [n for n, a, _ in results if a][0] == n_min, results


# -------------------------------------------------------------------- 5. rigid-body bound


def test_rigid_body_min_time_hand_case():
    # J1 + J2 = 2, fc = 1, Umax = 3: accelerate at 1, decelerate at 0.5; xf = 1.
    # v^2 / 2 (1/1 + 1/0.5) = 1 -> v = sqrt(2/3); tf = v/1 + v/0.5 = 3 sqrt(2/3) = sqrt(6).
    p = Plant(J1=1.0, J2=1.0, k=1.0, fc=1.0, fs=1.0)
    assert rigid_body_min_time(p, 3.0, 1.0) == pytest.approx(math.sqrt(6.0), rel=1e-14)
    # Table 1 by the same kinematics: peak speed from the distance, then the two phase times.
    Jt = TABLE1.J1 + TABLE1.J2
    a, dcc = (UMAX - TABLE1.fc) / Jt, TABLE1.fc / Jt
    v = math.sqrt(2 * XF / (1 / a + 1 / dcc))
    assert rigid_body_min_time(TABLE1, UMAX, XF) == pytest.approx(v / a + v / dcc, rel=1e-13)


@pytest.mark.parametrize("umax,xf", [(0.4, 1.0), (0.6, 0.5), (1.2, 2.0)])
def test_rigid_body_bound_is_a_lower_bound(umax, xf):
    s = spec("nonrobust", umax=umax, xf=xf)
    d = design(TABLE1, s)
    tb = rigid_body_min_time(TABLE1, umax, xf)
    assert d.tf >= tb
    # the largest N strictly below the bound is infeasible in the LP as well
    assert not sparse_feasible(TABLE1, s, math.ceil(tb / DT) - 1)


@pytest.mark.parametrize("k", [1e3, 1e4])
def test_stiff_spring_approaches_rigid_body_bound(k):
    p = replace(TABLE1, k=k)
    d = design(p, spec("nonrobust"))
    n_rb = math.ceil(rigid_body_min_time(p, UMAX, XF) / DT)
    assert n_rb <= d.N <= n_rb + 3
    # at the Table 1 stiffness it is clearly slower
    assert design(TABLE1, spec("nonrobust")).N >= n_rb + 5


# --------------------------------------------------- 6. analytic minimum of w1 between samples


@pytest.mark.parametrize("variant", ["nonrobust", "robust"])
def test_min_w1_between_samples_matches_dense_grid_spring_torque(designs, variant):
    """The spring_torque designs dip below zero between samples: an interior minimum."""
    d = designs[(variant, "spring_torque")]
    w_min, t_min = min_w1_between_samples(TABLE1, d.u, d.states, DT)
    t, w = dense_w1(TABLE1, d.u, d.states, DT)
    w = w.ravel()[:-1]  # drop t = tf
    t = t.ravel()[:-1]
    i = int(np.argmin(w))
    assert w_min <= w[i] + 1e-12  # analytic minimum is at or below every grid value
    assert w_min == pytest.approx(w[i], abs=1e-7)
    assert t_min == pytest.approx(t[i], abs=2 * DT / 2000)
    assert w_min < 0 and 0 < t_min < d.tf
    v = d.validation()
    assert v["reverses_between_samples"] is True
    assert v["min_w1_between"] == w_min


@pytest.mark.parametrize("variant", ["nonrobust", "robust"])
def test_min_w1_between_samples_velocity_margin_no_reversal(designs, variant):
    """Regression: on the velocity_margin designs w1 > 0 on all of (0, tf) (dense grid).  An
    earlier design.py returned a rounding-level negative value (~ -5e-13) AT t = tf and flagged
    reverses_between_samples = True: intervals without an interior root got the placeholder
    tau = dt, which in the last interval is t = tf, and only values[-1, -1] was excluded.
    The minimum must be interior, positive and equal to the dense-grid minimum.
    """
    d = designs[(variant, "velocity_margin")]
    t, w = dense_w1(TABLE1, d.u, d.states, DT)
    interior = w.ravel()[:-1]
    assert interior.min() > 0  # premise: no reversal anywhere on (0, tf)
    w_min, t_min = min_w1_between_samples(TABLE1, d.u, d.states, DT)
    assert t_min < d.tf - 1e-12, f"minimum reported at t = tf ({t_min}), which the function excludes"
    assert w_min > 0
    # w1 -> 0 at both ends, so compare with the grid away from the first and last intervals:
    # the analytic minimum can be no larger, and equals it when it lies in that window.
    tt = t.ravel()[:-1]
    middle = (tt > DT) & (tt < d.tf - DT)
    assert w_min <= interior[middle].min() + 1e-12
    assert DT < t_min < d.tf - DT  # seen: 0.1725 s (nonrobust), 0.2375 s (robust)
    i = int(np.argmin(np.where(middle, interior, np.inf)))
    assert w_min == pytest.approx(interior[i], abs=1e-7)
    assert t_min == pytest.approx(tt[i], abs=2 * DT / 2000)
    assert d.validation()["reverses_between_samples"] is False


def test_min_w1_between_samples_hand_profile_reversal():
    """Coarse dt = 50 ms, u = [0.6, 0.4, 0.6]: w1 > 0 at every sample but < 0 in between."""
    dt = 0.05
    u = np.array([0.6, 0.4, 0.6])
    x = own_states(TABLE1, u, dt, robust=False)
    assert x[1:, 2].min() > 0.5  # positive at all samples
    t, w = dense_w1(TABLE1, u, x, dt)
    w, t = w.ravel()[:-1], t.ravel()[:-1]
    i = int(np.argmin(w))
    assert w[i] < -0.05  # a genuine dip between samples
    w_min, t_min = min_w1_between_samples(TABLE1, u, x, dt)
    assert w_min == pytest.approx(w[i], abs=1e-6)
    assert t_min == pytest.approx(t[i], abs=2 * dt / 2000)
    assert 2 * dt < t_min < 3 * dt
    # the reported value is w1 at the reported time (own flow from the sample before)
    j = int(t_min // dt)
    A, B = own_matrices(TABLE1, False)
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4] = A, B
    E = expm(M * (t_min - j * dt))
    assert (E[2, :4] @ x[j] + E[2, 4] * (u[j] - TABLE1.fc)) == pytest.approx(w_min, abs=1e-12)
    # the 6-state layout gives the same answer
    x6 = own_states(TABLE1, u, dt, robust=True)
    w6, t6 = min_w1_between_samples(TABLE1, u, x6, dt)
    assert w6 == pytest.approx(w_min, abs=1e-12) and t6 == pytest.approx(t_min, abs=1e-12)


# ------------------------------------------------------------------ 7. secondary objective


@pytest.mark.parametrize("variant", ["nonrobust", "robust"])
def test_secondary_objectives_trade_off(designs, variant):
    vm, st = designs[(variant, "velocity_margin")], designs[(variant, "spring_torque")]
    robust = variant == "robust"
    ii = idx(robust)
    xs = {name: own_states(TABLE1, d.u, DT, robust) for name, d in (("vm", vm), ("st", st))}
    margin = {n: x[1:-1, ii["w1"]].min() for n, x in xs.items()}
    torque = {n: TABLE1.k * np.abs(x[:, ii["th1"]] - x[:, ii["th2"]]).max() for n, x in xs.items()}
    assert margin["vm"] >= margin["st"] - 1e-9
    assert torque["st"] <= torque["vm"] + 1e-9
    # and strictly: the two objectives pick different profiles
    assert margin["vm"] > margin["st"] + 1e-3
    assert torque["st"] < torque["vm"] - 1e-3
    # the spring_torque design sits on the velocity floor; objective values are reported
    assert margin["st"] == pytest.approx(EPS, abs=1e-6)
    assert st.objective_value == pytest.approx(torque["st"], rel=1e-6)
    assert vm.objective_value == pytest.approx(margin["vm"] * DT, rel=1e-6)


# ------------------------------------------------------------------------- 8. determinism


def test_design_is_deterministic():
    a = design(TABLE1, spec("robust", objective="spring_torque"))
    b = design(TABLE1, spec("robust", objective="spring_torque"))
    assert a.u.tobytes() == b.u.tobytes()
    assert a.trail == b.trail


# -------------------------------------------------------------------------------- 9. errors


@pytest.mark.parametrize(
    "changes,field",
    [
        (dict(umax=TABLE1.fs + EPS), "design.umax"),
        (dict(umax=0.2), "design.umax"),
        (dict(umax=3.8e-3), "design.umax"),
        (dict(dt=0.0), "design.dt"),
        (dict(dt=-0.005), "design.dt"),
        (dict(dt=float("nan")), "design.dt"),
        (dict(xf=0.0), "design.xf"),
        (dict(xf=-1.0), "design.xf"),
        (dict(epsilon=0.0), "design.epsilon"),
        (dict(epsilon=-1e-3), "design.epsilon"),
        (dict(variant="flexible"), "design.variant"),
        (dict(objective="least_impulse"), "design.objective"),
        (dict(max_tf=0.0), "design.max_tf"),
    ],
)
def test_design_spec_errors(changes, field):
    with pytest.raises(Rest2restError, match=field.replace(".", r"\.")):
        design(TABLE1, spec(**changes))


@pytest.mark.parametrize("max_tf", [0.3, 0.5, 0.56])
def test_max_tf_too_small_is_no_feasible(max_tf):
    # 0.3, 0.5: below the rigid-body bound 0.531 s; 0.56: above it but below the LP minimum 0.575 s
    with pytest.raises(Rest2restError, match="no feasible") as info:
        design(TABLE1, spec("nonrobust", max_tf=max_tf))
    assert "max_tf" in str(info.value)


def test_max_tf_exactly_at_minimum_is_feasible():
    """A cap exactly at the minimum (N = 115, tf = 0.575 s) still finds it (regression: the
    gallop once overshot the cap and returned "no feasible" without testing the cap)."""
    assert sparse_feasible(TABLE1, spec("nonrobust"), 115)
    d = design(TABLE1, spec("nonrobust", max_tf=0.5775))
    assert d.N == 115


@pytest.mark.parametrize(
    "changes,field",
    [
        (dict(J1=0.0), "plant.J1"),
        (dict(J1=-0.002), "plant.J1"),
        (dict(J2=0.0), "plant.J2"),
        (dict(k=0.0), "plant.k"),
        (dict(k=-1.0), "plant.k"),
        (dict(fs=0.1), "plant.fs"),  # fs < fc
        (dict(fc=-0.1), "plant.fc"),
        (dict(J1=float("nan")), "plant.J1"),
        (dict(k=float("nan")), "plant.k"),
        (dict(fs=float("inf")), "plant.fs"),
        (dict(beta=float("nan")), "plant.beta"),
        (dict(J2="0.01"), "plant.J2"),
    ],
)
def test_plant_errors(changes, field):
    values = TABLE1.as_dict()
    values.update(changes)
    with pytest.raises(Rest2restError, match=field.replace(".", r"\.")):
        Plant(**values)


# --------------------------------------------------------------- 10. bracket search (no LP)


def threshold_predicate(t: int, calls: list[int]):
    def feasible(n: int, slot: int) -> bool:
        calls.append(n)
        return n >= t

    return feasible


def check_trail(trail, lo, cap, t):
    for n, ok in trail:
        assert lo < n <= cap
        assert ok == (n >= t)


def first_round(guess):
    """The first probes min_samples uses around a guide's guess (None: no guide)."""
    return None if guess is None else [guess - 1, guess]


@pytest.mark.parametrize("lo", [0, 7, 106])
def test_bracket_search_finds_threshold(lo):
    """Caps far above the threshold; with and without first probes around a guess."""
    cap = lo + 5000
    for t in range(lo + 1, lo + 80):
        for guess in [None, lo + 1, lo + 2, t - 3, t - 1, t, t + 1, t + 4, t + 37, 2 * t + 3]:
            calls: list[int] = []
            N, trail = bracket_search(threshold_predicate(t, calls), lo, cap, first_round(guess))
            assert N == t, (t, guess)
            check_trail(trail, lo, cap, t)
            assert sorted(calls) == sorted(n for n, _ in trail)
            if t - 1 > lo:
                assert (t - 1, False) in trail
            assert (t, True) in trail
            # logarithmic in the distance searched, not a linear scan
            span = (t - lo) if guess is None else abs(guess - t) + 1
            assert len(trail) <= 4 * math.log2(span + 2) + 4, (t, guess, trail)


def test_bracket_search_none_when_infeasible_up_to_cap():
    for lo in (0, 10):
        for cap in range(lo + 1, lo + 60):
            for t in (cap + 1, cap + 10, 10**9):
                calls: list[int] = []
                N, trail = bracket_search(threshold_predicate(t, calls), lo, cap, None)
                assert N is None
                assert all(n <= cap for n in calls)
                assert all(ok is False for _, ok in trail)


def test_bracket_search_threshold_near_cap():
    """A threshold t <= cap is always found, even when the gallop overshoots the cap
    (regression: lo = 0, cap = 5, t = 5 once returned None without testing 5)."""
    failures = []
    for lo in (0, 7, 106):
        for t in range(lo + 1, lo + 70):
            for cap in range(t, t + 12):
                for guess in (None, t, t + 1):
                    N, trail = bracket_search(threshold_predicate(t, []), lo, cap, first_round(guess))
                    check_trail(trail, lo, cap, t)
                    if N != t:
                        failures.append((lo, t, cap, guess, N))
    assert not failures, f"{len(failures)} cases return a wrong N, e.g. (lo, t, cap, guess, N) = {failures[:5]}"


@pytest.mark.parametrize("lo", [0, 7, 106])
def test_bracket_search_finds_threshold_whatever_the_prediction(lo):
    """A prediction of the minimum, good, off or absurd, never costs the threshold; an exact one
    settles the search in the round after the first."""
    cap = lo + 400
    for t in range(lo + 1, lo + 60):
        for prediction in (t, t - 0.5, t + 3, t - 7, lo - 5.0, lo + 1.5, 10.0**6, None):
            calls: list[int] = []
            N, trail = bracket_search(threshold_predicate(t, calls), lo, cap, None, predict=lambda: prediction)
            assert N == t, (t, prediction)
            check_trail(trail, lo, cap, t)
            assert sorted(calls) == sorted(n for n, _ in trail)
            if prediction == t and t > lo + 3:
                assert len(trail) <= 4 and (t, True) in trail, (t, trail)


def test_bracket_search_first_probes_outside_range_are_clamped():
    """First probes above the cap or at/below lo still find the threshold."""
    assert bracket_search(lambda n, _: n >= 5, 0, 10, first=[20, 30])[0] == 5
    assert bracket_search(lambda n, _: n >= 5, 3, 10, first=[1, 3])[0] == 5


def test_plain_bisection_synthetic():
    for t in range(1, 200):
        N, solves = plain_bisection(lambda n: n >= t, 0, 256)
        assert N == t
        assert solves <= 8


# --------------------------------------------------------------------------- robust to k, J1, J2


@pytest.mark.parametrize("parameter", ["J1", "J2", "k"])
def test_sensitivity_states_are_central_differences_of_the_sampled_model(parameter):
    """Each sensitivity of design_matrices(plant, (p,)), run on an input, is the central difference
    of the nonrobust sampled model's state in p: d th2/d k for k, d (th1 - th2)/d J for J1, J2."""
    rng = np.random.default_rng(3)
    u = rng.uniform(0.0, UMAX, 60)
    Ad, Bd = zoh(*design_matrices(TABLE1, (parameter,)), DT)
    x = np.zeros((len(u) + 1, 6))
    for j, uj in enumerate(u):
        x[j + 1] = Ad @ x[j] + Bd * (uj - TABLE1.fc)
    h = 1e-5 * getattr(TABLE1, parameter)
    states = []
    for sign in (1, -1):
        plant = replace(TABLE1, **{parameter: getattr(TABLE1, parameter) + sign * h})
        A4, B4 = zoh(*design_matrices(plant), DT)
        y = np.zeros((len(u) + 1, 4))
        for j, uj in enumerate(u):
            y[j + 1] = A4 @ y[j] + B4 * (uj - plant.fc)
        states.append(y)
    fd = (states[0] - states[1]) / (2 * h)
    position = fd[:, 1] if parameter == "k" else fd[:, 0] - fd[:, 1]
    rate = fd[:, 3] if parameter == "k" else fd[:, 2] - fd[:, 3]
    np.testing.assert_allclose(x[:, 2], position, rtol=0, atol=1e-6 * np.abs(position).max())
    np.testing.assert_allclose(x[:, 5], rate, rtol=0, atol=1e-6 * np.abs(rate).max())


def test_zeroing_the_twist_sensitivity_to_one_of_k_j1_j2_zeroes_it_to_all():
    """k, J1 and J2 move the flexible mode's frequency (and J1 its gain, which a zero terminal twist
    makes harmless): a design robust to J1 alone has zero terminal sensitivity to k and J2 too, and
    what is left of an inertia error is the rigid body's offset, d thc/d ln J = -xf J / Jt."""
    d = design(TABLE1, spec("robust", robust_to=("J1",)))
    assert d.N == design(TABLE1, spec("robust")).N
    Ad, Bd = zoh(*design_matrices(TABLE1, ("k", "J1", "J2")), DT)
    x = np.zeros(10)
    for uj in d.u:
        x = Ad @ x + Bd * (uj - TABLE1.fc)
    sens = x[[2, 3, 4, 7, 8, 9]] * np.array([TABLE1.k, TABLE1.J1, TABLE1.J2] * 2)  # d . / d ln p
    assert np.abs(sens).max() < 1e-6 * XF
    Jt = TABLE1.J1 + TABLE1.J2
    thc = lambda J1, J2: (J1 * x_of(d.u, J1, J2)[0] + J2 * x_of(d.u, J1, J2)[1]) / (J1 + J2)  # noqa: E731
    h = 1e-6
    slope = (thc(TABLE1.J1 * (1 + h), TABLE1.J2) - thc(TABLE1.J1 * (1 - h), TABLE1.J2)) / (2 * h)
    assert slope == pytest.approx(-XF * TABLE1.J1 / Jt, rel=1e-4)


def x_of(u, J1, J2) -> np.ndarray:
    plant = replace(TABLE1, J1=J1, J2=J2)
    Ad, Bd = zoh(*design_matrices(plant), DT)
    x = np.zeros(4)
    for uj in u:
        x = Ad @ x + Bd * (uj - plant.fc)
    return x


@pytest.mark.parametrize("robust_to", [(), ("fc",), ("k", "k")])
def test_robust_to_must_name_distinct_stiffness_or_inertias(robust_to):
    with pytest.raises(Rest2restError, match=r"design.robust_to: must name distinct parameters of k, J1, J2"):
        spec("robust", robust_to=robust_to).check(TABLE1)


@pytest.mark.parametrize(("changes", "message"), [
    ({"k": 1e12}, "half periods per sample"),
    ({"J1": 1e-300}, "half periods per sample"),
    ({"dt": 1e-9}, "samples at dt = 1e-09 s exceed the 100000"),
])
def test_meaningless_magnitudes_are_refused_before_any_search_or_simulation(changes, message):
    """What used to hang for minutes: refused at once, naming design.dt or the simulation."""
    plant = replace(TABLE1, **{k: v for k, v in changes.items() if k != "dt"})
    s = spec("nonrobust", dt=changes.get("dt", DT))
    with pytest.raises(Rest2restError, match=f"design.dt: .*{message}"):
        s.check(plant)
    from rest2rest.simulation import simulate_batch

    with pytest.raises(Rest2restError, match=f"simulation: .*{message}"):
        simulate_batch([plant], np.full(10, 0.3), s.dt, 1.0 if "dt" not in changes else 1e-3)


def test_the_design_artefact_s1_column_is_the_sensitivity_of_th1_to_k():
    """s1 = d th1 / d k of the robust artefact, sign included, against central differences of the
    nonrobust sampled model under the design's own u."""
    from rest2rest.design.lp import design_table

    d = design(TABLE1, spec("robust"))
    frame, _ = design_table(d)
    h = 1e-5 * TABLE1.k
    th1 = []
    for k in (TABLE1.k + h, TABLE1.k - h):
        plant = replace(TABLE1, k=k)
        Ad, Bd = zoh(*design_matrices(plant), DT)
        x, path = np.zeros(4), [0.0]
        for uj in d.u:
            x = Ad @ x + Bd * (uj - plant.fc)
            path.append(x[0])
        th1.append(np.array(path))
    fd = (th1[0] - th1[1]) / (2 * h)
    np.testing.assert_allclose(frame["s1"], fd, rtol=0, atol=1e-6 * np.abs(fd).max())
    assert np.abs(fd).max() > 0.01  # a sensitivity that is there, with its sign


def test_the_terminal_sensitivity_residual_is_the_largest_of_every_sensitivity_and_its_rate():
    """robust_to k and J2: a terminal residual left in any of s2, q_J2 or their rates is the one reported."""
    d = design(TABLE1, spec("robust", robust_to=("k", "J2")))
    names = state_names(d.spec.sensitive)
    assert d.validation()["terminal_sensitivity_residual"] < 1e-7
    for name in ("s2", "q_J2", "s2d", "q_J2d"):
        states = d.states.copy()
        states[-1, names.index(name)] = 0.5
        assert replace(d, states=states).validation()["terminal_sensitivity_residual"] == 0.5, name


@pytest.mark.parametrize("variant", ["nonrobust", "robust"])
def test_the_velocity_margin_at_the_samples_is_the_least_w1_of_samples_2_to_N(designs, variant):
    """min_w1_samples: the least w1 of x(2..N) of an own recursion, not the terminal w1 = 0."""
    d = designs[(variant, "velocity_margin")]
    robust = variant == "robust"
    w1 = own_states(TABLE1, d.u, DT, robust)[1:d.N, idx(robust)["w1"]]
    got = d.validation()["min_w1_samples"]
    assert got == pytest.approx(w1.min(), abs=1e-9) and got >= EPS - 1e-9


@pytest.mark.parametrize("objective", [False, True])
def test_the_lp_bounds_the_first_input_by_the_breakaway_and_the_others_by_zero(objective):
    """In v = u - fc: v(1) >= fs + eps - fc, v(j) >= -fc and every v <= Umax - fc, phase-1 and design LP alike."""
    N, w = 60, 5  # columns [v(j), z(j+1)] per sample, 4 states
    lp = sparse_lp(TABLE1, spec("nonrobust"), N, objective)
    lower, upper = np.asarray(lp.col_lower_)[: N * w : w], np.asarray(lp.col_upper_)[: N * w : w]
    assert lower[0] == pytest.approx(TABLE1.fs + EPS - TABLE1.fc, rel=1e-12)
    np.testing.assert_allclose(lower[1:], -TABLE1.fc, rtol=1e-12)
    np.testing.assert_allclose(upper, UMAX - TABLE1.fc, rtol=1e-12)


def test_a_baseline_that_slides_backwards_before_tf_is_flagged_whatever_its_w1_at_tf():
    """rigid on a spring twice as stiff: disk 1 slides back at 2.1 rad/s between samples and still
    moves forward at 3.7 rad/s at tf.  No terminal constraint makes that w1(tf) round-off to allow."""
    d = design(replace(TABLE1, beta=0.0, k=2 * TABLE1.k), spec("rigid"))
    v = d.validation()
    assert d.states[-1, 2] > 3.0 and v["min_w1_between"] < -2.0
    assert v["reverses_between_samples"] is True


@pytest.mark.parametrize(("umax", "xf"), [(0.6, 1.0), (0.4, 0.3), (1.0, 2.0)])
def test_the_rigid_body_bound_proves_infeasible_exactly_the_n_below_it(umax, xf):
    """lower_bound_samples is the largest N with N dt < the rigid-body tf: N + 1 samples reach it."""
    tmin = rigid_body_min_time(TABLE1, umax, xf)
    lo = lower_bound_samples(TABLE1, spec(umax=umax, xf=xf))
    assert lo * DT < tmin <= (lo + 1) * DT
