"""The batch's journal (results/trials/rig/raw/{variant}/{key}/): one file per finished trial and
per failed attempt, one record per run, so that a batch resumes at the trial that failed."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from ... import artefacts
from ...errors import Rest2restError
from .settings import RigSettings, units_torque


def journal_key(profile_path, settle: float, dt: float, s: RigSettings, correction: dict | None = None) -> str:
    """12 hex digits naming the journal of one profile and the settings that shape its trials
    (correction: trials.correction of a corrected batch; None keeps an open-loop batch's key)."""
    import hashlib

    ident = {"profile": artefacts.file_hash(profile_path), "settle": settle, "dt": dt, **s.journal_settings}
    if correction is not None:
        ident["correction"] = correction
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:12]


def trial_path(journal: Path, i: int) -> Path:
    return journal / f"trial_{i:03d}.parquet"


def failed_path(journal: Path, i: int, attempt: int) -> Path:
    return journal / f"trial_{i:03d}.failed-{attempt}.parquet"


def failed_attempts(journal: Path, i: int) -> list[Path]:
    """The failed attempts of trial i, in order (trial_NNN.failed-K.parquet)."""
    attempts = {}
    for path in journal.glob(f"trial_{i:03d}.failed-*.parquet"):
        if path.stem.rsplit("-", 1)[1].isdigit():
            attempts[int(path.stem.rsplit("-", 1)[1])] = path
    return [attempts[k] for k in sorted(attempts)]


def run_records(journal: Path) -> list[dict]:
    """The run records of the journal (run_NNN.json: each run's link probe and scheduling), in order."""
    records = []
    for path in sorted(journal.glob("run_*.json")):
        try:
            records.append(json.loads(path.read_text()))
        except (OSError, ValueError):
            continue
    return sorted(records, key=lambda r: r.get("run", 0))


def write_run(journal: Path, record: dict) -> None:
    journal.mkdir(parents=True, exist_ok=True)
    with artefacts.atomic_path(journal / f"run_{record['run']:03d}.json") as tmp:
        Path(tmp).write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")


def kept(journal: Path, count: int) -> str:
    done = sum(trial_path(journal, i).exists() for i in range(count))
    return f"{done} finished trial(s) kept in {journal}, run again to resume"


def finished(journal: Path, count: int, key: str) -> list[bool]:
    """Which of trials 0..count-1 the journal holds as finished (a damaged or foreign file is refused)."""
    done = []
    for i in range(count):
        path = trial_path(journal, i)
        if path.exists() and artefacts.read(path, "rig_trial").meta.get("key") != key:
            raise Rest2restError(f"{path}: journalled with another profile or settings than the journal {journal}")
        done.append(path.exists())
    return done


def write_encoder_log(path: Path, rows: pd.DataFrame, dt: float, s: RigSettings, header: str) -> None:
    """One trial in the encoder-log format of data/README.md (raw counts), so identification can read it."""
    u = units_torque(rows["units"].to_numpy(), s)
    lines = [f"# {header}", "time_s,torque_Nm,encoder1_counts,encoder2_counts"]
    lines += [f"{j * dt:.6f},{torque:.10g},{c1},{c2}" for j, torque, c1, c2 in
              zip(rows["tick"], u, rows["counts1"], rows["counts2"])]
    with artefacts.atomic_path(path) as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n")


def write_trial(path: Path, rows: pd.DataFrame, meta: dict, prov: dict) -> None:
    artefacts.write(path, "rig_trial", rows, meta, prov)


