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


# A combination's own nominal plant (design.plant: nominal), from its plant: values.
rule sweep_plant:
    output:
        plant=sweep_path("plant"),
    params:
        **{p: sweep_value("plant", p) for p in PLANT_PARAMETERS},
    log:
        f"{SWEEP_LOGS}/plant.log",
    benchmark:
        f"{SWEEP_BENCHMARKS}/plant.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "plant " + " ".join(f"--{p} {{params.{p}}}" for p in PLANT_PARAMETERS) + " --out {output.plant} > {log} 2>&1"
        )


rule sweep_design:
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
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "design --plant {input.plant} --variant {wildcards.variant} --dt {params.dt}"
            " --umax {params.umax} --xf {params.xf} --epsilon {params.epsilon}"
            " --max-tf {params.max_tf}{params.variant} --out {output.design} > {log} 2>&1"
        )


rule sweep_trials:
    input:
        plant=sweep_plant_file,
        design=rules.sweep_design.output.design,
    output:
        trials=temp(sweep_path("trials")),
    params:
        n_trials=sweep_value("trials", "count"),
        seed=sweep_value("trials", "seed"),
        settle=sweep_value("trials", "settle"),
        model_error=lambda w: " ".join(
            f"{k}={v}" for k, v in sorted(sweep_config(w)["trials"]["spread"]["model_error"].items())
        ),
        friction_drift=sweep_value("trials", "spread", "friction_drift"),
        ripple_amplitude=sweep_value("trials", "spread", "ripple", "amplitude"),
        ripple_sectors=sweep_value("trials", "spread", "ripple", "sectors"),
        encoder_counts=sweep_value("trials", "spread", "encoder_counts"),
        clock_scale=sweep_value("trials", "spread", "clock", "scale"),
        clock_jitter=sweep_value("trials", "spread", "clock", "jitter"),
    log:
        f"{SWEEP_LOGS}/trials/{{variant}}.log",
    benchmark:
        f"{SWEEP_BENCHMARKS}/trials/{{variant}}.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "trials --backend sim --plant {input.plant} --profile {input.design}"
            " --count {params.n_trials} --seed {params.seed} --settle {params.settle}"
            " --model-error {params.model_error} --friction-drift {params.friction_drift}"
            " --ripple-amplitude {params.ripple_amplitude} --ripple-sectors {params.ripple_sectors}"
            " --encoder-counts {params.encoder_counts} --clock-scale {params.clock_scale}"
            " --clock-jitter {params.clock_jitter} --out {output.trials} > {log} 2>&1"
        )


rule sweep_statistics:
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
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "statistics --trials {input.trials} --design {input.design}"
            " --rest-band {params.rest_band} --out-dir {params.out_dir} > {log} 2>&1"
        )


rule sweep_comparison:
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
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "compare --stats {input.stats} --samples {params.samples} --seed {params.seed}"
            " --out {output.comparison} --paper {output.paper} > {log} 2>&1"
        )


rule sweep_sensitivity:
    input:
        plant=sweep_plant_file,
        designs=sweep_files(rules.sweep_design.output.design),
    output:
        curves=sweep_path("curves"),
        insensitivity=sweep_path("insensitivity"),
    params:
        parameters=lambda w: " ".join(sorted(sweep_config(w)["robustness"]["parameters"])),
        span=sweep_value("robustness", "span"),
        points=sweep_value("robustness", "points"),
        settle=sweep_value("robustness", "settle"),
        position_pct=sweep_value("robustness", "tolerance", "position_pct"),
        energy=sweep_value("robustness", "tolerance", "energy"),
    log:
        f"{SWEEP_LOGS}/robustness/curves.log",
    benchmark:
        f"{SWEEP_BENCHMARKS}/robustness/curves.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "sensitivity --plant {input.plant} --designs {input.designs} --parameters {params.parameters}"
            " --span {params.span} --points {params.points} --settle {params.settle}"
            " --tolerance-pct {params.position_pct} --tolerance-energy {params.energy}"
            " --out {output.curves} --insensitivity {output.insensitivity} > {log} 2>&1"
        )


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
            "sweep-summary --sweep {wildcards.sweep} {params.combinations} --out {output.summary} > {log} 2>&1"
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
            "plot-sweep --summary {input.summary} --tf {output.tf} --tradeoff {output.tradeoff} > {log} 2>&1"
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
            "sweep-report --summary {input.summary} --figures {input.figures} --out {output.page} > {log} 2>&1"
        )


# Every sweep of config/sweeps/: `snakemake --cores 2 sweeps`.
rule sweeps:
    input:
        expand(rules.sweep_report.output.page, sweep=sorted(SWEEPS)),
