"""The baselines an engineer tries before an LP: a rigid-body pulse, and that pulse input-shaped.

rigid: the minimum-time positive pulse for the lumped rigid body (Jt = J1 + J2, Coulomb friction
    fc, breakaway at fs), the spring ignored: Umax for a time tau, then the motor off while friction
    brings the body to rest at xf.
zv, zvd: a pulse of height Umax and length tau convolved with the zero-vibration (ZV) or
    zero-vibration-derivative (ZVD) shaper of the flexible mode with disk 1 sliding,
    omega = sqrt(k (1/J1 + 1/J2)) rad/s, zeta = beta (1/J1 + 1/J2) / (2 omega) (Singer and Seering):
        ZV:  amplitudes [1, K] / (1 + K) at [0, Td/2];
        ZVD: amplitudes [1, 2K, K^2] / (1 + K)^2 at [0, Td/2, Td];
    K = exp(-zeta pi / sqrt(1 - zeta^2)), Td = 2 pi / (omega sqrt(1 - zeta^2)).  The amplitudes are
    positive and sum to 1, so the shaped input stays within [0, Umax].

Friction does not enter classical shaping: the shaper cancels the flexible mode of a linear plant,
and disk 1 sticking (the mode then changes to sqrt(k / J2)) is outside its model; that is what the
comparison with the LP designs shows.  Friction enters here only through the rigid body: tau is
chosen so that the lumped body, started from rest, comes to rest at exactly xf under the sampled
input (bisection; the final position grows with tau).  The input is sampled at dt by its mean over
each hold interval (impulse kept), and tf is the sample at which the rigid body is at rest.

The design's states are the exact stick-slip simulation (rest2rest.simulation) of the model plant
with beta = 0, as the LP designs' are their design model's: what the design does on its own
model, sampled at t = j dt.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..errors import Rest2restError
from ..plant import Plant
from ..simulation import simulate_batch
from .spec import DesignSpec

_BISECTIONS = 60  # on tau: the bracket shrinks 2^60-fold, below double precision


def shaper(variant: str, plant: Plant) -> tuple[np.ndarray, np.ndarray]:
    """Impulse amplitudes (sum 1) and times (s) of the rigid (one impulse), ZV or ZVD shaper."""
    mu = 1.0 / plant.J1 + 1.0 / plant.J2
    omega = math.sqrt(plant.k * mu)
    zeta = plant.beta * mu / (2.0 * omega)
    root = math.sqrt(1.0 - zeta**2)
    K = math.exp(-zeta * math.pi / root)
    half = math.pi / (omega * root)  # Td / 2
    if variant == "rigid":
        return np.array([1.0]), np.array([0.0])
    if variant == "zv":
        return np.array([1.0, K]) / (1.0 + K), np.array([0.0, half])
    if variant == "zvd":
        return np.array([1.0, 2.0 * K, K**2]) / (1.0 + K) ** 2, np.array([0.0, half, 2.0 * half])
    raise Rest2restError(f"design.variant: {variant!r} is not a shaped baseline (rigid, zv, zvd)")


def sampled_input(amplitudes: np.ndarray, times: np.ndarray, tau: float, umax: float, dt: float,
                  n: int) -> np.ndarray:
    """n samples of the shaped pulse (Umax over [t_i, t_i + tau), weighted by A_i), each the mean
    over its hold interval [j dt, (j+1) dt), N m."""
    edges = np.arange(n + 1) * dt
    u = np.zeros(n)
    for a, t0 in zip(amplitudes, times):
        overlap = np.clip(np.minimum(edges[1:], t0 + tau) - np.maximum(edges[:-1], t0), 0.0, None)
        u += a * umax * overlap / dt
    return u


def rigid_motion(u: np.ndarray, plant: Plant, dt: float) -> tuple[float, float]:
    """Final position (rad) and rest time (s) of the lumped rigid body from rest under u (held per
    sample): it breaks away when u > fs, slides with Jt a = u - fc, sticks when its speed reaches 0
    and u <= fs; after the input, friction alone brings it to rest."""
    Jt = plant.J1 + plant.J2
    x = v = 0.0
    rest = 0.0
    for j, uj in enumerate(np.asarray(u, dtype=float).tolist()):  # Python floats: the same IEEE sums, faster
        if v == 0.0 and uj <= plant.fs:
            continue
        a = (uj - plant.fc) / Jt
        stop = -v / a if a < 0 else math.inf
        h = min(dt, stop)
        x += v * h + 0.5 * a * h * h
        v = 0.0 if stop <= dt else v + a * dt
        rest = j * dt + h
    if v > 0.0:  # coasting after the input: decelerates at fc / Jt
        stop = v * Jt / plant.fc
        x += 0.5 * v * stop
        rest = len(u) * dt + stop
    return x, rest


def shaped_design(plant: Plant, spec: DesignSpec):
    """The baseline of spec.variant: (u (N,) N m, predicted states (N+1, 4), tau s)."""
    spec.check(plant)
    amplitudes, times = shaper(spec.variant, plant)
    Jt = plant.J1 + plant.J2

    def samples(tau: float) -> int:
        # the input's end plus the rigid body's longest coast from Umax over tau
        return math.ceil((times[-1] + tau + (spec.umax - plant.fc) * tau / plant.fc) / spec.dt) + 2

    def final(tau: float) -> float:
        return rigid_motion(sampled_input(amplitudes, times, tau, spec.umax, spec.dt, samples(tau)), plant, spec.dt)[0]

    # xf = (Umax - fc) Umax tau^2 / (2 fc Jt) for the unsampled rigid pulse: bracket around it
    lo, hi = 0.0, 4.0 * math.sqrt(2.0 * plant.fc * Jt * spec.xf / ((spec.umax - plant.fc) * spec.umax)) + times[-1]
    while final(hi) < spec.xf:
        lo, hi = hi, 2.0 * hi
        if hi > spec.max_tf:
            raise Rest2restError(f"design: no {spec.variant} pulse reaches xf = {spec.xf} rad within "
                                 f"design.max_tf = {spec.max_tf} s")
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if final(mid) < spec.xf else (lo, mid)
    tau = hi
    u = sampled_input(amplitudes, times, tau, spec.umax, spec.dt, samples(tau))
    _, rest = rigid_motion(u, plant, spec.dt)
    N = max(math.ceil(rest / spec.dt - 1e-9), int(np.flatnonzero(u > 0)[-1]) + 1)
    if N > spec.max_samples:
        raise Rest2restError(f"design: the {spec.variant} pulse takes tf = {N * spec.dt:.3f} s > design.max_tf = "
                             f"{spec.max_tf} s")
    u = u[:N]
    # arrays: the design stage runs without pandas; energy=False: the same states, no energy bookkeeping
    sim = simulate_batch([replace(plant, beta=0.0)], u, spec.dt, 0.0, energy=False)
    states = np.column_stack([sim[name][0] for name in ("th1", "th2", "w1", "w2")])
    return u, states, tau
