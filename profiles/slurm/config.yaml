# Snakemake profile for a SLURM cluster, through snakemake-executor-plugin-slurm (docs/sweeps.md,
# "On a SLURM cluster").  Install the plugin into the project's venv, then run from the login node:
#   .venv/bin/pip install -r requirements-slurm.lock          # or: pip install -e '.[slurm]'
#   .venv/bin/snakemake --workflow-profile profiles/slurm sweeps
# It replaces profiles/default.  The working directory must be on a file system the nodes share, and
# the venv's Python must run on them (the jobs call the package through it).  Cluster specifics go on
# the command line or in a copy of this file: --default-resources slurm_account=ACC slurm_partition=P;
# without accounting (slurmdbd) add --slurm-status-command squeue --slurm-no-account.
executor: slurm
jobs: 100                # jobs queued at once
cores: 2                 # caps each job's threads (not the number of jobs), and is the rig batch's threads
latency-wait: 60         # s to wait for an output to show on the shared file system
printshellcmds: true
show-failed-logs: true
# The rig batch (rule trials_rig) is a localrule: it runs here, on the machine with the serial port,
# one batch per port at a time.
resources:
  - serial_port=1

# Memory (MB) and runtime (minutes) of every job unless set below; one CPU unless set-threads says more.
default-resources:
  mem_mb: 1000
  runtime: 15

# The minimum-time LP search solves two LPs at a time (design), one thread each.
set-threads:
  design: 2
  sweep_design: 2

# Measured (benchmarks/*.tsv, max_rss): a batch of 1000 trials at dt = 1 ms peaks at 0.6 GB and its
# statistics at 0.55 GB; memory grows with trials.count and with the samples per trial (1/dt).
set-resources:
  design:
    mem_mb: 1000
    runtime: 30
  sweep_design:
    mem_mb: 1000
    runtime: 30
  trials_sim:
    mem_mb: 2000
    runtime: 30
  sweep_trials:
    mem_mb: 2000
    runtime: 30
  statistics:
    mem_mb: 2000
  sweep_statistics:
    mem_mb: 2000
  sensitivity_curves:
    mem_mb: 2000
  sensitivity_map:
    mem_mb: 2000
  sweep_sensitivity:
    mem_mb: 2000
  sweep_summary:
    mem_mb: 2000
