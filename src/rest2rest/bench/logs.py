"""The identification's cost on long logs (`rest2rest bench logs`): wall time and peak memory of
`rest2rest identify`, and of reading the long log alone, on the shipped logs and on synthetic logs of
10^4 to 2 x 10^6 lines (pulses spread over the whole log, or a few pulse cycles in a log mostly at
rest), every run its own process."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from contextlib import nullcontext
from pathlib import Path

import pandas as pd

from ..errors import Rest2restError
from ..identification.segments import MAX_SEGMENTS, SEGMENT_SAMPLES
from ..identification.excitation import (DT, Imperfections, excitation_profiles, long_pulse_log, synthetic_logs,
                                         with_rest, write_log)
from ..identification.logs import expand_logs
from ..plant import TABLE1
from ..trials.batch import check_integer
from . import timed, write_benchmark

STRETCH = 10_000  # samples per simulated stretch of a long log (long_pulse_log): 2 x 10^6 lines in about a minute
KINDS = ("spread", "rest")  # the pulses over the whole log; REST_CYCLES pulse cycles between stretches at rest
REST_CYCLES = 8  # cycles of pulses_1..3 in a log mostly at rest (at most half of its lines)
# What each child runs (argv after the code), then prints its peak resident set: VmHWM of its own address
# space, kB.  Not ru_maxrss: Linux carries into it the parent's pages the child held before its exec.
CHILD = ("import sys\nrc = 0\n{code}\n"
         "print(next(line.split()[1] for line in open('/proc/self/status') if line.startswith('VmHWM:')))\n"
         "sys.exit(rc)")
FLOOR = "import rest2rest.identification.estimator"  # the memory every run pays before it reads a line
READ = "from rest2rest.identification.logs import read_log\nread_log(sys.argv[1], int(sys.argv[2]))"
IDENTIFY = "from rest2rest.cli import main\nrc = main(['identify', *sys.argv[1:]])"


def write_bench_logs(directory: Path, lines: int, seed: int, kind: str = "spread") -> Path:
    """The protocol's four breakaway logs and one pulse log of `lines` data lines, `pulses_1.csv`
    (excitation.long_pulse_log, stretches of STRETCH samples), Table 1 truth; the pulse log's path.
    kind 'rest': up to REST_CYCLES cycles of the pulses (at most half the lines, at least one cycle),
    with stretches at rest (torque 0, counts held; excitation.with_rest) before, between and after them."""
    imp = Imperfections()
    for name, frame in synthetic_logs(TABLE1, imp, seed).items():
        if name.startswith("breakaway"):
            write_log(directory / f"{name}.csv", frame, [f"rest2rest bench logs: profile {name}, seed {seed}"])
    path = directory / "pulses_1.csv"
    if kind == "spread":
        frame = long_pulse_log(TABLE1, imp, seed, lines, stretch=None if lines <= STRETCH else STRETCH)
    else:
        cycle = sum(excitation_profiles()[f"pulses_{i}"].size for i in (1, 2, 3))
        active = min(lines, cycle * max(1, min(REST_CYCLES, lines // (2 * cycle))))
        frame = long_pulse_log(TABLE1, imp, seed, active, stretch=None if active <= STRETCH else STRETCH)
        at = list(range(0, active, cycle)) + [active]
        frame = with_rest(frame, at, [(lines - active) // len(at) + (i < (lines - active) % len(at))
                                      for i in range(len(at))])
    write_log(path, frame, [f"rest2rest bench logs: pulses_1..3 repeated ({kind}), {lines} lines, seed {seed}"])
    return path


def run_child(code: str, *args: str) -> tuple[float, float]:
    """(wall time s, peak resident memory MB) of `code` (CHILD) run with args in a child interpreter: the
    time from its start to its exit, the peak it reports; an error naming the last stderr line if it fails."""
    with tempfile.TemporaryFile() as err:
        proc, seconds = timed(lambda: subprocess.run([sys.executable, "-c", CHILD.format(code=code), *args],
                                                     stdout=subprocess.PIPE, stderr=err, text=True))
        if proc.returncode != 0:
            err.seek(0)
            last = (err.read().decode(errors="replace").strip().splitlines() or [""])[-1]
            raise Rest2restError(f"bench logs: {' '.join(args[:3])} ... exited with {proc.returncode}: {last}")
    return seconds, int(proc.stdout.split()[-1]) / 1024.0


def logs_benchmark(sizes: tuple[int, ...] = (10_000, 100_000, 2_000_000), seed: int = 2010,
                   workdir: str | Path | None = None, kinds: tuple[str, ...] = KINDS,
                   shipped: str | Path | None = "data/encoder_logs") -> pd.DataFrame:
    """One row per kind and size (lines of the long pulse log), after one for the shipped logs (unless
    shipped is None): wall time and peak memory of identify and of reading one log alone, each a
    child interpreter (the long pulse log, of the shipped logs the longest), and the time per line
    relative to the first size's of its kind.  The logs are
    written to workdir (default: a temporary directory, removed afterwards)."""
    if not sizes or any(isinstance(n, bool) or not isinstance(n, int) or n < 2 for n in sizes):
        raise Rest2restError(f"bench logs: --lines must be integers >= 2, got {list(sizes)}")
    if not kinds or any(k not in KINDS for k in kinds):
        raise Rest2restError(f"bench logs: --kinds must be among {', '.join(KINDS)}, got {list(kinds)}")
    check_integer("--seed", seed, 0)
    if workdir is not None and os.path.lexists(workdir) and not Path(workdir).is_dir():
        raise Rest2restError(f"--workdir: {workdir} exists and is not a directory")
    with tempfile.TemporaryDirectory(prefix="rest2rest-logs-") if workdir is None else nullcontext(workdir) as root:
        root = Path(root)
        _, floor = run_child(FLOOR)
        runs = [("shipped", Path(shipped))] if shipped is not None else []
        for kind in kinds:
            for n in sizes:
                directory = root / (f"lines_{n}" if kind == "spread" else f"{kind}_{n}")
                directory.mkdir(parents=True, exist_ok=True)
                write_bench_logs(directory, n, seed, kind)
                runs.append((kind, directory))
        rows = []
        for kind, directory in runs:
            path = max(expand_logs([directory]), key=lambda p: p.stat().st_size) if kind == "shipped" else directory / "pulses_1.csv"
            lines = sum(1 for line in path.open() if line[:1].isdigit())
            read_s, read_mb = run_child(READ, str(path), str(Imperfections().counts_per_rev))
            ident_s, ident_mb = run_child(IDENTIFY, "--logs", str(directory), "--out", str(root / f"{kind}_{lines}.parquet"))
            rows.append({"logs": kind, "lines": lines, "log_MB": path.stat().st_size / 1e6, "read_s": read_s,
                         "read_peak_MB": read_mb, "identify_s": ident_s, "identify_peak_MB": ident_mb, "floor_MB": floor,
                         "identify_above_floor_MB": ident_mb - floor, "identify_us_per_line": 1e6 * ident_s / lines})
    table = pd.DataFrame(rows)
    first = table.groupby("logs")["identify_us_per_line"].transform("first")
    table["x_first_per_line"] = table["identify_us_per_line"] / first
    return table


def write_logs_benchmark(table: pd.DataFrame, out: str | Path) -> None:
    write_benchmark(table, out, "Identification on long logs",
                    "`rest2rest bench logs`: `logs` shipped: the shipped logs (data/encoder_logs); spread: one "
                    "synthetic pulse log of `lines` lines (the profiles pulses_1..3 over and over, "
                    f"{DT * 1e3:g} ms, Table 1 truth; built from exactly simulated stretches of {STRETCH} samples) "
                    f"beside the protocol's four breakaway logs; rest: the same with at most {REST_CYCLES} cycles "
                    "of the pulses (at most half the lines) and the rest of the lines at rest (torque 0, counts "
                    "held) before, between and after them, as a rig logs while the operator waits.  Every figure "
                    "is one child interpreter: `read` reads and validates the long pulse log (of the shipped logs the longest) alone, `identify` runs "
                    "`rest2rest identify` on the logs; wall time from its start to its exit; peak memory is the "
                    "child's peak resident set (VmHWM, which it reads from /proc/self/status as it ends; not "
                    "ru_maxrss, into which Linux carries the pages of the benchmark process the child held before "
                    "its exec), interpreter and libraries included: `floor_MB` is that of a child that only imports "
                    f"the estimator.  The fit uses at most {MAX_SEGMENTS} segments of at most "
                    f"{2 * SEGMENT_SAMPLES} samples per pulse log (method.md, Section 7), so beyond a few thousand "
                    "lines only reading and validating grow with the log.  Baseline, measured in the same run: the "
                    "first size of the same logs; x_first_per_line = identify time per line / that of the first "
                    "size (1 or below: linear or better).  Targets of issue 21, on an idle machine: the shipped "
                    "logs in under 5 s, 2 x 10^6 lines of either kind in under 30 s, peak memory under 400 MB.")
