# The sim batch: the trial-spread model of trials.spread on the simulator.
rule trials_sim:
    input:
        plant=plant_file(),
        design=rules.design.output.design,
    output:
        trials="results/trials/sim/{variant}.parquet",
    params:
        n_trials=config["trials"]["count"],
        seed=config["trials"]["seed"],
        settle=config["trials"]["settle"],
        model_error=[f"{k}={v}" for k, v in sorted(config["trials"]["spread"]["model_error"].items())],
        friction_drift=config["trials"]["spread"]["friction_drift"],
        ripple_amplitude=config["trials"]["spread"]["ripple"]["amplitude"],
        ripple_sectors=config["trials"]["spread"]["ripple"]["sectors"],
        encoder_counts=config["trials"]["spread"]["encoder_counts"],
        clock_scale=config["trials"]["spread"]["clock"]["scale"],
        clock_jitter=config["trials"]["spread"]["clock"]["jitter"],
        correction=correction_pairs,
    log:
        "logs/trials/sim/{variant}.log",
    benchmark:
        "benchmarks/trials/sim/{variant}.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "trials --backend sim --plant {input.plant:q} --profile {input.design:q}"
            " --count {params.n_trials:q} --seed {params.seed:q} --settle {params.settle:q}"
            " --model-error {params.model_error:q} --friction-drift {params.friction_drift:q}"
            " --ripple-amplitude {params.ripple_amplitude:q} --ripple-sectors {params.ripple_sectors:q}"
            " --encoder-counts {params.encoder_counts:q} --clock-scale {params.clock_scale:q}"
            " --clock-jitter {params.clock_jitter:q} --correction {params.correction:q}"
            " --out {output.trials:q} > {log:q} 2>&1"
        )


# The rig batch talks to the test bed: it runs on this machine (localrule), one batch per serial port
# at a time (the serial_port resource, limited to 1 in profiles/default), and alone (all cores: a job
# beside it would steal the real-time loop's CPU and make ticks late), with its progress on the
# terminal as well as in the log (Snakemake starts the log afresh on each run; the journal keeps
# every failed attempt).  The journal directory is deliberately not an output: Snakemake
# would delete it when a batch fails, and it holds the finished trials the next run resumes from.
# Inside the job the real-time loop runs in a child process under a watchdog parent that turns the
# motor off if either dies, and under SCHED_FIFO with locked memory where permitted (config/README.md).
localrules:
    trials_rig,


rule trials_rig:
    input:
        plant=plant_file(),
        design=rules.design.output.design,
    output:
        trials="results/trials/rig/{variant}.parquet",
    params:
        n_trials=config["trials"]["count"],
        settle=config["trials"]["settle"],
        rig=rig_settings,
        correction=correction_pairs,
        journal="results/trials/rig/raw",
    threads: workflow.cores
    resources:
        serial_port=1,
    log:
        "logs/trials/rig/{variant}.log",
    benchmark:
        "benchmarks/trials/rig/{variant}.tsv"
    conda:
        "../envs/rest2rest.yaml"
    shell:
        r2r(
            "trials --backend rig --plant {input.plant:q} --profile {input.design:q}"
            " --count {params.n_trials:q} --settle {params.settle:q} --rig {params.rig:q}"
            " --correction {params.correction:q} --journal {params.journal:q} --out {output.trials:q} 2>&1 | tee -i {log:q}"
        )
