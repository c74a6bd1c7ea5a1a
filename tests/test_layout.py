"""The package's architecture: no import cycle, and each shared fact defined in one place."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from rest2rest.plant import TABLE1

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "rest2rest"


def _module(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, modules: set[str]) -> set[str]:
    """The package modules `path` imports anywhere (top level or inside functions)."""
    name = _module(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package
            for _ in range(node.level - 1):
                base = base.rpartition(".")[0]
            stem = f"{base}.{node.module}" if node.level and node.module else (node.module if not node.level else base)
            # `from . import x` imports the submodule x when there is one
            targets = [f"{stem}.{a.name}" if f"{stem}.{a.name}" in modules else stem for a in node.names]
        else:
            continue
        found |= {t for t in targets if t in modules and t != name}
    return found


def import_graph() -> dict[str, set[str]]:
    paths = sorted(PACKAGE.rglob("*.py"))
    modules = {_module(p) for p in paths}
    return {_module(p): _imports(p, modules) for p in paths}


def test_the_graph_reader_sees_relative_and_nested_imports():
    graph = import_graph()
    assert "rest2rest.trials.batch" in graph["rest2rest.trials.rig.trials"]  # from ..batch import ...
    assert "rest2rest.artefacts" in graph["rest2rest.trials.rig.trials"]  # from ... import artefacts
    assert "rest2rest.trials.rig.link" in graph["rest2rest.trials.rig"]  # from . import link, in the package's __init__
    assert "rest2rest.design.lp" in graph["rest2rest.cli"]  # inside a handler


def test_no_import_cycle_in_the_package():
    graph = import_graph()
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle = path[path.index(nxt):] + [nxt] if nxt in path else [node, nxt]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])


def _source_lines(pattern: str) -> list[str]:
    rx = re.compile(pattern)
    return [f"{p.relative_to(PACKAGE)}:{i}" for p in sorted(PACKAGE.rglob("*.py"))
            for i, line in enumerate(p.read_text().splitlines(), 1) if rx.search(line.split("#")[0])]


def test_the_encoder_resolution_and_the_variants_are_written_once():
    assert _source_lines(r"\b8192\b") == ["encoder.py:12"]
    assert _variant_lists() == ["design/spec.py:" + str(_line_of("design/spec.py", "LP_VARIANTS = ")),
                                "design/spec.py:" + str(_line_of("design/spec.py", "BASELINES = "))]


def _variant_lists() -> list[str]:
    """Where a tuple, list or set literal names two or more design variants."""
    from rest2rest.design.spec import VARIANTS

    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
                names = [e.value for e in node.elts if isinstance(e, ast.Constant) and e.value in VARIANTS]
                if len(names) >= 2:
                    found.append(f"{path.relative_to(PACKAGE)}:{node.lineno}")
    return found


def _line_of(name: str, text: str) -> int:
    """The line of file `name` (in the package) where `text` first stands in code."""
    lines = (PACKAGE / name).read_text().splitlines()
    return next(i for i, line in enumerate(lines, 1) if text in line.split("#")[0] and not line.lstrip().startswith('"'))


def test_table1_is_defined_once_and_the_shipped_config_uses_it():
    assert _source_lines(r"0\.00214") == ["plant.py:" + str(_line_of("plant.py", "TABLE1 = "))]
    config = yaml.safe_load((ROOT / "config" / "config.yaml").read_text())
    assert config["plant"] == TABLE1.as_dict()


HEAVY = ("pandas", "scipy", "highspy", "matplotlib")  # what the config check and --help must not load


@pytest.mark.parametrize("code", [
    # What every Snakemake start runs (workflow/rules/common.smk): the shipped config checked in full.
    "from rest2rest import yamlio\nfrom rest2rest.config import validate_config\n"
    f"path = {str(ROOT / 'config' / 'config.yaml')!r}\n"
    "validate_config(yamlio.load(open(path).read(), path), "
    f"{str(ROOT / 'workflow' / 'schemas' / 'config.schema.yaml')!r})",
    "from rest2rest.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit as e:\n    assert e.code == 0, e.code",
])
def test_the_config_check_and_help_load_no_heavy_library(code):
    """In a fresh interpreter: neither path imports pandas, scipy, highspy nor matplotlib, which the
    stages themselves need (the light classes the config check reads live in checks.py)."""
    probe = f"import sys\n{code}\nprint(sorted({{m.split('.')[0] for m in sys.modules}} & {set(HEAVY)!r}))"
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[-1] == "[]"
