"""Benchmark of start-up (`rest2rest bench startup`): `rest2rest --help`, `--version`, a small design
run, the config check every Snakemake start pays and a dry run of the workflow, each a fresh
interpreter, against the bare interpreter (and each row's own floor) in the same run."""

from __future__ import annotations

import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import pandas as pd

from .. import artefacts
from ..errors import Rest2restError
from ..plant import TABLE1
from ..plant_io import plant_frame
from . import timed, write_benchmark
from .workflow import WORKFLOW_FILES

BARE = "python -c pass"  # the baseline every ratio is taken to
NUMPY = 'python -c "import numpy"'
SNAKEMAKE = "python -m snakemake --version"
# The timed commands by the name shown in the table, each with the row whose median it is measured over
# (over_ms: this median less that one): the design run over numpy, the dry run over Snakemake's own start.
ROWS = {
    BARE: None,
    NUMPY: BARE,
    'python -c "import numpy, pandas"': BARE,
    "python -m rest2rest --help": BARE,
    "python -m rest2rest --version": BARE,
    "python -m rest2rest design (nonrobust, dt 0.005 s)": NUMPY,
    'python -c "import rest2rest.config"': BARE,
    SNAKEMAKE: BARE,
    "python -m snakemake -n (the shipped config)": SNAKEMAKE,
}


def _commands(work: Path, root: Path) -> dict[str, list[str]]:
    """What is timed, by the name shown in the table (ROWS' order); `work` holds the design run's plant
    artefact (as the workflow's design jobs read theirs) and output, and `work/workflow` a copy of the
    workflow files at `root` for the dry run."""
    plant = work / "plant.parquet"
    artefacts.write(plant, "plant", plant_frame(TABLE1), {"source": "nominal"}, {})
    flow = work / "workflow"
    flow.mkdir()
    for item in WORKFLOW_FILES:
        source = root / item
        (shutil.copytree if source.is_dir() else shutil.copy)(source, flow / item)
    python = sys.executable
    design = ["design", "--plant", str(plant), "--variant", "nonrobust", "--dt", "0.005", "--umax", "0.6", "--xf", "1",
              "--out", str(work / "design.parquet")]
    argv = [[python, "-c", "pass"], [python, "-c", "import numpy"], [python, "-c", "import numpy, pandas"],
            [python, "-m", "rest2rest", "--help"], [python, "-m", "rest2rest", "--version"],
            [python, "-m", "rest2rest", *design], [python, "-c", "import rest2rest.config"],
            [python, "-m", "snakemake", "--version"], [python, "-m", "snakemake", "-n", "--snakefile", str(flow / "Snakefile"), "--directory", str(flow)]]
    return dict(zip(ROWS, argv))


def _wall_time(command: list[str], cwd: Path) -> float:
    """Seconds from starting `command` to its exit; an error if it fails.  PYTHONDONTWRITEBYTECODE is
    dropped from its environment, so that the warm-up caches the byte code as an installed package's
    is (else every run compiles the package's sources, a third of a design run's time)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    proc, seconds = timed(lambda: subprocess.run(command, cwd=cwd, stdout=subprocess.DEVNULL,
                                                 stderr=subprocess.PIPE, text=True, env=env))
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or [""])[-1]
        raise Rest2restError(f"bench startup: {' '.join(command[1:])} exited with {proc.returncode}: {last}")
    return seconds


def startup_benchmark(runs: int = 7, root: str | Path = ".") -> pd.DataFrame:
    """Median, min and max wall time of each command over `runs` runs (after one untimed warm-up each,
    the commands interleaved run by run), the median's ratio to the bare interpreter's, and its excess
    over its own baseline row's median (ROWS); the dry run is of the workflow files at root."""
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise Rest2restError(f"bench startup: --runs must be an integer >= 1, got {runs!r}")
    root = Path(root)
    missing = [item for item in WORKFLOW_FILES if not (root / item).exists()]
    if missing:
        raise Rest2restError(f"bench startup: {root} is not a rest2rest checkout (no {', '.join(missing)})")
    with tempfile.TemporaryDirectory(prefix="rest2rest-startup-") as tmp:
        work = Path(tmp)
        commands = _commands(work, root)
        times: dict[str, list[float]] = {name: [] for name in commands}
        for command in commands.values():  # warm-up: byte-code caches, page cache
            _wall_time(command, work)
        for _ in range(runs):
            for name, command in commands.items():
                times[name].append(_wall_time(command, work))
    median = {name: statistics.median(t) for name, t in times.items()}
    rows = [{"command": name, "runs": runs, "median_ms": 1e3 * median[name], "min_ms": 1e3 * min(t),
             "max_ms": 1e3 * max(t), "x_bare": median[name] / median[BARE], "baseline": ROWS[name] or "",
             "over_ms": 1e3 * (median[name] - median[ROWS[name]]) if ROWS[name] else float("nan")}
            for name, t in times.items()]
    return pd.DataFrame(rows)


def write_startup_benchmark(table: pd.DataFrame, out: str | Path) -> None:
    runs = int(table["runs"].iloc[0])
    write_benchmark(table, out, "Start-up benchmark: the CLI, the config check and the workflow's dry run",
                    "Each command runs as a fresh process of the interpreter running the benchmark (`python` "
                    "below), timed from its start to its exit (wall time, subprocess.run); median, min and max "
                    f"of {runs} run(s) after one untimed warm-up, the commands interleaved run by run.  Baselines, "
                    f"measured in the same run: the bare interpreter `{BARE}` (x_bare = median / its median) and, "
                    "per row, the one named in `baseline` (over_ms = median less its median).  `import numpy, "
                    "pandas` is what `--help` and `--version` must not pay; the design run (Table 1 plant as a "
                    "plant artefact, as the workflow's design jobs read theirs; umax 0.6 N m, xf 1 rad) pays numpy, "
                    "highspy and pyarrow's parquet writer, but neither pandas nor scipy: its over_ms is what it "
                    "costs beyond numpy.  `import rest2rest.config` is what every Snakemake start adds for the "
                    "config check (the JSON schema validator, YAML, numpy; no pandas, scipy or solver); the dry "
                    "run `snakemake -n` of the shipped config, in a fresh copy of the workflow files, is measured "
                    "over Snakemake's own start (`--version`).  The package's byte code is cached by the warm-up "
                    "(PYTHONDONTWRITEBYTECODE unset for the commands).  Targets: `rest2rest --help` under 0.25 s "
                    "(issue 10), the design run under 0.4 s (issue 24).")
