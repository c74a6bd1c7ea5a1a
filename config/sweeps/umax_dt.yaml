# Settings every combination of umax_dt.tsv shares, over config/config.yaml (merged like a second
# --configfile; a combination's trials are always simulated).
trials:
  count: 1000   # trials per design
