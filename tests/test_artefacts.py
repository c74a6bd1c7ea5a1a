"""Artefact readers refuse what is not a sound rest2rest artefact, in one line."""

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from rest2rest import artefacts
from rest2rest.errors import Rest2restError


def _written(tmp_path, **metadata):
    path = tmp_path / "a.parquet"
    artefacts.write(path, "plant", pd.DataFrame({"x": [1.0]}), {"n": 1}, {"inputs": {}})
    table = pq.read_table(path)
    meta = {**table.schema.metadata, **{k.encode(): v.encode() for k, v in metadata.items()}}
    pq.write_table(table.replace_schema_metadata({k: v for k, v in meta.items() if v != b"DROP"}), path)
    return path


def test_round_trip_keeps_meta_and_provenance(tmp_path):
    art = artefacts.read(_written(tmp_path), "plant")
    assert (art.kind, art.meta, art.provenance) == ("plant", {"n": 1}, {"inputs": {}})


@pytest.mark.parametrize(
    ("metadata", "message"),
    [
        ({"rest2rest.kind": "tea"}, "unknown artefact kind 'tea'"),
        ({"rest2rest.schema_version": "DROP"}, "damaged rest2rest metadata"),
        ({"rest2rest.schema_version": "one"}, "damaged rest2rest metadata"),
        ({"rest2rest.meta": "{not json"}, "damaged rest2rest metadata"),
        ({"rest2rest.kind": "DROP"}, "not a rest2rest artefact"),
    ],
)
def test_damaged_metadata_is_a_one_line_error(tmp_path, metadata, message):
    with pytest.raises(Rest2restError, match=message) as info:
        artefacts.read(_written(tmp_path, **metadata))
    assert "\n" not in str(info.value)


def test_written_files_are_readable_by_others(tmp_path):
    path = _written(tmp_path)
    artefacts.write(path, "plant", pd.DataFrame({"x": [1.0]}), {}, {})
    assert path.stat().st_mode & 0o044 == 0o044  # not mkstemp's private 0600
    assert isinstance(pq.read_table(path), pa.Table)
