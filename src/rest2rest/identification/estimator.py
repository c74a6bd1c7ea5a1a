"""The estimator: J1, J2, k, fc, fs, beta (and a torque offset u0) from validated encoder logs.

Logs hold the commanded motor torque u (N m, held over each sample) and raw encoder counts of
both disks.  Counts exist only at this boundary: `read_log` validates a file, unwraps 16- and
32-bit counter wrap-around and returns angles th1, th2 in rad.  Inside, SI units throughout.

The estimator (the paper's plant, method.md, plus a constant torque offset u0, N m, of the
amplifier: the disk feels u + u0):

0. segments (rest2rest.identification.segments): a pulse log is cut into spans where disk 1 rests,
   each span at its torque reversals into pieces, and the pieces are joined into segments of at most
   SEGMENT_SAMPLES (a shipped log is one segment); at most MAX_SEGMENTS of the segments that determine
   every parameter, spread over the log, are fitted, each from the measured state at its start.  The
   output error simulates every fitted sample per evaluation, so this bounds the fit's time; only
   reading and cutting grow with the log (method.md, Section 7, "Long logs");
1. start: equation-error least squares on the fitted segments.  Savitzky-Golay derivatives of the
   quantised angles give w, a; the sum of the two equations of motion on sliding samples,
   J1 a1 + J2 a2 + fc sign(w1) - u0 = u, and disk 2's equation on every sample,
   J2 a2 - k (th1 - th2) - beta (w1 - w2) = 0, are linear in [J1, J2, k, beta, fc, u0];
2. fs from breakaway: in a breakaway log the torque ramps slowly from rest (simulated from the ramp's start).  With the other
   parameters fixed, the log is simulated for each candidate sample of breakaway j (fs just
   below |u_j + u0|) and the best match of the encoder angles picks j; fs lies in
   (|u_(j-1) + u0|, |u_j + u0|], estimated by the midpoint.  Several breakaways, forward and
   backward at different angles, average out the offset and the friction ripple;
3. output error, one fit per segment: J1, J2, k, beta, u0 and a Coulomb friction fc_h per piece
   (a protocol log: its forward and backward halves) minimise the encoder-angle residuals of the exact stick-slip simulator
   (rest2rest.simulation), scipy least_squares with a finite-difference Jacobian.  The segments' fits run
   side by side (`SideBySide`): each evaluation of every fit, all its pieces with their base and perturbed
   plants, is one batch of the simulator, whose time per sample hardly grows with the batch (the fit's
   cost is the per-sample work of the simulator, paid once per round, not once per piece, plant and
   segment); each fit's steps are bit for bit those of the fit alone.  The backward half is simulated from the measured state at its
   start (disk 1 at rest, disk 2's angle and smoothed velocity): simulated over the whole log, the
   stop of the forward half, shifted by the unmodelled friction ripple, carried over as an angle offset
   that grew through the log and bent J1, J2, k by up to 12 % (reports/benchmarks/identification.md).
   The estimates of J1, J2, k, beta, u0 are the medians over the segments, robust to one segment whose
   fit goes astray; then step 2 again with them;
4. friction drift: the brake's friction drifts over a session, and the pulse logs come late in it,
   the breakaway logs early.  A log's place in the session is its profile's position in the
   protocol's order (`session_index`); fc and fs share one relative linear trend in it, fitted by
   least squares to log fc of the segments (fc of a segment: the mean of its fc_h; its index its log's)
   and log fs of the breakaways (`friction_trend`), and every fc and fs is moved along it to the session
   mean index.  fc is the mean over the segments whose fit cost is within ASTRAY_COST x the median cost
   (one astray fit is left out), fs the mean over the breakaways.  Logs not named after protocol
   profiles: no trend.

Standard errors: every fitted segment is an independent estimate (its own ripple phase, friction and
quantisation), so the standard errors of J1, J2, k, beta, u0 and fc are the between-segment scatter
sd / sqrt(L) of the L segments' estimates, with the t quantile of L - 1 degrees of freedom (one
segment only: the cluster-robust sandwich of its fit, clusters of CLUSTER_SAMPLES samples, z
quantile).  The cluster sandwich of one joint fit was too narrow (coverage 25-38 %).  fs from the
scatter of the breakaways (t quantile) plus the ramp's step.  95 % intervals: estimate +- q se.
fc's and fs's standard errors add the trend's: (distance of the group's mean index from the session
mean)^2 x var(slope), times the estimate squared.
"""


from __future__ import annotations

import math
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd
from scipy import optimize, special

from .. import artefacts
from ..encoder import rad_per_count
from ..errors import Rest2restError
from ..plant import PARAMETERS, UNITS, Plant
from ..simulation import TooManyEvents, simulate_batch
from .excitation import session_index
from .logs import PROGRESS_AFTER, Log, Progress, expand_logs, first_move, ramp_start, read_log
from .segments import (LACKS, MAX_SEGMENTS, SG_WINDOW, derivatives, pieces, refuse_uninformative, segments, selection,
                       stretches)

SHARED = ("J1", "J2", "k", "beta", "u0")  # output-error parameters common to every log, in this order
SLIDE_SPEED = 0.3  # rad/s: |w1| above this (after smoothing) counts as sliding for the start
CLUSTER_SAMPLES = 108  # 0.54 s: a quarter of a pulse log; ripple and drift correlate the residuals that long
OE_XTOL, OE_MAX_NFEV = 1e-8, 60  # output-error stopping rule (per pulse log)
ASTRAY_COST = 20.0  # a pulse log's fit whose cost exceeds this x the median cost went astray: left out of fc
BREAKAWAY_WINDOW = 30  # samples after first movement compared when picking the breakaway sample
Z95 = 1.959963984540054


def equation_error(logs: list[Log]) -> dict[str, float]:
    """Start values of J1, J2, k, beta, fc, u0 by linear least squares (module docstring, step 1)."""
    rows, rhs = [], []
    for log in logs:
        w1, w2, a1, a2 = derivatives(log)
        s = np.sign(w1)
        run = np.abs(w1) > SLIDE_SPEED
        # sliding with a steady direction over the whole filter window, away from torque steps
        steady = np.convolve((run & (s == np.roll(s, 1))).astype(float), np.ones(SG_WINDOW), "same") == SG_WINDOW
        still = np.convolve((np.diff(log.u, prepend=log.u[0]) == 0).astype(float), np.ones(SG_WINDOW), "same") == SG_WINDOW
        sl = steady & still
        rows.append(np.column_stack([a1[sl], a2[sl], 0 * a1[sl], 0 * a1[sl], s[sl], -np.ones(sl.sum())]))
        rhs.append(log.u[sl])
        rows.append(np.column_stack([0 * a2, a2, -(log.th1 - log.th2), -(w1 - w2), 0 * a2, 0 * a2]))
        rhs.append(np.zeros(a2.size))
    theta = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
    est = dict(zip(("J1", "J2", "k", "beta", "fc", "u0"), map(float, theta)))
    for name in ("J1", "J2", "k", "fc"):
        if not est[name] > 0:
            raise Rest2restError(f"identification: the pulse logs do not determine {name} (estimate {est[name]:.3g}); "
                                 "do they follow the protocol of data/README.md?")
    est["beta"] = max(est["beta"], 1e-5)  # a start value only; the output error refines it
    return est


def _plants(values: list[dict]) -> dict[str, np.ndarray]:
    cols = {p: np.array([v[p] for v in values]) for p in PARAMETERS}
    cols["fs"] = np.maximum(cols["fs"], cols["fc"])
    return cols


class Job(NamedTuple):
    """A log's first n samples to be simulated on each of the parameter sets `values` (each with its own u0)."""

    log: Log
    values: list
    n: int


def job(log: Log, values: list[dict], n: int | None = None) -> Job:
    return Job(log, values, log.u.size if n is None else n)


def _simulate(jobs: list[Job]) -> list[tuple[np.ndarray, np.ndarray]]:
    """th1, th2 (T, n) of every job, the jobs of one sample period in one batch of the simulator (logs
    of one rig differ in dt by round-off: each keeps its own).  A shorter job's input is 0 past its n
    samples; the simulator advances every trial on its own (elementwise, whatever the batch), so each
    job's angles are bit for bit those of the job simulated alone: the batch pays the simulator's
    per-sample work once for all (the fit's cost; `rest2rest bench logs`)."""
    groups: dict[float, list[int]] = {}
    for i, j in enumerate(jobs):
        groups.setdefault(j.log.dt, []).append(i)
    out: list = [None] * len(jobs)
    for index in groups.values():
        for i, angles in zip(index, _one_period([jobs[i] for i in index])):
            out[i] = angles
    return out


def _one_period(jobs: list[Job]) -> list[tuple[np.ndarray, np.ndarray]]:
    """_simulate of jobs of one sample period: one batch."""
    n = max(j.n for j in jobs)
    sets = [v for j in jobs for v in j.values]
    u, x0 = np.zeros((len(sets), n)), np.zeros((len(sets), 4))
    row = 0
    for j in jobs:
        for v in j.values:
            u[row, : j.n] = j.log.u[: j.n] + v["u0"]
            x0[row] = 0.0 if j.log.x0 is None else j.log.x0
            row += 1
    out = simulate_batch(_plants(sets), u, jobs[0].log.dt, 0.0, x0=x0, energy=False)
    ends = np.cumsum([len(j.values) for j in jobs])[:-1]
    return [(th1[:, : j.n], th2[:, : j.n])
            for j, th1, th2 in zip(jobs, np.split(out["th1"], ends), np.split(out["th2"], ends))]


def _residuals(jobs: list[Job], rad: float) -> list[np.ndarray]:
    """(T, 2n) encoder-angle residuals in counts (simulated minus measured) of every job (n: its log's
    length); inf for all T of a job when the simulator's event guard stops a plant of it: to
    least_squares (trf) a rejected step.  The guard in a batch of jobs: each job again on its own."""
    try:
        angles = _simulate(jobs)
    except TooManyEvents:
        if len(jobs) > 1:
            return [r for j in jobs for r in _residuals([j], rad)]
        return [np.full((len(jobs[0].values), 2 * jobs[0].n), np.inf)]
    return [np.hstack([(th1 - j.log.th1[: j.n]) / rad, (th2 - j.log.th2[: j.n]) / rad])
            for j, (th1, th2) in zip(jobs, angles)]


class Breakaway(NamedTuple):
    """fs (N m) found from one breakaway log, and the width (N m) of the interval it lies in."""

    fs: float
    width: float


class FsEstimate(NamedTuple):
    """fs (N m) over the breakaway logs, its standard error (N m) and each log's fs (N m)."""

    fs: float
    std_error: float
    per_log: list


class LogFit(NamedTuple):
    """The output-error fit of one segment of a pulse log: the parameter values (fc the mean over its
    pieces), the covariance of SHARED, the Coulomb friction of each piece (N m), scipy's least-squares
    result, and the residuals' sensitivity (counts per unit) to DIAGNOSED at the fit (fc: every piece's alike)."""

    values: dict
    covariance: np.ndarray
    fc_pieces: np.ndarray
    result: optimize.OptimizeResult
    sensitivity: np.ndarray


class FrictionTrend(NamedTuple):
    """The relative friction drift per log of the session, its variance, the session's mean index."""

    slope: float
    slope_var: float
    mean_index: float


class Residuals(NamedTuple):
    """A log's fit residuals: t (s) and simulated minus measured th1, th2 (counts)."""

    t: np.ndarray
    th1: np.ndarray
    th2: np.ndarray


def breakaways_fs(logs: list[Log], values: dict) -> list[Breakaway]:
    """fs (N m) from each breakaway log, and the width (N m) of its interval (step 2); each log simulated
    from the start of its ramp (`ramp_start`: disk 1 at rest there, after any stretch at rest), all in one batch."""
    cut = []
    for log in logs:
        a = ramp_start(log)
        if a:
            log = Log(name=log.name, dt=log.dt, u=log.u[a:], th1=log.th1[a:], th2=log.th2[a:],
                      x0=(float(log.th1[a]), float(log.th2[a]), 0.0, 0.0))
        m = first_move(log.th1)
        level = np.sign(log.u[m - 1]) * (log.u + values["u0"])
        candidates = list(range(max(1, m - 4), m))
        trials = [{**values, "fs": float(level[j] - 1e-9 * abs(level[j]))} for j in candidates]
        cut.append((job(log, trials, min(log.u.size, m + BREAKAWAY_WINDOW)), level, candidates))
    found = []
    for (jb, level, candidates), (th1, th2) in zip(cut, _simulate([c[0] for c in cut])):
        sse = np.sum((th1 - jb.log.th1[: jb.n]) ** 2 + (th2 - jb.log.th2[: jb.n]) ** 2, axis=1)
        j = candidates[int(np.argmin(sse))]
        found.append(Breakaway(fs=float(0.5 * (level[j - 1] + level[j])), width=float(level[j] - level[j - 1])))
    return found


def _fs_estimate(breakaways: list[Log], values: dict) -> FsEstimate:
    """fs (N m) over the breakaway logs, from the scatter of the single breakaways and their steps."""
    found = breakaways_fs(breakaways, values)
    fs = np.array([b.fs for b in found])
    step2 = np.mean([b.width**2 for b in found]) / 12.0  # uniform within the breakaway interval
    scatter = fs.var(ddof=1) / fs.size if fs.size > 1 else 0.0
    return FsEstimate(fs=float(fs.mean()), std_error=float(math.sqrt(scatter + step2 / fs.size)), per_log=fs.tolist())


def output_error(logs: list[Log], start: dict, rad: float, residuals=None) -> LogFit:
    """Least-squares refinement through the simulator (step 3): values, covariance of SHARED, per-log fc.

    The brake's friction differs between logs (pad wear, the warp under the angles a log covers),
    so each log i has its own Coulomb friction fc_i; fc is their mean.  residuals(jobs) -> the
    jobs' residuals (`_residuals`, the default; `SideBySide.residuals`: batched with other fits').
    """
    residuals = residuals or (lambda jobs: _residuals(jobs, rad))
    names = [*SHARED, *(f"fc_{i}" for i in range(len(logs)))]
    scale = np.array([abs(start[p]) if p not in ("u0", "beta") else 0.01 if p == "u0" else max(start[p], 1e-3)
                      for p in SHARED] + [start["fc"]] * len(logs))
    x0 = np.array([start[p] for p in SHARED] + [start["fc"]] * len(logs)) / scale
    step = 1e-4

    def values(x, i):
        v = dict(zip(names, x * scale))
        return {**start, **{p: v[p] for p in SHARED}, "fc": v[f"fc_{i}"]}

    own = [*SHARED, "fc"]

    def perturbed(x, i):
        base = values(x, i)
        scales = [*scale[: len(SHARED)], scale[len(SHARED) + i]]
        return [base] + [{**base, p: base[p] + step * sc} for p, sc in zip(own, scales)]

    cache: dict = {}

    def fun(x):  # every piece's base plant and its perturbed ones (the Jacobian's), in one batch
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = residuals([job(log, perturbed(x, i)) for i, log in enumerate(logs)])
        return np.concatenate([r[0] for r in cache[key]])

    def jac(x):
        fun(x)
        key = x.tobytes()
        if (key, "jac") not in cache:
            blocks = []
            for i, r in enumerate(cache[key]):
                d = ((r[1:] - r[0]) / step).T
                block = np.zeros((d.shape[0], len(names)))
                block[:, : len(SHARED)] = d[:, : len(SHARED)]
                block[:, len(SHARED) + i] = d[:, -1]
                blocks.append(block)
            cache[key, "jac"] = np.vstack(blocks)
        return cache[key, "jac"]

    lower = np.array([1e-9, 1e-9, 1e-9, 0.0, -np.inf] + [0.0] * len(logs))
    try:
        fit = optimize.least_squares(fun, x0, jac=jac, bounds=(lower, np.inf), method="trf", x_scale="jac",
                                     xtol=OE_XTOL, ftol=OE_XTOL, max_nfev=OE_MAX_NFEV)
    except ValueError:  # scipy: residuals not finite at the start (the simulator's event guard, `_residuals`)
        raise Rest2restError(f"identification: pulse log {logs[0].name.split(':')[0]}: the simulator cannot follow "
                             f"the start values on the segment from {logs[0].start * logs[0].dt:g} s (too many "
                             "events in one sample interval)") from None
    J, r = jac(fit.x), fun(fit.x)
    cov = _cluster_covariance(J, r, [log.u.size for log in logs]) * np.outer(scale, scale)
    shared = dict(zip(SHARED, fit.x[: len(SHARED)] * scale[: len(SHARED)]))
    fcs = fit.x[len(SHARED):] * scale[len(SHARED):]
    sensitivity = np.column_stack([J[:, : len(SHARED)] / scale[: len(SHARED)], J[:, len(SHARED):].sum(axis=1) / start["fc"]])
    return LogFit(values={**start, **shared, "fc": float(fcs.mean())}, covariance=cov[: len(SHARED), : len(SHARED)],
                  fc_pieces=fcs, result=fit, sensitivity=sensitivity)


class SideBySide:
    """The segments' output-error fits run side by side, one thread each, and each round of their
    simulations is one batch of the simulator: a fit asks for its residuals and waits until every fit
    still running has asked.  The fits are independent and a job's residuals do not depend on the batch
    (`_simulate`), so every fit takes the steps, and ends with the result, of the fit run alone, bit for
    bit; the simulator's per-sample work is paid once per round instead of once per fit."""

    def __init__(self, rad: float):
        self.rad = rad
        self.lock = threading.Condition()
        self.running = 0
        self.asked: dict[int, list[Job]] = {}
        self.answers: dict[int, list] = {}

    def fit(self, segs: list[list[Log]], start: dict, fitted=None) -> list[LogFit]:
        """output_error of each segment (its pieces) from start; fitted(i) called as fit i ends.  The
        first segment's error, in their order, is raised (as fitting them one by one would)."""
        self.running = len(segs)

        def one(i):
            ended = False
            try:
                fit = output_error(segs[i], start, self.rad, lambda jobs: self.residuals(i, jobs))
                ended = True
                return fit
            finally:  # the others no longer wait for this fit, ended or not
                with self.lock:
                    self.running -= 1
                    if ended and fitted is not None:
                        fitted(i)
                    self._round()

        with ThreadPoolExecutor(max_workers=max(1, len(segs))) as pool:
            futures = [pool.submit(one, i) for i in range(len(segs))]
        return [f.result() for f in futures]

    def residuals(self, i: int, jobs: list[Job]) -> list[np.ndarray]:
        with self.lock:
            self.asked[i] = jobs
            self._round()
            while i not in self.answers:
                self.lock.wait()
            answer = self.answers.pop(i)
        if isinstance(answer, BaseException):
            raise answer
        return answer

    def _round(self) -> None:
        """Once every running fit has asked: all their jobs in one batch, each fit's answer (or the batch's error)."""
        if not self.asked or len(self.asked) < self.running:
            return
        ids = sorted(self.asked)
        try:
            flat = iter(_residuals([j for i in ids for j in self.asked[i]], self.rad))
            self.answers.update({i: [next(flat) for _ in self.asked[i]] for i in ids})
        except Exception as error:  # handed to every waiting fit, raised there
            self.answers.update(dict.fromkeys(ids, error))
        self.asked.clear()
        self.lock.notify_all()


def _cluster_covariance(J: np.ndarray, r: np.ndarray, lengths: list[int]) -> np.ndarray:
    """Sandwich covariance (J'J)^-1 (sum_c J_c' r_c r_c' J_c) (J'J)^-1 over clusters of
    CLUSTER_SAMPLES consecutive samples of a log (both disks' residuals of those samples)."""
    labels, offset, cluster = [], 0, 0
    for n in lengths:
        c = cluster + np.arange(n) // CLUSTER_SAMPLES
        labels += [c, c]  # th1 then th2 residuals of the log
        cluster = c[-1] + 1
        offset += 2 * n
    labels = np.concatenate(labels)
    scores = np.zeros((cluster, J.shape[1]))
    np.add.at(scores, labels, J * r[:, None])
    bread = np.linalg.pinv(J.T @ J)
    g = cluster / max(cluster - 1, 1)  # small-sample correction
    return g * bread @ (scores.T @ scores) @ bread


@dataclass(frozen=True)
class Identification:
    """Estimates (PARAMETERS and u0), standard errors, 95 % intervals, the fs of each breakaway log,
    the rms residual (counts) of each pulse log and the simulator evaluations of the fit."""

    estimate: dict
    std_error: dict
    ci: dict
    breakaways: dict
    rms_counts: dict
    iterations: int
    diagnostics: dict


def identify(logs: list[Log], counts_per_rev: int, max_segments: int = MAX_SEGMENTS,
             progress_after: float = PROGRESS_AFTER) -> Identification:
    """Estimate J1, J2, k, fc, fs, beta (and the torque offset u0) from validated logs, each pulse log
    from at most max_segments segments; progress on stderr for a log whose fit has taken progress_after s."""
    pulses = [log for log in logs if not log.breakaway]
    breakaways = [log for log in logs if log.breakaway]
    names = ", ".join(log.name for log in logs)
    if not pulses:
        raise Rest2restError(f"identification: the logs {names} do not determine J1, J2, k, beta: none is a pulse log "
                             "(a torque that steps and excites the flexible mode; data/README.md)")
    if not breakaways:
        raise Rest2restError(f"identification: the logs {names} do not determine fs: none is a breakaway log "
                             "(a slow torque ramp from rest; data/README.md)")
    dts = {round(log.dt, 9) for log in logs}
    if len(dts) > 1:
        raise Rest2restError(f"identification: the logs have different sample periods {sorted(dts)} s")
    for log in pulses:  # the Savitzky-Golay derivatives of the start values need two windows
        if log.u.size < 2 * SG_WINDOW:
            raise Rest2restError(f"identification: pulse log {log.name}: {log.u.size} samples, fewer than the "
                                 f"{2 * SG_WINDOW} the derivatives need")
    for log in breakaways:
        if first_move(log.th1) == log.u.size:
            raise Rest2restError(f"identification: breakaway log {log.name} never breaks away (disk 1 does not move "
                                 f"under |u| up to {np.abs(log.u).max():.3g} N m): it does not determine fs")
    rad = rad_per_count(counts_per_rev)
    found = {log.name: selection(log, max_segments) for log in pulses}
    refuse_uninformative(pulses, {name: f[0] for name, f in found.items()})
    fitted = {log.name: stretches(log, found[log.name][1]) for log in pulses}
    units = [seg for log in pulses for seg in fitted[log.name]]  # each an independent estimate (below)
    start = equation_error([stretch for seg in units for stretch in seg])
    start["fs"] = _fs_estimate(breakaways, start).fs
    progress = {log.name: Progress(log.name, progress_after) for log in pulses}
    done = dict.fromkeys(progress, 0)

    def fitted_one(i):  # called by SideBySide under its lock: no two at once
        name = units[i][0].name
        done[name] += 1
        if done[name] < len(fitted[name]):
            progress[name](f"{done[name]} of {len(fitted[name])} segments fitted")

    fits = SideBySide(rad).fit([[p for stretch in seg for p in pieces(stretch)] for seg in units], start, fitted_one)
    per_seg = {p: np.array([f.values[p] for f in fits]) for p in (*SHARED, "fc")}
    values = {**start, **{p: float(np.median(v)) for p, v in per_seg.items()}}
    nfev = sum(f.result.nfev for f in fits)
    # fc: the mean over the pulse logs whose fit did not go astray (cost within ASTRAY_COST x the median)
    cost = np.array([f.result.cost for f in fits])
    good = cost <= ASTRAY_COST * np.median(cost)
    values["fc"] = float(per_seg["fc"][good].mean())
    fs_found = _fs_estimate(breakaways, values)
    fs_se = fs_found.std_error
    trend = friction_trend([seg[0].name for seg in units], per_seg["fc"], good,
                           [log.name for log in breakaways], np.array(fs_found.per_log))
    d, d_var, s_mean = trend.slope, trend.slope_var, trend.mean_index
    sp, sb = (np.array([session_index(name) or 0.0 for name in group])
              for group in ([seg[0].name for seg in units], [log.name for log in breakaways]))
    fc_l = per_seg["fc"][good] * np.exp(d * (s_mean - sp[good]))  # each log's fc moved to the session mean
    fs_b = np.array(fs_found.per_log) * np.exp(d * (s_mean - sb))
    values["fc"], values["fs"] = float(fc_l.mean()), float(fs_b.mean())
    fs_values = fs_b.tolist()
    fs_se = math.sqrt(fs_se**2 + (values["fs"] * (s_mean - sb.mean()))**2 * d_var)
    L = len(units)
    if L > 1:  # every fitted segment is an independent estimate: the between-segment scatter, t quantile
        se = {p: float(v.std(ddof=1) / math.sqrt(L)) for p, v in per_seg.items()}
        q = {p: special.stdtrit(L - 1, 0.975) for p in per_seg}
        Lg = int(good.sum())
        if Lg > 1:
            se["fc"] = float(math.sqrt(fc_l.var(ddof=1) / Lg + (values["fc"] * (s_mean - sp[good].mean()))**2 * d_var))
            q["fc"] = special.stdtrit(Lg - 1, 0.975)
    else:  # one segment: the cluster sandwich of its fit
        cov, pieces_fc = fits[0].covariance, fits[0].fc_pieces
        se = {p: float(math.sqrt(cov[i, i])) for i, p in enumerate(SHARED)}
        se["fc"] = float(pieces_fc.std(ddof=1) / math.sqrt(pieces_fc.size))
        q = {p: Z95 for p in per_seg}
    se["fs"] = fs_se
    q["fs"] = special.stdtrit(len(fs_values) - 1, 0.975) if len(fs_values) > 1 else Z95
    ci = {p: (values[p] - q[p] * se[p], values[p] + q[p] * se[p]) for p in (*PARAMETERS, "u0")}
    Plant(**{p: values[p] for p in PARAMETERS})  # refuses a non-physical result (fs < fc, ...)
    flat = iter(r[0] for r in _residuals([job(stretch, [values]) for seg in units for stretch in seg], rad))
    residuals = [[next(flat) for _ in seg] for seg in units]
    rms = {log.name: float(np.sqrt(np.mean(np.hstack([r for rs, seg in zip(residuals, units) if seg[0].name == log.name
                                                      for r in rs]) ** 2)))
           for log in pulses if fitted[log.name]}
    diag = diagnostics(pulses, units, fits, residuals, values, found)
    refuse_bad_fit(units, fits, residuals, values, ci, diag, rad)
    return Identification(estimate={p: float(values[p]) for p in (*PARAMETERS, "u0")}, std_error=se, ci=ci,
                          breakaways=dict(zip([log.name for log in breakaways], fs_values)), rms_counts=rms,
                          iterations=int(nfev), diagnostics=diag)


QUANTISATION_RMS = 1.0 / math.sqrt(12.0)  # counts: the rms error of rounding an angle to the encoder's count
DETERMINED = 0.05  # relative: a parameter that quantisation alone leaves this uncertain is not determined by the logs
NOT_A_FIT = 0.3  # a fit whose rms residual exceeds this fraction of the rms motion (counts) is not a fit (good fits: up to 8 %)
DIAGNOSED = (*SHARED, "fc")  # the parameters of the correlation matrix and the condition number


def diagnostics(pulses: list[Log], units: list[list[Log]], fits: list[LogFit], residuals: list[list[np.ndarray]],
                values: dict, found: dict) -> dict:
    """What says whether the fit is a fit, for the plant artefact's metadata and the report.

    segments: each fitted segment (log, time span s, why chosen, rms residual of th1, th2 in counts and in
    quantisation steps); skipped: per pulse log, the candidate segments and why the others were not
    fitted; correlation: the parameters' correlation matrix (DIAGNOSED order) and condition_number, both
    of the fits' sensitivities pooled over the segments (columns scaled to unit length); quantisation_se:
    each parameter's standard error if quantisation were the only error (relative to its estimate; u0 in N m)."""
    chosen = [c for _, picked in found.values() for c in picked]  # in the order of units
    eligible = {name: sum(not c.lacks for c in candidates) for name, (candidates, _) in found.items()}
    rows = []
    for seg, c, fit, rs in zip(units, chosen, fits, residuals):
        r1, r2 = (np.hstack([np.split(r, 2)[i] for r in rs]) for i in (0, 1))
        r = np.r_[r1, r2]
        rows.append({"log": seg[0].name, "spans_s": [[round(x.start * x.dt, 9), round((x.start + x.u.size) * x.dt, 9)]
                                                     for x in seg],
                     "why": (f"disk 1 steps in {', '.join(f'{m:+d}' for m in c.moving1)} samples of its pieces (sign: "
                             f"torque direction), disk 2 in {c.moving2}; one of the {eligible[seg[0].name]} eligible "
                             "segments, spread over the log"),
                     "rms_th1_counts": float(np.sqrt(np.mean(r1**2))), "rms_th2_counts": float(np.sqrt(np.mean(r2**2))),
                     "rms_quantisation_steps": float(np.sqrt(np.mean(r**2)) / QUANTISATION_RMS),
                     "evaluations": int(fit.result.nfev)})
    skipped = {}
    for log in pulses:
        candidates, picked = found[log.name]
        lacks = [c.lacks for c in candidates if c.lacks]
        skipped[log.name] = {"candidates": len(candidates), "eligible": eligible[log.name], "fitted": len(picked),
                             "not_eligible": {LACKS[k]: lacks.count(k) for k in dict.fromkeys(lacks)},
                             "disk1_at_rest_cut_out_s": round((log.u.size - sum(b - a for c in candidates for a, b in c.groups))
                                                                 * log.dt, 9)}
    G = np.vstack([f.sensitivity for f in fits])
    info = G.T @ G
    norm = np.sqrt(np.diag(info))
    with np.errstate(divide="ignore", invalid="ignore"):
        cov = np.linalg.pinv(info)
        corr = cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
        corr = 0.5 * (corr + corr.T)  # exactly symmetric
        eig = np.linalg.eigvalsh(info / np.outer(norm, norm))
    se_q = np.sqrt(np.diag(cov)) * QUANTISATION_RMS
    return {"segments": rows, "skipped": skipped, "parameters": list(DIAGNOSED),
            "correlation": [[float(v) for v in row] for row in corr],
            "condition_number": float(math.sqrt(eig[-1] / eig[0])) if eig[0] > 0 else math.inf,
            "quantisation_se": {p: float(se_q[i] / (abs(values[p]) if p != "u0" else 1.0)) for i, p in enumerate(DIAGNOSED)}}


def refuse_bad_fit(units: list[list[Log]], fits: list[LogFit], residuals: list[list[np.ndarray]], values: dict,
                   ci: dict, diag: dict, rad: float) -> None:
    """One-line refusals of a result that cannot be right: a parameter the logs do not determine (quantisation
    alone leaves it more than DETERMINED uncertain), a segment's fit at a bound, an rms residual above NOT_A_FIT
    of the motion, a 95 % interval wider than the estimate."""
    names = ", ".join(dict.fromkeys(seg[0].name for seg in units))
    for p, rel in diag["quantisation_se"].items():
        if p != "u0" and not rel <= DETERMINED:
            raise Rest2restError(f"identification: the pulse log(s) {names} do not determine {p} (quantisation alone "
                                 f"leaves it +-{100 * rel:.3g} %, the condition number is {diag['condition_number']:.3g})")
    for seg, fit in zip(units, fits):
        at = [p for p, a in zip(SHARED, fit.result.active_mask) if a] + (["fc"] if fit.result.active_mask[len(SHARED):].any() else [])
        if at:
            raise Rest2restError(f"identification: not a fit: {', '.join(at)} at its bound on pulse log {seg[0].name} "
                                 f"from {seg[0].start * seg[0].dt:g} s")
    motion = np.hstack([np.r_[x.th1 - x.th1[0], x.th2 - x.th2[0]] for seg in units for x in seg]) / rad
    r = np.hstack([r for rs in residuals for r in rs])
    if not np.sqrt(np.mean(r**2)) <= NOT_A_FIT * np.sqrt(np.mean(motion**2)):
        raise Rest2restError(f"identification: not a fit: rms residual {np.sqrt(np.mean(r**2)):.3g} counts on {names}, "
                             f"more than {100 * NOT_A_FIT:g} % of the disks' rms motion ({np.sqrt(np.mean(motion**2)):.3g} counts)")
    for p in PARAMETERS:
        lo, hi = ci[p]
        if not hi - lo <= abs(values[p]):
            raise Rest2restError(f"identification: not a fit: the 95 % interval of {p} ({lo:.3g} .. {hi:.3g} {UNITS[p]}) "
                                 f"is wider than the estimate {values[p]:.3g}")


def friction_trend(pulse_names, fc_logs, good, breakaway_names, fs_logs) -> FrictionTrend:
    """The relative friction drift per log of the session, its variance and the session's mean index.

    The brake's friction drifts over a session (pad temperature, wear) and fc, fs are one brake, so
    they share one relative linear trend in the session index: ordinary least squares of log fc of the
    (good) pulse logs and log fs of the breakaway logs on [1_pulse, 1_breakaway, index], two intercepts
    and a common slope d.  No trend (0, 0, 0) when a log is not named after a protocol profile (its
    place in the session is unknown) or the trend is not determined (fewer than 4 logs, one per group)."""
    names = [n for n, g in zip(pulse_names, good) if g] + list(breakaway_names)
    idx = [session_index(n) for n in names]
    if any(i is None for i in [session_index(n) for n in (*pulse_names, *breakaway_names)]) or len(names) < 4:
        return FrictionTrend(slope=0.0, slope_var=0.0, mean_index=0.0)
    npulse = int(np.sum(good))
    X = np.column_stack([np.r_[np.ones(npulse), np.zeros(len(fs_logs))], np.r_[np.zeros(npulse), np.ones(len(fs_logs))],
                         np.array(idx)])
    y = np.log(np.r_[np.asarray(fc_logs)[good], fs_logs])
    if np.linalg.matrix_rank(X) < 3:
        return FrictionTrend(slope=0.0, slope_var=0.0, mean_index=0.0)
    theta, *_ = np.linalg.lstsq(X, y, rcond=None)
    dof = y.size - 3
    s2 = float(np.sum((y - X @ theta) ** 2) / dof) if dof > 0 else 0.0
    d_var = float(s2 * np.linalg.inv(X.T @ X)[2, 2])
    # the mean over the logs, each once (a long log's segments share its name)
    s_mean = float(np.mean([session_index(n) for n in dict.fromkeys((*pulse_names, *breakaway_names))]))
    return FrictionTrend(slope=float(theta[2]), slope_var=d_var, mean_index=s_mean)


def identification_frame(result: Identification) -> pd.DataFrame:
    """The 'plant' artefact table (same schema as the nominal plant's)."""
    return pd.DataFrame({
        "name": list(PARAMETERS),
        "estimate": [result.estimate[p] for p in PARAMETERS],
        "std_error": [result.std_error[p] for p in PARAMETERS],
        "ci_low": [result.ci[p][0] for p in PARAMETERS],
        "ci_high": [result.ci[p][1] for p in PARAMETERS],
        "unit": [UNITS[p] for p in PARAMETERS],
    })


def run_identify(log_paths, counts_per_rev: int, out) -> Identification:
    """`rest2rest identify`: read and validate every log, identify, write the 'plant' artefact."""
    paths = expand_logs(log_paths)
    names = [p.name for p in paths]
    if len(set(names)) != len(names):
        raise Rest2restError(f"identification: two logs named {sorted(n for n in names if names.count(n) > 1)[0]}")
    logs = [read_log(p, counts_per_rev) for p in paths]
    result = identify(logs, counts_per_rev)
    meta = {"source": "identified", "counts_per_rev": counts_per_rev, "dt": logs[0].dt,
            "u0": result.estimate["u0"], "u0_std_error": result.std_error["u0"],
            "logs": names, "breakaway_fs": result.breakaways, "rms_residual_counts": result.rms_counts,
            "output_error_evaluations": result.iterations, "fit_diagnostics": result.diagnostics}
    prov = artefacts.provenance({"identification": {"counts_per_rev": counts_per_rev}},
                                {f"log:{p.name}": p for p in paths})
    artefacts.write(out, "plant", identification_frame(result), meta, prov)
    return result


def fit_residuals(plant_path, log_paths) -> dict[str, Residuals]:
    """Per pulse log: t (s) and the residuals of th1, th2 (counts) of the identified plant's simulation
    on the segments identify fits (the whole of a shipped log; NaN between segments of a long log,
    which is not simulated there).  A breakaway log is fitted only near its breakaway: left out."""
    art = artefacts.read(plant_path, "plant")
    if art.meta.get("source") != "identified":
        raise Rest2restError(f"{plant_path}: not an identified plant (source {art.meta.get('source')!r})")
    values = {**dict(zip(art.frame["name"], art.frame["estimate"].astype(float))), "u0": art.meta["u0"]}
    cpr = art.meta["counts_per_rev"]
    rad = rad_per_count(cpr)
    out = {}
    identified_from = art.provenance.get("inputs", {})
    for path in expand_logs(log_paths):
        recorded = identified_from.get(f"log:{Path(path).name}")
        if recorded is None:
            raise Rest2restError(f"{path}: not among the logs {plant_path} was identified from")
        if recorded != artefacts.file_hash(path):
            raise Rest2restError(f"{path}: changed since {plant_path} was identified from it (identify again)")
        log = read_log(path, cpr)
        if log.breakaway:
            continue
        th1, th2 = np.full(log.u.size, np.nan), np.full(log.u.size, np.nan)
        for seg in (stretch for chosen in segments(log) for stretch in chosen):
            r = _residuals([job(seg, [values])], rad)[0][0]
            th1[seg.start: seg.start + seg.u.size], th2[seg.start: seg.start + seg.u.size] = np.split(r, 2)
        out[log.name] = Residuals(t=np.arange(log.u.size) * log.dt, th1=th1, th2=th2)
    return out
