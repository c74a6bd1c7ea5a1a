# Parameter sweeps (README "Sweeps and clusters", rest2rest.sweeps).  Every combination of a
# config/sweeps/{sweep}.tsv runs design -> trials (sim) -> statistics -> comparison and sensitivity
# curves in results/sweeps/{sweep}/{combination}/, with the combination's own config as params
# (sweep_config, common.smk); sweep_summary gathers the combinations into one artefact, then its
# figures and page.  Not part of rule all: the target is `sweeps` (every sweep) or one sweep's page,
# reports/sweep_{sweep}.html.  A combination's trial batches are temporary (85 MB each at 1 ms and
# 1000 trials): deleted once their statistics are written; --notemp keeps them.
SWEEP_LOGS = "logs/sweeps/{sweep}/{combination}"
SWEEP_BENCHMARKS = "benchmarks/sweeps/{sweep}/{combination}"


wildcard_constraints:
    sweep=_one_of(SWEEPS),
    combination=_one_of({c for combinations in SWEEPS.values() for c in combinations}),


# The per-combination rules are the main rules with the combination's paths and config values:
# the command of each is the main rule's (use rule ... with:), so the two cannot drift apart.


# A combination's own nominal plant (design.plant: nominal), from its plant: values.
use rule nominal_plant as sweep_plant with:
    output:
        plant=sweep_path("plant"),
    params:
        **{p: sweep_value("plant", p) for p in PLANT_PARAMETERS},
    log:
        f"{SWEEP_LOGS}/plant.log",
    benchmark:
        f"{SWEEP_BENCHMARKS}/plant.tsv"


use rule design as sweep_design with:
    input:
        plant=sweep_plant_file,
    output:
        design=sweep_path("design"),
    params:
        dt=sweep_value("design", "dt"),
        umax=sweep_value("design", "umax"),
        xf=sweep_value("design", "xf"),
        epsilon=sweep_value("design", "epsilon"),
        max_tf=sweep_value("design", "max_tf"),
        variant=sweep_variant_options,
    log:
        f"{SWEEP_LOGS}/design/{{variant}}.log",
    benchmark:
        f"{SWEEP_BENCHMARKS}/design/{{variant}}.tsv"


use rule trials_sim as sweep_trials with:
    input:
        plant=sweep_plant_file,
        design=rules.sweep_design.output.design,
    output:
        trials=temp(sweep_path("trials")),
    params:
        n_trials=sweep_value("trials", "count"),
        seed=sweep_value("trials", "seed"),
        settle=sweep_value("trials", "settle"),
        model_error=lambda w: [
            f"{k}={v}" for k, v in sorted(sweep_config(w)["trials"]["spread"]["model_error"].items())
        ],
        friction_drift=sweep_value("trials", "spread", "friction_drift"),
        ripple_amplitude=sweep_value("trials", "spread", "ripple", "amplitude"),
        ripple_sectors=sweep_value("trials", "spread", "ripple", "sectors"),
        encoder_counts=sweep_value("trials", "spread", "encoder_counts"),
        clock_scale=sweep_value("trials", "spread", "clock", "scale"),
        clock_jitter=sweep_value("trials", "spread", "clock", "jitter"),
        correction=lambda w: correction_args(sweep_config(w)["trials"]["correction"]),
    log:
        f"{SWEEP_LOGS}/trials/{{variant}}.log",
    benchmark:
        f"{SWEEP_BENCHMARKS}/trials/{{variant}}.tsv"


use rule statistics as sweep_statistics with:
    input:
        trials=rules.sweep_trials.output.trials,
        design=rules.sweep_design.output.design,
    output:
        **{table: sweep_path("stats", table=table) for table in STATS_TABLES},
    params:
        rest_band=sweep_value("statistics", "rest_band"),
        out_dir=lambda wildcards, output: os.path.dirname(output[0]),
    log:
        f"{SWEEP_LOGS}/stats/{{variant}}.log",
    benchmark:
        f"{SWEEP_BENCHMARKS}/stats/{{variant}}.tsv"


use rule comparison as sweep_comparison with:
    input:
        stats=sweep_files(rules.sweep_statistics.output.trials, variants=spec.LP_VARIANTS),
    output:
        comparison=sweep_path("comparison"),
        paper=sweep_path("paper"),
    params:
        samples=sweep_value("statistics", "bootstrap", "samples"),
        seed=sweep_value("statistics", "bootstrap", "seed"),
    log:
        f"{SWEEP_LOGS}/stats/comparison.log",
    benchmark:
        f"{SWEEP_BENCHMARKS}/stats/comparison.tsv"


use rule sensitivity_curves as sweep_sensitivity with:
    input:
        plant=sweep_plant_file,
        designs=sweep_files(rules.sweep_design.output.design),
    output:
        curves=sweep_path("curves"),
        insensitivity=sweep_path("insensitivity"),
    params:
        parameters=lambda w: sorted(sweep_config(w)["robustness"]["parameters"]),
        span=sweep_value("robustness", "span"),
        points=sweep_value("robustness", "points"),
        settle=sweep_value("robustness", "settle"),
        position_pct=sweep_value("robustness", "tolerance", "position_pct"),
        energy=sweep_value("robustness", "tolerance", "energy"),
        correction=lambda w: correction_args(sweep_config(w)["trials"]["correction"]),
    log:
        f"{SWEEP_LOGS}/robustness/curves.log",
    benchmark:
        f"{SWEEP_BENCHMARKS}/robustness/curves.tsv"


rule sweep_summary:
    input:
        sweep_summary_inputs,
    output:
        summary="results/sweeps/{sweep}/summary.parquet",
    params:
        combinations=sweep_summary_args,
    log:
        "logs/sweeps/{sweep}/summary.log",
    benchmark:
        "benchmarks/sweeps/{sweep}/summary.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "sweep-summary --sweep={wildcards.sweep:q} {params.combinations:q} --out {output.summary:q} > {log:q} 2>&1"
        )


rule sweep_figures:
    input:
        summary=rules.sweep_summary.output.summary,
    output:
        tf="reports/figures/sweeps/{sweep}/tf.png",
        tradeoff="reports/figures/sweeps/{sweep}/tradeoff.png",
    log:
        "logs/sweeps/{sweep}/figures.log",
    benchmark:
        "benchmarks/sweeps/{sweep}/figures.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "plot-sweep --summary {input.summary:q} --tf {output.tf:q} --tradeoff {output.tradeoff:q} > {log:q} 2>&1"
        )


rule sweep_report:
    input:
        summary=rules.sweep_summary.output.summary,
        figures=list(rules.sweep_figures.output),
    output:
        page="reports/sweep_{sweep}.html",
    log:
        "logs/sweeps/{sweep}/report.log",
    benchmark:
        "benchmarks/sweeps/{sweep}/report.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "sweep-report --summary {input.summary:q} --figures {input.figures:q} --out {output.page:q} > {log:q} 2>&1"
        )


# Every sweep of config/sweeps/: `snakemake --cores 2 sweeps`.
rule sweeps:
    input:
        expand(rules.sweep_report.output.page, sweep=sorted(SWEEPS)),
