from rest2rest.statistics import TABLES as STATS_TABLES


rule statistics:
    input:
        trials=f"results/trials/{BACKEND}/{{variant}}.parquet",
        design="results/design/{variant}.parquet",
    output:
        tables=expand("results/stats/{{variant}}/{table}.parquet", table=STATS_TABLES),
    params:
        rest_band=config["statistics"]["rest_band"],
        out_dir=lambda wildcards: f"results/stats/{wildcards.variant}",
    log:
        "logs/stats/{variant}.log",
    benchmark:
        "benchmarks/stats/{variant}.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        "rest2rest statistics --trials {input.trials} --design {input.design}"
        " --rest-band {params.rest_band} --out-dir {params.out_dir} > {log} 2>&1"


rule comparison:
    input:
        stats=expand("results/stats/{variant}/trials.parquet", variant=VARIANTS),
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
        "rest2rest compare --stats {input.stats} --samples {params.samples} --seed {params.seed}"
        " --out {output.comparison} --paper {output.paper} > {log} 2>&1"


rule extreme_trials_figure:
    input:
        trials=expand("results/trials/{backend}/{variant}.parquet", backend=BACKEND, variant=VARIANTS),
        stats=expand("results/stats/{variant}/trials.parquet", variant=VARIANTS),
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
        "rest2rest plot-extremes --trials {input.trials} --stats {input.stats} --out {output.figure} > {log} 2>&1"


rule positions_figure:
    input:
        positions="results/stats/{variant}/positions.parquet",
        outliers="results/stats/{variant}/outliers.parquet",
    output:
        figure=report(
            "reports/figures/positions_{variant}.png",
            caption="../report/positions.rst",
            category="Trials",
            subcategory="{variant}",
        ),
    log:
        "logs/figures/positions_{variant}.log",
    benchmark:
        "benchmarks/figures/positions_{variant}.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        "rest2rest plot-positions --positions {input.positions} --outliers {input.outliers}"
        " --out {output.figure} > {log} 2>&1"


rule spring_torque_figure:
    input:
        spring=expand("results/stats/{variant}/spring.parquet", variant=VARIANTS),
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
        "rest2rest plot-spring --spring {input.spring} --out {output.figure} > {log} 2>&1"
