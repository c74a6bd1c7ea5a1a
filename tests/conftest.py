"""Shared fixtures and helpers: the paper's Table 1 plant and a nominal plant file; the CLI run in
process with its stderr; a copy of the workflow files and Snakemake run in it."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from rest2rest.bench.workflow import WORKFLOW_FILES  # what a user's fresh clone runs the workflow from
from rest2rest.cli import main
from rest2rest.plant import TABLE1 as TABLE1_PLANT, Plant

ROOT = Path(__file__).resolve().parents[1]

# The analytic cases take beta = 0 (Table 1 does not give it).
TABLE1 = {**TABLE1_PLANT.as_dict(), "beta": 0.0}


@pytest.fixture
def table1() -> Plant:
    return Plant(**TABLE1)


@pytest.fixture
def plant_yaml(tmp_path):
    path = tmp_path / "plant.yaml"
    path.write_text(yaml.safe_dump(TABLE1))
    return path


def cli(capsys, *args) -> tuple[int, str]:
    """`rest2rest ARGS` in this process: its exit code and what it wrote to stderr."""
    code = main([str(a) for a in args])
    return code, capsys.readouterr().err


def copy_workflow(target: Path, source: Path = ROOT, items: tuple[str, ...] = WORKFLOW_FILES) -> Path:
    """The workflow files of source copied into target (an existing directory), which is returned."""
    for item in items:
        path = source / item
        (shutil.copytree if path.is_dir() else shutil.copy)(path, target / item)
    return target


def snakemake(workdir: Path, *args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    """The venv's Snakemake in workdir, its output captured as text."""
    return subprocess.run([str(Path(sys.executable).parent / "snakemake"), *args], cwd=workdir, env=env,
                          capture_output=True, text=True)
