"""Encoder logs (data/README.md): reading and validating them, and writing CSV logs and profiles.

Logs hold the commanded motor torque u (N m, held over each sample) and raw encoder counts of
both disks.  Counts exist only at this boundary: `read_log` validates a file, unwraps 16- and
32-bit counter wrap-around and returns angles th1, th2 in rad.
"""

from __future__ import annotations

import bisect
import csv
import io
import locale
import math
import os
import re
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .. import artefacts
from ..encoder import rad_per_count
from ..errors import Rest2restError

if TYPE_CHECKING:  # only frame_log's synthetic frames are pandas: reading a log file needs no pandas
    import pandas as pd

LOG_COLUMNS = ("time_s", "torque_Nm", "encoder1_counts", "encoder2_counts")
PROFILE_COLUMNS = ("time_s", "torque_Nm")
COUNTER_MODULI = (2**16, 2**32)  # 16- and 32-bit hardware counters
MAX_STEP_REV = 0.25  # rev per sample: a larger step is impossible for the rig (> 300 rad/s at 5 ms)
MAX_COUNT = 2**53  # counts held exactly in a float; hardware counters have 16 or 32 bits
TIME_TOLERANCE = 0.01  # relative: every time step within 1 % of the mean step
CHUNK_BYTES = 1 << 22  # a log is read 4 MB at a time: the reader's working memory, whatever the log's length
ENCODING = locale.getpreferredencoding(False)  # what Path.read_text() decodes with
PROGRESS_AFTER = 3.0  # s: work on one log that runs longer than this reports its progress on stderr
PROGRESS_EVERY = 1.0  # s between progress lines
RAMP_SAMPLES = 5  # a breakaway log's torque rises over at least this many samples before disk 1 moves
RAMP_STEP = 0.01  # relative: the largest step of a slow ramp (the protocol's: 0.2 % of fs)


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
    start: int = 0  # a segment's first sample in its log

    @property
    def breakaway(self) -> bool:
        """A breakaway log: the torque rises slowly (`ramp_start`) up to disk 1's first movement, or, in
        a log in which disk 1 never moves, over RAMP_SAMPLES steps somewhere (a ramp that never broke away)."""
        m = first_move(self.th1)
        rising = _rising(self.u)
        if m < self.u.size:
            return m > RAMP_SAMPLES and bool(rising[m - RAMP_SAMPLES: m].all())
        return bool(np.any(np.convolve(rising, np.ones(RAMP_SAMPLES), "valid") == RAMP_SAMPLES))


def _rising(u: np.ndarray) -> np.ndarray:
    """Per sample: the torque rose from the sample before in one direction, by at most RAMP_STEP of itself."""
    du = np.abs(u[1:]) - np.abs(u[:-1])
    return np.r_[False, (u[1:] * u[:-1] > 0) & (du > 0) & (du <= RAMP_STEP * np.abs(u[1:]))]


def ramp_start(log: Log) -> int:
    """The first sample of the slow ramp that breaks disk 1 loose in a breakaway log (0 in a protocol log;
    later after a stretch at rest)."""
    return int(np.flatnonzero(~_rising(log.u[: first_move(log.th1)]))[-1])


def first_move(th: np.ndarray) -> int:
    moved = np.flatnonzero(th != th[0])
    return int(moved[0]) if moved.size else th.size


# --------------------------------------------------------------------------- log files


class Progress:
    """Progress lines `identify: NAME: TEXT` on stderr, only once the work has run `after` s (a
    short log stays quiet), then at most one every PROGRESS_EVERY s."""

    def __init__(self, name: str, after: float = PROGRESS_AFTER) -> None:
        self.name, self.after = name, after
        self.start, self.last = time.monotonic(), -math.inf

    def __call__(self, text: str) -> None:
        now = time.monotonic()
        if now - self.start >= self.after and now - self.last >= PROGRESS_EVERY:
            print(f"identify: {self.name}: {text}", file=sys.stderr, flush=True)
            self.last = now


class LineNumbers:
    """The file line of each data row, kept as runs of consecutive lines (a skipped blank line starts
    a new run), so that a long log needs no list of line numbers."""

    def __init__(self) -> None:
        self._rows: list[int] = []
        self._lines: list[int] = []

    def add(self, row: int, lines) -> None:
        """Rows row, row + 1, ... are on `lines` (ascending line numbers)."""
        lines = np.asarray(lines, dtype=np.int64)
        for k in np.flatnonzero(np.diff(lines, prepend=-2) != 1):
            self._rows.append(row + int(k))
            self._lines.append(int(lines[k]))

    def __getitem__(self, row: int) -> int:
        k = bisect.bisect_right(self._rows, row) - 1
        return self._lines[k] + row - self._rows[k]


def _blocks(path: Path, chunk_bytes: int):
    """(text, bytes read so far, file size) of about chunk_bytes of whole lines at a time, newlines
    translated as read_text() does; one-line errors for a missing or unreadable file."""
    try:
        f = open(path, "rb")
    except FileNotFoundError:
        raise Rest2restError(f"{path}: no such file") from None
    except OSError as exc:
        raise Rest2restError(f"{path}: cannot read ({exc.strerror or exc})") from None
    with f:
        size, rest = os.fstat(f.fileno()).st_size, b""
        while data := f.read(chunk_bytes):
            data = rest + data
            cut = data.rfind(b"\n") + 1  # cut after a newline: a UTF-8 character is never split
            rest = data[cut:]
            if cut:
                yield _decode(path, data[:cut]), f.tell() - len(rest), size
        if rest:
            yield _decode(path, rest), f.tell(), size


def _decode(path: Path, data: bytes) -> str:
    try:
        text = data.decode(ENCODING)
    except UnicodeDecodeError:
        raise Rest2restError(f"{path}: not a text file") from None
    return text.replace("\r\n", "\n").replace("\r", "\n")


def _check_header(path: Path, line: int, text: str, columns: tuple[str, ...]) -> None:
    header = [h.strip() for h in text.split(",")]
    missing = [c for c in columns if c not in header]
    extra = [h for h in header if h not in columns]
    if missing or extra or header != list(columns):
        what = (f"missing column(s) {', '.join(missing)}" if missing else
                f"extra column(s) {', '.join(extra)}" if extra else "columns out of order")
        raise Rest2restError(f"{path}: line {line}: {what}; expected header {','.join(columns)}")


def _data_blocks(path: Path, columns: tuple[str, ...], chunk_bytes: int):
    """(line number of its first line, text, bytes read so far, file size) of each block of the data
    rows, after the comment lines and the header (which is checked)."""
    blocks = _blocks(path, chunk_bytes)
    line = 0
    for text, read, size in blocks:
        lines = text.removeprefix("\ufeff").splitlines(keepends=True)  # a byte-order mark (spreadsheets write one)
        start = next((i for i, s in enumerate(lines) if not s.startswith("#")), len(lines))
        if start == len(lines):  # comments only so far
            line += start
            continue
        if not lines[start].strip():
            raise Rest2restError(f"{path}: line {line + start + 1}: blank, where the header row "
                                 f"{','.join(columns)} is expected")
        _check_header(path, line + start + 1, lines[start].rstrip("\n"), columns)
        line += start + 1
        yield line + 1, "".join(lines[start + 1:]), read, size
        for text, read, size in blocks:
            yield None, text, read, size
        return
    raise Rest2restError(f"{path}: empty file (no header row {','.join(columns)})")


_OTHER_BREAKS = re.compile("[\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029]")  # line breaks of splitlines() besides \n


def _fast_rows(text: str, columns: tuple[str, ...], integer: tuple[str, ...]) -> list[np.ndarray] | None:
    """The columns of a block of plain rows parsed by numpy's C reader, or None when the block needs
    the exact row-by-row check (a blank line, quotes, a value numpy reads differently from Python,
    or one that is refused): numpy accepts a subset of what int() and float() accept, and gives
    the same values on it."""
    if _OTHER_BREAKS.search(text):
        return None
    dtype = np.dtype([(c, np.int64 if c in integer else np.float64) for c in columns])
    try:
        rows = np.loadtxt(io.StringIO(text), delimiter=",", dtype=dtype, comments=None, quotechar=None, ndmin=1)
    except ValueError:
        return None
    if rows.size != text.count("\n") + (not text.endswith("\n")):  # numpy skips blank lines
        return None
    out = [rows[c] for c in columns]
    if not all(np.all(np.abs(v) <= MAX_COUNT) if c in integer else np.all(np.isfinite(v)) for c, v in zip(columns, out)):
        return None
    return out


def _exact_rows(path: Path, first_line: int, text: str, columns: tuple[str, ...],
                integer: tuple[str, ...]) -> tuple[list[np.ndarray], list[int]]:
    """The columns and line numbers of a block, row by row with int() and float() (blank lines skipped);
    one-line errors naming the line."""
    rows = [(first_line + i, fields) for i, fields in enumerate(csv.reader(text.splitlines())) if fields]
    n = len(columns)
    values = [np.empty(len(rows), np.int64 if c in integer else np.float64) for c in columns]
    for r, (line, fields) in enumerate(rows):
        if len(fields) != n:
            raise Rest2restError(f"{path}: line {line}: expected {n} values, found {len(fields)}")
        for c, text in enumerate(fields):
            try:
                if "_" in text or not text.isascii():  # int() and float() take 1_000 and non-ASCII digits; a log has neither
                    raise ValueError(text)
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
            values[c][r] = v
    return values, [line for line, _ in rows]


def _table(path: Path, columns: tuple[str, ...], integer: tuple[str, ...], chunk_bytes: int,
           progress: Progress) -> tuple[list[np.ndarray], LineNumbers]:
    """The data rows' columns (int64 for `integer`, float64 otherwise) and their line numbers, read
    chunk_bytes at a time (numpy's reader, the exact row-by-row check where it declines); one-line errors."""
    parts: list[list[np.ndarray]] = []
    lines, rows, line = LineNumbers(), 0, 0
    for first, text, read, size in _data_blocks(path, columns, chunk_bytes):
        line = first or line
        if not text:
            continue
        fast = _fast_rows(text, columns, integer)
        if fast is None:
            block, numbers = _exact_rows(path, line, text, columns, integer)
        else:
            block, numbers = fast, np.arange(line, line + fast[0].size)
        lines.add(rows, numbers)
        parts.append(block)
        rows += block[0].size
        line += len(text.splitlines()) if fast is None else fast[0].size
        progress(f"{rows:,} lines read ({100 * read / size:.0f} % of {size / 1e6:.0f} MB)")
    if rows < 2:
        raise Rest2restError(f"{path}: empty file (fewer than 2 data rows)")
    return [_join(parts, c) for c in range(len(columns))], lines


def _join(parts: list[list], c: int) -> np.ndarray:
    """Column c of the blocks in one array, each block's column freed as it is copied (lower peak memory)."""
    out = np.concatenate([p[c] for p in parts])
    for p in parts:
        p[c] = None
    return out


def check_time(path: Path, t: np.ndarray, lines) -> float:
    """The sample period dt (s) of a strictly increasing, uniform time column (lines: the file line of each row)."""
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


def unwrap_counts(counts: np.ndarray, counts_per_rev: int, where: str, lines) -> np.ndarray:
    """Counts (int) with 16- and 32-bit counter wrap-around removed, relative to the first sample.

    A step larger than MAX_STEP_REV revolutions is a wrap if it is one modulo 2^16 or 2^32
    away from a possible step; otherwise it is refused, naming the line.
    """
    steps = np.diff(counts.astype(np.int64))
    limit = MAX_STEP_REV * counts_per_rev
    big = np.flatnonzero(np.abs(steps) > limit)
    fixed = np.zeros(big.size, bool)
    for modulus in COUNTER_MODULI:  # the smallest modulus that makes a step possible
        wrapped = steps[big] - modulus * np.round(steps[big] / modulus).astype(np.int64)
        take = ~fixed & (np.abs(wrapped) <= limit)
        steps[big[take]] = wrapped[take]
        fixed |= take
    if not fixed.all():
        i = big[np.argmin(fixed)]
        raise Rest2restError(f"{where}: line {lines[i + 1]}: impossible jump of {steps[i]} counts in one sample "
                             f"(more than {MAX_STEP_REV:g} rev, and not a 16- or 32-bit counter wrap)")
    return np.concatenate([[0], np.cumsum(steps)])


def read_log(path: str | Path, counts_per_rev: int, chunk_bytes: int = CHUNK_BYTES,
             progress_after: float = PROGRESS_AFTER) -> Log:
    """A validated encoder log (data/README.md), angles in rad; one-line errors naming file and line.

    Read chunk_bytes at a time; progress on stderr once reading has taken progress_after s."""
    path = Path(path)
    if isinstance(counts_per_rev, bool) or not isinstance(counts_per_rev, int) or counts_per_rev < 4:
        raise Rest2restError(f"counts_per_rev: must be an integer >= 4, got {counts_per_rev!r}")
    (t, u, c1, c2), lines = _table(path, LOG_COLUMNS, LOG_COLUMNS[2:], chunk_bytes, Progress(path.name, progress_after))
    dt = check_time(path, t, lines)
    del t
    rad = rad_per_count(counts_per_rev)
    th1, th2 = (unwrap_counts(c, counts_per_rev, str(path), lines) * rad for c in (c1, c2))
    return Log(name=path.stem, dt=dt, u=u, th1=th1, th2=th2)


def frame_log(name: str, frame: pd.DataFrame, counts_per_rev: int) -> Log:
    """A Log from an in-memory synthetic log (the same unwrapping as a file's)."""
    lines = range(2, len(frame) + 2)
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


def write_csv(path: Path, comments: list[str], columns, rows: Iterable[str]) -> None:
    with artefacts.atomic_path(path) as tmp:
        Path(tmp).write_text("".join(f"# {c}\n" for c in comments) + ",".join(columns) + "\n" + "\n".join(rows) + "\n")
