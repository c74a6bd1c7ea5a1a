# Two commands do all the set-up on a fresh machine with Python 3.11:
#   make run    the full simulation-branch reproduction (snakemake --cores 2)
#   make test   the test suite
# Both create .venv and install the pinned dependencies (requirements.lock) on first use;
# `make test` also installs Debian's chromium if it is missing (as root).  Nothing here needs
# the venv on PATH: the rules call the package through Snakemake's own Python.

PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-loaded bench lint clean chromium test-slurm

$(STAMP): requirements.lock pyproject.toml
	@command -v $(PYTHON) >/dev/null || { echo "make: $(PYTHON) not found; set PYTHON=/path/to/python3.11" >&2; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -r requirements.lock
	$(BIN)/pip install --quiet --no-deps -e .
	touch $@

run: $(STAMP)
	$(BIN)/snakemake --cores 2

# The report test renders reports/index.html in headless Chromium (Debian package).
chromium:
	@command -v chromium >/dev/null || { apt-get update -qq && apt-get install -y -qq chromium; } \
	  || { echo "make: install Chromium (Debian: apt-get install chromium) for the report test" >&2; exit 1; }

# pytest-xdist: WORKERS processes (one a core); --dist loadfile runs each module whole on one worker,
# so a module's fixtures (a Snakemake run, a rig batch) are built once.  The emulated rig's real-time
# tests (ALONE) then run on their own: a neighbour worker's bursts of processes come and go inside
# a trial, after the probe that skips a timing test on a loaded machine (two clean-clone runs gave a
# motor-off 149 and 198 ms after a SIGKILL beside the other worker; CPU hogs alone never did).
WORKERS ?= 2
PYTEST := $(BIN)/pytest -q
ALONE := tests/test_rig_emulated.py

test: $(STAMP) chromium
	$(PYTEST) -n $(WORKERS) --dist loadfile --ignore=$(ALONE)
	$(PYTEST) $(ALONE)

# The suite with two CPU hogs beside it (tests/loaded.sh): no test may depend on an idle machine.
test-loaded: $(STAMP) chromium
	tests/loaded.sh $(PYTEST) -n $(WORKERS) --dist loadfile --ignore=$(ALONE)
	tests/loaded.sh $(PYTEST) $(ALONE)

# The SLURM executor plugin (requirements-slurm.lock) and the example sweep through SLURM on a
# one-node cluster of Debian's slurmctld, slurmd and munge, installed when missing (as root), started
# for the test and stopped after it (tests/slurm/test-slurm.sh; docs/sweeps.md).
SLURM_STAMP := $(VENV)/.installed-slurm

$(SLURM_STAMP): $(STAMP) requirements-slurm.lock
	$(BIN)/pip install --quiet -r requirements-slurm.lock
	touch $@

test-slurm: $(SLURM_STAMP)
	tests/slurm/test-slurm.sh

bench: $(STAMP)
	$(BIN)/rest2rest bench design --out reports/benchmarks/design.md
	$(BIN)/rest2rest bench process --out reports/benchmarks/process.md
	$(BIN)/snakemake --cores 2 results/design/nonrobust.parquet
	$(BIN)/rest2rest bench sim --design results/design/nonrobust.parquet --out reports/benchmarks/simulation.md
	$(BIN)/rest2rest bench rig --design results/design/nonrobust.parquet --trials 5 --hogs 2 --out reports/benchmarks/rig.md
	$(BIN)/rest2rest bench minimax --out reports/benchmarks/minimax.md
	$(BIN)/rest2rest bench robustness --design results/design/nonrobust.parquet --out reports/benchmarks/robustness.md
	$(BIN)/rest2rest bench startup --out reports/benchmarks/startup.md
	$(BIN)/rest2rest bench logs --out reports/benchmarks/logs.md
	$(BIN)/rest2rest bench correction --out reports/benchmarks/correction.md
	$(BIN)/rest2rest bench workflow --out reports/benchmarks/workflow.md

lint: $(STAMP)
	$(BIN)/snakemake --lint

clean:
	rm -rf results logs benchmarks reports/figures reports/index.html reports/report.html .snakemake
