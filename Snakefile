# rest2rest: rest-to-rest LP pulse designs for a two-mass oscillator with friction.
# Run `snakemake --cores 2` (profiles/default is picked up). Logic lives in the rest2rest
# package; the rules only wire files, config values (through params) and logs.

import glob
import os
import sys

from rest2rest.config import validate_config
from rest2rest.errors import Rest2restError
from rest2rest.identification.logs import log_files


configfile: "config/config.yaml"


try:
    validate_config(config, workflow.source_path("workflow/schemas/config.schema.yaml"))
    if config["design"]["plant"] == "identified":
        log_files(config["identification"]["logs"])  # refuses a missing or empty log directory
except Rest2restError as error:
    sys.exit(f"rest2rest: {error}")  # one line, no traceback

VARIANTS = sorted(config["design"]["variants"])
BACKEND = config["trials"]["backend"]


include: "workflow/rules/common.smk"
include: "workflow/rules/identification.smk"
include: "workflow/rules/plant.smk"
include: "workflow/rules/design.smk"
include: "workflow/rules/trials.smk"
include: "workflow/rules/statistics.smk"
include: "workflow/rules/report.smk"


# The report depends on every artefact and figure, so it is built last.
rule all:
    input:
        "reports/index.html",
    default_target: True
