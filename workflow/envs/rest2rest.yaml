# Software of every rule under --use-conda: the rest2rest package and its pinned dependencies.
# The rules then call `python -m rest2rest` with this environment's Python (R2R in
# workflow/rules/common.smk); without --use-conda, the Python that runs Snakemake.
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - -r ../../requirements.lock
      - -e ../..
