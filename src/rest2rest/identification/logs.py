"""Encoder logs (data/README.md): reading and validating them, and writing CSV logs and profiles.

Logs hold the commanded motor torque u (N m, held over each sample) and raw encoder counts of
both disks.  Counts exist only at this boundary: `read_log` validates a file, unwraps 16- and
32-bit counter wrap-around and returns angles th1, th2 in rad.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .. import artefacts
from ..encoder import rad_per_count
from ..errors import Rest2restError

LOG_COLUMNS = ("time_s", "torque_Nm", "encoder1_counts", "encoder2_counts")
PROFILE_COLUMNS = ("time_s", "torque_Nm")
COUNTER_MODULI = (2**16, 2**32)  # 16- and 32-bit hardware counters
MAX_STEP_REV = 0.25  # rev per sample: a larger step is impossible for the rig (> 300 rad/s at 5 ms)
MAX_COUNT = 2**53  # counts held exactly in a float; hardware counters have 16 or 32 bits
TIME_TOLERANCE = 0.01  # relative: every time step within 1 % of the mean step


@dataclass(frozen=True)
class Log:
    """One validated encoder log: name (file stem), dt (s), u (N,) commanded torque (N m),
    th1, th2 (N,) disk angles relative to the first sample (rad)."""

    name: str
    dt: float
    u: np.ndarray
    th1: np.ndarray
    th2: np.ndarray
    x0: tuple | None = None  # initial state [th1, th2, w1, w2] of a segment (None: rest at 0)

    @property
    def breakaway(self) -> bool:
        """A breakaway log: disk 1 starts from rest later than the second sample (a slow ramp)."""
        return first_move(self.th1) > 1



def first_move(th: np.ndarray) -> int:
    moved = np.flatnonzero(th != th[0])
    return int(moved[0]) if moved.size else th.size



# --------------------------------------------------------------------------- log files


def _rows(path: Path, columns: tuple[str, ...]) -> tuple[list[tuple[int, list[str]]], int]:
    """(line number, fields) of every data row after the comment lines and the header."""
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        raise Rest2restError(f"{path}: no such file") from None
    except UnicodeDecodeError:
        raise Rest2restError(f"{path}: not a text file") from None
    start = 0
    while start < len(lines) and lines[start].startswith("#"):
        start += 1
    if start == len(lines) or not lines[start].strip():
        raise Rest2restError(f"{path}: empty file (no header row {','.join(columns)})")
    header = [h.strip() for h in lines[start].split(",")]
    missing = [c for c in columns if c not in header]
    extra = [h for h in header if h not in columns]
    if missing or extra or header != list(columns):
        what = (f"missing column(s) {', '.join(missing)}" if missing else
                f"extra column(s) {', '.join(extra)}" if extra else "columns out of order")
        raise Rest2restError(f"{path}: line {start + 1}: {what}; expected header {','.join(columns)}")
    rows = [(start + 2 + i, fields) for i, fields in enumerate(csv.reader(lines[start + 1:])) if fields]
    if len(rows) < 2:
        raise Rest2restError(f"{path}: empty file (fewer than 2 data rows)")
    return rows, len(columns)


def _table(path: Path, columns: tuple[str, ...], integer: tuple[str, ...] = ()) -> tuple[np.ndarray, list[int]]:
    """The data rows as a float array (rows, columns) and their line numbers; one-line errors."""
    rows, n = _rows(path, columns)
    values = np.empty((len(rows), n))
    for r, (line, fields) in enumerate(rows):
        if len(fields) != n:
            raise Rest2restError(f"{path}: line {line}: expected {n} values, found {len(fields)}")
        for c, text in enumerate(fields):
            try:
                v = int(text) if columns[c] in integer else float(text)
            except ValueError:
                kind = "an integer count" if columns[c] in integer else "a number"
                raise Rest2restError(f"{path}: line {line}: {columns[c]}: expected {kind}, got {text.strip()!r}") from None
            if columns[c] in integer and not abs(v) <= MAX_COUNT:
                shown = text.strip() if len(text.strip()) <= 20 else text.strip()[:20] + "..."
                raise Rest2restError(f"{path}: line {line}: {columns[c]}: {shown} is beyond any hardware counter "
                                     "(|count| <= 2^53)")
            if not math.isfinite(v):
                raise Rest2restError(f"{path}: line {line}: {columns[c]}: not finite ({text.strip()})")
            values[r, c] = v
    return values, [line for line, _ in rows]


def check_time(path: Path, t: np.ndarray, lines: list[int]) -> float:
    """The sample period dt (s) of a strictly increasing, uniform time column."""
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        raise Rest2restError(f"{path}: line {lines[bad[0] + 1]}: time_s not increasing ({t[bad[0]]:g} then {t[bad[0] + 1]:g})")
    dt = (t[-1] - t[0]) / (t.size - 1)
    bad = np.flatnonzero(np.abs(steps - dt) > TIME_TOLERANCE * dt)
    if bad.size:
        raise Rest2restError(f"{path}: line {lines[bad[0] + 1]}: time step {steps[bad[0]]:g} s differs from the "
                             f"mean {dt:g} s by more than {TIME_TOLERANCE:.0%} (time_s must be uniform)")
    return float(dt)


def unwrap_counts(counts: np.ndarray, counts_per_rev: int, where: str, lines: list[int]) -> np.ndarray:
    """Counts (int) with 16- and 32-bit counter wrap-around removed, relative to the first sample.

    A step larger than MAX_STEP_REV revolutions is a wrap if it is one modulo 2^16 or 2^32
    away from a possible step; otherwise it is refused, naming the line.
    """
    steps = np.diff(counts.astype(np.int64))
    limit = MAX_STEP_REV * counts_per_rev
    for i in np.flatnonzero(np.abs(steps) > limit):
        for modulus in COUNTER_MODULI:
            wrapped = steps[i] - modulus * round(steps[i] / modulus)
            if abs(wrapped) <= limit:
                steps[i] = wrapped
                break
        else:
            raise Rest2restError(f"{where}: line {lines[i + 1]}: impossible jump of {steps[i]} counts in one sample "
                                 f"(more than {MAX_STEP_REV:g} rev, and not a 16- or 32-bit counter wrap)")
    return np.concatenate([[0], np.cumsum(steps)])


def read_log(path: str | Path, counts_per_rev: int) -> Log:
    """A validated encoder log (data/README.md), angles in rad; one-line errors naming file and line."""
    path = Path(path)
    if isinstance(counts_per_rev, bool) or not isinstance(counts_per_rev, int) or counts_per_rev < 4:
        raise Rest2restError(f"counts_per_rev: must be an integer >= 4, got {counts_per_rev!r}")
    values, lines = _table(path, LOG_COLUMNS, integer=LOG_COLUMNS[2:])
    dt = check_time(path, values[:, 0], lines)
    rad = rad_per_count(counts_per_rev)
    th1, th2 = (unwrap_counts(values[:, c].astype(np.int64), counts_per_rev, str(path), lines) * rad for c in (2, 3))
    return Log(name=path.stem, dt=dt, u=values[:, 1].copy(), th1=th1, th2=th2)


def frame_log(name: str, frame: pd.DataFrame, counts_per_rev: int) -> Log:
    """A Log from an in-memory synthetic log (the same unwrapping as a file's)."""
    lines = list(range(2, len(frame) + 2))
    rad = rad_per_count(counts_per_rev)
    th1, th2 = (unwrap_counts(frame[c].to_numpy(), counts_per_rev, name, lines) * rad for c in LOG_COLUMNS[2:])
    return Log(name=name, dt=check_time(Path(name), frame["time_s"].to_numpy(), lines),
               u=frame["torque_Nm"].to_numpy(), th1=th1, th2=th2)


def log_files(directory: str | Path) -> list[Path]:
    """The *.csv logs of a directory, sorted by name; refuses a directory without any."""
    directory = Path(directory)
    if not directory.is_dir():
        raise Rest2restError(f"{directory}: no such directory of encoder logs")
    files = sorted(directory.glob("*.csv"))
    if not files:
        raise Rest2restError(f"{directory}: no encoder logs (*.csv) in it")
    return files


def expand_logs(paths) -> list[Path]:
    """Log files from a mix of directories (their *.csv, sorted) and files."""
    out: list[Path] = []
    for p in map(Path, paths):
        out += log_files(p) if p.is_dir() else [p]
    return out


def write_csv(path: Path, comments: list[str], columns, rows: list[str]) -> None:
    with artefacts.atomic_path(path) as tmp:
        Path(tmp).write_text("".join(f"# {c}\n" for c in comments) + ",".join(columns) + "\n" + "\n".join(rows) + "\n")
