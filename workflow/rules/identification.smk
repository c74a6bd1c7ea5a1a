# The encoder logs are listed when the workflow is parsed, so adding, removing or editing one
# reruns the identification and everything downstream of it.
# glob.escape: a [ or * in the directory's name is the name, not a pattern.
LOGS = sorted(glob.glob(os.path.join(glob.escape(config["identification"]["logs"]), "*.csv")))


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
            "identify --logs {input.logs:q} --counts-per-rev {params.counts_per_rev:q}"
            " --out {output.plant:q} > {log:q} 2>&1"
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
            "plot-identification --plant {input.plant:q} --logs {input.logs:q} --out {output.figure:q} > {log:q} 2>&1"
        )
