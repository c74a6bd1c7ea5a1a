"""rest2rest: rest-to-rest motion of a two-mass torsional oscillator with friction.

Modules mirror the pipeline (docs/outputs.md lists them): identification (encoder logs to a plant),
design (the paper's LPs and the baselines), simulation (the exact stick-slip simulator),
robustness (each design under model error), trials (simulated and rig batches), statistics,
figures and report; with plant, encoder, artefacts, config (and the light checks it reads), bench and
cli beside them.
"""
