"""Every design against its own terminal condition, before it is written.

An LP (nonrobust, robust) must end at rest at xf on its design model, with robust's sensitivities
zero there; a baseline (rigid, zv, zvd) must bring its lumped rigid body to rest at xf by tf; every
LP and the minimax design must break disk 1 away at the first sample, u(0) >= fs + eps.  A design
that misses its condition (a baseline at a dt too coarse for its pulse, a target below the first
sample's breakaway step) is refused in one line rather than written.
"""

from __future__ import annotations

import numpy as np

from ..errors import Rest2restError
from ..plant import SENSITIVE, sensitivity_names, state_names
from .shaping import rigid_motion
from .spec import BASELINES, LP_VARIANTS

# Relative to xf: the largest terminal position error (rad), in xf; velocities (rad/s) in xf per dt;
# sensitivities scaled by their parameter (rad per relative error), as positions.
TERMINAL_TOL = 1e-6


def check_terminal(d) -> None:
    """Refuse a design (rest2rest.design.lp.Design) that misses its own terminal condition."""
    spec, plant, u = d.spec, d.plant, d.u
    pos_tol, vel_tol = TERMINAL_TOL * spec.xf, TERMINAL_TOL * spec.xf / spec.dt
    where = f"design: the {spec.variant} design at dt = {spec.dt:g} s, xf = {spec.xf:g} rad"
    if spec.variant in BASELINES:
        x, rest = rigid_motion(u, plant, spec.dt)
        if abs(x - spec.xf) > pos_tol or rest > d.tf * (1 + 1e-9):
            raise Rest2restError(
                f"{where} ends its rigid body at {x:.6g} rad (at rest at {rest:.4g} s, tf = {d.tf:.4g} s), not at xf: "
                "the sampled pulse cannot reach xf (a finer dt or a larger xf)")
        return
    if u[0] < plant.fs + spec.epsilon - 1e-9:
        raise Rest2restError(f"{where}: u(0) = {u[0]:.6g} N m is below breakaway fs + epsilon = "
                             f"{plant.fs + spec.epsilon:.6g} N m")
    if spec.variant not in LP_VARIANTS:  # minimax imposes no terminal state (its bound is the LP's)
        return
    final = dict(zip(state_names(spec.sensitive), d.states[-1]))
    misses = {"th1": abs(final["th1"] - spec.xf) / pos_tol, "th2": abs(final["th2"] - spec.xf) / pos_tol,
              "w1": abs(final["w1"]) / vel_tol, "w2": abs(final["w2"]) / vel_tol}
    for name, p in zip(sensitivity_names(spec.sensitive), (q for q in SENSITIVE if q in spec.sensitive)):
        scale = getattr(plant, p)
        misses[name] = abs(final[name]) * scale / pos_tol
        misses[f"{name}d"] = abs(final[f"{name}d"]) * scale / vel_tol
    worst = max(misses, key=misses.get)
    if not np.isfinite(misses[worst]) or misses[worst] > 1.0:
        raise Rest2restError(f"{where} misses its terminal state: {worst}(tf) = {final[worst]:.6g} "
                             f"(tolerance {TERMINAL_TOL:g} relative to xf)")
