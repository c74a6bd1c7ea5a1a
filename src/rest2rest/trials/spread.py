"""The trial-spread model: seeded draws of each simulated trial's true plant, friction and clock.

The design is made from the model (nominal) plant.  Each simulated trial runs the same profile
on its own "true" plant and rig, drawn relative to the model (config/README.md explains every
magnitude):

- model error: each of J1, J2, k, fc, fs, beta of the true plant is the model value times
  (1 + e), e = std * z, drawn per trial (the batch samples the identification uncertainty);
- friction drift: fc and fs of trial i (0-based, of n) are further scaled by
  1 + drift * i / (n - 1), the brake pad wearing over the batch;
- ripple (warped disk): fc and fs are scaled by 1 + a cos(phi + theta) on one revolution of disk 1,
  piecewise constant over S sectors (theta at the sector centres), phi the trial's start angle
  relative to the warp, uniform in [0, 2 pi);
- sample clock: the hold edges of trial i fall at e_j = j dt (1 + s_i) + d_ij (e_0 = 0), a
  relative period error s_i and a latency jitter d_ij that does not accumulate (absolute deadlines);
- encoders: positions are reported in whole counts, th = round(th_true C / (2 pi)) 2 pi / C.

Every z is a standard normal clipped to +-3 (so no draw can make a parameter non-physical);
each source has its own random stream spawned from the seed, so changing one magnitude leaves
the draws of the others unchanged.  Same seed and settings give the same batch, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..encoder import COUNTS_PER_REV, MIN_COUNTS_PER_REV
from ..errors import Rest2restError
from ..plant import PARAMETERS, Plant
from .batch import check_batch, check_integer

CLIP = 3.0  # standard normal draws are clipped to +-CLIP
# The bounds of the spread magnitudes (the config schema gives types only; these are checked
# when the config is loaded and when a Spread is built): relative std of the model error (with
# CLIP it keeps every factor >= 0.1), friction drift, ripple amplitude, clock scale; sectors.
MAX_MODEL_ERROR = 0.3
MAX_DRIFT, MAX_RIPPLE, MAX_CLOCK_SCALE = 0.5, 0.5, 0.01
MAX_SECTORS = 4096
# Where each field sits in the config's trials.spread mapping (named in errors).
CONFIG_KEYS = {"model_error": "model_error", "friction_drift": "friction_drift", "ripple_amplitude": "ripple.amplitude",
               "ripple_sectors": "ripple.sectors", "encoder_counts": "encoder_counts", "clock_scale": "clock.scale",
               "clock_jitter": "clock.jitter"}


def _default_model_error() -> dict[str, float]:
    return {"J1": 0.01, "J2": 0.01, "k": 0.08, "fc": 0.01, "fs": 0.05, "beta": 0.3}


@dataclass(frozen=True)
class Spread:
    """Magnitudes of the trial-to-trial spread (defaults justified in config/README.md).

    model_error: relative std of each true parameter about the model value (J1, J2, k, fc, fs, beta).
    friction_drift: relative change of fc and fs from the first trial to the last.
    ripple_amplitude: relative amplitude a of the once-per-revolution friction ripple.
    ripple_sectors: number S of constant-friction sectors per revolution of disk 1.
    encoder_counts: encoder counts per revolution C.
    clock_scale: relative std of the true sample period about dt.
    clock_jitter: std of the latency of each hold edge, s.
    """

    model_error: dict = field(default_factory=_default_model_error)
    friction_drift: float = -0.02
    ripple_amplitude: float = 0.01
    ripple_sectors: int = 16
    encoder_counts: int = COUNTS_PER_REV
    clock_scale: float = 1e-4
    clock_jitter: float = 1e-4

    def __post_init__(self) -> None:
        if not isinstance(self.model_error, dict) or set(self.model_error) != set(PARAMETERS):
            raise Rest2restError(f"spread.model_error: expected exactly the keys {', '.join(PARAMETERS)}")
        for name, value in self.model_error.items():
            _number(f"spread.model_error.{name}", value, 0.0, MAX_MODEL_ERROR)
        _number("spread.friction_drift", self.friction_drift, -MAX_DRIFT, MAX_DRIFT)
        _number("spread.ripple_amplitude", self.ripple_amplitude, 0.0, MAX_RIPPLE)
        _number("spread.clock_scale", self.clock_scale, 0.0, MAX_CLOCK_SCALE)
        _number("spread.clock_jitter", self.clock_jitter, 0.0, math.inf)
        check_integer("spread.ripple_sectors", self.ripple_sectors, 2, MAX_SECTORS)
        check_integer("spread.encoder_counts", self.encoder_counts, MIN_COUNTS_PER_REV)

    @classmethod
    def from_config(cls, spread: dict) -> "Spread":
        """From the config's trials.spread mapping (nested as in config/config.yaml)."""
        values = {}
        for name, key in CONFIG_KEYS.items():
            value = spread
            for part in key.split("."):
                value = value[part]
            values[name] = dict(value) if name == "model_error" else value
        return cls(**values)

    def check_timing(self, dt: float) -> None:
        """Refuse a clock spread that could make a hold interval non-positive at period dt (s)."""
        if 2 * CLIP * self.clock_jitter >= dt * (1 - CLIP * self.clock_scale):
            raise Rest2restError(
                f"spread.clock_jitter: {self.clock_jitter} s is too large for dt = {dt} s "
                f"(needs {2 * CLIP:g} jitter < dt (1 - {CLIP:g} clock_scale))"
            )


def check_config(spread: dict, dt: float) -> Spread:
    """The config's trials.spread as a Spread, its clock checked against dt (s); errors name the
    config key (trials.spread.ripple.amplitude, ...), not the field."""
    try:
        result = Spread.from_config(spread)
        result.check_timing(dt)
        return result
    except Rest2restError as exc:
        where, _, what = str(exc).partition(":")
        field_name, _, rest = where.removeprefix("spread.").partition(".")
        key = ".".join(filter(None, (CONFIG_KEYS[field_name], rest)))
        raise Rest2restError(f"trials.spread.{key}:{what}") from None


def _number(name: str, value, lo: float, hi: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
        raise Rest2restError(f"{name}: must be a number in [{lo:g}, {hi:g}], got {value!r}")


def _z(rng: np.random.Generator, shape) -> np.ndarray:
    return np.clip(rng.standard_normal(shape), -CLIP, CLIP)


@dataclass(frozen=True)
class Draw:
    """One batch of trials: true plants (arrays (T,)), ripples (T, S) or None, hold intervals
    (T, steps) s or None, and the per-trial scalars that produced them."""

    plants: dict
    ripples: np.ndarray | None
    intervals: np.ndarray | None
    friction_factor: np.ndarray
    ripple_phase: np.ndarray
    clock_scale: np.ndarray


def draw(nominal: Plant, spread: Spread, count: int, seed: int, dt: float, n_steps: int) -> Draw:
    """The true plant, friction ripple and sample clock of `count` trials of n_steps samples at dt (s)."""
    check_batch(count, seed)
    spread.check_timing(dt)
    err_rng, ripple_rng, clock_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3))
    z = _z(err_rng, (len(PARAMETERS), count))
    plants = {p: getattr(nominal, p) * (1.0 + spread.model_error[p] * z[i]) for i, p in enumerate(PARAMETERS)}
    trend = spread.friction_drift * (np.arange(count) / (count - 1) if count > 1 else np.zeros(1))
    friction_factor = 1.0 + trend
    plants["fc"] = plants["fc"] * friction_factor
    plants["fs"] = np.maximum(plants["fs"] * friction_factor, plants["fc"])  # static never below Coulomb
    phase = ripple_rng.uniform(0.0, 2.0 * np.pi, count)
    ripples = None
    if spread.ripple_amplitude > 0:
        centres = 2.0 * np.pi * (np.arange(spread.ripple_sectors) + 0.5) / spread.ripple_sectors
        ripples = 1.0 + spread.ripple_amplitude * np.cos(phase[:, None] + centres[None, :])
    scale = spread.clock_scale * _z(clock_rng, count)
    latency = spread.clock_jitter * _z(clock_rng, (count, n_steps + 1))
    latency[:, 0] = 0.0  # the trial's clock starts at its first command
    intervals = None
    if spread.clock_scale > 0 or spread.clock_jitter > 0:
        intervals = dt * (1.0 + scale[:, None]) + np.diff(latency, axis=1)
    return Draw(plants=plants, ripples=ripples, intervals=intervals, friction_factor=friction_factor,
                ripple_phase=phase, clock_scale=scale)
