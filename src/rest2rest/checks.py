"""The settings of the sensitivity and statistics stages that the config check needs: the
relative-error grid, the insensitivity tolerances and the bounds of a check grid and of the
bootstrap.

Light on purpose (numpy only): every Snakemake start imports rest2rest.config, which checks these
at load, and must not pay for pandas, scipy or the solver that the stages themselves need.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import Rest2restError
from .plant import PARAMETERS

# Plants one map or one check grid may hold: 10^6 (a 999 x 999 map) is about 5 minutes of batch simulation
# at dt 5 ms (bench robustness: 61 x 61 in 1 s); beyond, a mistyped size, not a study.
MAX_PLANTS = 10**6
MAX_MAP_POINTS = 999
# Bootstrap resamples of the comparison (CLI and config statistics.bootstrap.samples alike).
SAMPLES_RANGE = (100, 1_000_000)


@dataclass(frozen=True)
class Grid:
    """The relative-error grid: `points` (odd, >= 3, so that e = 0 is on it) values over
    [-span, +span], 0 < span < 1; the parameters varied (a subset of PARAMETERS)."""

    parameters: tuple[str, ...]
    span: float = 0.3
    points: int = 61

    def __post_init__(self) -> None:
        unknown = [p for p in self.parameters if p not in PARAMETERS]
        if not self.parameters or unknown:
            raise Rest2restError(f"parameters: expected names among {', '.join(PARAMETERS)}, got "
                                 f"{', '.join(unknown) or 'none'}")
        if len(set(self.parameters)) != len(self.parameters):
            raise Rest2restError(f"parameters: a parameter named twice in {', '.join(self.parameters)}")
        if isinstance(self.span, bool) or not isinstance(self.span, (int, float)) or not 0 < self.span < 1:
            raise Rest2restError(f"span: must be a number in (0, 1), got {self.span!r}")
        if isinstance(self.points, bool) or not isinstance(self.points, int) or not 3 <= self.points <= MAX_MAP_POINTS \
                or self.points % 2 == 0:
            raise Rest2restError(f"points: must be an odd integer in [3, {MAX_MAP_POINTS}] (the grid holds e = 0; a map "
                                 f"has points^2 plants, at most {MAX_PLANTS:.0e}), got {self.points!r}")

    @property
    def rel_errors(self) -> np.ndarray:
        return np.linspace(-self.span, self.span, self.points)


def check_box_points(points, box: dict, name: str = "--check-points") -> None:
    """Refuse a dense check grid of the box (points per boxed parameter) that is not one, or that
    holds more than MAX_PLANTS plants."""
    if isinstance(points, bool) or not isinstance(points, int) or points < 2:
        raise Rest2restError(f"{name}: must be an integer >= 2, got {points!r}")
    if points ** len(box) > MAX_PLANTS:
        raise Rest2restError(f"{name}: {points} points on each of the {len(box)} boxed parameters make "
                             f"{points ** len(box)} plants per design, more than {MAX_PLANTS:.0e}")


@dataclass(frozen=True)
class Tolerance:
    """The insensitivity tolerances: final position error of disk 1, % of xf; residual vibration energy, J."""

    position_pct: float = 5.0
    energy: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("position_pct", "energy"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < math.inf:
                raise Rest2restError(f"tolerance.{name}: must be a finite number > 0, got {value!r}")


def check_samples(samples) -> None:
    """Refuse a number of bootstrap resamples outside SAMPLES_RANGE, before any is drawn."""
    lo, hi = SAMPLES_RANGE
    if isinstance(samples, bool) or not isinstance(samples, int) or not lo <= samples <= hi:
        raise Rest2restError(f"samples: must be an integer in [{lo}, {hi}], got {samples!r}")
