# The plant the designs (and the trials' model) use: design.plant, identified or nominal.
PLANT = {"identified": "results/identification/parameters.parquet", "nominal": "results/plant/nominal.parquet"}[
    config["design"]["plant"]
]


def design_plant(wildcards):
    """Input function of the design and trials rules: the plant file design.plant selects."""
    return PLANT


def rig_settings(wildcards):
    """trials.rig flattened to the sorted KEY=VALUE pairs of `rest2rest trials --rig`, shell-quoted."""
    import shlex

    rig = config["trials"]["rig"]
    flat = {**{k: v for k, v in rig.items() if k != "torque"}, **rig["torque"]}
    flat["counts_per_rev"] = config["identification"]["counts_per_rev"]
    return " ".join(shlex.quote(f"{k}={v}") for k, v in sorted(flat.items()))
