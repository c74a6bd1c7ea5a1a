"""The rest2rest command: artefacts it writes, what inspect shows, and every bad input."""

import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml

from rest2rest import artefacts
from rest2rest.cli import main

DESIGN = ["--variant", "nonrobust", "--dt", "0.005", "--umax", "0.6", "--xf", "1"]


def run_cli(*args) -> int:
    return main([str(a) for a in args])


def test_design_writes_a_versioned_artefact_with_provenance(plant_yaml, tmp_path, capsys):
    out = tmp_path / "d.parquet"
    assert run_cli("design", "--plant", plant_yaml, *DESIGN, "--out", out) == 0
    art = artefacts.read(out, "design")
    assert art.schema_version == artefacts.SCHEMA_VERSIONS["design"]
    assert art.provenance["inputs"]["plant"] == artefacts.file_hash(plant_yaml)
    assert art.provenance["config"]["design"]["umax"] == 0.6
    assert art.meta["N"] == len(art.frame) - 1
    assert art.meta["tf"] == pytest.approx(art.meta["N"] * 0.005)
    assert list(art.frame.columns[:6]) == ["t", "u", "th1", "th2", "w1", "w2"]
    capsys.readouterr()
    assert run_cli("inspect", out) == 0
    shown = capsys.readouterr().out
    for needle in ("kind: design", "schema_version: 1", "config_hash", "package_version", "N: ", "status: Optimal"):
        assert needle in shown


def test_identical_runs_give_identical_bytes(plant_yaml, tmp_path):
    a, b = tmp_path / "a.parquet", tmp_path / "b.parquet"
    for out in (a, b):
        assert run_cli("design", "--plant", plant_yaml, *DESIGN[:1], "robust", *DESIGN[2:], "--out", out) == 0
    assert a.read_bytes() == b.read_bytes()


def test_plant_artefact_feeds_design_like_its_yaml(plant_yaml, tmp_path):
    values = yaml.safe_load(plant_yaml.read_text())
    plant = tmp_path / "plant.parquet"
    assert run_cli("plant", *[x for p, v in values.items() for x in (f"--{p}", v)], "--out", plant) == 0
    from_yaml, from_artefact = tmp_path / "y.parquet", tmp_path / "p.parquet"
    assert run_cli("design", "--plant", plant_yaml, *DESIGN, "--out", from_yaml) == 0
    assert run_cli("design", "--plant", plant, *DESIGN, "--out", from_artefact) == 0
    assert artefacts.read(from_yaml).frame.equals(artefacts.read(from_artefact).frame)


def _bad_plant(tmp_path, text: str) -> Path:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("plant_text", "message"),
    [
        ("J1: 0.002\nJ2: 0.01\nk: 1.5\nfc: 0.1\nfs: 0.2\n", "missing key(s) beta"),
        ("J1: 0.002\nJ2: 0.01\nk: 1.5\nfc: 0.1\nfs: 0.2\nbeta: 0\nmass: 3\n", "unknown key(s) mass"),
        ("J1: -0.002\nJ2: 0.01\nk: 1.5\nfc: 0.1\nfs: 0.2\nbeta: 0\n", "plant.J1: must be > 0"),
        ("J1: 0.002\nJ2: 0.01\nk: 0\nfc: 0.1\nfs: 0.2\nbeta: 0\n", "plant.k: must be > 0"),
        ("J1: 0.002\nJ2: 0.01\nk: 1.5\nfc: 0.3\nfs: 0.2\nbeta: 0\n", "plant.fs"),
        ("J1: heavy\nJ2: 0.01\nk: 1.5\nfc: 0.1\nfs: 0.2\nbeta: 0\n", "plant.J1: must be a finite number"),
        ("J1: .nan\nJ2: 0.01\nk: 1.5\nfc: 0.1\nfs: 0.2\nbeta: 0\n", "plant.J1: must be a finite number"),
        ("J1: [0.002\n", "not valid YAML"),
        ("- 1\n- 2\n", "expected a mapping"),
    ],
)
def test_bad_plant_file_is_one_line_error_and_no_artefact(tmp_path, capsys, plant_text, message):
    out = tmp_path / "d.parquet"
    assert run_cli("design", "--plant", _bad_plant(tmp_path, plant_text), *DESIGN, "--out", out) == 2
    err = capsys.readouterr().err
    assert message in err and "bad.yaml" in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists() and list(tmp_path.glob("*.parquet")) == []


@pytest.mark.parametrize(
    ("override", "message"),
    [
        (["--umax", "0.25"], "design.umax"),
        (["--dt", "0"], "design.dt"),
        (["--dt", "-0.005"], "design.dt"),
        (["--xf", "0"], "design.xf"),
        (["--xf", "nan"], "design.xf"),
        (["--epsilon", "0"], "design.epsilon"),
        (["--max-tf", "0.3"], "no feasible nonrobust design"),
    ],
)
def test_bad_design_request_is_one_line_error_and_no_artefact(plant_yaml, tmp_path, capsys, override, message):
    out = tmp_path / "d.parquet"
    assert run_cli("design", "--plant", plant_yaml, *DESIGN, *override, "--out", out) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not out.exists()


def test_wrong_kind_missing_file_and_non_parquet_are_refused(plant_yaml, tmp_path, capsys):
    design = tmp_path / "d.parquet"
    assert run_cli("design", "--plant", plant_yaml, *DESIGN, "--out", design) == 0
    capsys.readouterr()
    assert run_cli("design", "--plant", design, *DESIGN, "--out", tmp_path / "x.parquet") == 2
    assert "expected a 'plant' artefact, found 'design'" in capsys.readouterr().err
    assert run_cli("plot-profiles", "--designs", tmp_path / "none.parquet", "--out", tmp_path / "f.png") == 2
    assert "no such file" in capsys.readouterr().err
    junk = tmp_path / "junk.parquet"
    junk.write_text("not parquet")
    assert run_cli("inspect", junk) == 2
    assert "not a parquet artefact" in capsys.readouterr().err
    assert not (tmp_path / "x.parquet").exists() and not (tmp_path / "f.png").exists()


def test_schema_version_mismatch_is_refused(plant_yaml, tmp_path):
    out = tmp_path / "d.parquet"
    assert run_cli("design", "--plant", plant_yaml, *DESIGN, "--out", out) == 0
    table = pq.read_table(out)
    meta = dict(table.schema.metadata)
    meta[b"rest2rest.schema_version"] = b"99"
    pq.write_table(table.replace_schema_metadata(meta), out)
    with pytest.raises(artefacts.Rest2restError, match="schema version 99; this rest2rest reads version 1"):
        artefacts.read(out, "design")


def test_failed_write_leaves_nothing_behind(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(pq, "write_table", broken)
    with pytest.raises(OSError):
        artefacts.write(tmp_path / "a.parquet", "plant", __import__("pandas").DataFrame({"x": [1.0]}), {}, {})
    assert list(tmp_path.iterdir()) == []


def test_errors_reach_the_shell_as_one_line_without_traceback(tmp_path):
    bad = _bad_plant(tmp_path, "J1: 1\n")
    proc = subprocess.run(
        [sys.executable, "-m", "rest2rest.cli", "design", "--plant", str(bad), *DESIGN, "--out", str(tmp_path / "o.parquet")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr
    assert proc.stderr.startswith("rest2rest design: error:") and "bad.yaml" in proc.stderr


@pytest.mark.parametrize("command", ["plant", "design", "inspect", "plot-profiles", "bench", "simulate", "trials",
                                     "bench-sim", "statistics", "compare", "plot-extremes", "plot-positions",
                                     "plot-spring", "report", "excite", "synth-logs", "identify",
                                     "plot-identification", "bench-identification", "rig-emulator", "bench-rig"])
def test_every_subcommand_has_help(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--help"])
    assert exit_.value.code == 0
    assert "usage: rest2rest " + command in capsys.readouterr().out
