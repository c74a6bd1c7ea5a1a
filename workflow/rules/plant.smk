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
            "plant --J1 {params.J1:q} --J2 {params.J2:q} --k {params.k:q} --fc {params.fc:q}"
            " --fs {params.fs:q} --beta {params.beta:q} --out {output.plant:q} > {log:q} 2>&1"
        )
