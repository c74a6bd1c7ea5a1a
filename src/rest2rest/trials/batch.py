"""The trials artefact shared by both backends: its columns, the design profile a batch runs,
the checks of a batch request and the one writer of a batch."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .. import artefacts
from ..design.spec import VARIANTS
from ..errors import Rest2restError
from ..plant import Plant

if TYPE_CHECKING:
    import pandas as pd  # imported where a table is built: the config check reads this module's checks

# Long-format columns of a trials artefact: the encoder view, then the simulator's true states
# (NaN in a rig batch, which cannot see them).  A rig batch adds TIMING_COLUMNS.
TRIAL_COLUMNS = ("trial", "t", "t_true", "u", "th1", "th2", "th1_true", "th2_true", "w1", "w2", "mode",
                 "friction", "spring", "energy")
TIMING_COLUMNS = ("t_send", "t_reply", "late")
SETTLE = 1.0  # s, the default window logged after the profile ends (config trials.settle)


def read_design(path: str | Path, plant: Plant | None = None) -> artefacts.Artefact:
    """A design artefact, checked for what its readers rely on: columns t and u, metadata N, dt (s),
    tf = N dt, xf > 0 (rad), umax (N m) with u in [0, umax], a known variant and a valid plant, and
    with `plant` (the reader's model) made on that plant: a design of another plant is refused."""
    art = artefacts.read(path, "design")
    artefacts.require_columns(art, path, ("t", "u"))
    artefacts.require_meta(art, path, {"N": int, "dt": float, "tf": float, "xf": float, "umax": float, "plant": dict,
                                       "variant": str})
    m = art.meta
    N = m["N"]
    if N < 1 or len(art.frame) != N + 1:
        raise Rest2restError(f"{path}: design metadata N = {N!r} does not match its {len(art.frame)} rows")
    if not (m["dt"] > 0 and abs(m["tf"] - N * m["dt"]) <= 1e-9 * m["tf"]):
        raise Rest2restError(f"{path}: design metadata tf = {m['tf']!r} s is not N dt = {N} x {m['dt']!r} s")
    if not m["xf"] > 0:
        raise Rest2restError(f"{path}: design metadata xf = {m['xf']!r} rad is not a rotation > 0")
    if m["variant"] not in VARIANTS:
        raise Rest2restError(f"{path}: design metadata variant {m['variant']!r} is not one of {', '.join(VARIANTS)}")
    try:
        Plant(**m["plant"])
    except (Rest2restError, TypeError) as exc:
        raise Rest2restError(f"{path}: design metadata plant: {exc}") from None
    if plant is not None and m["plant"] != plant.as_dict():
        raise Rest2restError(f"{path}: made on another plant ({m['plant']}) than the one given ({plant.as_dict()})")
    u = art.frame["u"].to_numpy(dtype=float)[:N]
    if u.min() < 0 or u.max() > m["umax"] * (1 + 1e-9):
        raise Rest2restError(f"{path}: column 'u' leaves [0, umax = {m['umax']:g}] N m (from {u.min():.4g} to {u.max():.4g})")
    return art


def read_profile(path: str | Path, plant: Plant | None = None) -> tuple[np.ndarray, dict]:
    """The input profile u (N,) N m of a checked design artefact (read_design, on `plant` if given), and its metadata."""
    art = read_design(path, plant)
    return art.frame["u"].to_numpy(dtype=float)[: art.meta["N"]], art.meta


def check_integer(name: str, value, lo: int, hi: int | None = None) -> None:
    """Refuse a value that is not an integer in [lo, hi] (hi None: no upper bound), naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo or (hi is not None and value > hi):
        bounds = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise Rest2restError(f"{name}: must be an integer {bounds}, got {value!r}")


# The longest settle window of a batch, s (CLI and config trials.settle alike), checked before anything is drawn.
MAX_SETTLE = 60.0


def check_settle(settle) -> None:
    """Refuse a settle window (s) that is not a number in [0, MAX_SETTLE]."""
    if isinstance(settle, bool) or not isinstance(settle, (int, float)) or not 0 <= settle <= MAX_SETTLE:
        raise Rest2restError(f"settle: must be a number of seconds in [0, {MAX_SETTLE:g}], got {settle!r}")


def check_batch(count, seed) -> None:
    """Refuse a trial count below 1 or a negative seed."""
    check_integer("count", count, 1)
    check_integer("seed", seed, 0)


def write_batch(out_path, frame: pd.DataFrame, settings: dict, design_meta: dict, nominal: Plant,
                samples_per_trial: int, table: list[dict], inputs: dict, **extra) -> None:
    """Write a 'trials' artefact: the backend's settings, the design's N, tf, dt and variant, the
    nominal plant, and the per-trial side table (one record per trial); extra goes into the metadata."""
    meta = {**settings, "variant": design_meta.get("variant"), "N": design_meta["N"], "tf": design_meta["tf"],
            "dt": design_meta["dt"], "samples_per_trial": samples_per_trial, "nominal_plant": nominal.as_dict(),
            "trial_table": table, **extra}
    artefacts.write(out_path, "trials", frame, meta, artefacts.provenance({"trials": settings}, inputs))


def trial_table(art: artefacts.Artefact) -> pd.DataFrame:
    """The per-trial side table of a trials artefact as a DataFrame, one row per trial."""
    import pandas as pd

    return pd.DataFrame(art.meta["trial_table"])
