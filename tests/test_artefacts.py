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
        ({"rest2rest.schema_version": "0"}, "'plant' artefact has schema version 0; this rest2rest reads version 1"),
        ({"rest2rest.schema_version": "2"}, "'plant' artefact has schema version 2; this rest2rest reads version 1"),
    ],
)
def test_damaged_metadata_is_a_one_line_error(tmp_path, metadata, message):
    with pytest.raises(Rest2restError, match=message) as info:
        artefacts.read(_written(tmp_path, **metadata))
    assert "\n" not in str(info.value)


def test_required_metadata_and_columns_are_of_their_kind():
    art = artefacts.Artefact(kind="design", schema_version=1, frame=pd.DataFrame({"x": [1.0, 2.0], "ok": [True, False]}),
                             meta={"dt": 0.005, "N": 100, "half": 2.5, "flag": True}, provenance={})
    artefacts.require_meta(art, "d.parquet", {"dt": float, "N": int})
    artefacts.require_meta(art, "d.parquet", {"N": float})  # a whole number is a finite number too
    for key, kind, shown in (("half", int, "an integer, got 2.5"), ("flag", float, "a finite number, got True")):
        with pytest.raises(Rest2restError, match=f"d.parquet: 'design' metadata {key} must be {shown}"):
            artefacts.require_meta(art, "d.parquet", {key: kind})
    artefacts.require_columns(art, "d.parquet", ("x",))
    with pytest.raises(Rest2restError, match=r"d.parquet: column 'ok' is not numeric \(bool\)"):
        artefacts.require_columns(art, "d.parquet", ("x", "ok"))


def test_a_numeric_column_read_without_pandas_is_floats_and_refuses_a_missing_value(tmp_path):
    path = tmp_path / "a.parquet"
    artefacts.write(path, "plant", pd.DataFrame({"n": [1, 2**53 + 1], "x": [0.5, None], "s": ["a", "b"]}), {}, {})
    table = artefacts.read_table(path, "plant")[0]
    n = artefacts.numeric_column(table, path, "plant", "n")
    assert n.dtype == float and n.tolist() == [1.0, float(2**53 + 1)]  # as float() rounds it
    with pytest.raises(Rest2restError, match=f"^{path}: column 'x' has a non-finite value in row 1$"):
        artefacts.numeric_column(table, path, "plant", "x")
    with pytest.raises(Rest2restError, match="column .s. is not numeric"):
        artefacts.numeric_column(table, path, "plant", "s")
    with pytest.raises(Rest2restError, match="'plant' artefact lacks column\\(s\\) y"):
        artefacts.numeric_column(table, path, "plant", "y")


def test_written_files_are_readable_by_others(tmp_path):
    path = _written(tmp_path)
    artefacts.write(path, "plant", pd.DataFrame({"x": [1.0]}), {}, {})
    assert path.stat().st_mode & 0o044 == 0o044  # not mkstemp's private 0600
    assert isinstance(pq.read_table(path), pa.Table)


# --------------------------------------------------------------------------- every write goes through atomic_path


def _frame():
    return pd.DataFrame({"x": [1.0, 2.0]})


@pytest.mark.parametrize(("target", "message"), [
    (lambda d: d, "exists and is not a regular file"),  # an existing directory
    (lambda d: d / "file.txt" / "a.parquet", "cannot write here"),  # parent is a file
    (lambda d: "/proc/rest2rest.parquet", "cannot write"),
    (lambda d: "/sys/rest2rest.parquet", "cannot write"),
    (lambda d: "", "not a file path"),
])
def test_bad_output_paths_are_one_line_errors_and_leave_nothing(tmp_path, target, message):
    (tmp_path / "file.txt").write_text("a file")
    before = sorted(tmp_path.rglob("*"))
    with pytest.raises(Rest2restError, match=message):
        artefacts.write(target(tmp_path), "plant", _frame(), {}, {"inputs": {}})
    assert sorted(tmp_path.rglob("*")) == before


def test_a_device_at_the_output_is_never_replaced():
    with pytest.raises(Rest2restError, match="/dev/full: exists and is not a regular file"):
        artefacts.write("/dev/full", "plant", _frame(), {}, {"inputs": {}})
    assert not __import__("pathlib").Path("/dev/full").is_file()


def test_a_full_disk_is_one_line_and_leaves_no_temporary_file(tmp_path):
    import subprocess

    disk = tmp_path / "disk"
    disk.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16k", "tmpfs", str(disk)], check=True)
    try:
        big = pd.DataFrame({"x": __import__("numpy").random.default_rng(0).standard_normal(100_000)})
        with pytest.raises(Rest2restError, match=r"a.parquet: cannot write \(.*No space left on device"):
            artefacts.write(disk / "a.parquet", "plant", big, {}, {"inputs": {}})
        assert list(disk.iterdir()) == []
    finally:
        subprocess.run(["umount", str(disk)], check=True)


def test_files_written_together_are_all_removed_when_one_fails(tmp_path):
    """A set (a directory of logs, the statistics tables) is whole or absent: the block's files and
    the directory it made go; a file written before the block stays."""
    before = tmp_path / "before.parquet"
    artefacts.write(before, "plant", _frame(), {}, {"inputs": {}})
    out = tmp_path / "set"
    (tmp_path / "blocked").mkdir()
    with pytest.raises(Rest2restError, match="exists and is not a regular file"):
        with artefacts.together(out):
            artefacts.write(out / "a.parquet", "plant", _frame(), {}, {"inputs": {}})
            artefacts.write(tmp_path / "b.parquet", "plant", _frame(), {}, {"inputs": {}})
            artefacts.write(tmp_path / "blocked", "plant", _frame(), {}, {"inputs": {}})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["before.parquet", "blocked"]
    with artefacts.together(out):
        artefacts.write(out / "a.parquet", "plant", _frame(), {}, {"inputs": {}})
    assert (out / "a.parquet").is_file()


def test_a_failed_set_leaves_the_empty_directory_that_was_there_before_it(tmp_path):
    out = tmp_path / "set"
    out.mkdir()
    (tmp_path / "blocked").mkdir()
    with pytest.raises(Rest2restError, match="exists and is not a regular file"):
        with artefacts.together(out):
            artefacts.write(out / "a.parquet", "plant", _frame(), {}, {"inputs": {}})
            artefacts.write(tmp_path / "blocked", "plant", _frame(), {}, {"inputs": {}})
    assert out.is_dir() and list(out.iterdir()) == []


def test_two_outputs_of_one_set_on_one_path_are_refused(tmp_path):
    """`compare --out z --paper z`, `bench ... --out x.csv` (its .csv copy): refused, nothing left."""
    with pytest.raises(Rest2restError, match="z.parquet: two outputs of one command on the same path"):
        with artefacts.together():
            artefacts.write(tmp_path / "z.parquet", "plant", _frame(), {}, {"inputs": {}})
            artefacts.write(tmp_path / "." / "z.parquet", "plant", _frame(), {}, {"inputs": {}})
    assert list(tmp_path.iterdir()) == []


def test_synthetic_logs_on_a_full_disk_leave_no_partial_set(tmp_path, capsys):
    import subprocess

    from rest2rest.cli import main

    disk = tmp_path / "disk"
    disk.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(disk)], check=True)
    try:
        assert main(["synth-logs", "--out", str(disk / "logs")]) == 2
        err = capsys.readouterr().err
        assert "No space left on device" in err and err.count("\n") == 1
        assert list(disk.iterdir()) == []
    finally:
        subprocess.run(["umount", str(disk)], check=True)


def test_an_interrupted_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    """A reader never sees a partial file: interrupted after some bytes, the old artefact is intact."""
    path = tmp_path / "a.parquet"
    artefacts.write(path, "plant", _frame(), {"old": True}, {"inputs": {}})
    real = pq.write_table

    def partial(table, where, **kw):
        real(table, where, **kw)
        with open(where, "r+b") as handle:
            handle.truncate(100)
        raise KeyboardInterrupt

    monkeypatch.setattr(pq, "write_table", partial)
    with pytest.raises(KeyboardInterrupt):
        artefacts.write(path, "plant", _frame(), {"old": False}, {"inputs": {}})
    assert artefacts.read(path).meta == {"old": True}
    assert [p.name for p in tmp_path.iterdir()] == ["a.parquet"]


def test_temporary_files_a_killed_writer_left_are_removed_by_the_next_write(tmp_path):
    stale = tmp_path / ".robust.r2r-abc123.parquet"
    stale.write_bytes(b"half")
    other = tmp_path / ".nonrobust.r2r-abc123.parquet"  # another path's: left alone
    other.write_bytes(b"half")
    artefacts.write(tmp_path / "robust.parquet", "plant", _frame(), {}, {"inputs": {}})
    assert not stale.exists() and other.exists()


def test_sigterm_during_a_command_ends_in_one_line(tmp_path):
    """The CLI turns SIGTERM into one line and exit 143 (a write in progress cleans up)."""
    import signal
    import subprocess
    import sys

    code = ("import signal, time, sys\nfrom rest2rest import cli\n"
            "def slow(args):\n    print('running', flush=True)\n    time.sleep(30)\n"
            "cli.COMMANDS[0].run = slow\n"
            "sys.exit(cli.main(['plant', '--J1', '1', '--J2', '1', '--k', '1', '--fc', '0.1', '--fs', '0.2', "
            "'--beta', '0', '--out', 'x.parquet']))\n")
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline() == "running\n"  # the command runs (however long the imports took on a busy machine)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143 and err.strip() == "rest2rest plant: terminated" and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []
