"""The encoder boundary: counts exist only here; inside, angles are in rad.

Both disks carry 2048-cycle quadrature encoders, COUNTS_PER_REV counts per revolution.
"""

from __future__ import annotations

import math

import numpy as np

COUNTS_PER_REV = 8192  # 2048 cycles in quadrature


def rad_per_count(counts_per_rev: int = COUNTS_PER_REV) -> float:
    """Angle of one encoder count, rad."""
    return 2.0 * math.pi / counts_per_rev


def quantise(th, counts_per_rev: int = COUNTS_PER_REV) -> np.ndarray:
    """What an encoder of counts_per_rev counts/rev reports for angles th (rad), in rad."""
    step = rad_per_count(counts_per_rev)
    return np.round(np.asarray(th) / step) * step
