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
            "design --plant {input.plant:q} --variant {wildcards.variant:q} --dt {params.dt:q}"
            " --umax {params.umax:q} --xf {params.xf:q} --epsilon {params.epsilon:q}"
            " --max-tf {params.max_tf:q} {params.variant:q} --out {output.design:q} > {log:q} 2>&1"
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
            "plot-profiles --designs {input.designs:q} --out {output.figure:q} > {log:q} 2>&1"
        )
