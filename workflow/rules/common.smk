# Shared by every .smk file: the imports, the config check, the config-derived names and the
# helpers.  The Snakefile includes this file first; the other .smk files take their imports,
# names and helpers from it alone, and upstream paths from rules.X.output.

import copy
import glob
import os
import shlex
import sys
from pathlib import Path

import yaml
from snakemake.settings.types import DeploymentMethod

from rest2rest import yamlio
from rest2rest.config import check_workflow_path, replace_choices, validate_config
from rest2rest.design import spec
from rest2rest.errors import Rest2restError
from rest2rest.identification.logs import log_files
from rest2rest.statistics import TABLES as STATS_TABLES
from rest2rest.trials.correction import Correction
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
        # The Snakefile's configfile, then those of --configfile over it, in order (Snakemake's precedence).
        given = list(workflow.config_settings.configfiles)
        for path in workflow.configfiles[len(given):] + given:  # a key given twice: Snakemake's reader keeps it silently
            override = yamlio.load(Path(path).read_text(), str(path))
            if isinstance(override, dict):  # a mapping of choices replaced, not merged (config.REPLACED)
                replace_choices(config, copy.deepcopy(override))
        check_command_line_config(overrides, yamlio.load(Path(schema_path).read_text(), schema_path))
        # Numbers as YAML 1.2 reads them: 1e-3 in a file, and the text Snakemake makes of --config values.
        config.update(yamlio.numbers(config))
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
            for log in log_files(config["identification"]["logs"]):  # refuses a missing or empty log directory
                check_workflow_path(str(log), "identification.logs")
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
    """The shell command of a rule: `rest2rest COMMAND` run as R2R.  Every field in COMMAND is
    quoted by Snakemake's :q (a list: each element), so no path or value is read by the shell."""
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
    """trials.rig (and identification.counts_per_rev) as the sorted KEY=VALUE pairs of
    `rest2rest trials --rig` (RigSettings.as_pairs: tuples as comma-separated numbers)."""
    s = RigSettings.from_config(config["trials"]["rig"], config["identification"]["counts_per_rev"])
    return list(s.as_pairs())


def correction_args(section):
    """A trials.correction section as the KEY=VALUE pairs of `rest2rest trials --correction`
    (Correction.as_pairs: stop's keys flattened), a list for the shell's :q."""
    return list(Correction.from_config(section).as_pairs())


def correction_pairs(wildcards):
    """The config's trials.correction as `--correction` pairs."""
    return correction_args(config["trials"]["correction"])


def minimax_args(m=None):
    """design.minimax (default: the config's) as the option words of `rest2rest design --variant
    minimax` and `pareto` (box sorted)."""
    m = m or config["design"]["minimax"]
    box = [f"{k}={v}" for k, v in sorted(m["box"].items())]
    return ["--box", *box, "--scenarios", m["scenarios"], "--scenario-points", m["points"], "--tf-factor", m["tf_factor"]]


def design_options(variant, design):
    """The design command's option words that belong to one variant, from a design config section: the
    LPs' objective, robust's robust_to, minimax's box; so that no other design's command changes with them."""
    options = ["--objective", design["objective"]] if variant in spec.LP_VARIANTS else []
    if variant == "robust":
        options += ["--robust-to", *sorted(design["robust_to"], key=spec.ROBUST_TO.index)]
    return options + (minimax_args(design["minimax"]) if variant == spec.MINIMAX else [])


def variant_options(wildcards):
    """design_options of the config's design section."""
    return design_options(wildcards.variant, config["design"])


# Sweeps (sweeps.smk, rest2rest.sweeps): every config/sweeps/*.tsv is a table of config combinations.
# Each combination is checked here like the config (a bad table: one line naming the file, row and
# column; nothing runs), expanded with Paramspace into one directory per combination, and run with
# its own config: the sweep rules take their params from sweep_config(wildcards), not from config.
import re

from snakemake.utils import Paramspace

from rest2rest.plant import PARAMETERS as PLANT_PARAMETERS
from rest2rest.sweeps import LAYOUT as SWEEP_LAYOUT, load_sweeps, parameter_args

SWEEP_TABLES = "config/sweeps"
SWEEP_DIR = "results/sweeps/{sweep}/{combination}"


def _sweep_combinations():
    """sweep -> {combination directory name: (its config, its parameters)}; exits in one line on a bad table."""
    try:
        found = load_sweeps(SWEEP_TABLES, config, workflow.source_path("../schemas/config.schema.yaml"))
    except Rest2restError as error:
        sys.exit(f"rest2rest: {error}")  # one line, no traceback
    combinations = {}
    for sweep in found:
        space = Paramspace(sweep.frame, filename_params="*", single_wildcard="combination")
        combinations[sweep.name] = {
            name: (cfg, sweep.parameters(i)) for i, (name, cfg) in enumerate(zip(space.instance_patterns, sweep.configs))
        }
    return combinations


SWEEPS = _sweep_combinations()


def _one_of(names):
    """A wildcard constraint matching exactly these names (nothing when there are none)."""
    return "|".join(re.escape(n) for n in sorted(names)) or "(?!)"


def sweep_path(what, prefix=SWEEP_DIR, **names):
    """The pattern of a combination's artefact `what` (rest2rest.sweeps.LAYOUT); names fill its {variant}, {table}."""
    return f"{prefix}/{SWEEP_LAYOUT[what].format(**{'variant': '{variant}', **names})}"


def sweep_config(wildcards):
    """The config of the {sweep} {combination}."""
    return SWEEPS[wildcards.sweep][wildcards.combination][0]


def sweep_value(*keys):
    """A params function: the combination's config value at keys, e.g. sweep_value("design", "dt")."""

    def value(wildcards):
        node = sweep_config(wildcards)
        for key in keys:
            node = node[key]
        return node

    return value


def sweep_variants(wildcards):
    """The combination's design variants, in a fixed order."""
    return sorted(sweep_config(wildcards)["design"]["variants"])


def sweep_compared(wildcards):
    """Whether the combination compares robust with nonrobust (both configured), as COMPARED for the main run."""
    return set(spec.LP_VARIANTS) <= set(sweep_variants(wildcards))


def sweep_files(pattern, variants=None):
    """An input function: pattern filled for the combination (and each of its variants, or those given)."""

    def files(wildcards):
        chosen = sweep_variants(wildcards) if variants is None else variants
        return expand(pattern, sweep=wildcards.sweep, combination=wildcards.combination, variant=chosen)

    return files


def sweep_plant_file(wildcards):
    """The combination's plant (its design.plant): the run's identified plant, or its own nominal plant."""
    if sweep_config(wildcards)["design"]["plant"] == "identified":
        return rules.identify.output.plant
    return expand(rules.sweep_plant.output.plant, sweep=wildcards.sweep, combination=wildcards.combination)


def sweep_variant_options(wildcards):
    """design_options of the combination's design section."""
    return design_options(wildcards.variant, sweep_config(wildcards)["design"])


def sweep_summary_inputs(wildcards):
    """Every artefact the summary of {sweep} reads, combination by combination."""
    files = []
    for combination, (cfg, _) in SWEEPS[wildcards.sweep].items():
        names = {"sweep": wildcards.sweep, "combination": combination}
        variants = sorted(cfg["design"]["variants"])
        files += expand(rules.sweep_sensitivity.output.insensitivity, **names)
        files += expand(rules.sweep_design.output.design, **names, variant=variants)
        files += expand(rules.sweep_statistics.output.trials, **names, variant=variants)
        if set(spec.LP_VARIANTS) <= set(variants):
            files += expand(rules.sweep_comparison.output.comparison, **names)
    return files


def sweep_summary_args(wildcards):
    """The --combination DIR KEY=VALUE... option words of `rest2rest sweep-summary` for every combination of {sweep}."""
    words = []
    for combination, (_, parameters) in SWEEPS[wildcards.sweep].items():
        directory = SWEEP_DIR.format(sweep=wildcards.sweep, combination=combination)
        words += ["--combination", directory, *parameter_args(parameters)]
    return words
