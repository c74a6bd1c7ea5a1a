# The plant the designs (and the trials' model) use: design.plant, identified or nominal.
PLANT = {"identified": "results/identification/parameters.parquet", "nominal": "results/plant/nominal.parquet"}[
    config["design"]["plant"]
]


def design_plant(wildcards):
    """Input function of the design and trials rules: the plant file design.plant selects."""
    return PLANT


def rig_settings(wildcards):
    """trials.rig (and identification.counts_per_rev) as the sorted, shell-quoted KEY=VALUE pairs
    of `rest2rest trials --rig`."""
    import shlex
    from dataclasses import asdict

    from rest2rest.trials.rig import RigSettings

    s = RigSettings.from_config(config["trials"]["rig"], config["identification"]["counts_per_rev"])
    return " ".join(shlex.quote(f"{k}={v}") for k, v in sorted(asdict(s).items()))
