rule statistics:
    input:
        trials=trials_file(),
        design=rules.design.output.design,
    output:
        # One named output per table of rest2rest.statistics.TABLES (positions, outliers, trials, spring).
        **{table: f"results/stats/{{variant}}/{table}.parquet" for table in STATS_TABLES},
    params:
        rest_band=config["statistics"]["rest_band"],
        out_dir=lambda wildcards, output: os.path.dirname(output[0]),
    log:
        "logs/stats/{variant}.log",
    benchmark:
        "benchmarks/stats/{variant}.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "statistics --trials {input.trials:q} --design {input.design:q}"
            " --rest-band {params.rest_band:q} --out-dir {params.out_dir:q} > {log:q} 2>&1"
        )


rule comparison:
    input:
        stats=expand(rules.statistics.output.trials, variant=spec.LP_VARIANTS),
    output:
        comparison="results/stats/comparison.parquet",
        paper="results/stats/paper.parquet",
    params:
        samples=config["statistics"]["bootstrap"]["samples"],
        seed=config["statistics"]["bootstrap"]["seed"],
    log:
        "logs/stats/comparison.log",
    benchmark:
        "benchmarks/stats/comparison.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "compare --stats {input.stats:q} --samples {params.samples:q} --seed {params.seed:q}"
            " --out {output.comparison:q} --paper {output.paper:q} > {log:q} 2>&1"
        )


rule extreme_trials_figure:
    input:
        trials=expand(trials_file(), variant=VARIANTS),
        stats=expand(rules.statistics.output.trials, variant=VARIANTS),
    output:
        figure=report(
            "reports/figures/extreme_trials.png",
            caption="../report/extreme_trials.rst",
            category="Trials",
        ),
    log:
        "logs/figures/extreme_trials.log",
    benchmark:
        "benchmarks/figures/extreme_trials.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "plot-extremes --trials {input.trials:q} --stats {input.stats:q} --out {output.figure:q} > {log:q} 2>&1"
        )


# The position box plots of every variant in one job: one process draws them all, paying Python's
# and matplotlib's start-up once instead of once per variant (about 1 s of CPU each).
rule positions_figure:
    input:
        positions=expand(rules.statistics.output.positions, variant=VARIANTS),
        outliers=expand(rules.statistics.output.outliers, variant=VARIANTS),
    output:
        **{
            variant: report(
                f"reports/figures/positions_{variant}.png",
                caption="../report/positions.rst",
                category="Trials",
                subcategory=variant,
            )
            for variant in VARIANTS
        },
    log:
        "logs/figures/positions.log",
    benchmark:
        "benchmarks/figures/positions.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "plot-positions --positions {input.positions:q} --outliers {input.outliers:q}"
            " --out {output:q} > {log:q} 2>&1"
        )


rule spring_torque_figure:
    input:
        spring=expand(rules.statistics.output.spring, variant=VARIANTS),
    output:
        figure=report(
            "reports/figures/spring_torque.png",
            caption="../report/spring_torque.rst",
            category="Trials",
        ),
    log:
        "logs/figures/spring_torque.log",
    benchmark:
        "benchmarks/figures/spring_torque.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "plot-spring --spring {input.spring:q} --out {output.figure:q} > {log:q} 2>&1"
        )
