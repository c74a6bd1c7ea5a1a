"""Plant files in and out: PLANT.yaml and the 'plant' artefact (nominal or identified)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from . import artefacts
from .errors import Rest2restError
from .plant import PARAMETERS, UNITS, Plant

if TYPE_CHECKING:
    import pandas as pd


def load_plant(path: str | Path) -> Plant:
    """A Plant from a YAML file (keys J1, J2, k, fc, fs, beta in SI units) or a plant artefact."""
    path = Path(path)
    if path.suffix == ".parquet":
        table = artefacts.read_table(path, "plant")[0]  # without pandas: every design job reads its plant here
        estimate = artefacts.numeric_column(table, path, "plant", "estimate")
        if "name" not in table.column_names:
            raise Rest2restError(f"{path}: 'plant' artefact lacks column(s) name")
        names = table.column("name").to_pylist()
        twice = [name for i, name in enumerate(names) if name in names[:i]]
        if twice:
            raise Rest2restError(f"{path}: parameter {twice[0]} given twice")
        return Plant.from_mapping(dict(zip(names, estimate.tolist())), source=str(path))
    if path.suffix not in (".yaml", ".yml"):
        raise Rest2restError(f"{path}: a plant is a .yaml file or a plant .parquet artefact")
    from . import yamlio  # here: a design job reads its plant from the parquet artefact, without YAML

    artefacts.require_regular(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise Rest2restError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise Rest2restError(f"{path}: cannot read ({exc})") from None
    return Plant.from_mapping(yamlio.load(text, str(path)), source=str(path))


def plant_frame(plant: Plant) -> pd.DataFrame:
    """The plant artefact's table: one row per parameter, uncertainty columns NaN (nominal)."""
    import pandas as pd

    return pd.DataFrame(
        {
            "name": list(PARAMETERS),
            "estimate": [getattr(plant, p) for p in PARAMETERS],
            "std_error": np.nan,
            "ci_low": np.nan,
            "ci_high": np.nan,
            "unit": [UNITS[p] for p in PARAMETERS],
        }
    )
