"""The rest2rest command: artefacts it writes, what inspect shows, and every bad input."""

import argparse
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pyarrow.parquet as pq
import pandas as pd
import pytest
import yaml

from rest2rest import artefacts
from rest2rest.cli import build_parser, main
from rest2rest.errors import Rest2restError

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


def test_a_design_job_on_a_plant_artefact_loads_neither_pandas_scipy_nor_yaml(plant_yaml, tmp_path):
    """The workflow's design jobs read their plant from a .parquet artefact: in a fresh interpreter
    that run imports no pandas (arrow's to_numpy would), scipy, matplotlib, the YAML reader nor
    importlib.metadata (the versions in the artefact are the packages' own attributes)."""
    values = yaml.safe_load(plant_yaml.read_text())
    plant = tmp_path / "plant.parquet"
    assert run_cli("plant", *[x for p, v in values.items() for x in (f"--{p}", v)], "--out", plant) == 0
    argv = ["design", "--plant", str(plant), *DESIGN, "--out", str(tmp_path / "d.parquet")]
    code = (f"import sys\nfrom rest2rest.cli import main\ntry:\n    main({argv!r})\nexcept SystemExit as e:\n"
            "    assert not e.code, e.code\n"
            "heavy = {'pandas', 'scipy', 'matplotlib', 'yaml', 'importlib.metadata'}\n"
            "print(sorted(({m.split('.')[0] for m in sys.modules} | set(sys.modules)) & heavy))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[-1] == "[]"


def test_a_plant_artefact_naming_a_parameter_twice_is_refused(plant_yaml, tmp_path, capsys):
    values = yaml.safe_load(plant_yaml.read_text())
    plant = tmp_path / "plant.parquet"
    assert run_cli("plant", *[x for p, v in values.items() for x in (f"--{p}", v)], "--out", plant) == 0
    art = artefacts.read(plant, "plant")
    twice = tmp_path / "twice.parquet"
    artefacts.write(twice, "plant", pd.concat([art.frame, art.frame[art.frame["name"] == "k"].assign(estimate=99.0)]),
                    art.meta, art.provenance)
    capsys.readouterr()
    assert run_cli("design", "--plant", twice, *DESIGN, "--out", tmp_path / "d.parquet") == 2
    err = capsys.readouterr().err
    assert err == f"rest2rest design: error: {twice}: parameter k given twice\n" and not (tmp_path / "d.parquet").exists()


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
    with pytest.raises(Rest2restError, match=r"a.parquet: cannot write \(disk full\)"):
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


COMMANDS = ["plant", "excite", "synth-logs", "identify", "plot-identification", "design", "plot-profiles", "inspect",
            "simulate", "sensitivity", "plot-sensitivity", "pareto", "corrections", "plot-corrections", "trials", "rig-emulator", "statistics", "compare",
            "plot-extremes", "plot-positions", "plot-spring", "report", "sweep-summary", "plot-sweep",
            "sweep-report", "bench"]
BENCHMARKS = ["design", "process", "sim", "rig", "identification", "logs", "minimax", "robustness", "startup",
              "correction", "workflow"]


@pytest.mark.parametrize("command", [*COMMANDS, *(f"bench {b}" for b in BENCHMARKS)])
def test_every_subcommand_has_help(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([*command.split(), "--help"])
    assert exit_.value.code == 0
    assert "usage: rest2rest " + command in capsys.readouterr().out


def _listed(help_text: str, names) -> list[str]:
    """The names of `names` in the order their lines start a help text's command list."""
    return [word for line in help_text.splitlines() if (word := line.strip().split(" ")[0]) in names]


def test_help_lists_the_commands_in_pipeline_order(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    assert _listed(capsys.readouterr().out, COMMANDS) == COMMANDS
    with pytest.raises(SystemExit):
        main(["bench", "--help"])
    assert _listed(capsys.readouterr().out, BENCHMARKS) == BENCHMARKS


@pytest.mark.parametrize("old", ["bench-sim", "bench-rig", "bench-identification"])
def test_the_old_benchmark_commands_are_gone(old, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([old, "--help"])
    assert exit_.value.code == 2 and "invalid choice" in capsys.readouterr().err


def test_bench_needs_a_benchmark(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["bench"])
    assert exit_.value.code == 2 and "BENCHMARK" in capsys.readouterr().err


@pytest.mark.parametrize(("argv", "start"), [
    ([], "rest2rest: error: the following arguments are required: COMMAND"),
    (["bogus"], "rest2rest: error: argument COMMAND: invalid choice: 'bogus'"),
    (["design", "--variant", "zz"], "rest2rest design: error: argument --variant: invalid choice: 'zz'"),
    (["bench", "design", "--dt", "abc"], "rest2rest bench design: error: argument --dt: invalid float value: 'abc'"),
])
def test_a_usage_error_is_one_line_pointing_at_help(argv, start, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and err.startswith(start) and err.count("\n") == 1, err
    assert err.rstrip().endswith(f"(see {start.split(': error')[0]} --help)")


def _parsers(parser: argparse.ArgumentParser):
    """parser and every subparser below it, each with its options declared."""
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                sub.declare()
                yield from _parsers(sub)


def test_every_option_of_every_command_has_help():
    parsers = list(_parsers(build_parser()))
    assert len(parsers) == 1 + len(COMMANDS) + len(BENCHMARKS)
    missing = []
    for parser in parsers:
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                missing += [f"{parser.prog} {a.dest}" for a in action._choices_actions if not a.help]
            if not isinstance(action, argparse._HelpAction) and action.help in (None, "", argparse.SUPPRESS):
                missing.append(f"{parser.prog} {'/'.join(action.option_strings) or action.dest}")
    assert missing == []


def test_version_is_the_installed_package_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out == f"rest2rest {version('rest2rest')}\n"


@pytest.mark.parametrize("option", ["--help", "--version"])
def test_help_and_version_import_neither_numpy_nor_pandas(option):
    code = (f"import sys\nfrom rest2rest.cli import main\ntry:\n    main([{option!r}])\nexcept SystemExit as e:\n"
            "    assert e.code == 0, e.code\nprint(sorted({'numpy', 'pandas'} & set(sys.modules)))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[-1] == "[]"


def _defaults(*argv) -> argparse.Namespace:
    return build_parser().parse_args([str(a) for a in argv])


def test_defaults_are_those_of_the_dataclasses_they_fill():
    from dataclasses import fields

    from rest2rest.design.spec import DesignSpec
    from rest2rest.encoder import COUNTS_PER_REV
    from rest2rest.identification.excitation import Imperfections
    from rest2rest.trials.batch import SETTLE
    from rest2rest.trials.rig import RigSettings
    from rest2rest.trials.spread import Spread

    spec = {f.name: f.default for f in fields(DesignSpec)}
    args = _defaults("design", "--plant", "p.yaml", *DESIGN, "--out", "d.parquet")
    assert (args.epsilon, args.objective, args.max_tf) == (spec["epsilon"], spec["objective"], spec["max_tf"])
    spread = Spread()
    args = _defaults("trials", "--backend", "sim", "--plant", "p", "--profile", "d", "--count", 1, "--out", "o")
    assert args.settle == SETTLE
    assert (args.friction_drift, args.ripple_amplitude, args.ripple_sectors, args.encoder_counts, args.clock_scale,
            args.clock_jitter) == (spread.friction_drift, spread.ripple_amplitude, spread.ripple_sectors,
                                   spread.encoder_counts, spread.clock_scale, spread.clock_jitter)
    imp = Imperfections()
    args = _defaults("synth-logs", "--out", "logs")
    assert (args.ripple_amplitude, args.ripple_sectors, args.friction_drift, args.torque_offset,
            args.counts_per_rev) == (imp.ripple, imp.sectors, imp.drift, imp.offset, imp.counts_per_rev)
    assert _defaults("identify", "--logs", "logs", "--out", "p.parquet").counts_per_rev == COUNTS_PER_REV
    parser = dict((p.prog, p) for p in _parsers(build_parser()))["rest2rest trials"]
    rig_help = next(a.help for a in parser._actions if a.dest == "rig")
    # One key a line, each as typed: the defaults' lines read back give the defaults.
    lines = rig_help.split("\n")[1:]
    assert [line.split("=")[0].split(":")[0] for line in lines] == [f.name for f in fields(RigSettings)]
    typed = [line for line in lines if "=" in line and not line.startswith("port=")]
    assert RigSettings.from_pairs(["port=/dev/null", *typed]) == RigSettings(port="/dev/null")


def test_help_prints_defaults_as_typed_and_every_variant(capsys):
    from rest2rest.design.spec import VARIANTS

    with pytest.raises(SystemExit):
        main(["design", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "default k " in text and "default fc=0.05 k=0.1 " in text and "['" not in text
    start = text.rindex("--variant {")  # the option's help, after the usage line
    variant = text[start:text.index("--dt DT", start)]
    assert all(f"{v}:" in variant or f"{v}," in variant for v in VARIANTS), variant


def test_ctrl_c_is_one_line_and_exit_130(plant_yaml, tmp_path, capsys, monkeypatch):
    import rest2rest.design.lp

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(rest2rest.design.lp, "design", interrupted)
    assert run_cli("design", "--plant", plant_yaml, *DESIGN, "--out", tmp_path / "d.parquet") == 130
    assert capsys.readouterr().err == "rest2rest design: interrupted\n"
    assert not (tmp_path / "d.parquet").exists()


def test_errors_of_a_benchmark_name_it(capsys, tmp_path):
    assert main(["bench", "startup", "--runs", "0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rest2rest bench startup: error:") and err.count("\n") == 1
    assert main(["bench", "startup", "--root", str(tmp_path), "--out", str(tmp_path / "s.md")]) == 2
    assert capsys.readouterr().err == (f"rest2rest bench startup: error: bench startup: {tmp_path} is not a rest2rest "
                                       "checkout (no Snakefile, workflow, config, profiles, data)\n")
    assert not (tmp_path / "s.md").exists()
