"""What a design is asked for: the variants, the secondary objectives and the specification.

Light on purpose (no numpy, no solver): the CLI's option choices, the config check and the
workflow's wildcard constraints all read VARIANTS and OBJECTIVES from here.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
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
ROBUST_TO = ("k", "J1", "J2")  # as rest2rest.plant.SENSITIVE (not imported: this module stays light)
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
    robust_to: for robust, the parameters (of k, J1, J2) whose terminal sensitivity it zeroes;
        the paper's robust design is ("k",) (docs/method.md, section 3).
    start: None (rest at 0, the paper's move) or (th1_0 rad, th2_0 rad, w2_0 rad/s): disk 1 stuck at
        th1_0, disk 2 ringing about it, the start of a correction move (an LP variant only; xf is
        then the absolute target, rad).
    damped: nonrobust only: the design model keeps the plant's damping beta (N m s/rad) across the
        spring.  The corrections' LP does: a short move's velocity margin is too small for what
        beta takes from w1, and disk 1 would stick mid-move.
    """

    variant: str
    dt: float
    umax: float
    xf: float
    epsilon: float = 1e-3
    objective: str = "velocity_margin"
    max_tf: float = 5.0
    robust_to: tuple = ("k",)
    start: tuple | None = None
    damped: bool = False

    @property
    def max_samples(self) -> int:
        """The most samples N of a design, N dt <= max_tf up to the round-off of the product
        (115 samples of 5 ms make 0.5750000000000001 s, within max_tf = 0.575 s)."""
        return int(math.floor(self.max_tf / self.dt + 1e-9))

    @property
    def sensitive(self) -> tuple[str, ...]:
        """The parameters whose terminal sensitivity the design zeroes: robust_to for robust, else none."""
        return tuple(self.robust_to) if self.variant == "robust" else ()

    def settings(self) -> dict:
        """The fields this variant's design depends on, for its artefact and provenance: the
        secondary objective only for the LPs, robust_to only for robust (so that a baseline's file
        neither claims an objective nor changes with one)."""
        unused = ({"objective"} if self.variant not in LP_VARIANTS else set()) | \
                 ({"robust_to"} if self.variant != "robust" else set()) | ({"start"} if self.start is None else set()) | \
                 ({"damped"} if not self.damped else set())
        return {name: value for name, value in asdict(self).items() if name not in unused}

    def check(self, plant: Plant, plant_name: str = "the design's plant") -> None:
        """Refuse specifications that cannot give a design, naming the field (and, for the breakaway
        torque, plant_name: which plant's fs it compares with)."""
        if self.variant not in VARIANTS:
            raise Rest2restError(f"design.variant: must be one of {', '.join(VARIANTS)}, got {self.variant!r}")
        if not self.robust_to or any(p not in ROBUST_TO for p in self.robust_to) or \
                len(set(self.robust_to)) != len(self.robust_to):
            raise Rest2restError(f"design.robust_to: must name distinct parameters of {', '.join(ROBUST_TO)}, "
                                 f"got {list(self.robust_to)!r}")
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
                f"fs + epsilon = {plant.fs + self.epsilon:g} N m (fs of {plant_name})"
            )
        if self.start is not None:
            self.check_start(plant)
        if self.damped and self.variant != "nonrobust":
            raise Rest2restError(f"design.damped: the damped design model is nonrobust's only, not {self.variant}'s")
        plant.check_sampling(self.dt, math.ceil(self.max_tf / self.dt - 1e-9), "design.dt")
        if self.max_tf < 2 * self.dt:
            raise Rest2restError(f"design.max_tf: {self.max_tf} s leaves fewer than two samples of dt = {self.dt} s")

    def check_start(self, plant: Plant) -> None:
        """Refuse a start state that is not three finite numbers, an LP variant, disk 1 stuck
        (spring torque |k (th1_0 - th2_0)| <= fs) and a target ahead of it."""
        start = self.start
        if self.variant not in LP_VARIANTS or len(start) != 3 or \
                not all(isinstance(v, (int, float)) and math.isfinite(v) for v in start):
            raise Rest2restError(f"design.start: must be (th1_0, th2_0, w2_0), finite, for an LP variant "
                                 f"({', '.join(LP_VARIANTS)}), got {start!r} for {self.variant}")
        th1, th2, _ = start
        if abs(plant.k * (th1 - th2)) > plant.fs:
            raise Rest2restError(f"design.start: spring torque {plant.k * (th1 - th2):.4g} N m exceeds fs = "
                                 f"{plant.fs:g} N m: disk 1 is not stuck")
        if not self.xf > th1:
            raise Rest2restError(f"design.start: target xf = {self.xf} rad is not ahead of th1_0 = {th1} rad")
