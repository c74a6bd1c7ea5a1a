rule nominal_plant:
    output:
        plant="results/plant/nominal.parquet",
    params:
        J1=config["plant"]["J1"],
        J2=config["plant"]["J2"],
        k=config["plant"]["k"],
        fc=config["plant"]["fc"],
        fs=config["plant"]["fs"],
        beta=config["plant"]["beta"],
    log:
        "logs/plant/nominal.log",
    benchmark:
        "benchmarks/plant/nominal.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "plant --J1 {params.J1} --J2 {params.J2} --k {params.k} --fc {params.fc}"
            " --fs {params.fs} --beta {params.beta} --out {output.plant} > {log} 2>&1"
        )
