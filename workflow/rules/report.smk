rule report:
    input:
        artefacts=[
            plant_file(),
            *expand(rules.design.output.design, variant=VARIANTS),
            *expand(trials_file(), variant=VARIANTS),
            *expand(list(rules.statistics.output), variant=VARIANTS),
            *([rules.comparison.output.comparison, rules.comparison.output.paper] if COMPARED else []),
            rules.sensitivity_curves.output.curves,
            rules.sensitivity_curves.output.insensitivity,
            *([rules.sensitivity_map.output.surface] if MAPPED else []),
            *([rules.pareto.output.pareto] if spec.MINIMAX in VARIANTS else []),
            *expand(rules.corrections.output.corrections, variant=CORRECTED),
        ],
        figures=[
            *([rules.identification_residuals_figure.output.figure] if IDENTIFIED else []),
            rules.input_profiles_figure.output.figure,
            rules.extreme_trials_figure.output.figure,
            *rules.positions_figure.output,
            rules.spring_torque_figure.output.figure,
            *rules.sensitivity_figures.output,
            *([rules.corrections_figure.output.figure] if CORRECTED else []),
        ],
    output:
        page="reports/index.html",
    params:
        # The sweep pages run so far, linked (a param, not an input: rule all never runs a sweep).
        sweeps=lambda wildcards: sorted(glob.glob("reports/sweep_*.html")),
    log:
        "logs/report/index.log",
    benchmark:
        "benchmarks/report/index.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "report --artefacts {input.artefacts:q} --figures {input.figures:q} --sweeps {params.sweeps:q}"
            " --out {output.page:q} > {log:q} 2>&1"
        )
