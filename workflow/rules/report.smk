# The comparison and its paper table need both variants; with one, the report shows that one alone.
COMPARED = ["results/stats/comparison.parquet", "results/stats/paper.parquet"] if len(VARIANTS) == 2 else []
IDENTIFIED = config["design"]["plant"] == "identified"


rule report:
    input:
        artefacts=[
            PLANT,
            *expand("results/design/{variant}.parquet", variant=VARIANTS),
            *expand("results/trials/{backend}/{variant}.parquet", backend=BACKEND, variant=VARIANTS),
            *expand("results/stats/{variant}/{table}.parquet", variant=VARIANTS, table=STATS_TABLES),
            *COMPARED,
        ],
        figures=[
            *(["reports/figures/identification_residuals.png"] if IDENTIFIED else []),
            "reports/figures/input_profiles.png",
            "reports/figures/extreme_trials.png",
            *expand("reports/figures/positions_{variant}.png", variant=VARIANTS),
            "reports/figures/spring_torque.png",
        ],
    output:
        page="reports/index.html",
    log:
        "logs/report/index.log",
    benchmark:
        "benchmarks/report/index.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        "rest2rest report --artefacts {input.artefacts} --figures {input.figures} --out {output.page} > {log} 2>&1"
