"""Loading and validating what users hand in: the workflow config and plant files."""

from __future__ import annotations

from pathlib import Path

import jsonschema
import numpy as np
import pandas as pd
import yaml

from . import artefacts
from .errors import Rest2restError
from .design import DesignSpec
from .plant import PARAMETERS, UNITS, Plant


def validate_config(config: dict, schema_path: str | Path) -> None:
    """Check config against the JSON schema and the relations between its keys.

    The first problem becomes a one-line error naming the key as a dotted path, e.g.
    "config: design.dt: ...".
    """
    schema = yaml.safe_load(Path(schema_path).read_text())
    validator = jsonschema.Draft202012Validator(schema)
    errors = sorted(validator.iter_errors(config), key=lambda e: (list(map(str, e.path)), e.message))
    if errors:
        _schema_error(errors[0])
    # What the schema cannot say: relations between keys (fs >= fc, umax > fs + epsilon of plant:).
    try:
        plant = Plant.from_mapping(config["plant"])
        for variant in config["design"]["variants"]:
            DesignSpec(variant, **{k: v for k, v in config["design"].items() if k not in ("variants", "plant")}).check(plant)
    except Rest2restError as exc:
        raise Rest2restError(f"config: {exc}") from None


def _schema_error(error: jsonschema.ValidationError) -> None:
    where = ".".join(map(str, error.path)) or "(top level)"
    if error.validator == "additionalProperties":
        unknown = sorted(set(error.instance) - set(error.schema.get("properties", {})))
        raise Rest2restError(f"config: {where}: unknown key(s) {', '.join(unknown)}")
    if error.validator == "required":
        raise Rest2restError(f"config: {where}: {error.message.replace(' is a required property', '')} is missing")
    raise Rest2restError(f"config: {where}: {error.message}")


def load_plant(path: str | Path) -> Plant:
    """A Plant from a YAML file (keys J1, J2, k, fc, fs, beta in SI units) or a plant artefact."""
    path = Path(path)
    if path.suffix == ".parquet":
        art = artefacts.read(path, "plant")
        artefacts.require_columns(art, path, ("estimate",))
        values = dict(zip(art.frame["name"], art.frame["estimate"].astype(float)))
        return Plant.from_mapping(values, source=str(path))
    if path.suffix not in (".yaml", ".yml"):
        raise Rest2restError(f"{path}: a plant is a .yaml file or a plant .parquet artefact")
    try:
        values = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise Rest2restError(f"{path}: no such file") from None
    except yaml.YAMLError as exc:
        raise Rest2restError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    return Plant.from_mapping(values, source=str(path))


def plant_frame(plant: Plant) -> pd.DataFrame:
    """The plant artefact's table: one row per parameter, uncertainty columns NaN (nominal)."""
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
