"""Exact, event-driven stick-slip simulation of the two-mass plant (method.md).

    J1 th1'' + beta (w1 - w2) + k (th1 - th2) = u - f
    J2 th2'' - beta (w1 - w2) - k (th1 - th2) = 0

Friction on disk 1 (static fs + Coulomb fc, N m), with u_sum = u - k (th1 - th2) - beta (w1 - w2):
sliding (w1 != 0) f = fc sign(w1); stuck (w1 == 0, |u_sum| <= fs) f = u_sum; breakaway when
|u_sum| > fs, in the direction sign(u_sum).  At slip onset and whenever w1 reaches 0 the rule is
the same: slide in direction sign(u_sum) if |u_sum| > fs, else stick.

Within one friction mode the plant is linear with constant forcing, and in both modes it splits
into a rigid part c(t) = c0 + c1 t + a t^2/2 and one damped oscillator y'' + 2 sig y' + om2 y = om2 yeq:

    sliding (s = +-1): y = th1 - th2, c = (J1 th1 + J2 th2)/Jt, F = u - s fc, a = F/Jt,
                       om2 = k mu, 2 sig = beta mu, yeq = F J2/(k Jt)   (Jt = J1 + J2, mu = 1/J1 + 1/J2)
                       th1 = c + (J2/Jt) y, th2 = c - (J1/Jt) y
    stuck   (s = 0):   y = th2 - th1, c = th1 (fixed), a = 0, om2 = k/J2, 2 sig = beta/J2, yeq = 0
                       th1 = c, th2 = c + y;  u_sum = u + k y + beta y'

so every quantity is closed form in t.  The event functions are s w1 (sliding; its convexity
changes only at zeros of y'''), u_sum -+ fs (stuck; monotone between zeros of y''') and the sector
boundaries of the friction ripple (sliding; th1 is monotone).  Each interval is cut at the next zero
of y''' (closed form), so on every piece w1' resp. u_sum is monotone: a zero of w1 that dips below
0 and comes back is found from the sign of w1' at the ends (interior extremum), never missed.
Roots are polished with a bracketed, safeguarded Newton iteration to ~1e-14 s.

All trials of a batch are advanced together, sample by sample; only trials with an event inside
the current interval take the event-resolving path.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from .errors import Rest2restError
from .plant import PARAMETERS, Plant, check_sampling

if TYPE_CHECKING:
    import pandas as pd

COLUMNS = ("t", "th1", "th2", "w1", "w2", "mode", "f", "spring", "E", "W_in", "W_friction", "W_damping")
_TOL_T = 1e-14  # s, root-polishing tolerance
_MIN_PHASE = 1e-11  # rad: a zero of y''' closer than this to the piece start is the one just passed
_MAX_PIECES = 10_000  # per interval; only a degenerate input could need more


class TooManyEvents(Rest2restError):
    """More than _MAX_PIECES events in one sample interval: a degenerate plant or input (the identification's
    optimiser takes it as a rejected step; anywhere else it ends the run)."""


# --------------------------------------------------------------------------- validation


def _floats(value, name: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise Rest2restError(f"{name}: expected numbers") from None


def _scalar(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise Rest2restError(f"{name}: expected a number, got {value!r}")
    return float(value)


def _plant_arrays(plants) -> dict[str, np.ndarray]:
    """Per-trial parameters, shape (T,), from a sequence of Plant or a mapping of arrays."""
    if isinstance(plants, Mapping):
        missing = [p for p in PARAMETERS if p not in plants]
        extra = sorted(map(str, set(plants) - set(PARAMETERS)))
        if missing or extra:
            raise Rest2restError(f"plants: expected keys {', '.join(PARAMETERS)}; missing {missing}, unknown {extra}")
        cols = {p: np.atleast_1d(_floats(plants[p], f"plants.{p}")) for p in PARAMETERS}
        shape = cols["J1"].shape
        for name, v in cols.items():
            if v.ndim != 1 or v.shape != shape or v.size == 0:
                raise Rest2restError(f"plants.{name}: expected a non-empty 1-D array of shape {shape}, got {v.shape}")
        checks = [(name, "must be finite", lambda v: ~np.isfinite(v)) for name in PARAMETERS]
        checks += [(name, "must be > 0", lambda v: v <= 0) for name in ("J1", "J2", "k")]
        checks += [(name, "must be >= 0", lambda v: v < 0) for name in ("fc", "beta")]
        for name, message, bad in checks:
            if np.any(bad(cols[name])):
                raise Rest2restError(f"plants.{name}[{np.flatnonzero(bad(cols[name]))[0]}]: {message}")
        if np.any(cols["fs"] < cols["fc"]):
            i = np.flatnonzero(cols["fs"] < cols["fc"])[0]
            raise Rest2restError(f"plants.fs[{i}]: static friction must be >= Coulomb friction fc")
        return cols
    if isinstance(plants, Sequence) and len(plants) > 0 and all(isinstance(p, Plant) for p in plants):
        return {p: np.array([getattr(q, p) for q in plants], dtype=float) for p in PARAMETERS}
    raise Rest2restError("plants: expected a non-empty sequence of Plant or a mapping of parameter arrays")


def _check_profile(u, dt, settle, substeps, per_trial: bool = False) -> tuple[np.ndarray, float, int]:
    """Validated u (N,) N m (per_trial: (N,) or (T, N)), dt s, and the number M of settle samples."""
    u = _floats(u, "u")
    if u.ndim != 1 and not (per_trial and u.ndim == 2):
        raise Rest2restError(f"u: expected a 1-D array of torques (N m), got shape {u.shape}")
    if not np.all(np.isfinite(u)):
        raise Rest2restError("u: contains NaN or inf")
    dt, settle = _scalar(dt, "dt"), _scalar(settle, "settle")
    if not (math.isfinite(dt) and dt > 0):
        raise Rest2restError(f"dt: must be finite and > 0 (s), got {dt!r}")
    if not (math.isfinite(settle) and settle >= 0):
        raise Rest2restError(f"settle: must be finite and >= 0 (s), got {settle!r}")
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise Rest2restError(f"substeps: must be an integer >= 1, got {substeps!r}")
    if u.shape[-1] == 0 and settle == 0:
        raise Rest2restError("u: empty profile and no settle window: nothing to simulate")
    return u, dt, math.ceil(settle / dt - 1e-9) if settle > 0 else 0


def _check_ripples(ripples, n_trials: int) -> np.ndarray | None:
    """Friction factors per trial and sector, shape (T, S), or None for constant friction."""
    if ripples is None:
        return None
    r = _floats(ripples, "ripple")
    if r.ndim == 1:
        r = np.broadcast_to(r, (n_trials, r.size))
    if r.ndim != 2 or r.shape[0] != n_trials or r.shape[1] == 0:
        raise Rest2restError(f"ripple: expected shape (S,) or ({n_trials}, S) with S >= 1, got {np.shape(ripples)}")
    if not np.all(np.isfinite(r)) or np.any(r <= 0):
        raise Rest2restError("ripple: factors must be finite and > 0")
    return np.ascontiguousarray(r)


def _check_x0(x0, n_trials: int) -> np.ndarray:
    if x0 is None:
        return np.zeros((n_trials, 4))
    x = _floats(x0, "x0")
    if x.shape == (4,):
        x = np.tile(x, (n_trials, 1))
    if x.shape != (n_trials, 4):
        raise Rest2restError(f"x0: expected [th1, th2, w1, w2] of shape (4,) or ({n_trials}, 4), got {np.shape(x0)}")
    if not np.all(np.isfinite(x)):
        raise Rest2restError("x0: contains NaN or inf")
    return x.copy()


# --------------------------------------------------------------------------- closed forms


def _cs(D, w, t):
    """Basis C(t), S(t) of y'' = -D y: C(0) = 1, S(0) = 0, C' = -D S, S' = C (w = sqrt|D|, 1/s)."""
    if (D > 0).all():
        wt = w * t
        return np.cos(wt), np.sin(wt) / w
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        wt = w * t
        under, over = D > 0, D < 0
        C = np.where(under, np.cos(wt), np.where(over, np.cosh(wt), 1.0))
        S = np.where(under, np.sin(wt) / w, np.where(over, np.sinh(wt) / w, t))
    return C, S


def _first_zero(z0, P, D, w):
    """First t > 0 (s) where z0 C(t) + P S(t) = 0, inf if none."""
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        phase = np.mod(-np.arctan2(z0, P / w), np.pi)
        t = np.where(phase < _MIN_PHASE, phase + np.pi, phase) / w
        if not (D > 0).all():
            rho = -z0 * w / P
            t_over = np.where((rho > 0) & (rho < 1), np.arctanh(rho) / w, np.inf)
            t_crit = -z0 / P
            t_over = np.where(t_over * w < _MIN_PHASE, np.inf, t_over)
            t_crit = np.where(t_crit > 0, t_crit, np.inf)
            t = np.where(D > 0, t, np.where(D < 0, t_over, t_crit))
    return t


class _Piece(NamedTuple):
    """One trial's closed-form motion in a fixed mode, from local time 0 (arrays of shape (n,))."""

    s: np.ndarray  # mode: +1/-1 sliding, 0 stuck
    c0: np.ndarray  # rigid part: position rad, velocity rad/s, acceleration rad/s^2
    c1: np.ndarray
    a: np.ndarray
    yeq: np.ndarray  # oscillator equilibrium rad, deviation y0 rad, rate v0 rad/s
    y0: np.ndarray
    v0: np.ndarray
    sig: np.ndarray  # decay rate 1/s, om2 = natural frequency^2 1/s^2, D = om2 - sig^2, w = sqrt|D|
    om2: np.ndarray
    D: np.ndarray
    w: np.ndarray
    nsig: np.ndarray  # -sig, -om2, -2 sig and a/2, once per piece rather than once per evaluation
    nom2: np.ndarray
    n2sig: np.ndarray
    ha: np.ndarray
    al1: np.ndarray  # th1 = c + al1 y, th2 = c + al2 y
    al2: np.ndarray
    fc: np.ndarray  # friction of the current sector, N m
    fs: np.ndarray
    k: np.ndarray
    beta: np.ndarray
    bound: np.ndarray  # next sector boundary in the sliding direction, rad
    u: np.ndarray  # motor torque held over the interval, N m


def _nonzero(mask) -> np.ndarray:
    """Indices of the true entries of a 1-D mask (np.flatnonzero without its ravel)."""
    return mask.nonzero()[0]


def _take(p: _Piece, i) -> _Piece:
    return _Piece(*(f[i] for f in p))


def _eval(p: _Piece, t):
    """State at local time t (s): th1, th2, w1, w2, and y'' (1/s^2), y''' (1/s^3) of the oscillator."""
    C, S = _cs(p.D, p.w, t)
    e = np.exp(p.nsig * t)
    sS = p.sig * S
    y = e * ((C + sS) * p.y0 + S * p.v0)
    v = e * (p.nom2 * S * p.y0 + (C - sS) * p.v0)
    y2 = p.n2sig * v - p.om2 * y
    y3 = p.n2sig * y2 - p.om2 * v
    c = p.c0 + t * (p.c1 + p.ha * t)
    cd = p.c1 + p.a * t
    Y = p.yeq + y
    return c + p.al1 * Y, c + p.al2 * Y, cd + p.al1 * v, cd + p.al2 * v, y, v, y2, y3


def _u_sum_of(p: _Piece, e):
    """Stuck mode: u_sum (N m) and its rate (N m/s) from the state e = _eval(p, t)."""
    _, _, _, _, y, v, y2, _ = e
    return p.u + p.k * y + p.beta * v, p.k * v + p.beta * y2


def _u_sum(p: _Piece, t):
    """Stuck mode: u_sum (N m) and its rate (N m/s) at local time t."""
    return _u_sum_of(p, _eval(p, t))


def _w1_of(p: _Piece, e):
    """Sliding mode: g = s w1 (rad/s) and g' (rad/s^2) from the state e = _eval(p, t)."""
    _, _, w1, _, _, _, y2, _ = e
    return p.s * w1, p.s * (p.a + p.al1 * y2)


def _w1_event(p: _Piece, t):
    """Sliding mode: g = s w1 (rad/s) and g' (rad/s^2) at local time t."""
    return _w1_of(p, _eval(p, t))


def _w1_extremum(p: _Piece, t):
    """Sliding mode: g' and g'' of g = s w1."""
    _, _, _, _, _, _, y2, y3 = _eval(p, t)
    return p.s * (p.a + p.al1 * y2), p.s * p.al1 * y3


def _sector_event(p: _Piece, t):
    """Sliding mode: signed distance past the next sector boundary (rad) and its rate."""
    th1, _, w1, _, _, _, _, _ = _eval(p, t)
    return p.s * (th1 - p.bound), p.s * w1


def _damping_integral(p: _Piece, t):
    """Integral over [0, t] of y'(tau)^2 d tau (rad^2/s), closed form in every damping regime."""
    A = p.v0
    B = -(p.om2 * p.y0 + p.sig * p.v0)  # y' = exp(-sig tau) (A C + B S)
    C2, S2 = _cs(p.D, p.w, 2.0 * t)  # C(2 tau), S(2 tau)
    g = np.exp(-2.0 * p.sig * t)
    dS, dC = g * S2, g * C2 - 1.0
    # d/dt (g S(2t)) = 2 g C(2t) - 2 sig g S(2t), d/dt (g C(2t)) = -2 D g S(2t) - 2 sig g C(2t): invert (det 4 om2)
    I_s = -(p.sig * dS + dC) / (2.0 * p.om2)
    I_c = (p.D * dS - p.sig * dC) / (2.0 * p.om2)
    x = 2.0 * p.sig * t
    with np.errstate(invalid="ignore", divide="ignore"):
        I_0 = t * np.where(x == 0.0, 1.0, -np.expm1(-x) / x)
        underdamped = p.D > p.sig**2
        I_ss = np.where(underdamped, (I_0 - I_c) / (2.0 * p.D), 0.0)
        if not np.all(underdamped):
            _, S1 = _cs(p.D, p.w, t)
            I_ss = np.where(underdamped, I_ss, (I_s - g * S1**2) / (2.0 * p.sig))
    return A * A * 0.5 * (I_0 + I_c) + A * B * I_s + B * B * I_ss


def _root(fun, lo, hi, f_lo):
    """t in [lo, hi] (s) where f changes sign, f_lo = f(lo): safeguarded Newton, to ~1e-14 s.

    fun(j, t) -> (f, df/dt) for the problems with indices j; the bracket keeps the sign change.
    """
    lo, hi = lo.copy(), hi.copy()
    sign = np.sign(f_lo)
    t = np.where(sign == 0, lo, 0.5 * (lo + hi))
    todo = _nonzero(sign != 0)
    for _ in range(200):
        if todo.size == 0:
            return t
        f, df = fun(todo, t[todo])
        f, df, tt = f * sign[todo], df * sign[todo], t[todo]
        same = f > 0  # still on the side of lo
        l = lo[todo] = np.where(same, tt, lo[todo])
        h = hi[todo] = np.where(same, hi[todo], tt)
        with np.errstate(invalid="ignore", divide="ignore"):
            tn = tt - f / df
        tn = np.where((tn > l) & (tn < h), tn, 0.5 * (l + h))
        t[todo] = np.where(f == 0, tt, tn)
        tol = _TOL_T + 4.0 * np.finfo(float).eps * np.abs(tt)
        todo = todo[(f != 0) & (np.abs(tn - tt) > tol) & (h - l > tol)]
    raise Rest2restError("simulation: event root finding did not converge")


# --------------------------------------------------------------------------- events within one piece


class _Trials:
    """Per-trial parameters (T,) and the stuck/sliding oscillator constants derived from them, stacked so that
    one fancy index gathers a piece's constants (a step's cost is its count of numpy calls, not their size)."""

    def __init__(self, cols: dict[str, np.ndarray], ripple: np.ndarray | None):
        self.J1, self.J2, self.k = cols["J1"], cols["J2"], cols["k"]
        self.fc, self.fs, self.beta = cols["fc"], cols["fs"], cols["beta"]
        self.ripple = ripple
        self.n_sectors = 1 if ripple is None else ripple.shape[1]
        self.index = np.arange(self.J1.size)
        self.Jt = self.J1 + self.J2
        mu = 1.0 / self.J1 + 1.0 / self.J2
        # row 0: stuck (disk 2 on the spring), row 1: sliding (relative mode)
        self.om2 = np.stack([self.k / self.J2, self.k * mu])
        self.sig = np.stack([0.5 * self.beta / self.J2, 0.5 * self.beta * mu])
        self.D = self.om2 - self.sig**2
        self.w = np.sqrt(np.abs(self.D))
        zero, one = np.zeros_like(self.J1), np.ones_like(self.J1)
        # per mode: sig, om2, D, w, al1, al2 (th1 = c + al1 y, th2 = c + al2 y), -sig, -om2, -2 sig; (9, 2, T)
        self.modal = np.stack([self.sig, self.om2, self.D, self.w, np.stack([zero, self.J2 / self.Jt]),
                               np.stack([one, -self.J1 / self.Jt]), -self.sig, -self.om2, -2.0 * self.sig])
        self.const = np.stack([self.J1, self.J2, self.k, self.Jt, self.beta, self.fc, self.fs])  # (7, T)

    def friction(self, i, sector):
        """fc, fs (N m) of trials i in their current sectors."""
        if self.ripple is None:
            return self.fc[i], self.fs[i]
        r = self.ripple[i, sector % self.n_sectors]
        return self.fc[i] * r, self.fs[i] * r


def _sliding(th1, th2, w1, w2, J1, J2, k, Jt, u, s, fc):
    """Sliding mode's c0, c1 (rad, rad/s), a (rad/s^2), yeq, y (rad), v0 (rad/s) of a piece."""
    F = u - s * fc
    return ((J1 * th1 + J2 * th2) / Jt, (J1 * w1 + J2 * w2) / Jt, F / Jt, F * J2 / (k * Jt), th1 - th2, w1 - w2)


def _stuck(th1, th2, w1, w2):
    """Stuck mode's c0, c1, a, yeq, y, v0 of a piece (as _sliding)."""
    zero = np.zeros(th1.shape)  # shared: no field of a piece is ever written
    return th1, zero, zero, zero, th2 - th1, w2 - w1


def _piece(tr: _Trials, i, x, mode, sector, u: np.ndarray) -> _Piece:
    """Closed-form motion of trials i from states x (n, 4) in their current modes and sectors, under u (n,) N m.
    A batch in one mode computes that mode's closed form only; a mixed one picks each trial's by its mode."""
    th1, th2, w1, w2 = x.T
    J1, J2, k, Jt, beta, fc, fs = tr.const[:, i]
    if tr.ripple is not None:
        r = tr.ripple[i, sector % tr.n_sectors]
        fc, fs = fc * r, fs * r
    slide = mode != 0
    n_slide = np.count_nonzero(slide)
    s = mode.astype(float)
    if n_slide == slide.size:
        sig, om2, D, w, al1, al2, nsig, nom2, n2sig = tr.modal[:, 1, i]
        c0, c1, a, yeq, y, v0 = _sliding(th1, th2, w1, w2, J1, J2, k, Jt, u, s, fc)
    elif n_slide == 0:
        sig, om2, D, w, al1, al2, nsig, nom2, n2sig = tr.modal[:, 0, i]
        c0, c1, a, yeq, y, v0 = _stuck(th1, th2, w1, w2)
    else:
        sig, om2, D, w, al1, al2, nsig, nom2, n2sig = tr.modal[:, slide.astype(np.intp), i]
        c0, c1, a, yeq, y, v0 = (np.where(slide, on, off) for on, off in zip(
            _sliding(th1, th2, w1, w2, J1, J2, k, Jt, u, s, fc), _stuck(th1, th2, w1, w2)))
    if tr.ripple is None:
        bound = np.full(s.shape, np.inf)
    else:
        bound = (sector + (mode > 0)) * (2.0 * np.pi / tr.n_sectors)
    return _Piece(s=s, c0=c0, c1=c1, a=a, yeq=yeq, y0=y - yeq, v0=v0, sig=sig, om2=om2, D=D, w=w, nsig=nsig, nom2=nom2,
                  n2sig=n2sig, ha=0.5 * a, al1=al1, al2=al2, fc=fc, fs=fs, k=k, beta=beta, bound=bound, u=u)


def _next_inflection(p: _Piece):
    """First zero of y''' after local time 0 (s): w1' (sliding) and u_sum (stuck) are monotone before it."""
    y2 = p.n2sig * p.v0 - p.om2 * p.y0
    y3 = p.n2sig * y2 - p.om2 * p.v0
    # y''' solves the homogeneous oscillator: y'''(t) = exp(-sig t) (y3 C + (y4 + sig y3) S)
    return _first_zero(y3, p.nsig * y3 - p.om2 * y2, p.D, p.w)


def _stuck_events(p: _Piece, b, e0, eb, stuck):
    """Breakaway time in [0, b] (s; inf if none) and direction, for the stuck trials (u_sum monotone; the
    others' entries are meaningless); e0, eb: the states _eval at 0 and b."""
    us0 = p.u + p.k * e0[4] + p.beta * e0[5]  # u_sum (_u_sum_of) at 0 and b
    usb = p.u + p.k * eb[4] + p.beta * eb[5]
    now = np.abs(us0) > p.fs
    up = ~now & (usb > p.fs)
    down = ~now & ~up & (usb < -p.fs)
    t = np.where(now, 0.0, np.inf)
    direction = np.where(now, np.sign(us0), np.where(up, 1.0, -1.0))
    j = _nonzero((up | down) & stuck)
    if j.size:
        q = _take(p, j)
        thr = np.where(up[j], q.fs, -q.fs)

        def f(i, tt):
            us, dus = _u_sum(_take(q, i), tt)
            return us - thr[i], dus

        t[j] = _root(f, np.zeros(j.size), b[j], us0[j] - thr)
    return t, direction


def _stop_time(p: _Piece, g0, b, e0, eb, slide):
    """First time in [0, b] (s; inf if none) where g = s w1 of the sliding trials reaches 0 (g0 = g(0);
    e0, eb: the states _eval at 0 and b; the others' entries are meaningless).

    g' is monotone on the piece, so: g0 > 0 >= g(b) is a single crossing; g0 > 0, g(b) > 0 and
    g'(0) < 0 < g'(b) is a dip to an interior minimum, a stop if g is <= 0 there.  At slip onset
    (g0 == 0, the rule has chosen this direction) the slip is never undone at t = 0, which would
    chatter; it stops only after a positive excursion, past the interior maximum of a falling g.
    A g0 < 0 (round-off just past a stop) stops at once.
    """
    d0 = p.s * (p.a + p.al1 * e0[6])  # g' at 0 (_w1_of)
    gb, db = _w1_of(p, eb)
    moving, stopped = g0 > 0, gb <= 0
    cross = moving & stopped
    after_max = (g0 == 0) & stopped & (d0 > 0) & (db < 0)
    dip = moving & (gb > 0) & (d0 < 0) & (db > 0)
    t = np.where(g0 < 0, 0.0, np.inf)
    j = _nonzero((after_max | dip) & slide)
    if j.size:
        lo, hi, f_lo = np.zeros_like(b), b.copy(), g0.copy()
        q = _take(p, j)
        te = _root(lambda i, tt: _w1_extremum(_take(q, i), tt), np.zeros(j.size), b[j], d0[j])
        ge = _w1_event(q, te)[0]
        am = after_max[j]
        lo[j] = np.where(am, te, 0.0)
        hi[j] = np.where(am, b[j], te)
        f_lo[j] = np.where(am, ge, g0[j])
        cross[j] = np.where(am, ge > 0, ge <= 0)
    else:
        lo, hi, f_lo = None, b, g0
    j = _nonzero(cross & slide)
    if j.size:
        q = _take(p, j)
        t[j] = _root(lambda i, tt: _w1_event(_take(q, i), tt), np.zeros(j.size) if lo is None else lo[j], hi[j],
                     f_lo[j])
    return t


def _crossing_time(p: _Piece, th1_0, t_end, slide):
    """Time in [0, t_end] (s; inf if none) where th1 of the sliding trials reaches the next sector boundary
    (th1 monotone; the others' entries are meaningless)."""
    p0 = p.s * (th1_0 - p.bound)
    pe = _sector_event(p, t_end)[0]
    t = np.where(p0 >= 0, 0.0, np.inf)
    j = _nonzero((p0 < 0) & (pe >= 0) & slide)
    if j.size:
        q = _take(p, j)
        t[j] = _root(lambda i, tt: _sector_event(_take(q, i), tt), np.zeros(j.size), t_end[j], p0[j])
    return t


_NONE, _STOP, _CROSS, _BREAK = 0, 1, 2, 3


def _events(tr: _Trials, p: _Piece, x, b, e0, eb):
    """First event of each trial in [0, b]: time (s), kind (_NONE.._BREAK), breakaway direction
    (e0, eb: the states _eval at 0 and b, each evaluated once for all trials).  The stuck and the
    sliding trials' tests run elementwise on all trials and are picked by mode (fewer numpy calls
    than splitting the batch); only the trials with an event inside find its root."""
    stuck = p.s == 0
    slide = ~stuck
    n_stuck = np.count_nonzero(stuck)
    if n_stuck:
        t_st, direction = _stuck_events(p, b, e0, eb, stuck)
        if n_stuck == b.size:  # the sliding trials' tests skipped: none is
            return t_st, np.where(np.isfinite(t_st), _BREAK, _NONE).astype(np.int8), direction
    t_sl = _stop_time(p, p.s * x[:, 2], b, e0, eb, slide)
    k_sl = np.where(np.isfinite(t_sl), _STOP, _NONE)
    if tr.ripple is not None:
        t_cross = _crossing_time(p, x[:, 0], np.minimum(t_sl, b), slide)
        first = np.isfinite(t_cross)  # t_cross <= t_stop: a boundary reached at the stop is crossed first
        k_sl = np.where(first, _CROSS, k_sl)
        t_sl = np.where(first, t_cross, t_sl)
    if not n_stuck:
        return t_sl, k_sl.astype(np.int8), np.zeros(b.shape)
    t = np.where(stuck, t_st, t_sl)
    kind = np.where(stuck, np.where(np.isfinite(t_st), _BREAK, _NONE), k_sl).astype(np.int8)
    return t, kind, np.where(stuck, direction, 0.0)


# --------------------------------------------------------------------------- time stepping


def _friction_now(tr: _Trials, x, mode, sector, u: np.ndarray):
    """Friction torque f (N m) just after the current instant and u_sum (N m), under u (T,) N m."""
    fc, fs = (tr.fc, tr.fs) if tr.ripple is None else tr.friction(tr.index, sector)
    u_sum = u - tr.k * (x[:, 0] - x[:, 1]) - tr.beta * (x[:, 2] - x[:, 3])
    return np.where(mode != 0, mode * fc, u_sum), u_sum, fs


def _piece_step(tr: _Trials, ix, x, mode, sector, acc, rem, u: np.ndarray):
    """Advance trials ix to their next event or inflection or the end of the interval; True where done.
    acc (T, 3): the energy bookkeeping (J), updated; None: none kept (a fit wants only the angles)."""
    xs, md, sec, r, u = x[ix], mode[ix], sector[ix], rem[ix], u[ix]
    p = _piece(tr, ix, xs, md, sec, u)
    t_infl = _next_inflection(p)
    end = t_infl >= r
    b = np.where(end, r, t_infl)
    t2 = np.zeros((2, b.size))  # at 0 and at b in one evaluation
    t2[1] = b
    e = _eval(p, t2)
    e0, eb = tuple(v[0] for v in e), tuple(v[1] for v in e)
    t_ev, kind, direction = _events(tr, p, xs, b, e0, eb)
    event = kind != _NONE
    th1, th2, w1, w2 = eb[:4]
    tau, done = b, end  # no event (the common case): every trial reaches b in its mode
    if event.any():  # only the trials with an event end before b, and change mode or sector there
        tau, done = np.where(event, t_ev, b), ~event & end
        j = _nonzero(event)
        th1, th2, w1, w2 = (v.copy() for v in eb[:4])
        th1[j], th2[j], w1[j], w2[j] = _eval(_take(p, j), tau[j])[:4]
        stop = kind == _STOP
        w1 = np.where(stop, 0.0, w1)
        # w1 reached 0: slide on in the direction of u_sum if it beats static friction, else stick
        u_sum = u - p.k * (th1 - th2) + p.beta * w2
        new_mode = np.where(np.abs(u_sum) > p.fs, np.sign(u_sum), 0.0)
        mode[ix] = np.where(stop, new_mode, np.where(kind == _BREAK, direction, md))
        sector[ix] = sec + np.where(kind == _CROSS, p.s, 0.0).astype(sector.dtype)
    if acc is not None:
        dth1 = th1 - xs[:, 0]
        acc[ix, 0] += u * dth1
        acc[ix, 1] += p.s * p.fc * dth1
        acc[ix, 2] += p.beta * _damping_integral(p, tau)
    for col, v in enumerate((th1, th2, w1, w2)):  # column by column: cheaper than np.stack
        x[ix, col] = v
    rem[ix] = r - tau
    return done


def _run(tr: _Trials, u_steps: np.ndarray, h, x0: np.ndarray, energy: bool = True) -> dict[str, np.ndarray]:
    """Simulate all trials over len(u_steps) intervals; outputs shaped (steps + 1, T).

    u_steps: (steps,) torque of every trial, or (steps, T) each trial's own, N m.
    h: interval length, s: a number, or (steps, T) per interval and trial.
    energy: also the cumulative W_in, W_friction, W_damping (J); False: the states only.
    """
    n_trials, n_steps = x0.shape[0], len(u_steps)
    n_out = n_steps + 1
    u_steps = np.broadcast_to(u_steps.T, (n_trials, n_steps)).T
    x = x0.copy()
    mode = np.sign(x[:, 2]).astype(np.int8)
    if tr.ripple is None:
        sector = np.zeros(n_trials, np.int64)
    else:
        pos = x[:, 0] * tr.n_sectors / (2.0 * np.pi)
        sector = np.where(mode < 0, np.ceil(pos) - 1, np.floor(pos)).astype(np.int64)
    h = np.broadcast_to(h, (n_steps, n_trials))
    acc = np.zeros((n_trials, 3)) if energy else None  # input work, friction loss, damping loss (J)
    states = np.empty((n_out, n_trials, 4))  # th1, th2, w1, w2: one write per sample
    out = {"f": np.empty((n_out, n_trials))}
    out["mode"] = np.empty((n_out, n_trials), np.int8)
    if energy:
        out.update({name: np.empty((n_out, n_trials)) for name in ("W_in", "W_friction", "W_damping")})
    for i in range(n_out):
        u = u_steps[i] if i < n_steps else np.zeros(n_trials)
        f, u_sum, fs = _friction_now(tr, x, mode, sector, u)
        brk = (mode == 0) & (np.abs(u_sum) > fs)  # a new input level may break disk 1 loose at once
        if brk.any():
            mode[brk] = np.sign(u_sum[brk])
            f = _friction_now(tr, x, mode, sector, u)[0]
        states[i] = x
        out["mode"][i], out["f"][i] = mode, f
        if energy:
            out["W_in"][i], out["W_friction"][i], out["W_damping"][i] = acc.T
        if i == n_steps:
            break
        rem = h[i].copy()
        ix = tr.index
        for _ in range(_MAX_PIECES):
            if ix.size == 0:
                break
            ix = ix[~_piece_step(tr, ix, x, mode, sector, acc, rem, u)]
        else:
            raise TooManyEvents("simulation: too many events in one sample interval (degenerate input?)")
    out.update({name: states[:, :, j].copy() for j, name in enumerate(("th1", "th2", "w1", "w2"))})
    return out


# --------------------------------------------------------------------------- public API


def _check_intervals(intervals, n_trials: int, n_steps: int) -> np.ndarray | None:
    """Hold durations per trial and sample, shape (T, N + M), s, or None for the nominal dt."""
    if intervals is None:
        return None
    h = _floats(intervals, "intervals")
    if h.shape != (n_trials, n_steps):
        raise Rest2restError(f"intervals: expected shape ({n_trials}, {n_steps}) (trials, samples), got {h.shape}")
    if not np.all(np.isfinite(h)) or np.any(h <= 0):
        raise Rest2restError("intervals: hold durations must be finite and > 0 (s)")
    return h


def _simulate(cols, u, dt, settle, ripples, x0, substeps, intervals=None, energy=True) -> dict[str, np.ndarray]:
    u, dt, n_settle = _check_profile(u, dt, settle, substeps, per_trial=True)
    n_samples = u.shape[-1] + n_settle
    omega = float(np.max(np.sqrt(cols["k"] * (1.0 / cols["J1"] + 1.0 / cols["J2"]))))
    check_sampling(omega, dt, n_samples * substeps, "simulation")
    n_trials = cols["J1"].size
    if u.ndim == 2 and u.shape[0] != n_trials:
        raise Rest2restError(f"u: expected one profile per trial, shape ({n_trials}, N), got {u.shape}")
    tr = _Trials(cols, _check_ripples(ripples, n_trials))
    x0 = _check_x0(x0, n_trials)
    # (steps,) or, one profile per trial, (steps, T)
    u_steps = np.repeat(np.concatenate([u, np.zeros(u.shape[:-1] + (n_settle,))], axis=-1), substeps, axis=-1).T
    held = _check_intervals(intervals, n_trials, n_samples)
    h = dt / substeps if held is None else np.repeat(held / substeps, substeps, axis=1).T
    out = _run(tr, u_steps, h, x0, energy)
    th1, th2, w1, w2 = out["th1"], out["th2"], out["w1"], out["w2"]
    out["spring"] = tr.k * (th1 - th2)
    if energy:
        out["E"] = 0.5 * (tr.J1 * w1**2 + tr.J2 * w2**2 + tr.k * (th1 - th2) ** 2)
    out = {name: out[name].T for name in COLUMNS[1:] if name in out}
    out["t"] = np.arange(n_samples * substeps + 1) / substeps * dt
    if held is not None:
        out["t_true"] = np.concatenate([np.zeros((n_trials, 1)), np.cumsum(h.T, axis=1)], axis=1)
    return out


def simulate_batch(
    plants, u, dt: float, settle: float, ripples=None, x0=None, substeps: int = 1, intervals=None, energy: bool = True
) -> dict[str, np.ndarray]:
    """Simulate T trials of the same input profile (or each its own), each with its own plant and friction ripple.

    plants: sequence of T Plant, or a mapping {J1, J2, k, fc, fs, beta} of arrays of shape (T,)
        (kg m^2, kg m^2, N m/rad, N m, N m, N m s/rad).
    u: (N,) motor torque, N m, held over [j dt, (j+1) dt), or (T, N) one profile per trial; then
        u = 0 for M = ceil(settle/dt) samples.
    dt: sample period, s.  settle: settle window after the profile, s.
    ripples: None (constant friction) or (S,) / (T, S) factors on fc and fs for S equal sectors of
        one revolution of disk 1 (sector i: th1 mod 2 pi in [2 pi i/S, 2 pi (i+1)/S)).
    x0: None (rest at 0) or [th1, th2, w1, w2] of shape (4,) or (T, 4); rad, rad/s.
    substeps: output points per sample.
    intervals: None (every sample lasts dt) or (T, N + M) true hold durations, s, of each trial's
        samples (a real sample clock); sample j of trial i then lasts intervals[i, j].

    Returns a dict: "t" (n,) s and, shaped (T, n) with n = (N + M) substeps + 1: th1, th2 (rad),
    w1, w2 (rad/s), mode (int8: +1/-1 sliding forward/backward, 0 stuck, just after t), f (friction
    torque just after t, N m), spring = k (th1 - th2) (N m), E (stored energy, J), and the
    cumulative W_in (input work), W_friction (friction loss), W_damping (damping loss), J, with
    W_in = W_friction + W_damping + E - E(0).  With intervals, also "t_true" (T, n): the true
    time of each output point, s ("t" stays the nominal grid).
    energy: False leaves out E, W_in, W_friction, W_damping and their bookkeeping (a fit's many
    evaluations want only the angles; the other outputs are bit for bit the same).
    """
    if not isinstance(energy, bool):
        raise Rest2restError(f"energy: expected True or False, got {energy!r}")
    return _simulate(_plant_arrays(plants), u, dt, settle, ripples, x0, substeps, intervals, energy)


def simulate(plant: Plant, u, dt: float, settle: float, ripple=None, x0=None, substeps: int = 1) -> pd.DataFrame:
    """One trial (see simulate_batch); a DataFrame with the columns COLUMNS, one row per output time."""
    if not isinstance(plant, Plant):
        raise Rest2restError(f"plant: expected a Plant, got {type(plant).__name__}")
    if ripple is not None and np.ndim(ripple) != 1:
        raise Rest2restError(f"ripple: expected a 1-D array of S factors, got shape {np.shape(ripple)}")
    if np.ndim(u) != 1:
        raise Rest2restError(f"u: expected a 1-D array of torques (N m), got shape {np.shape(u)}")
    if x0 is not None and np.shape(x0) != (4,):
        raise Rest2restError(f"x0: expected [th1, th2, w1, w2] of shape (4,), got {np.shape(x0)}")
    import pandas as pd  # here, not at the top: the design stage simulates without it

    out = _simulate(_plant_arrays([plant]), u, dt, settle, ripple, x0, substeps)
    return pd.DataFrame({name: out[name] if name == "t" else out[name][0] for name in COLUMNS})
