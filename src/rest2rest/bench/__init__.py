"""Benchmarks, each measured against a baseline in the same run and written to a markdown file
(with a .csv copy): design (the min-time LP search), process (whole design processes at fine dt),
sim (the simulated batch), rig (the rig loop's timing through the emulator), identification (accuracy
and coverage on random truths), minimax (the scenario LP's size and solve time), robustness (the
sensitivity map), startup (the CLI's start-up time), correction (the correction LP), workflow (the
whole default Snakemake run)."""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

import pandas as pd

from ..artefacts import atomic_path, together
from ..errors import Rest2restError


def timed(fn):
    """(fn(), seconds it took on the performance counter)."""
    start = time.perf_counter()
    result = fn()
    return result, time.perf_counter() - start


def write_benchmark(table: pd.DataFrame, out: str | Path, title: str, text: str) -> None:
    """A benchmark's markdown file `out`: title, the machine it ran on, text, the table (a missing
    figure, such as a baseline not run, an empty cell); a CSV copy beside it."""
    out = Path(out)
    if not out.name or out.name in (".", ".."):
        raise Rest2restError(f"{str(out)!r}: not a file path")
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())  # others' jobs on a shared machine slow every figure
    machine = (f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
               f"Python {platform.python_version()}, load average (1, 5, 15 min) {load} when written.")
    with together():  # both or neither; an `out` ending in .csv is refused, not written over by its copy
        with atomic_path(out.with_suffix(".csv")) as tmp:
            table.to_csv(tmp, index=False, float_format="%.6g")
        with atomic_path(out) as tmp:
            shown = table.astype(object).where(table.notna(), None)  # tabulate prints None, not NaN, as missingval
            Path(tmp).write_text(f"# {title}\n\n{machine}  {text}\n\n"
                                 + shown.to_markdown(index=False, floatfmt=".4g", missingval="") + "\n")
