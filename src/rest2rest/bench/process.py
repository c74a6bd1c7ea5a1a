"""Benchmark of whole `rest2rest design` processes at fine dt (`rest2rest bench process`): each
against its baseline as a process of its own in the same run, the paper's dense LP search at
0.5 ms, the bare interpreter at 0.1 ms, and the baselines' former validation at 1 ms."""

from __future__ import annotations

import statistics
import sys
import tempfile
from pathlib import Path

import pandas as pd
import yaml

from ..design.spec import BASELINES, LP_VARIANTS
from ..errors import Rest2restError
from ..plant import TABLE1
from . import write_benchmark
from .startup import _wall_time

UMAX, XF = 0.6, 1.0
# The baselines' validation before issue 24: the whole move simulated at 20 points per sample.
_SUBSTEP_VALIDATION = (
    "from dataclasses import replace\n"
    "from rest2rest.design.lp import design\nfrom rest2rest.design.spec import DesignSpec\n"
    "from rest2rest.plant import TABLE1\nfrom rest2rest.simulation import simulate\n"
    "d = design(TABLE1, DesignSpec(variant={variant!r}, dt={dt!r}, umax={umax!r}, xf={xf!r}))\n"
    "w1 = simulate(replace(TABLE1, beta=0.0), d.u, d.spec.dt, 0.0, substeps=20)['w1'].to_numpy()\n"
    "print(w1.min(), w1.argmin())\n"
)
_DENSE_SEARCH = (
    "from rest2rest.bench.design import baseline_search\nfrom rest2rest.design.spec import DesignSpec\n"
    "from rest2rest.plant import TABLE1\n"
    "for variant in {variants!r}:\n"
    "    print(baseline_search(TABLE1, DesignSpec(variant=variant, dt={dt!r}, umax={umax!r}, xf={xf!r})))\n"
)


def _design(work: Path, variant: str, dt: float) -> list[str]:
    return [sys.executable, "-m", "rest2rest", "design", "--plant", str(work / "plant.yaml"), "--variant", variant,
            "--dt", str(dt), "--umax", str(UMAX), "--xf", str(XF), "--out", str(work / f"{variant}.parquet")]


def _cases(work: Path, lp_dt: float, fine_dt: float, baseline_dt: float) -> list[tuple[str, list, str, list]]:
    """(case, our commands, baseline, its commands): each side's time is the sum over its commands."""
    python = sys.executable
    cases = [(f"design {' + '.join(LP_VARIANTS)}, dt {lp_dt} s", [_design(work, v, lp_dt) for v in LP_VARIANTS],
              "the paper's dense LP search, both variants",
              [[python, "-c", _DENSE_SEARCH.format(variants=LP_VARIANTS, dt=lp_dt, umax=UMAX, xf=XF)]]),
             (f"design robust, dt {fine_dt} s", [_design(work, "robust", fine_dt)], "python -c pass",
              [[python, "-c", "pass"]])]
    for variant in BASELINES:
        cases.append((f"design {variant}, dt {baseline_dt} s", [_design(work, variant, baseline_dt)],
                      "its design validated on 20 simulated points per sample",
                      [[python, "-c", _SUBSTEP_VALIDATION.format(variant=variant, dt=baseline_dt, umax=UMAX, xf=XF)]]))
    return cases


def process_benchmark(runs: int = 3, lp_dt: float = 0.0005, fine_dt: float = 0.0001,
                      baseline_dt: float = 0.001) -> pd.DataFrame:
    """Median wall time (s) over `runs` runs of each case's processes and of its baseline's, the runs
    interleaved case by case; speedup = baseline / ours."""
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise Rest2restError(f"bench process: --runs must be an integer >= 1, got {runs!r}")
    with tempfile.TemporaryDirectory(prefix="rest2rest-process-") as tmp:
        work = Path(tmp)
        (work / "plant.yaml").write_text(yaml.safe_dump(TABLE1.as_dict()))
        cases = _cases(work, lp_dt, fine_dt, baseline_dt)
        times = {case: ([], []) for case, *_ in cases}
        for _ in range(runs):
            for case, ours, _, baseline in cases:
                times[case][0].append(sum(_wall_time(c, work) for c in ours))
                times[case][1].append(sum(_wall_time(c, work) for c in baseline))
    rows = []
    for case, ours, name, baseline in cases:
        mine, theirs = (statistics.median(t) for t in times[case])
        rows.append({"case": case, "processes": len(ours), "runs": runs, "ours_s": mine, "baseline": name,
                     "baseline_s": theirs, "speedup": theirs / mine})
    return pd.DataFrame(rows)


def write_process_benchmark(table: pd.DataFrame, out: str | Path) -> None:
    runs = int(table["runs"].iloc[0])
    write_benchmark(table, out, "Whole-process design benchmark at fine dt",
                    f"Plant: Table 1, Umax {UMAX} N m, xf {XF} rad.  Each side runs as fresh processes of the "
                    "interpreter running the benchmark, timed from start to exit (wall time); a side of several "
                    f"processes is their sum; median of {runs} run(s), the cases interleaved run by run.  "
                    "speedup = baseline_s / ours_s.  Targets of issue 24: >= 15x the dense search at 0.5 ms, "
                    "<= 2.5 s for robust at 0.1 ms, <= 1 s for each baseline design at 1 ms.")
