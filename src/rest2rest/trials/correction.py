"""What a trial with corrections is asked for (config trials.correction): a first move, then up to
`moves` correction moves, each a minimum-time LP designed from what the encoders saw once disk 1
stuck (docs/method.md, section 11).  Light (no solver, no simulator): the config check reads it.

Between moves (trials/moves.py), from the encoders only:
- disk 1's landing angle (its count, constant over the observation window) and disk 2's ringing
  about it, y = th2 - th1 = exp(-sig tau) (A cos(omega tau) + B sin(omega tau)), fitted over the
  window (`fit_ringing`; omega too with the fc_k estimator, which turns it into k = J2 omega^2);
- the update of the model plant: fc from the landing (`estimate_fc`: the fc, fs scaled with it,
  whose exact simulation of the move lands where the encoder did);
- the next move: the LP from the stuck, ringing state predicted to the move's start
  (DesignSpec.start), on the updated plant, unless the stop rule says no (`stop_reason`).

The backends share those functions (moves.window_estimate, moves.next_move); the sim backend's
loop is in trials/sim.py, the rig's in trials/rig/corrected.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from ..design.spec import LP_VARIANTS
from ..errors import Rest2restError
from ..plant import Plant
from .batch import check_integer

# s the structure waits after the observation window while the correction LP is solved by
# default (trials.correction.wait): the online budget of one solve, 50 ms at dt 5 ms;
# bench correction measures the step.  A longer wait is safe: disk 1 is stuck, the torque zero.
SOLVE_BUDGET = 0.05
MAX_WAIT = 10.0  # s: a wait longer than this is a typo, not a slow machine
MAX_MOVES = 5  # corrections per trial: each costs about one observation window and a short move
# The correction LP's variants: the LPs', and auto (Correction).
VARIANTS = (*LP_VARIANTS, "auto")
# fc: the landing updates fc (fs scaled).  fc_k: the ringing frequency of disk 2 updates k first.
ESTIMATORS = ("fc", "fc_k")
# Fraction of disk 2's stuck ringing period T2 = 2 pi sqrt(J2/k) the window must cover: a quarter
# for the amplitude and phase at a known frequency, a half to tell the frequency as well.
MIN_WINDOW = {"fc": 0.25, "fc_k": 0.5}


@dataclass(frozen=True)
class Correction:
    """trials.correction (config/README.md).

    moves: corrections after the first move (0: the paper's trial, byte-identical artefacts).
    aim: the first move's target as a fraction of xf, in (0, 1]: positive torque cannot move back.
    estimator: one of ESTIMATORS.  observe: s of encoder record after disk 1 sticks, before the
    next move is designed.  variant: the correction LP's variant (of VARIANTS): nonrobust (on
    the damped model), robust (zero terminal sensitivity to k), or auto: robust where k could
    not be updated from the ringing (estimator fc, or too little ringing to tell it), else nonrobust.
    tf_factor: a correction has ceil(tf_factor N_min) samples (at most the first move's), its
        velocity margin maximised: a minimum-time short move keeps w1 within mm/s of zero, and
        a small k error then sticks disk 1 mid-move.
    stop_counts: no correction for a remaining distance below this many encoder counts.
    fc_tolerance: relative uncertainty of the updated fc; a correction whose predicted error
        tf^2 fc_tolerance fc / (2 Jt) is not below the remaining distance is not made.
    wait: s between the observation window and a correction, the time its estimate and LP may
        take (on a real-time rig a longer solve is a fault); SOLVE_BUDGET by default.
    """

    moves: int = 0
    aim: float = 0.85
    estimator: str = "fc_k"
    observe: float = 0.5
    variant: str = "auto"
    tf_factor: float = 1.1
    stop_counts: int = 1
    fc_tolerance: float = 0.01
    wait: float = SOLVE_BUDGET

    def __post_init__(self) -> None:
        check_integer("trials.correction.moves", self.moves, 0, MAX_MOVES)
        if isinstance(self.aim, bool) or not isinstance(self.aim, (int, float)) or not 0 < self.aim <= 1:
            raise Rest2restError(f"trials.correction.aim: must be a fraction of xf in (0, 1], got {self.aim!r}")
        if self.estimator not in ESTIMATORS:
            raise Rest2restError(f"trials.correction.estimator: must be one of {', '.join(ESTIMATORS)}, "
                                 f"got {self.estimator!r}")
        if self.variant not in VARIANTS:
            raise Rest2restError(f"trials.correction.variant: must be one of {', '.join(VARIANTS)}, "
                                 f"got {self.variant!r}")
        for name, key, lo, hi in (("observe", "observe", 0, 10.0), ("fc_tolerance", "stop.fc_tolerance", 0, 1.0),
                                  ("tf_factor", "tf_factor", 1, 3.0), ("wait", "wait", 0, MAX_WAIT)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi or value == 0:
                raise Rest2restError(f"trials.correction.{key}: must be a number in ({lo:g}, {hi:g}], got {value!r}"
                                     if lo == 0 else f"trials.correction.{key}: must be a number in [{lo:g}, {hi:g}], "
                                     f"got {value!r}")
        check_integer("trials.correction.stop.counts", self.stop_counts, 1, 1000)

    @classmethod
    def from_config(cls, section: dict) -> "Correction":
        """From the config's trials.correction mapping (stop: {counts, fc_tolerance} nested)."""
        values = {k: v for k, v in section.items() if k != "stop"}
        stop = section.get("stop", {})
        return cls(**values, **{f"stop_{k}" if k == "counts" else k: v for k, v in stop.items()})

    def as_pairs(self) -> list[str]:
        """The KEY=VALUE pairs of `rest2rest trials --correction`, in field order."""
        return [f"{f.name}={getattr(self, f.name)}" for f in fields(self)]

    def check_window(self, plant: Plant) -> None:
        """Refuse an observation window shorter than the estimator needs on this plant."""
        period = 2 * math.pi * math.sqrt(plant.J2 / plant.k)
        need = MIN_WINDOW[self.estimator] * period
        if self.observe < need:
            raise Rest2restError(f"trials.correction.observe: {self.observe} s is shorter than the {need:.3f} s "
                                 f"({MIN_WINDOW[self.estimator]:g} of disk 2's ringing period {period:.3f} s) "
                                 f"the {self.estimator} estimator needs")

    def samples(self, dt: float) -> tuple[int, int]:
        """(observation window, solve wait) in samples of dt s."""
        return math.ceil(self.observe / dt - 1e-9), math.ceil(self.wait / dt - 1e-9)
