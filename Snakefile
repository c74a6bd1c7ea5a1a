# rest2rest: rest-to-rest LP pulse designs for a two-mass oscillator with friction.
# Run `snakemake --cores 2` (profiles/default is picked up). Logic lives in the rest2rest
# package; the rules only wire files, config values (through params) and logs, and call the
# package through the Python that runs Snakemake (R2R in common.smk), whatever PATH says.
#
# Override config values with a second config file after the first, not with --config:
#   snakemake --cores 2 --configfile config/config.yaml my.yaml


configfile: "config/config.yaml"


# common.smk first: it checks the config (one-line error, nothing run) and holds the imports,
# names and helpers every other file uses.  The stage files follow upstream first, because a
# rule names its inputs as rules.X.output of the rules above it.
include: "workflow/rules/common.smk"
include: "workflow/rules/identification.smk"
include: "workflow/rules/plant.smk"
include: "workflow/rules/design.smk"
include: "workflow/rules/trials.smk"
include: "workflow/rules/statistics.smk"
include: "workflow/rules/robustness.smk"
include: "workflow/rules/sweeps.smk"
include: "workflow/rules/report.smk"


# Every artefact and figure of the run (the report's inputs) and the report, so a deleted
# intermediate file is made again, with everything downstream of it.
rule all:
    input:
        rules.report.input.artefacts,
        rules.report.input.figures,
        rules.report.output.page,
    default_target: True
