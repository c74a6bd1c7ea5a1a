# The plant the designs (and the trials' model) use: design.plant, identified or nominal.
PLANT = {"identified": "results/identification/parameters.parquet", "nominal": "results/plant/nominal.parquet"}[
    config["design"]["plant"]
]


def design_plant(wildcards):
    """Input function of the design and trials rules: the plant file design.plant selects."""
    return PLANT
