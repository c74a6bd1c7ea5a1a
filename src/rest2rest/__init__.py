"""rest2rest: rest-to-rest motion of a two-mass torsional oscillator with friction.

Modules mirror the pipeline: plant (model, ZOH), design (min-time LPs), simulation (exact
stick-slip simulator), artefacts (versioned parquet), config (inputs), figures, bench, cli.
"""
