"""Versioned, deterministic parquet artefacts.

Every artefact is one parquet file whose key-value metadata names its kind and schema
version and carries its provenance (package version, hash of the configuration subset the
stage used, hashes of its input files) and its scalar metadata.  Nothing time-, host- or
run-dependent goes in, so identical runs write byte-identical files.  Writes go to a
temporary file in the target directory and are renamed into place, so a failed stage
leaves no partial artefact and keeps the previous good one.
"""

from __future__ import annotations

import contextvars
import hashlib
import json
import os
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from . import __version__
from .errors import Rest2restError

if TYPE_CHECKING:  # pyarrow is imported where a file is read or written: the config check imports this module
    import pandas as pd
    import pyarrow as pa

# Schema version of each artefact kind: bump when its columns or metadata change meaning.
SCHEMA_VERSIONS = {"plant": 1, "design": 1, "simulation": 1, "trials": 2, "rig_trial": 1, "position_stats": 1, "outliers": 1,
                   "trial_stats": 2, "spring_stats": 1, "comparison": 2, "paper_claims": 2, "sensitivity_curves": 1,
                   "sensitivity_map": 1, "insensitivity": 1, "pareto": 1, "sweep_summary": 1,
                   "corrections": 1}
_PREFIX = "rest2rest."


@dataclass(frozen=True)
class Artefact:
    """A read artefact: its table, scalar metadata and provenance."""

    kind: str
    schema_version: int
    frame: pd.DataFrame
    meta: dict
    provenance: dict


def file_hash(path: str | Path) -> str:
    """sha256 of a file's bytes, hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _canonical(value) -> str:
    return json.dumps(_plain(value), sort_keys=True, separators=(",", ":"))


def _plain(value):
    """numpy scalars to Python ones, recursively, so metadata serialises canonically."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def provenance(config: dict, inputs: dict[str, str | Path]) -> dict:
    """Provenance of a stage: package version, hash of its config subset, input hashes.

    inputs maps a role (e.g. "plant") to the input file; roles keep the record independent
    of where the files live.
    """
    return {
        "package_version": __version__,
        "config": _plain(config),
        "config_hash": hashlib.sha256(_canonical(config).encode()).hexdigest(),
        "inputs": {role: file_hash(path) for role, path in sorted(inputs.items())},
    }


def _temporary_prefix(path: Path) -> str:
    return f".{path.stem}.r2r-"


@contextmanager
def atomic_path(path: str | Path):
    """A temporary path beside `path`, renamed onto it when the block succeeds and removed
    when it fails or is interrupted, so readers never see a partial file.  The file gets the
    usual mode (0666 less the umask), not mkstemp's private 0600.  Inside `together` the rename
    waits for the whole set.

    Every write of the project goes through here, so this is where bad output paths are refused
    in one line naming the path (an empty path, a directory, anything but a regular file at the
    path, which is never replaced: /dev/full stays a device; a parent that is a file; no
    permission; a full disk).  Temporary files of this naming that a killed writer left beside
    the path are removed first: only a write to that path makes them."""
    path = Path(path)
    if not str(path) or path.name in ("", ".", ".."):
        raise Rest2restError(f"{str(path)!r}: not a file path")
    if os.path.lexists(path) and not path.is_file():
        raise Rest2restError(f"{path}: exists and is not a regular file; refusing to replace it")
    pending = _TOGETHER.get()
    if pending is not None and path.resolve() in (target.resolve() for _, target in pending):
        raise Rest2restError(f"{path}: two outputs of one command on the same path")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        for stale in path.parent.glob(_temporary_prefix(path) + "*" + path.suffix):
            stale.unlink(missing_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=_temporary_prefix(path), suffix=path.suffix, dir=path.parent)
    except OSError as exc:
        raise Rest2restError(f"{path}: cannot write here ({exc.strerror or exc})") from None
    os.close(fd)
    staged = False
    try:
        yield tmp
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        if pending is None:
            os.replace(tmp, path)
        else:
            pending.append((tmp, path))
            staged = True
    except OSError as exc:
        raise Rest2restError(f"{path}: cannot write ({exc.strerror or exc})") from None
    finally:
        if not staged and os.path.exists(tmp):
            os.unlink(tmp)


_TOGETHER: contextvars.ContextVar[list | None] = contextvars.ContextVar("together", default=None)


@contextmanager
def together(directory: str | Path | None = None):
    """Files that one command writes as a set (a directory of logs, the statistics tables, a command's
    two outputs): each is written to its temporary file, and all are renamed into place only when
    the block succeeds.  When it fails or is interrupted, the temporary files are removed, and
    `directory` too if the block made it and left it empty: the previous set, if any, stays whole
    and no partial set is left to be read as a whole one."""
    made = directory is not None and not os.path.lexists(directory)
    pending: list[tuple[str, Path]] = []
    token = _TOGETHER.set(pending)
    try:
        yield
        _TOGETHER.reset(token)
        token = None
        for tmp, path in pending:
            if os.path.lexists(path) and not path.is_file():  # made meanwhile: refuse before any rename
                raise Rest2restError(f"{path}: exists and is not a regular file; refusing to replace it")
        for tmp, path in pending:
            try:
                os.replace(tmp, path)
            except OSError as exc:
                raise Rest2restError(f"{path}: cannot write ({exc.strerror or exc})") from None
    finally:
        if token is not None:
            _TOGETHER.reset(token)
        for tmp, _ in pending:
            if os.path.exists(tmp):
                os.unlink(tmp)
        if made and os.path.isdir(directory) and not os.listdir(directory):
            os.rmdir(directory)


def _numeric_table(columns: Mapping[str, np.ndarray]) -> pa.Table:
    """The table of numeric (integer or float) numpy columns, from their buffers: pa.table would
    import pandas (to ask whether each array is a pandas object), which a design run does not need."""
    import pyarrow as pa

    arrays = []
    for name, values in columns.items():
        values = np.ascontiguousarray(values)
        if values.dtype.kind not in "iuf":
            raise TypeError(f"column {name!r}: {values.dtype} is not an integer or float column")
        arrays.append(pa.Array.from_buffers(pa.from_numpy_dtype(values.dtype), len(values), [None, pa.py_buffer(values)]))
    return pa.Table.from_arrays(arrays, names=list(columns))


def write(path: str | Path, kind: str, frame: pd.DataFrame | Mapping[str, np.ndarray], meta: dict, prov: dict) -> None:
    """Write frame (a DataFrame, or numeric columns by name: the same file) with kind, schema
    version, meta and provenance, atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = _numeric_table(frame) if isinstance(frame, Mapping) else pa.Table.from_pandas(frame, preserve_index=False)
    table = table.replace_schema_metadata(
        {
            _PREFIX + "kind": kind,
            _PREFIX + "schema_version": str(SCHEMA_VERSIONS[kind]),
            _PREFIX + "meta": _canonical(meta),
            _PREFIX + "provenance": _canonical(prov),
        }
    )
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")


def require_regular(path: str | Path) -> None:
    """Refuse an input that exists but is not a regular file (a FIFO would block the read, a
    directory or device is no input); a missing one is left to the reader to name."""
    if os.path.exists(path) and not os.path.isfile(path):
        raise Rest2restError(f"{path}: not a regular file")


def read(path: str | Path, kind: str | None = None, columns: list[str] | None = None) -> Artefact:
    """Read an artefact (only `columns`, if given); refuse a wrong kind or schema version with a
    one-line error."""
    table, found, found_version, meta, prov = read_table(path, kind, columns)
    return Artefact(kind=found, schema_version=found_version, frame=table.to_pandas(), meta=meta, provenance=prov)


def read_table(path: str | Path, kind: str | None = None,
               columns: list[str] | None = None) -> tuple[pa.Table, str, int, dict, dict]:
    """`read` without pandas: the arrow table, kind, schema version, meta and provenance."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    require_regular(path)
    try:
        # ParquetFile, not pq.read_table: that one imports pyarrow.dataset (tens of ms in every process).
        with pq.ParquetFile(path) as source:
            table = source.read(columns=columns)
    except FileNotFoundError:
        raise Rest2restError(f"{path}: no such file") from None
    except (OSError, pa.ArrowException) as exc:
        raise Rest2restError(f"{path}: not a parquet artefact ({str(exc).splitlines()[0]})") from None
    raw = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    found = raw.get(_PREFIX + "kind")
    if found is None:
        raise Rest2restError(f"{path}: not a rest2rest artefact (no {_PREFIX}kind metadata)")
    if kind is not None and found != kind:
        raise Rest2restError(f"{path}: expected a {kind!r} artefact, found {found!r}")
    if found not in SCHEMA_VERSIONS:
        raise Rest2restError(f"{path}: unknown artefact kind {found!r}")
    try:
        found_version = int(raw[_PREFIX + "schema_version"])
        meta, prov = json.loads(raw[_PREFIX + "meta"]), json.loads(raw[_PREFIX + "provenance"])
    except (KeyError, ValueError) as exc:
        raise Rest2restError(f"{path}: damaged rest2rest metadata ({type(exc).__name__}: {exc})") from None
    if not isinstance(meta, dict) or not isinstance(prov, dict):
        raise Rest2restError(f"{path}: damaged rest2rest metadata (meta and provenance must be JSON objects)")
    expected = SCHEMA_VERSIONS[found]
    if found_version != expected:
        raise Rest2restError(
            f"{path}: {found!r} artefact has schema version {found_version}; this rest2rest reads version {expected}"
        )
    missing = [c for c in columns or () if c not in table.column_names]  # ParquetFile.read skips them silently
    if missing:
        raise Rest2restError(f"{path}: {found!r} artefact lacks column(s) {', '.join(missing)}")
    return table, found, found_version, meta, prov


def require_meta(art: Artefact, path: str | Path, keys: dict[str, type]) -> None:
    """Refuse an artefact whose metadata lacks a key the reader relies on, or holds a value of another
    type there (int or float: a finite number; int: a whole one), naming the key."""
    for key, kind in keys.items():
        value = art.meta.get(key)
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        ok = (number and np.isfinite(value) and (kind is float or isinstance(value, int))) if kind in (int, float) \
            else isinstance(value, kind)
        if not ok:
            what = {int: "an integer", float: "a finite number", str: "text"}.get(kind, kind.__name__)
            raise Rest2restError(f"{path}: {art.kind!r} metadata {key} must be {what}, got {value!r}")


def numeric_column(table: pa.Table, path: str | Path, kind: str, column: str) -> np.ndarray:
    """A column of a `read_table` table as floats, refused as `require_columns` does (missing, not
    numeric, not finite), without pandas."""
    import pyarrow as pa

    if column not in table.column_names:
        raise Rest2restError(f"{path}: {kind!r} artefact lacks column(s) {column}")
    values = table.column(column)
    if not (pa.types.is_integer(values.type) or pa.types.is_floating(values.type)):
        raise Rest2restError(f"{path}: column {column!r} is not numeric ({values.type})")
    # Through Python floats (None: NaN), for the small tables read here (a plant's six rows): arrow's
    # to_numpy imports pandas, most of a design job's start-up.
    values = np.array(values.to_pylist(), dtype=float)
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise Rest2restError(f"{path}: column {column!r} has a non-finite value in row {bad[0]}")
    return values


def require_columns(art: Artefact, path: str | Path, columns: tuple[str, ...]) -> None:
    """Refuse an artefact missing columns or holding non-numeric or non-finite values in them."""
    import pandas as pd
    missing = [c for c in columns if c not in art.frame.columns]
    if missing:
        raise Rest2restError(f"{path}: {art.kind!r} artefact lacks column(s) {', '.join(missing)}")
    for column in columns:
        if not pd.api.types.is_numeric_dtype(art.frame[column]) or pd.api.types.is_bool_dtype(art.frame[column]):
            raise Rest2restError(f"{path}: column {column!r} is not numeric ({art.frame[column].dtype})")
        values = art.frame[column].to_numpy(dtype=float)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise Rest2restError(f"{path}: column {column!r} has a non-finite value in row {bad[0]}")

