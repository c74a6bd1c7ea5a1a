"""Between the moves of a corrected trial (trials/correction.py, docs/method.md section 11): when
disk 1 stuck, disk 2's ringing, the updated model plant, the stop rule, and the moves' designs."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..design.lp import Design, design, design_at, lower_bound_samples, min_samples
from ..design.minimax import Minimax
from ..design.spec import DesignSpec
from ..errors import Rest2restError
from ..plant import Plant
from ..simulation import simulate_batch
from .correction import Correction

# Below this amplitude (encoder counts) the ringing is too small to tell its frequency: k stays.
MIN_RINGING_COUNTS = 5
# The range and steps of the fc search: factors on the model fc, bisected.
FC_RANGE, FC_STEPS = (0.5, 2.0), 16
# Rows at most in one simulation of estimate_fc's rounds: 255 candidates for one trial (2 rounds).
FC_ROWS = 2048
# s above the rigid-body bound at which a correction's search opens (correction_move).
FIRST_GUESS = (0.15, 0.21)
# Relative range of the frequency grid of the ringing fit, and its points.
OMEGA_RANGE, OMEGA_POINTS = 0.3, 121


def stick_sample(th1_enc: np.ndarray, after: int, window: int, wait: int) -> int | None:
    """The first sample j in [after, after + wait] from which encoder 1 (rad) stays constant over
    the window (j .. j + window), or None: disk 1 did not stick in time."""
    for j in range(after, min(after + wait, th1_enc.size - window - 1) + 1):
        if np.all(th1_enc[j:j + window + 1] == th1_enc[j]):
            return j
    return None


@dataclass(frozen=True)
class Ringing:
    """Disk 2 about a stuck disk 1: y = th2 - th1 = exp(-sig tau) (A cos(omega tau) + B sin(omega tau)),
    tau = t - t0 (s); A, B rad, omega rad/s, sig 1/s; th1 rad, disk 1's angle to within a fraction
    of a count (the encoder's count plus the fitted offset of disk 2's ringing centre)."""

    t0: float
    A: float
    B: float
    omega: float
    sig: float
    th1: float

    def at(self, t: float) -> tuple[float, float]:
        """(y rad, y' rad/s) at time t, s."""
        tau = t - self.t0
        e, c, s = math.exp(-self.sig * tau), math.cos(self.omega * tau), math.sin(self.omega * tau)
        y = e * (self.A * c + self.B * s)
        dy = e * ((self.B * self.omega - self.sig * self.A) * c - (self.A * self.omega + self.sig * self.B) * s)
        return y, dy

    @property
    def amplitude(self) -> float:
        return math.hypot(self.A, self.B)


def _ringing_lsq(tau: np.ndarray, y: np.ndarray, omegas: np.ndarray, sig: float):
    """Least-squares (offset, A, B) (F, 3) and residual (F,) of y = offset + ringing, for each frequency."""
    e = np.exp(-sig * tau)[None, :]
    X = np.stack([np.ones((len(omegas), tau.size)), e * np.cos(omegas[:, None] * tau),
                  e * np.sin(omegas[:, None] * tau)], axis=2)  # (F, n, 3)
    coef = np.linalg.solve(X.transpose(0, 2, 1) @ X, (X.transpose(0, 2, 1) @ y)[..., None])[..., 0]
    res = ((y - (X @ coef[..., None])[..., 0]) ** 2).sum(1)
    return coef, res


def fit_ringing(t: np.ndarray, th1_enc: np.ndarray, th2_enc: np.ndarray, model: Plant, fit_frequency: bool,
                counts_per_rev: int) -> Ringing:
    """Disk 2's ringing over the window from the encoder angles (rad) at times t (s).

    y = th2 - th1 is fitted with a constant offset: disk 1's true angle lies up to half a count
    from its reading, and disk 2 rings about the true one (the offset, clipped to half a count,
    refines th1).  The frequency is the model's stuck-mode sqrt(k/J2) (damping beta/(2 J2) from
    the model), or, with fit_frequency and a ringing of at least MIN_RINGING_COUNTS counts, the
    best of a grid of +-OMEGA_RANGE about it refined to a tenth of its step.
    """
    tau = t - t[0]
    y = th2_enc - th1_enc[0]
    count = 2 * math.pi / counts_per_rev
    om = math.sqrt(model.k / model.J2)
    sig = model.beta / (2 * model.J2)
    omegas = np.array([om])
    coef, res = _ringing_lsq(tau, y, omegas, sig)
    if fit_frequency and math.hypot(*coef[0, 1:]) >= MIN_RINGING_COUNTS * count:
        grid = om * np.linspace(1 - OMEGA_RANGE, 1 + OMEGA_RANGE, OMEGA_POINTS)
        best = grid[np.argmin(_ringing_lsq(tau, y, grid, sig)[1])]
        omegas = best + (grid[1] - grid[0]) * np.linspace(-1, 1, 21)
        coef, res = _ringing_lsq(tau, y, omegas, sig)
    i = int(np.argmin(res))
    offset, A, B = (float(v) for v in coef[i])
    th1 = float(th1_enc[0]) + min(max(offset, -count / 2), count / 2)
    return Ringing(float(t[0]), A, B, float(omegas[i]), sig, th1)


def k_told(ringing: Ringing, estimator: str, counts_per_rev: int) -> bool:
    """Whether the ringing updates k: the fc_k estimator and at least MIN_RINGING_COUNTS of ringing."""
    return estimator == "fc_k" and ringing.amplitude >= MIN_RINGING_COUNTS * 2 * math.pi / counts_per_rev


def updated_k(model: Plant, ringing: Ringing, estimator: str) -> float:
    """k (N m/rad) for the next move: J2 omega^2 of the fitted ringing with fc_k, else the model's
    (the stuck mode's damping shifts omega by sig^2/omega, below 1e-4 relative: left out)."""
    return model.J2 * ringing.omega**2 if estimator == "fc_k" else model.k


def estimate_fc(models: list[Plant], profiles: np.ndarray, x0: np.ndarray, read: np.ndarray, landing: np.ndarray,
                dt: float, max_rows: int = FC_ROWS) -> np.ndarray:
    """fc (N m) per trial: the fc (fs scaled with it) whose exact simulation of the trial's move,
    from x0 (T, 4), puts disk 1 at landing (T,) rad at sample read (T,).

    Bisection (FC_STEPS halvings of FC_RANGE times the model's fc, all trials at once): the
    landing falls as fc grows, with a jump where disk 1 starts to stick mid-move, which a
    secant would not survive.  Trials whose landing is outside the range get its end.  The
    halvings are taken in rounds (fc_rounds): each round simulates every midpoint its halvings
    could visit in one batch (a simulation's cost is mostly per sample, not per row), then walks
    them; the midpoints are dyadic, exact in floating point, so the result is the plain bisection's
    (max_rows = trials: one halving per round, the plain bisection itself).
    """
    base = {p: np.array([getattr(m, p) for m in models]) for p in ("J1", "J2", "k", "fc", "fs", "beta")}
    lo, hi = np.full(len(models), FC_RANGE[0]), np.full(len(models), FC_RANGE[1])
    n = int(read.max())
    pad = max(0, n - profiles.shape[1])
    u = np.pad(profiles, ((0, 0), (0, pad)))[:, :n]
    for levels in fc_rounds(len(models), max_rows):
        lo, hi = _bisect_round(base, u, x0, read, landing, dt, lo, hi, levels)
    return base["fc"] * 0.5 * (lo + hi)


def fc_rounds(trials: int, max_rows: int = FC_ROWS) -> list[int]:
    """The halvings per round of estimate_fc's FC_STEPS for `trials` trials: as few rounds as
    keep a round's batch (trials x (2^levels - 1) rows) within max_rows, split evenly."""
    levels = max(1, int(math.log2(max_rows / trials + 1)))
    rounds = math.ceil(FC_STEPS / min(levels, FC_STEPS))
    return [FC_STEPS // rounds + (r < FC_STEPS % rounds) for r in range(rounds)]


def _bisect_round(base: dict, u: np.ndarray, x0: np.ndarray, read: np.ndarray, landing: np.ndarray, dt: float,
                  lo: np.ndarray, hi: np.ndarray, levels: int) -> tuple[np.ndarray, np.ndarray]:
    """`levels` halvings of [lo, hi] (factors on fc, (T,)): one simulation of the 2^levels - 1
    interior grid points of each trial's bracket, then the bisection's walk through them."""
    T, points = lo.size, 2**levels
    f = lo[:, None] + (hi - lo)[:, None] * (np.arange(1, points) / points)[None, :]  # (T, points - 1)
    rows = np.repeat(np.arange(T), points - 1)
    fc = base["fc"][rows] * f.ravel()
    batch = {**{p: v[rows] for p, v in base.items()}, "fc": fc, "fs": base["fs"][rows] * f.ravel()}
    th1 = simulate_batch(batch, u[rows], dt, 0.0, x0=x0[rows])["th1"][np.arange(rows.size), read[rows]]
    short = (th1 < landing[rows]).reshape(T, points - 1)  # lands short of the encoder: fc is smaller
    ilo, ihi, trial = np.zeros(T, dtype=int), np.full(T, points), np.arange(T)
    for _ in range(levels):
        mid = (ilo + ihi) // 2
        s = short[trial, mid - 1]
        ihi, ilo = np.where(s, mid, ihi), np.where(s, ilo, mid)
    grid = lambda i: lo + (hi - lo) * (i / points)
    return grid(ilo), grid(ihi)


def updated_plant(model: Plant, fc: float, k: float) -> Plant:
    """The model with fc updated, fs scaled with it, and k."""
    return replace(model, fc=fc, fs=model.fs * fc / model.fc, k=k)


def predicted_error(plant: Plant, tf: float, fc_tolerance: float) -> float:
    """rad: how far a move of tf s lands off when fc is off by fc_tolerance: tf^2 dfc / (2 Jt)."""
    return tf**2 * fc_tolerance * plant.fc / (2 * (plant.J1 + plant.J2))


def stop_reason(remaining: float, count: float, stop_counts: int) -> str | None:
    """Why no correction is designed for a remaining distance (rad) given one count (rad), or None."""
    if abs(remaining) < stop_counts * count:
        return f"within {stop_counts} encoder count(s) of the target ({remaining:+.4g} rad to go)"
    if remaining < 0:
        return f"overshot by {-remaining:.4g} rad: positive torque cannot move back"
    return None


# --------------------------------------------------------------------------- between two moves (both backends)


def window_estimate(t: np.ndarray, th1_enc: np.ndarray, th2_enc: np.ndarray, stuck: int, n_obs: int, model: Plant,
                    corr: Correction, counts_per_rev: int) -> tuple[Ringing, float]:
    """Disk 2's ringing over the observation window from sample `stuck` (n_obs samples; t s and
    the encoder angles rad from the move's start) and k (N m/rad) for the next move."""
    window = slice(stuck, stuck + n_obs + 1)
    ringing = fit_ringing(t[window], th1_enc[window], th2_enc[window], model, corr.estimator == "fc_k",
                          counts_per_rev)
    return ringing, updated_k(model, ringing, corr.estimator)


def landing_stop(ringing: Ringing, design_meta: dict, corr: Correction, counts_per_rev: int) -> str | None:
    """Why no correction follows the landing at ringing.th1 (rad; stop_reason), or None.  The rule
    needs the landing only, so both backends ask it before they pay for the fc estimate."""
    return stop_reason(design_meta["xf"] - ringing.th1, 2 * math.pi / counts_per_rev, corr.stop_counts)


@dataclass(frozen=True)
class NextMove:
    """A correction move: its design on the updated plant, the start state it was designed from
    (th1_0, th2_0 rad, w2_0 rad/s) and its record for the trial's metadata."""

    plant: Plant
    design: Design
    start: tuple[float, float, float]
    record: dict

    @property
    def x0(self) -> list[float]:
        """The estimated start state (th1, th2 rad, w1, w2 rad/s): disk 1 stuck."""
        return [self.start[0], self.start[1], 0.0, self.start[2]]


def next_move(model: Plant, fc: float, k: float, ringing: Ringing, t_start: float, index: int, design_meta: dict,
              corr: Correction, max_samples: int, counts_per_rev: int) -> tuple[NextMove | None, str | None]:
    """Correction move `index` starting at t_start (s, on the ringing's clock) on the model updated
    to fc (N m) and k (N m/rad), from disk 2's ringing predicted to t_start; at most max_samples
    long; for a landing the stop rule let through (landing_stop).  (the move, None), or (None, why
    not): an LP that cannot meet it, or a predicted error not below the remaining distance."""
    plant = updated_plant(model, fc, k)
    remaining = design_meta["xf"] - ringing.th1
    y, dy = ringing.at(t_start)
    start = (ringing.th1, ringing.th1 + y, dy)
    try:
        variant = correction_variant(corr, k_told(ringing, corr.estimator, counts_per_rev))
        dsg = correction_move(plant, correction_spec(design_meta, corr, start, max_samples, variant), corr.tf_factor)
    except Rest2restError as exc:
        return None, f"no correction move: {exc}"
    err = predicted_error(plant, dsg.tf, corr.fc_tolerance)
    if err >= remaining:
        return None, f"predicted error {err:.4g} rad is not below the remaining {remaining:.4g} rad"
    record = {"move": index, "N": dsg.N, "variant": dsg.spec.variant, "start": float(t_start), "fc": plant.fc,
              "k": plant.k, "start_state": list(start), "ringing_amplitude": ringing.amplitude, "predicted_error": err}
    return NextMove(plant, dsg, start, record), None


# --------------------------------------------------------------------------- the first move


def first_move(u: np.ndarray, design_meta: dict, aim: float) -> np.ndarray:
    """The first move's profile u (N m): the design's own at aim 1, else the same design (its
    variant, settings and plant, from the artefact's metadata) redesigned for aim xf."""
    if aim == 1:
        return u
    fields = ("variant", "dt", "umax", "xf", "epsilon", "objective", "max_tf", "robust_to")
    settings = {k: design_meta[k] for k in fields if k in design_meta}
    if "robust_to" in settings:
        settings["robust_to"] = tuple(settings["robust_to"])
    spec = DesignSpec(**{**settings, "xf": aim * design_meta["xf"]})
    mm = None
    if "minimax" in design_meta:
        m = design_meta["minimax"]
        mm = Minimax(box=dict(m["box"]), scenarios=m["scenarios"], points=m["points"], tf_factor=m["tf_factor"])
    return design(Plant(**design_meta["plant"]), spec, mm).u


def correction_variant(corr: Correction, k_updated: bool) -> str:
    """The LP variant of a correction: corr.variant, auto resolved: robust when k was not updated
    from the ringing (its terminal sensitivity to k zeroed instead), else nonrobust."""
    if corr.variant != "auto":
        return corr.variant
    return "nonrobust" if k_updated else "robust"


def correction_spec(design_meta: dict, corr: Correction, start: tuple, max_samples: int,
                    variant: str | None = None) -> DesignSpec:
    """The correction LP: the batch design's dt, umax, xf (absolute), epsilon and objective, the
    variant (default corr.variant; nonrobust on the damped model: DesignSpec.damped), from
    `start` (th1_0, th2_0, w2_0), at most max_samples long."""
    variant = variant or corr.variant
    return DesignSpec(variant=variant, dt=design_meta["dt"], umax=design_meta["umax"], xf=design_meta["xf"],
                      epsilon=design_meta.get("epsilon", 1e-3), objective=design_meta.get("objective", "velocity_margin"),
                      max_tf=max_samples * design_meta["dt"], start=start, damped=variant == "nonrobust")


def correction_move(plant: Plant, spec: DesignSpec, tf_factor: float) -> Design:
    """The correction: the minimal N of the LP from spec.start (phase-1 LPs only), then the
    velocity-margin LP at ceil(tf_factor N) samples (at most spec.max_tf), by dual simplex.

    The search opens at FIRST_GUESS samples above the rigid-body bound: from the stuck, ringing
    states first moves leave over the default box the minimum lay 27 to 44 samples above it at
    dt 5 ms (the flexible mode's period and the breakaway set it, not the distance), so one round
    usually brackets it.
    """
    spec.check(plant)
    lo = lower_bound_samples(plant, spec)
    guess = [lo + round(g / spec.dt) for g in FIRST_GUESS]
    fastest, _, _ = min_samples(plant, spec, first=guess)
    N = min(math.ceil(tf_factor * fastest - 1e-9), math.floor(spec.max_tf / spec.dt + 1e-9))
    if N <= fastest:  # no room for margin: the minimal N, where the interior point is the robust choice
        return design_at(plant, spec, fastest)
    return design_at(plant, spec, N, solver="simplex")
