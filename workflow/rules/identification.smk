# The encoder logs are listed when the workflow is parsed, so adding, removing or editing one
# reruns the identification and everything downstream of it.
LOGS = sorted(glob.glob(os.path.join(config["identification"]["logs"], "*.csv")))


rule identify:
    input:
        logs=LOGS,
    output:
        plant="results/identification/parameters.parquet",
    params:
        counts_per_rev=config["identification"]["counts_per_rev"],
    log:
        "logs/identification/identify.log",
    benchmark:
        "benchmarks/identification/identify.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "identify --logs {input.logs} --counts-per-rev {params.counts_per_rev}"
            " --out {output.plant} > {log} 2>&1"
        )


rule identification_residuals_figure:
    input:
        plant=rules.identify.output.plant,
        logs=rules.identify.input.logs,
    output:
        figure=report(
            "reports/figures/identification_residuals.png",
            caption="../report/identification_residuals.rst",
            category="Identification",
        ),
    log:
        "logs/figures/identification_residuals.log",
    benchmark:
        "benchmarks/figures/identification_residuals.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "plot-identification --plant {input.plant} --logs {input.logs} --out {output.figure} > {log} 2>&1"
        )
