"""The simulated trial batch: a seeded model of the spread between rig trials, and its artefacts.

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
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from . import artefacts
from .errors import Rest2restError
from .plant import PARAMETERS, Plant
from .simulation import simulate, simulate_batch

CLIP = 3.0  # standard normal draws are clipped to +-CLIP
MAX_MODEL_ERROR = 0.3  # relative std; with CLIP it keeps every factor >= 0.1
# Long-format columns of a trials artefact: the encoder view, then the simulator's true states.
TRIAL_COLUMNS = ("trial", "t", "t_true", "u", "th1", "th2", "th1_true", "th2_true", "w1", "w2", "mode",
                 "friction", "spring", "energy")
SIMULATION_COLUMNS = ("t", "u", "th1", "th2", "w1", "w2", "mode", "friction", "spring", "energy",
                      "W_in", "W_friction", "W_damping")
_RENAME = {"f": "friction", "E": "energy"}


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
    encoder_counts: int = 8192
    clock_scale: float = 1e-4
    clock_jitter: float = 1e-4

    def __post_init__(self) -> None:
        if not isinstance(self.model_error, dict) or set(self.model_error) != set(PARAMETERS):
            raise Rest2restError(f"spread.model_error: expected exactly the keys {', '.join(PARAMETERS)}")
        for name, value in self.model_error.items():
            _number(f"spread.model_error.{name}", value, 0.0, MAX_MODEL_ERROR)
        _number("spread.friction_drift", self.friction_drift, -0.5, 0.5)
        _number("spread.ripple_amplitude", self.ripple_amplitude, 0.0, 0.5)
        _number("spread.clock_scale", self.clock_scale, 0.0, 0.01)
        _number("spread.clock_jitter", self.clock_jitter, 0.0, math.inf)
        _integer("spread.ripple_sectors", self.ripple_sectors, 2)
        _integer("spread.encoder_counts", self.encoder_counts, 1)

    @classmethod
    def from_config(cls, spread: dict) -> "Spread":
        """From the config's trials.spread mapping (nested as in config/config.yaml)."""
        return cls(
            model_error=dict(spread["model_error"]),
            friction_drift=spread["friction_drift"],
            ripple_amplitude=spread["ripple"]["amplitude"],
            ripple_sectors=spread["ripple"]["sectors"],
            encoder_counts=spread["encoder_counts"],
            clock_scale=spread["clock"]["scale"],
            clock_jitter=spread["clock"]["jitter"],
        )

    def check_timing(self, dt: float) -> None:
        """Refuse a clock spread that could make a hold interval non-positive at period dt (s)."""
        if 2 * CLIP * self.clock_jitter >= dt * (1 - CLIP * self.clock_scale):
            raise Rest2restError(
                f"spread.clock_jitter: {self.clock_jitter} s is too large for dt = {dt} s "
                f"(needs {2 * CLIP:g} jitter < dt (1 - {CLIP:g} clock_scale))"
            )


def _number(name: str, value, lo: float, hi: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
        raise Rest2restError(f"{name}: must be a number in [{lo:g}, {hi:g}], got {value!r}")


def _integer(name: str, value, lo: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise Rest2restError(f"{name}: must be an integer >= {lo}, got {value!r}")


def check_config(config: dict) -> None:
    """What the config schema cannot say about trials: the rig link's bandwidth vs dt, the clock
    spread vs dt, and a settle window long enough for the statistics."""
    if config["trials"]["backend"] == "rig":
        from .rig import RigSettings, check_budget

        try:
            check_budget(RigSettings.from_config(config["trials"]["rig"], config["identification"]["counts_per_rev"]),
                         config["design"]["dt"])
        except Rest2restError as exc:
            raise Rest2restError(f"config: {exc}") from None
    try:
        Spread.from_config(config["trials"]["spread"]).check_timing(config["design"]["dt"])
    except Rest2restError as exc:
        raise Rest2restError(f"config: trials.{exc}") from None
    # The statistics take the steady state over one ringing period of disk 2 after tf.
    period = 2.0 * math.pi * math.sqrt(config["plant"]["J2"] / config["plant"]["k"])
    if config["trials"]["settle"] < period:
        raise Rest2restError(
            f"config: trials.settle: {config['trials']['settle']} s is shorter than one ringing period of disk 2, "
            f"2 pi sqrt(J2/k) = {period:.3f} s, which the steady-state statistics need"
        )


def check_batch(count, seed) -> None:
    _integer("count", count, 1)
    _integer("seed", seed, 0)


# --------------------------------------------------------------------------- the draws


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
    return Draw(plants, ripples, intervals, friction_factor, phase, scale)


def quantise(th, counts: int) -> np.ndarray:
    """What an encoder of `counts` counts/rev reports for angles th (rad), in rad."""
    step = 2.0 * np.pi / counts
    return np.round(np.asarray(th) / step) * step


def simulate_trials(nominal: Plant, u, dt: float, settle: float, spread: Spread, count: int, seed: int):
    """Draw and simulate a batch: (simulate_batch output plus encoder th1, th2 as "th1_enc", "th2_enc"; Draw)."""
    u = np.asarray(u, dtype=float)
    n_steps = u.size + (math.ceil(settle / dt - 1e-9) if 0 < settle < math.inf else 0)  # bad settle: simulate_batch says so
    d = draw(nominal, spread, count, seed, dt, n_steps)
    out = simulate_batch(d.plants, u, dt, settle, ripples=d.ripples, intervals=d.intervals)
    out.setdefault("t_true", np.broadcast_to(out["t"], out["th1"].shape))
    out["th1_enc"] = quantise(out["th1"], spread.encoder_counts)
    out["th2_enc"] = quantise(out["th2"], spread.encoder_counts)
    return out, d


# --------------------------------------------------------------------------- artefacts


def read_profile(path: str | Path) -> tuple[np.ndarray, dict]:
    """The input profile u (N,) N m of a design artefact, and its metadata (dt s, N, tf s, variant)."""
    art = artefacts.read(path, "design")
    artefacts.require_columns(art, path, ("t", "u"))
    N = art.meta.get("N")
    if not isinstance(N, int) or N < 1 or len(art.frame) != N + 1:
        raise Rest2restError(f"{path}: design metadata N = {N!r} does not match its {len(art.frame)} rows")
    return art.frame["u"].to_numpy(dtype=float)[:N], art.meta


def _profile_column(u: np.ndarray, n: int) -> np.ndarray:
    """u at every output sample: the profile, then 0 through the settle window."""
    return np.concatenate([u, np.zeros(n - u.size)])


def simulation_frame(df: pd.DataFrame, u: np.ndarray) -> pd.DataFrame:
    """The 'simulation' artefact table from a simulate() frame."""
    df = df.rename(columns=_RENAME)
    df.insert(1, "u", _profile_column(u, len(df)))
    return df[list(SIMULATION_COLUMNS)]


def trials_frame(out: dict, u: np.ndarray) -> pd.DataFrame:
    """Long format, one row per (trial, sample), trial-major; th1, th2 as the encoders report them."""
    n_trials, n = out["th1"].shape
    return pd.DataFrame(
        {
            "trial": np.repeat(np.arange(n_trials, dtype=np.int32), n),
            "t": np.tile(out["t"], n_trials),
            "t_true": out["t_true"].ravel(),
            "u": np.tile(_profile_column(u, n), n_trials),
            "th1": out["th1_enc"].ravel(),
            "th2": out["th2_enc"].ravel(),
            "th1_true": out["th1"].ravel(),
            "th2_true": out["th2"].ravel(),
            "w1": out["w1"].ravel(),
            "w2": out["w2"].ravel(),
            "mode": out["mode"].ravel(),
            "friction": out["f"].ravel(),
            "spring": out["spring"].ravel(),
            "energy": out["E"].ravel(),
        }
    )


def trial_records(d: Draw) -> list[dict]:
    """The per-trial side table: the true plant and the draws that made it, one record per trial."""
    rows = []
    for i in range(d.friction_factor.size):
        row = {"trial": i, **{p: float(d.plants[p][i]) for p in PARAMETERS}}
        row.update(friction_factor=float(d.friction_factor[i]), ripple_phase=float(d.ripple_phase[i]),
                   clock_scale=float(d.clock_scale[i]))
        rows.append(row)
    return rows


def trial_table(art: artefacts.Artefact) -> pd.DataFrame:
    """The per-trial side table of a trials artefact as a DataFrame, one row per trial."""
    return pd.DataFrame(art.meta["trial_table"])


def run_simulation(plant_path, profile_path, settle: float, out_path) -> pd.DataFrame:
    """`rest2rest simulate`: one noiseless simulation of a design profile; writes a 'simulation' artefact."""
    from .config import load_plant

    plant = load_plant(plant_path)
    u, design_meta = read_profile(profile_path)
    frame = simulation_frame(simulate(plant, u, design_meta["dt"], settle), u)
    meta = {"variant": design_meta.get("variant"), "N": design_meta["N"], "tf": design_meta["tf"],
            "dt": design_meta["dt"], "settle": settle, "plant": plant.as_dict()}
    prov = artefacts.provenance({"simulate": {"settle": settle}}, {"plant": plant_path, "profile": profile_path})
    artefacts.write(out_path, "simulation", frame, meta, prov)
    return frame


def run_trials(plant_path, profile_path, settle: float, spread: Spread, count: int, seed: int, out_path) -> pd.DataFrame:
    """`rest2rest trials --backend sim`: the simulated batch of one design; writes a 'trials' artefact."""
    from .config import load_plant

    check_batch(count, seed)
    nominal = load_plant(plant_path)
    u, design_meta = read_profile(profile_path)
    dt = design_meta["dt"]
    out, d = simulate_trials(nominal, u, dt, settle, spread, count, seed)
    frame = trials_frame(out, u)
    settings = {"backend": "sim", "count": count, "seed": seed, "settle": settle, "spread": asdict(spread)}
    meta = {**settings, "variant": design_meta.get("variant"), "N": design_meta["N"], "tf": design_meta["tf"],
            "dt": dt, "samples_per_trial": out["t"].size, "nominal_plant": nominal.as_dict(),
            "trial_table": trial_records(d)}
    prov = artefacts.provenance({"trials": settings}, {"plant": plant_path, "profile": profile_path})
    artefacts.write(out_path, "trials", frame, meta, prov)
    return frame
