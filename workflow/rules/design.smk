rule design:
    input:
        plant=plant_file(),
    output:
        design="results/design/{variant}.parquet",
    params:
        dt=config["design"]["dt"],
        umax=config["design"]["umax"],
        xf=config["design"]["xf"],
        epsilon=config["design"]["epsilon"],
        max_tf=config["design"]["max_tf"],
        variant=variant_options,
    log:
        "logs/design/{variant}.log",
    benchmark:
        "benchmarks/design/{variant}.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "design --plant {input.plant} --variant {wildcards.variant} --dt {params.dt}"
            " --umax {params.umax} --xf {params.xf} --epsilon {params.epsilon}"
            " --max-tf {params.max_tf}{params.variant} --out {output.design} > {log} 2>&1"
        )


rule input_profiles_figure:
    input:
        designs=expand(rules.design.output.design, variant=VARIANTS),
    output:
        figure=report(
            "reports/figures/input_profiles.png",
            caption="../report/input_profiles.rst",
            category="Design",
        ),
    log:
        "logs/figures/input_profiles.log",
    benchmark:
        "benchmarks/figures/input_profiles.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "plot-profiles --designs {input.designs} --out {output.figure} > {log} 2>&1"
        )
