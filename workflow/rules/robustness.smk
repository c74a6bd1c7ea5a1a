# Robustness to model error: every design on the model plant with one parameter in error (curves
# and insensitivity widths), and the mapped designs with two at once; then their figures.  With
# trials.correction.moves > 0 every grid point is the corrected trial (much slower: one LP per
# correction per point).


rule sensitivity_curves:
    input:
        plant=plant_file(),
        designs=expand(rules.design.output.design, variant=VARIANTS),
    output:
        curves="results/robustness/curves.parquet",
        insensitivity="results/robustness/insensitivity.parquet",
    params:
        parameters=sorted(config["robustness"]["parameters"]),
        span=config["robustness"]["span"],
        points=config["robustness"]["points"],
        settle=config["robustness"]["settle"],
        position_pct=config["robustness"]["tolerance"]["position_pct"],
        energy=config["robustness"]["tolerance"]["energy"],
        correction=correction_pairs,
    log:
        "logs/robustness/curves.log",
    benchmark:
        "benchmarks/robustness/curves.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "sensitivity --plant {input.plant:q} --designs {input.designs:q} --parameters {params.parameters:q}"
            " --span {params.span:q} --points {params.points:q} --settle {params.settle:q}"
            " --tolerance-pct {params.position_pct:q} --tolerance-energy {params.energy:q}"
            " --correction {params.correction:q} --out {output.curves:q} --insensitivity {output.insensitivity:q} > {log:q} 2>&1"
        )


rule sensitivity_map:
    input:
        plant=plant_file(),
        designs=expand(rules.design.output.design, variant=MAPPED),
    output:
        surface=f"results/robustness/map_{MAP_X}_{MAP_Y}.parquet",
    params:
        grid=[MAP_X, MAP_Y],
        span=config["robustness"]["span"],
        points=config["robustness"]["points"],
        settle=config["robustness"]["settle"],
        correction=correction_pairs,
    log:
        "logs/robustness/map.log",
    benchmark:
        "benchmarks/robustness/map.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "sensitivity --plant {input.plant:q} --designs {input.designs:q} --grid {params.grid:q}"
            " --span {params.span:q} --points {params.points:q} --settle {params.settle:q}"
            " --correction {params.correction:q} --out {output.surface:q} > {log:q} 2>&1"
        )


rule pareto:
    input:
        plant=plant_file(),
        designs=expand(rules.design.output.design, variant=[v for v in spec.LP_VARIANTS if v in VARIANTS]),
    output:
        pareto="results/robustness/pareto.parquet",
    params:
        dt=config["design"]["dt"],
        umax=config["design"]["umax"],
        xf=config["design"]["xf"],
        epsilon=config["design"]["epsilon"],
        max_tf=config["design"]["max_tf"],
        minimax=minimax_args(),
        factors=sorted(config["design"]["minimax"]["pareto"]["factors"]),
        check_points=config["design"]["minimax"]["pareto"]["check_points"],
        settle=config["robustness"]["settle"],
        correction=correction_pairs,
    log:
        "logs/robustness/pareto.log",
    benchmark:
        "benchmarks/robustness/pareto.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "pareto --plant {input.plant:q} --dt {params.dt:q} --umax {params.umax:q} --xf {params.xf:q}"
            " --epsilon {params.epsilon:q} --max-tf {params.max_tf:q} {params.minimax:q} --factors {params.factors:q}"
            " --check-points {params.check_points:q} --settle {params.settle:q} --designs {input.designs:q}"
            " --correction {params.correction:q}"
            " --out {output.pareto:q} > {log:q} 2>&1"
        )


# The robustness figures in one job (one process: the start-up paid once), each from its own
# artefact; the map and the pareto front only where their artefacts are made.
ROBUSTNESS_FIGURES = {
    "curves": (rules.sensitivity_curves.output.curves, "sensitivity_curves"),
    **({"map": (rules.sensitivity_map.output.surface, "sensitivity_map")} if MAPPED else {}),
    **({"pareto": (rules.pareto.output.pareto, "pareto")} if spec.MINIMAX in VARIANTS else {}),
}


rule sensitivity_figures:
    input:
        **{source: artefact for source, (artefact, _) in ROBUSTNESS_FIGURES.items()},
    output:
        **{
            figure: report(f"reports/figures/{figure}.png", caption=f"../report/{figure}.rst", category="Robustness")
            for _, figure in ROBUSTNESS_FIGURES.values()
        },
    params:
        sources=lambda wildcards, input: [f"--{source}={input[source]}" for source in ROBUSTNESS_FIGURES],
    log:
        "logs/figures/sensitivity.log",
    benchmark:
        "benchmarks/figures/sensitivity.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "plot-sensitivity {params.sources:q} --out {output:q} > {log:q} 2>&1"
        )


# What measurement buys (issue 20, docs/method.md section 11): each corrected design's worst landing
# over the minimax box's check grid, open loop and with 1 and 2 corrections of trials.correction (its
# moves raised to 2 for the figure), for the report.  The designs: the paper's pair and minimax, the
# ones the report's corrections section weighs; a baseline's grid costs as much (about 25 CPU s).
CORRECTED = [v for v in VARIANTS if v in (*spec.LP_VARIANTS, spec.MINIMAX)]


rule corrections:
    input:
        plant=plant_file(),
        design=rules.design.output.design,
    output:
        corrections="results/robustness/corrections/{variant}.parquet",
    params:
        box=[f"{k}={v}" for k, v in sorted(config["design"]["minimax"]["box"].items())],
        points=config["design"]["minimax"]["pareto"]["check_points"],
        settle=config["trials"]["settle"],
        correction=lambda w: correction_args({**config["trials"]["correction"],
                                              "moves": max(config["trials"]["correction"]["moves"], 2)}),
    log:
        "logs/robustness/corrections/{variant}.log",
    benchmark:
        "benchmarks/robustness/corrections/{variant}.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "corrections --plant {input.plant:q} --design {input.design:q} --box {params.box:q}"
            " --points {params.points:q} --settle {params.settle:q} --correction {params.correction:q}"
            " --out {output.corrections:q} > {log:q} 2>&1"
        )


rule corrections_figure:
    input:
        corrections=expand(rules.corrections.output.corrections, variant=CORRECTED),
    output:
        figure=report(
            "reports/figures/corrections.png",
            caption="../report/corrections.rst",
            category="Robustness",
        ),
    log:
        "logs/figures/corrections.log",
    benchmark:
        "benchmarks/figures/corrections.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "plot-corrections --corrections {input.corrections:q} --out {output.figure:q} > {log:q} 2>&1"
        )
