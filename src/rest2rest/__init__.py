"""rest2rest: rest-to-rest motion of a two-mass torsional oscillator with friction.

Modules mirror the pipeline (docs/outputs.md lists them): identification (encoder logs to a plant),
design (the paper's LPs and the baselines), simulation (the exact stick-slip simulator),
robustness (each design under model error), trials (simulated and rig batches), statistics,
figures and report; with plant, encoder, artefacts, config (and the light checks it reads), bench and
cli beside them.
"""

# The package version, in this one place (pyproject.toml reads it): every artefact records it, and
# importlib.metadata would cost each job some 40 ms of imports (email among them) to look it up.
__version__ = "0.1.0"
