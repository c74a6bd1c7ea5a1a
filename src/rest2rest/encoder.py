"""The encoder boundary: counts exist only here; inside, angles are in rad.

Both disks carry 2048-cycle quadrature encoders, COUNTS_PER_REV counts per revolution.
"""

from __future__ import annotations

import math

import numpy as np

COUNTS_PER_REV = 8192  # 2048 cycles in quadrature
# The fewest counts per revolution of any encoder here (sim spread, rig, identification): one
# quadrature cycle.  Fewer reads every move of less than a turn as no move at all.
MIN_COUNTS_PER_REV = 4


def rad_per_count(counts_per_rev: int = COUNTS_PER_REV) -> float:
    """Angle of one encoder count, rad."""
    return 2.0 * math.pi / counts_per_rev


def quantise(th, counts_per_rev: int = COUNTS_PER_REV) -> np.ndarray:
    """What an encoder of counts_per_rev counts/rev reports for angles th (rad), in rad."""
    step = rad_per_count(counts_per_rev)
    return np.round(np.asarray(th) / step) * step
