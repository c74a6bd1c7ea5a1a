"""What of a pulse log is fitted: segments cut where the disks move, chosen by the information they hold.

A rig logs before, between and after the excitation: stretches in which disk 1 sticks carry nothing
about J1, fc or u0, and once disk 2 has stopped ringing nothing about J2, k or beta either.  A pulse
log is cut into spans at every stretch of QUIET_SAMPLES or more samples with disk 1 stuck (its first
RING_SAMPLES, disk 2's ringing after the stop, stay with the span before); the spans are cut into
units, and the units joined into segments that hold both torque directions (`segment_bounds`), each
contiguous stretch of a segment simulated from the measured state at its start.  A segment is
eligible when it determines every parameter: disk 1 slides in every piece (each has its own fc), in
both directions (u0 apart from fc), and disk 2 moves (J2, k, beta).  At most max_segments eligible
segments, spread evenly over the log, are fitted (`choose`); each is an independent estimate (its
own ripple phase and friction), so spreading them samples the session.
"""

from __future__ import annotations

from typing import NamedTuple

import math

import numpy as np

from ..errors import Rest2restError
from .logs import Log

SG_WINDOW, SG_ORDER = 9, 3  # Savitzky-Golay: 45 ms at 5 ms, a fifth of the flexible period
SEGMENT_SAMPLES = 512  # a pulse log is fitted in segments of at most this many samples (2.56 s at 5 ms): a shipped log is one
MAX_SEGMENTS = 8  # segments fitted per pulse log, spread over it: bounds the output error's time (a few s each)
QUIET_SAMPLES = 200  # 1 s with disk 1 stuck (the protocol has 0.7 s after each half): a stretch at rest, cut out
RING_SAMPLES = 140  # of such a stretch, its first 0.7 s (disk 2 ringing after the stop: k, beta) stay in the span
MIN_MOVING = SG_WINDOW  # samples in which a disk's encoder steps, per piece, for the segment to be eligible


def savgol(x: np.ndarray, deriv: int, delta: float) -> np.ndarray:
    """The deriv-th derivative (per delta s) of x by Savitzky-Golay: the degree-SG_ORDER least-squares
    polynomial over each centred window of SG_WINDOW samples, and over the first and last window at
    the edges (scipy.signal.savgol_filter's mode 'interp', to round-off; scipy.signal is not imported
    for it: its import, which pulls in scipy.stats, cost more than the shipped logs' cutting)."""
    if x.size < SG_WINDOW:
        raise ValueError(f"savgol: {x.size} samples, fewer than the window's {SG_WINDOW}")
    m = SG_WINDOW // 2
    V = np.vander(np.arange(-m, m + 1, dtype=float), SG_ORDER + 1, increasing=True)
    weights = math.factorial(deriv) * np.linalg.pinv(V)[deriv] / delta**deriv
    out = np.empty(x.size)
    out[m:x.size - m] = np.correlate(x, weights, "valid")
    for lo, at in ((0, np.arange(m)), (x.size - SG_WINDOW, np.arange(SG_WINDOW - m, SG_WINDOW))):
        poly = np.polyder(np.polyfit(np.arange(SG_WINDOW, dtype=float), x[lo:lo + SG_WINDOW], SG_ORDER), deriv)
        out[lo + at] = np.polyval(poly, at) / delta**deriv
    return out


def derivatives(log: Log):
    """Savitzky-Golay w1, w2 (rad/s) and a1, a2 (rad/s^2) of a log's angles."""
    return (savgol(log.th1, 1, log.dt), savgol(log.th2, 1, log.dt), savgol(log.th1, 2, log.dt),
            savgol(log.th2, 2, log.dt))


def cuts(u: np.ndarray) -> list[int]:
    """Where a pulse log is cut into pieces: the first sample of each new torque direction (zeros between
    keep the direction), when both sides keep at least 2 SG_WINDOW samples.  The shipped logs have one."""
    nz = np.flatnonzero(u != 0)
    s = np.sign(u[nz])
    out, prev = [], 0
    for r in nz[1:][s[1:] != s[:-1]].tolist():
        if r - prev >= 2 * SG_WINDOW and u.size - r >= 2 * SG_WINDOW:
            out.append(r)
            prev = r
    return out


def measured_state(log: Log, m: int, w1: float, w2: float) -> tuple:
    """[th1, th2, w1, w2] at sample m from the angles and the smoothed velocities w1, w2 (rad/s) there;
    w1 is 0 unless th1 moved over the last 3 samples (disk 1 stuck: an exact rest, not the filter's blur)."""
    moving1 = log.th1[m] != log.th1[m - 1] or log.th1[m] != log.th1[max(m - 3, 0)]
    return (float(log.th1[m]), float(log.th2[m]), float(w1) if moving1 else 0.0, float(w2))


def part(log: Log, a: int, b: int, x0, name: str) -> Log:
    return Log(name=name, dt=log.dt, u=log.u[a:b], th1=log.th1[a:b], th2=log.th2[a:b], x0=x0, start=log.start + a)


def pieces(log: Log) -> list[Log]:
    """A pulse log (or segment) cut at each reversal of the torque (`cuts`; a protocol log: its forward
    and backward halves), each later piece simulated from the measured state at its start (disk 1 at rest,
    disk 2's angle and smoothed velocity), so that a ripple-shifted stop of the piece before does not carry over."""
    at = cuts(log.u)
    if not at:
        return [log]
    w1, w2, _, _ = derivatives(log)
    edges = [0, *at, log.u.size]
    return [part(log, a, b, log.x0 if a == 0 else measured_state(log, a, w1[a], w2[a]), f"{log.name}:{i}")
            for i, (a, b) in enumerate(zip(edges[:-1], edges[1:]))]


def spans(th1: np.ndarray, th2: np.ndarray) -> list[tuple[int, int]]:
    """The spans [a, b) of a pulse log between its stretches of at least QUIET_SAMPLES samples with disk 1
    stuck (th1 constant).  A span keeps of the stretch after it the first RING_SAMPLES (disk 2 ringing),
    or up to the first sample from which disk 2 too holds still, if that comes first; the next span
    starts at the stretch's last sample (disk 1 at rest, the torque that moves it next held from there)."""
    same = np.r_[False, th1[1:] == th1[:-1]]  # sample i shows the angle of sample i - 1
    edges = np.flatnonzero(np.diff(np.r_[0, same.astype(np.int8), 0]))
    out, a = [], 0
    for lo, hi in zip(edges[::2] - 1, edges[1::2]):  # disk 1 at one angle over samples lo .. hi - 1
        if hi - lo < QUIET_SAMPLES:
            continue
        if lo > a:
            moved2 = np.flatnonzero(th2[lo:hi] != th2[hi - 1])
            still = lo + (int(moved2[-1]) + 1 if moved2.size else 0)  # nothing moves from here to hi - 1
            out.append((a, min(lo + RING_SAMPLES, still + 1)))
        a = hi - 1
    if a < th1.size - 1:
        out.append((a, th1.size))
    return out or [(0, th1.size)]


def _bounds(u: np.ndarray) -> list[tuple[int, int]]:
    """The units [a, b) of a span: consecutive pieces (cut at `cuts`, and every SEGMENT_SAMPLES
    within a longer piece) joined while they fit in SEGMENT_SAMPLES; a shorter span is one unit."""
    edges = [0, *cuts(u), u.size]
    starts = []
    for a, b in zip(edges[:-1], edges[1:]):
        starts += [a, *range(a + SEGMENT_SAMPLES, b - 2 * SG_WINDOW, SEGMENT_SAMPLES)]
    starts.append(u.size)
    bounds, a = [], 0
    for prev, nxt in zip(starts[:-1], starts[1:]):
        if nxt - a > SEGMENT_SAMPLES and prev > a:
            bounds.append((a, prev))
            a = prev
    return bounds + [(a, u.size)]


def segment_bounds(log: Log) -> list[list[tuple[int, int]]]:
    """The candidate segments of a pulse log, in order, each a list of contiguous stretches [a, b).

    The units of each span (`spans`, `_bounds`) are joined, across the rest between spans too, until a
    segment holds both torque directions (u0 apart from fc) or would pass 2 SEGMENT_SAMPLES; a unit of
    zero torque (disk 2 ringing alone) stays on its own."""
    units = [(a + lo, a + hi) for a, b in spans(log.th1, log.th2) for lo, hi in _bounds(log.u[a:b])]
    out, cur, dirs = [], [], set()
    for a, b in units:
        signs = set(np.sign(log.u[a:b][log.u[a:b] != 0][[0, -1]]).tolist()) if np.any(log.u[a:b]) else set()
        if cur and (not signs or not dirs or {-1.0, 1.0} <= dirs
                    or sum(y - x for x, y in cur) + b - a > 2 * SEGMENT_SAMPLES):
            out.append(cur)
            cur, dirs = [], set()
        cur.append((a, b))
        dirs |= signs
    out.append(cur)
    return [_contiguous(seg) for seg in out]


def _contiguous(seg: list[tuple[int, int]]) -> list[tuple[int, int]]:
    out = [seg[0]]
    for a, b in seg[1:]:
        out[-1:] = [(out[-1][0], b)] if a == out[-1][1] else [out[-1], (a, b)]
    return out


class Candidate(NamedTuple):
    """A candidate segment of a pulse log: its contiguous stretches [a, b), the samples in which disk 1's
    encoder steps in each of its pieces (sign: the piece's torque direction), disk 2's stepping samples,
    and why it is not eligible ('' when it is)."""

    groups: tuple
    moving1: tuple
    moving2: int
    lacks: str


# what a segment that fails each check does not determine, and why
LACKS = {"slide": "J1, fc: disk 1 does not slide under every torque pulse",
         "direction": "fc, u0: disk 1 slides in one direction only",
         "disk2": "J2, k, beta: disk 2 never moves"}


def candidate(log: Log, groups: list[tuple[int, int]]) -> Candidate:
    """The information check of a segment of a pulse log (module docstring)."""
    moving1, moving2 = [], 0
    for a, b in groups:
        u, th1, th2 = log.u[a:b], log.th1[a:b], log.th2[a:b]
        edges = [0, *cuts(u), u.size]
        step1 = np.r_[False, th1[1:] != th1[:-1]]
        moving1 += [int(np.sign(u[lo:hi][u[lo:hi] != 0][:1].sum())) * int(step1[lo:hi].sum())
                    for lo, hi in zip(edges[:-1], edges[1:])]
        moving2 += int(np.count_nonzero(th2[1:] != th2[:-1]))
    lacks = ("slide" if min(abs(m) for m in moving1) < MIN_MOVING else
             "direction" if not (max(moving1) > 0 > min(moving1)) else
             "disk2" if moving2 < MIN_MOVING else "")
    return Candidate(groups=tuple(groups), moving1=tuple(moving1), moving2=moving2, lacks=lacks)


def choose(candidates: list[Candidate], max_segments: int) -> list[Candidate]:
    """At most max_segments of the eligible candidates, spread evenly over the log, in order."""
    eligible = [c for c in candidates if not c.lacks]
    if not eligible:
        return []
    picked = np.unique(np.round(np.linspace(0, len(eligible) - 1, min(max_segments, len(eligible)))).astype(int))
    return [eligible[i] for i in picked.tolist()]


def _start_state(log: Log, a: int, span_start: bool) -> tuple | None:
    """The state a stretch starting at sample a is simulated from (None at the log's start: rest at 0).

    At a span's start disk 1 has been at rest for QUIET_SAMPLES, and the torque held from a moves it
    next: disk 2's velocity from a window that ends at a (one centred on a would see the pulse's kick).
    Elsewhere: the velocities from a window centred on the cut, not from the edge of the stretch."""
    if a == 0:
        return log.x0
    if span_start:
        window = log.th2[max(a - 2 * SG_WINDOW + 1, 0): a + 1]
        w2 = (savgol(window, 1, log.dt)[-1]
              if np.any(window != window[-1]) else 0.0)  # encoder 2 did not step: at rest, exactly
        return (float(log.th1[a]), float(log.th2[a]), 0.0, float(w2))
    lo = max(a - SG_WINDOW, 0)
    w1, w2, _, _ = derivatives(part(log, lo, min(a + SG_WINDOW + 1, log.u.size), None, log.name))
    return measured_state(log, a, w1[a - lo], w2[a - lo])


def selection(log: Log, max_segments: int = MAX_SEGMENTS) -> tuple[list[Candidate], list[Candidate]]:
    """(every candidate segment of a pulse log, the chosen ones) (module docstring)."""
    found = [candidate(log, groups) for groups in segment_bounds(log)]
    return found, choose(found, max_segments)


def segments(log: Log, max_segments: int = MAX_SEGMENTS) -> list[list[Log]]:
    """The chosen segments of a pulse log (`selection`, `stretches`)."""
    return stretches(log, selection(log, max_segments)[1])


def stretches(log: Log, chosen: list[Candidate]) -> list[list[Log]]:
    """The chosen segments of a pulse log, each a list of its contiguous stretches, each simulated from
    the measured state at its start ([[log]] when one segment is the whole log); [] when none is chosen."""
    if [c.groups for c in chosen] == [((0, log.u.size),)]:
        return [[log]]
    starts = {a for a, _ in spans(log.th1, log.th2)}
    return [[part(log, a, b, _start_state(log, a, a in starts), log.name) for a, b in c.groups] for c in chosen]


def refuse_uninformative(pulses: list[Log], found: dict[str, list[Candidate]]) -> None:
    """A one-line refusal when no pulse log has an eligible segment, naming what the logs do not determine
    (the most common reason over their segments) and the logs."""
    if any(not c.lacks for cs in found.values() for c in cs):
        return
    reasons = [c.lacks for cs in found.values() for c in cs]
    why = max(LACKS, key=reasons.count)
    names = ", ".join(log.name for log in pulses)
    raise Rest2restError(f"identification: the pulse log(s) {names} do not determine {LACKS[why]} in them")
