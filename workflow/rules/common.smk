# Shared by every .smk file: the imports, the config check, the config-derived names and the
# helpers.  The Snakefile includes this file first; the other .smk files take their imports,
# names and helpers from it alone, and upstream paths from rules.X.output.

import glob
import os
import shlex
import sys
from pathlib import Path

import yaml
from snakemake.settings.types import DeploymentMethod

from rest2rest.config import validate_config
from rest2rest.design import spec
from rest2rest.errors import Rest2restError
from rest2rest.identification.logs import log_files
from rest2rest.statistics import TABLES as STATS_TABLES
from rest2rest.trials.rig import RigSettings

# A second config file after the first: every key of the file replaces that key only.
OVERRIDE_HINT = "put overrides in a second config file: --configfile config/config.yaml my.yaml"


def _as_text(value):
    """A --config value as the user could have typed it (mappings and lists in YAML flow style)."""
    if isinstance(value, (dict, list)):
        return yaml.safe_dump(value, default_flow_style=True, width=1_000_000).strip()
    return "" if value is None else str(value)


def _keys_named(name, schema, prefix=""):
    """The dotted paths of the schema's keys called name, at any depth."""
    for key, sub in schema.get("properties", {}).items():
        path = f"{prefix}{key}"
        if key == name:
            yield path
        yield from _keys_named(name, sub, f"{path}.")


def check_command_line_config(overrides, schema):
    """Refuse the --config entries Snakemake cannot apply as meant, before the schema check.

    Snakemake's --config sets top-level keys only (its CLI itself refuses a dotted key such as
    design.umax, before the workflow is read): a scalar replaces a whole section, and a mapping is
    merged into the section with every value read as text.  overrides: the --config entries.
    """
    for key, value in overrides.items():
        entry = f"--config {key}={_as_text(value)}"
        if "." in key:  # Snakemake 9's CLI refuses this itself; kept for a Snakemake that passes it on
            raise Rest2restError(f"config: {entry}: Snakemake's --config cannot set a nested key, so {OVERRIDE_HINT}")
        if key not in schema["properties"]:
            nested = sorted(_keys_named(key, schema))
            if nested:
                where = f"{' and '.join(nested)} {'is' if len(nested) == 1 else 'are'} nested"
            else:
                where = f"the top-level keys are {', '.join(schema['properties'])}"
            raise Rest2restError(
                f"config: {entry}: {key} is not a top-level key ({where}); Snakemake's --config sets "
                f"top-level keys only, so {OVERRIDE_HINT}"
            )
        if not isinstance(value, dict):
            raise Rest2restError(
                f"config: {entry}: this replaces the whole {key} section; Snakemake's --config replaces "
                f"whole top-level keys, so {OVERRIDE_HINT}"
            )


def check_config():
    """The loaded config against the schema and the relations between keys (rest2rest.config), the
    --config entries and the identification logs; the first problem ends the run in one line."""
    schema_path = workflow.source_path("../schemas/config.schema.yaml")
    overrides = dict(workflow.config_settings.config)
    try:
        check_command_line_config(overrides, yaml.safe_load(Path(schema_path).read_text()))
        try:
            validate_config(config, schema_path)
        except Rest2restError as error:
            # A wrong type under a mapping given to --config (design.umax: '0.5' is not of type
            # 'number'): Snakemake read its values as text.
            what = str(error).removeprefix("config: ")
            key = what.split(":")[0].split(".")[0]
            if key in overrides and "is not of type" in what:
                raise Rest2restError(
                    f"config: --config {key}={_as_text(overrides[key])}: {what}; Snakemake's --config "
                    f"reads every value of a mapping as text, so {OVERRIDE_HINT}"
                ) from None
            raise
        if config["design"]["plant"] == "identified":
            log_files(config["identification"]["logs"])  # refuses a missing or empty log directory
    except Rest2restError as error:
        sys.exit(f"rest2rest: {error}")  # one line, no traceback


check_config()



def _python():
    """The Python that runs Snakemake, named `python` where that is the same file (a venv's bin/
    python3.11 and bin/python), so .venv/bin/snakemake and .venv/bin/python -m snakemake give the
    same shell commands (Snakemake reruns a job whose command text changed)."""
    python = os.path.join(os.path.dirname(sys.executable), "python")
    return python if os.path.exists(python) and os.path.samefile(python, sys.executable) else sys.executable


# The package's CLI through the Python that runs Snakemake, so no rule depends on PATH.  With
# --use-conda a rule runs in workflow/envs/rest2rest.yaml, whose own Python has the package.
if DeploymentMethod.CONDA in workflow.deployment_settings.deployment_method:
    R2R = "python -m rest2rest"
else:
    R2R = f"{shlex.quote(_python())} -m rest2rest"


def r2r(command):
    """The shell command of a rule: `rest2rest COMMAND` run as R2R."""
    return f"{R2R} {command}"


VARIANTS = sorted(config["design"]["variants"])  # the configured variants, in a fixed order
BACKEND = config["trials"]["backend"]  # sim or rig: which rule makes the trial batches
IDENTIFIED = config["design"]["plant"] == "identified"
# The comparison and its paper table are the paper's: robust vs nonrobust, when both are configured.
COMPARED = set(spec.LP_VARIANTS) <= set(VARIANTS)
# The designs of the sensitivity map: those of robustness.map.variants that are configured (none: no map).
MAPPED = sorted(set(config["robustness"]["map"]["variants"]) & set(VARIANTS))
MAP_X, MAP_Y = config["robustness"]["map"]["parameters"]


wildcard_constraints:
    variant="|".join(spec.VARIANTS),


# The files of the config's choices, from the rules that make them: call these in a rule file
# included after those rules (Snakemake knows rules.X once rule X is defined).
def plant_file():
    """The plant the designs and the trials' model use (design.plant): identify's or nominal_plant's."""
    return rules.identify.output.plant if IDENTIFIED else rules.nominal_plant.output.plant


def trials_file():
    """The trial batch of a {variant} on trials.backend: trials_sim's or trials_rig's (a pattern)."""
    return rules.trials_rig.output.trials if BACKEND == "rig" else rules.trials_sim.output.trials


def rig_settings(wildcards):
    """trials.rig (and identification.counts_per_rev) as the sorted, shell-quoted KEY=VALUE pairs
    of `rest2rest trials --rig`."""
    from dataclasses import asdict

    s = RigSettings.from_config(config["trials"]["rig"], config["identification"]["counts_per_rev"])
    return " ".join(shlex.quote(f"{k}={v}") for k, v in sorted(asdict(s).items()))


def minimax_args():
    """design.minimax as the options of `rest2rest design --variant minimax` and `pareto` (box sorted)."""
    m = config["design"]["minimax"]
    box = " ".join(f"{k}={v}" for k, v in sorted(m["box"].items()))
    return f"--box {box} --scenarios {m['scenarios']} --scenario-points {m['points']} --tf-factor {m['tf_factor']}"


def minimax_options(wildcards):
    """The design rule's minimax options: for the minimax variant only, so no other design's command changes."""
    return f" {minimax_args()}" if wildcards.variant == spec.MINIMAX else ""
