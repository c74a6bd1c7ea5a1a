"""Benchmark of the CLI's start-up (`rest2rest bench startup`): `rest2rest --help`, `--version` and a
small design run, each a fresh interpreter, against the bare interpreter in the same run."""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import pandas as pd
import yaml

from ..errors import Rest2restError
from ..plant import TABLE1
from . import timed, write_benchmark

BARE = "python -c pass"  # the baseline every ratio is taken to


def _commands(work: Path) -> dict[str, list[str]]:
    """What is timed, by the name shown in the table; `work` holds the design run's plant and output."""
    plant = work / "plant.yaml"
    plant.write_text(yaml.safe_dump(TABLE1.as_dict()))
    python = sys.executable
    design = ["design", "--plant", str(plant), "--variant", "nonrobust", "--dt", "0.005", "--umax", "0.6", "--xf", "1",
              "--out", str(work / "design.parquet")]
    return {
        BARE: [python, "-c", "pass"],
        'python -c "import numpy, pandas"': [python, "-c", "import numpy, pandas"],
        "python -m rest2rest --help": [python, "-m", "rest2rest", "--help"],
        "python -m rest2rest --version": [python, "-m", "rest2rest", "--version"],
        "python -m rest2rest design (nonrobust, dt 0.005 s)": [python, "-m", "rest2rest", *design],
    }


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


def startup_benchmark(runs: int = 7) -> pd.DataFrame:
    """Median, min and max wall time of each command over `runs` runs (after one untimed warm-up each,
    the commands interleaved run by run), and the median's ratio to the bare interpreter's."""
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise Rest2restError(f"bench startup: --runs must be an integer >= 1, got {runs!r}")
    with tempfile.TemporaryDirectory(prefix="rest2rest-startup-") as tmp:
        work = Path(tmp)
        commands = _commands(work)
        times: dict[str, list[float]] = {name: [] for name in commands}
        for command in commands.values():  # warm-up: byte-code caches, page cache
            _wall_time(command, work)
        for _ in range(runs):
            for name, command in commands.items():
                times[name].append(_wall_time(command, work))
    bare = statistics.median(times[BARE])
    rows = [{"command": name, "runs": runs, "median_ms": 1e3 * statistics.median(t), "min_ms": 1e3 * min(t),
             "max_ms": 1e3 * max(t), "x_bare": statistics.median(t) / bare} for name, t in times.items()]
    return pd.DataFrame(rows)


def write_startup_benchmark(table: pd.DataFrame, out: str | Path) -> None:
    runs = int(table["runs"].iloc[0])
    write_benchmark(table, out, "CLI start-up benchmark",
                    "Each command runs as a fresh process of the interpreter running the benchmark (`python` "
                    "below), timed from its start to its exit (wall time, subprocess.run); median, min and max "
                    f"of {runs} run(s) after one untimed warm-up, the "
                    "commands interleaved run by run.  Baseline, measured in the same run: the bare interpreter "
                    f"`{BARE}`; x_bare = median / its median.  `import numpy, pandas` is what `--help` and "
                    "`--version` must not pay; the design run (Table 1 plant, umax 0.6 N m, xf 1 rad) pays numpy "
                    "and the LP, but neither pandas nor scipy.  The package's byte code is cached by the warm-up "
                    "(PYTHONDONTWRITEBYTECODE unset for the commands).  Targets: `rest2rest --help` under 0.25 s "
                    "(issue 10), the design run under 0.4 s (issue 24).")
