"""What a design is asked for: the variants, the secondary objectives and the specification.

Light on purpose (no numpy, no solver): the CLI's option choices, the config check and the
workflow's wildcard constraints all read VARIANTS and OBJECTIVES from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..errors import Rest2restError

if TYPE_CHECKING:
    from ..plant import Plant

# The LP designs of the paper (compared as the paper does), the minimax design over a box of
# model errors (design/minimax.py), and the baselines an engineer would try first (design/shaping.py).
LP_VARIANTS = ("nonrobust", "robust")
MINIMAX = "minimax"
BASELINES = ("rigid", "zv", "zvd")
VARIANTS = (*LP_VARIANTS, MINIMAX, *BASELINES)
# Secondary objectives among the feasible profiles at the minimal N.  Least total impulse
# is not offered: momentum balance fixes sum(u) dt = N dt fc for every feasible profile.
OBJECTIVES = ("velocity_margin", "spring_torque")


@dataclass(frozen=True)
class DesignSpec:
    """What to design.

    variant: one of VARIANTS: "nonrobust", "robust" (zero terminal sensitivity to the stiffness k),
        "minimax" (the least worst terminal error over a box of model errors, design/minimax.py),
        or a baseline "rigid", "zv", "zvd" (design/shaping.py).
    dt: sample (hold) period, s.  umax: largest motor torque Umax, N m.  xf: target, rad.
    epsilon: margin eps of the breakaway (N m) and no-reversal (rad/s) constraints.
    objective: secondary objective at the minimal N (see OBJECTIVES).
    max_tf: horizon cap, s; no feasible design with tf <= max_tf is an error.
    """

    variant: str
    dt: float
    umax: float
    xf: float
    epsilon: float = 1e-3
    objective: str = "velocity_margin"
    max_tf: float = 5.0

    def check(self, plant: Plant) -> None:
        """Refuse specifications that cannot give a design, naming the field."""
        if self.variant not in VARIANTS:
            raise Rest2restError(f"design.variant: must be one of {', '.join(VARIANTS)}, got {self.variant!r}")
        if self.objective not in OBJECTIVES:
            raise Rest2restError(
                f"design.objective: must be one of {', '.join(OBJECTIVES)}, got {self.objective!r}"
            )
        for name in ("dt", "xf", "epsilon", "max_tf", "umax"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0:
                raise Rest2restError(f"design.{name}: must be a finite number > 0, got {value}")
        if plant.fc <= 0:
            raise Rest2restError(
                f"plant.fc: {plant.fc} N m: positive pulses need Coulomb friction fc > 0 to bring the disks to rest"
            )
        if self.umax <= plant.fs + self.epsilon:
            raise Rest2restError(
                f"design.umax: {self.umax} N m cannot break disk 1 away: it must exceed "
                f"fs + epsilon = {plant.fs + self.epsilon:g} N m"
            )
        if self.max_tf < 2 * self.dt:
            raise Rest2restError(f"design.max_tf: {self.max_tf} s leaves fewer than two samples of dt = {self.dt} s")

