"""Shared fixtures and helpers: the paper's Table 1 plant and a nominal plant file; the CLI run in
process with its stderr; a copy of the workflow files and Snakemake run in it; the default config's
full run, made once for the whole session."""

import fcntl
import os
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


@pytest.fixture(scope="session")
def default_run(tmp_path_factory) -> Path:
    """The default config's full run (`snakemake --cores 2` in a fresh copy of the workflow files,
    PATH without the venv: the rules must not need it), made once for the whole session, whichever
    pytest-xdist workers ask for it (a lock file beside their temp dirs). Read it only: a test that
    changes a run copies this one first (copy_workflow(target, default_run))."""
    base = tmp_path_factory.getbasetemp()
    shared = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    root, done = shared / "default-run", shared / "default-run.done"
    with (shared / "default-run.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes: the other workers wait here
        if not done.exists():
            shutil.rmtree(root, ignore_errors=True)  # a run another worker failed
            root.mkdir()
            copy_workflow(root)
            venv = Path(sys.executable).parent.resolve()
            path = [d for d in os.environ["PATH"].split(os.pathsep) if d and Path(d).resolve() != venv]
            proc = snakemake(root, "--cores", "2", env={**os.environ, "PATH": os.pathsep.join(path)})
            assert proc.returncode == 0, proc.stderr[-3000:]
            done.touch()
    return root
