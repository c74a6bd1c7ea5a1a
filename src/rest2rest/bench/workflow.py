"""Benchmark of the whole default run (`rest2rest bench workflow`): `snakemake --cores 2` on the
shipped config from a fresh copy of the workflow files (as a user's clone has them), against the
workflow files of a baseline git revision (one job per figure) run the same way in the same run,
the runs interleaved.  Both copies call the installed package; a third side, the workflow files and
the package (src/) of the revision before issue 24's whole-run cuts, calls its own package, so the
package's cuts are measured too.  Every side's outputs must be byte-identical, or the comparison is
refused."""

from __future__ import annotations

import hashlib
import io
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

import pandas as pd

from ..errors import Rest2restError
from . import timed, write_benchmark

WORKFLOW_FILES = ("Snakefile", "workflow", "config", "profiles", "data")  # what a fresh clone runs from
# The last revision with one job per figure (38 jobs): issue 24's whole-run figure, 41.9 s on an idle
# 2-core machine, was measured on it.  No longer a default side: its config/ lacks trials.correction.wait
# (added since), so its corrections grids differ and the comparison is refused.
BASELINE_REVISION = "60e595c"
# The revision before the whole run's package cuts (batched sensitivity designs, the position figures'
# outliers, the corrections grid without the record's tail): its workflow run on its own src/.
PACKAGE_REVISION = "e568acb"


def _copy(root: Path, target: Path) -> None:
    for item in WORKFLOW_FILES:
        source = root / item
        (shutil.copytree if source.is_dir() else shutil.copy)(source, target / item)


def _archive(root: Path, revision: str, target: Path, package: bool = False) -> None:
    """The workflow files of a git revision of the checkout at root (package: and its src/, which
    _run then imports instead of the installed package), extracted into target."""
    try:
        proc = subprocess.run(["git", "-C", str(root), "archive", "--format=tar", revision, *WORKFLOW_FILES,
                               *(["src"] if package else [])],
                              capture_output=True)
    except FileNotFoundError:
        raise Rest2restError(f"bench workflow: --baseline {revision}: no git to read it with") from None
    if proc.returncode != 0:
        last = (proc.stderr.decode(errors="replace").strip().splitlines() or [""])[-1]
        raise Rest2restError(f"bench workflow: --baseline {revision}: git archive failed: {last}")
    with tarfile.open(fileobj=io.BytesIO(proc.stdout)) as tar:
        tar.extractall(target, filter="data")


def _outputs(work: Path) -> dict[str, str]:
    """sha256 of every file under results/ and reports/ (the benchmark's own files aside)."""
    return {str(p.relative_to(work)): hashlib.sha256(p.read_bytes()).hexdigest()
            for top in ("results", "reports") for p in sorted((work / top).rglob("*"))
            if p.is_file() and "benchmarks" not in p.relative_to(work).parts}


def _job_seconds(work: Path) -> dict[str, float]:
    """Each job's wall time (s) from Snakemake's benchmark files, by the file's path under benchmarks/."""
    return {str(p.relative_to(work / "benchmarks").with_suffix("")): float(pd.read_csv(p, sep="\t")["s"].iloc[-1])
            for p in sorted((work / "benchmarks").rglob("*.tsv"))}


def _run(work: Path, cores: int) -> dict:
    """One `snakemake --cores` run in work: wall time, CPU time of it and its jobs, jobs, outputs' hashes."""
    env = dict(os.environ)
    if (work / "src" / "rest2rest").is_dir():  # a revision's own package, ahead of the installed one
        env["PYTHONPATH"] = os.pathsep.join([str(work / "src"), *filter(None, [env.get("PYTHONPATH")])])
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc, seconds = timed(lambda: subprocess.run([sys.executable, "-m", "snakemake", "--cores", str(cores)],
                                                 cwd=work, capture_output=True, text=True, env=env))
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or [""])[-1]
        raise Rest2restError(f"bench workflow: snakemake in {work} exited with {proc.returncode}: {last}")
    jobs = _job_seconds(work)
    return {"wall_s": seconds, "cpu_s": after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime,
            "jobs": len(jobs), "identify_s": jobs.get("identification/identify", float("nan")),
            "figure_jobs": sum(name.startswith("figures/") for name in jobs),
            "figures_s": sum(s for name, s in jobs.items() if name.startswith("figures/")), "outputs": _outputs(work)}


def workflow_benchmark(root: str | Path = ".", baseline: str | None = None, runs: int = 1,
                       cores: int = 2, package: str | None = None) -> pd.DataFrame:
    """Median over `runs` of each side's run (ours: the workflow files at root; package: git revision
    `package` of root with its own src/; the baseline: the workflow files of git revision `baseline`
    of root; None: no such side), each from a fresh copy, the sides interleaved run by run; speedup =
    baseline wall / ours (the last side's).  Refused if the sides' outputs differ."""
    for name, value, low in (("--runs", runs, 1), ("--cores", cores, 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise Rest2restError(f"bench workflow: {name} must be an integer >= {low}, got {value!r}")
    root = Path(root)
    missing = [item for item in WORKFLOW_FILES if not (root / item).exists()]
    if missing:
        raise Rest2restError(f"bench workflow: {root} is not a rest2rest checkout (no {', '.join(missing)})")
    sides = {"this tree": lambda target: _copy(root, target)}
    if package is not None:
        sides[f"revision {package} (its own package)"] = lambda target: _archive(root, package, target, package=True)
    if baseline is not None:
        sides[f"revision {baseline} (one job per figure)"] = lambda target: _archive(root, baseline, target)
    results: dict[str, list[dict]] = {side: [] for side in sides}
    with tempfile.TemporaryDirectory(prefix="rest2rest-workflow-") as tmp:
        for i in range(runs):
            works = {side: Path(tmp) / f"run{i}-{j}" for j, side in enumerate(sides)}
            for side, work in works.items():  # every copy made before any run: a bad --baseline fails at once
                work.mkdir()
                sides[side](work)
            for side, work in works.items():
                results[side].append(_run(work, cores))
    reference, *others = [run["outputs"] for side in results.values() for run in side]
    for hashes in others:
        differ = sorted(f for f in set(hashes) | set(reference) if hashes.get(f) != reference.get(f))
        if differ:
            raise Rest2restError(f"bench workflow: the runs' outputs differ in {len(differ)} file(s), first "
                                 f"{differ[0]}: not the same run")
    rows = []
    for side, side_runs in results.items():
        row = {"workflow": side, "runs": runs, "cores": cores}
        for key in ("wall_s", "cpu_s", "jobs", "identify_s", "figure_jobs", "figures_s"):
            row[key] = statistics.median(run[key] for run in side_runs)
        rows.append(row)
    table = pd.DataFrame(rows)
    table["speedup"] = table["wall_s"].iloc[-1] / table["wall_s"] if len(sides) > 1 else float("nan")
    return table


def write_workflow_benchmark(table: pd.DataFrame, out: str | Path) -> None:
    runs, cores = int(table["runs"].iloc[0]), int(table["cores"].iloc[0])
    write_benchmark(table, out, "Whole-run benchmark: the default `snakemake --cores` run",
                    f"Each row: `python -m snakemake --cores {cores}` on the shipped config in a fresh copy of "
                    "the workflow files (Snakefile, workflow/, config/, profiles/, data/), the installed package, "
                    "but a row 'its own package': that revision's workflow files on its own src/ (the package "
                    f"before the whole run's cuts); median of {runs} run(s), the sides interleaved run by run; every "
                    "side's outputs (results/, reports/) checked byte-identical.  wall_s: start to exit; cpu_s: user + system "
                    "time of Snakemake and every job; jobs: those with a benchmark file (every job but rule "
                    "all's); identify_s and figures_s: the identification job's and "
                    "the figure jobs' wall times from Snakemake's benchmark files.  speedup = the last row's "
                    "wall_s / this row's.  The issue measured 41.9 s and 38 jobs on an idle 2-core machine on revision "
                    f"{BASELINE_REVISION}'s workflow (one job per figure; identification 11.7 s, each figure job "
                    "2.2-2.7 s), before the corrections grids were added.  Target of issue 24: <= 25 s.")
