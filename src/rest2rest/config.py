"""The workflow config: its JSON schema, and the relations between keys the schema cannot state."""

from __future__ import annotations

import math
from pathlib import Path

import jsonschema

from . import yamlio
from .checks import Grid, Tolerance, check_box_points, check_samples
from .design.minimax import Minimax
from .design.spec import VARIANTS, DesignSpec
from .errors import Rest2restError
from .plant import Plant
from .trials.batch import check_settle
from .trials.correction import Correction
from .trials.rig import check_config as check_rig
from .trials.spread import check_config as check_spread


# Mappings that are a set of choices, not of settings: an override file's value replaces the whole
# mapping (box: {J1: 0.05} boxes J1 alone); every other mapping merges key by key.
REPLACED = (("design", "minimax", "box"),)


def replace_choices(config: dict, override: dict) -> dict:
    """config (merged with override key by key, as Snakemake merges a second --configfile) with
    each REPLACED mapping that override sets taken whole from override."""
    for keys in REPLACED:
        node, source = config, override
        for key in keys[:-1]:
            node, source = node.get(key), source.get(key) if isinstance(source, dict) else None
            if not isinstance(node, dict) or not isinstance(source, dict):
                break
        else:
            if keys[-1] in source:
                node[keys[-1]] = source[keys[-1]]
    return config


def validate_config(config: dict, schema_path: str | Path) -> None:
    """Check config against the JSON schema and the relations between its keys.

    The first problem becomes a one-line error naming the key as a dotted path, e.g.
    "config: design.dt: ...".
    """
    schema = yamlio.load(Path(schema_path).read_text(), str(schema_path))
    validator = jsonschema.Draft202012Validator(schema)
    errors = sorted(validator.iter_errors(config), key=lambda e: (list(map(str, e.path)), e.message))
    if errors:
        _schema_error(errors[0])
    try:
        check_relations(config)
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


def check_workflow_path(path: str, where: str) -> None:
    """A path the workflow passes to a command, refused when it can never work there: braces
    (Snakemake reads them as a wildcard) or a leading - (the command reads it as an option).  Any
    other character is quoted (the rules' :q)."""
    if "{" in path or "}" in path:
        raise Rest2restError(f"{where}: {path!r}: braces in a path are read by Snakemake as a wildcard; rename it")
    if path.startswith("-"):
        raise Rest2restError(f"{where}: {path!r}: a path starting with - is read as an option; write ./{path}")


def check_relations(config: dict) -> None:
    """What the schema cannot say: a log directory the workflow can pass on, a physical plant (fs >= fc), a design that can break disk 1
    away (umax > fs + epsilon) for every variant, the spread's bounds (defined once, in Spread) and
    its clock vs dt, the rig link's bandwidth vs dt, and a settle window long enough for the
    statistics (one ringing period of disk 2, over which they take the steady state)."""
    check_workflow_path(config["identification"]["logs"], "identification.logs")
    plant = Plant.from_mapping(config["plant"])
    design = config["design"]
    # At load only the nominal plant exists: an identified one is checked again when the designs are made.
    name = "the nominal plant, plant:" + ("" if design["plant"] == "nominal" else
                                          "; the designs' identified plant is checked when they are made")
    for variant in design["variants"]:
        DesignSpec(variant=variant, dt=design["dt"], umax=design["umax"], xf=design["xf"], epsilon=design["epsilon"],
                   objective=design["objective"], max_tf=design["max_tf"],
                   robust_to=tuple(design["robust_to"])).check(plant, name)
    minimax(design["minimax"])
    trials = config["trials"]
    for key, check in (("trials.settle", lambda: check_settle(trials["settle"])),
                       ("statistics.bootstrap.samples", lambda: check_samples(config["statistics"]["bootstrap"]["samples"]))):
        try:
            check()
        except Rest2restError as exc:
            raise Rest2restError(f"{key}: {str(exc).split(': ', 1)[1]}") from None
    check_spread(trials["spread"], design["dt"])
    Correction.from_config(trials["correction"]).check_window(plant)
    if trials["backend"] == "rig":
        check_rig(trials["rig"], config["identification"]["counts_per_rev"], design["dt"], design["umax"])
    check_robustness(config)
    period = 2.0 * math.pi * math.sqrt(plant.J2 / plant.k)
    if trials["settle"] < period:
        raise Rest2restError(
            f"trials.settle: {trials['settle']} s is shorter than one ringing period of disk 2, "
            f"2 pi sqrt(J2/k) = {period:.3f} s, which the steady-state statistics need"
        )


def check_robustness(config: dict) -> None:
    """The robustness section's grids and tolerances (bounds defined in rest2rest.checks).
    robustness.map.variants may name variants not configured: the map takes those that are."""
    r = config["robustness"]
    for where, parameters in (("robustness", r["parameters"]), ("robustness.map", r["map"]["parameters"])):
        try:
            Grid(parameters=tuple(parameters), span=r["span"], points=r["points"])
        except Rest2restError as exc:
            key = str(exc).split(":")[0]
            raise Rest2restError(str(exc).replace(key, f"{where}.{key}" if key == "parameters" else f"robustness.{key}", 1)) \
                from None
    try:
        Tolerance(**r["tolerance"])
    except Rest2restError as exc:
        raise Rest2restError(f"robustness.{exc}") from None
    unknown = [v for v in r["map"]["variants"] if v not in VARIANTS]
    if unknown:
        raise Rest2restError(f"robustness.map.variants: {', '.join(map(repr, unknown))} not among {', '.join(VARIANTS)}")
    if not 0 < r["settle"] <= 60:  # its lower bound, one ringing period, is checked on the design's plant
        raise Rest2restError(f"robustness.settle: must be a number of seconds in (0, 60], got {r['settle']!r}")


def minimax(section: dict) -> Minimax:
    """design.minimax as a Minimax (its bounds defined there), its pareto factors each one too."""
    values = {k: (dict(v) if k == "box" else v) for k, v in section.items() if k != "pareto"}
    mm = Minimax(**values)
    check_box_points(section["pareto"]["check_points"], mm.box, "design.minimax.pareto.check_points")
    for factor in section["pareto"]["factors"]:
        try:
            Minimax(**{**values, "tf_factor": factor})
        except Rest2restError as exc:
            raise Rest2restError(str(exc).replace("design.minimax.tf_factor", "design.minimax.pareto.factors")) from None
    return mm
