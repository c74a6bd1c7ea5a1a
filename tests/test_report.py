"""The report page: contents, identical bytes, bad input, and every figure loading in headless Chromium."""

import re
import shutil
import subprocess

import pytest

from rest2rest import artefacts, statistics
from rest2rest.cli import main
from test_statistics import make_batches

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def run_cli(*args) -> int:
    return main([str(a) for a in args])


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A small run made with the CLI, as the workflow does it: its artefacts and figures."""
    root = tmp_path_factory.mktemp("report")
    batches = make_batches(root, count=6)
    files, stats = [], {}
    for variant, (design, trials) in batches.items():
        out = root / "stats" / variant
        assert run_cli("statistics", "--trials", trials, "--design", design, "--out-dir", out) == 0
        stats[variant] = out
        files += [design, trials, *(out / f"{t}.parquet" for t in ("positions", "outliers", "trials", "spring"))]
    files += [root / "comparison.parquet", root / "paper.parquet"]
    assert run_cli("compare", "--stats", *(stats[v] / "trials.parquet" for v in statistics.LP_VARIANTS),
                   "--samples", 500, "--out", files[-2], "--paper", files[-1]) == 0
    fig = root / "figures"
    assert run_cli("plot-profiles", "--designs", *(batches[v][0] for v in statistics.LP_VARIANTS),
                   "--out", fig / "input_profiles.png") == 0
    assert run_cli("plot-extremes", "--trials", *(batches[v][1] for v in statistics.LP_VARIANTS),
                   "--stats", *(stats[v] / "trials.parquet" for v in statistics.LP_VARIANTS),
                   "--out", fig / "extreme_trials.png") == 0
    for v in statistics.LP_VARIANTS:
        assert run_cli("plot-positions", "--positions", stats[v] / "positions.parquet", "--outliers",
                       stats[v] / "outliers.parquet", "--out", fig / f"positions_{v}.png") == 0
    assert run_cli("plot-spring", "--spring", *(stats[v] / "spring.parquet" for v in statistics.LP_VARIANTS),
                   "--out", fig / "spring_torque.png") == 0
    figures = sorted(fig.glob("*.png"))
    page = root / "index.html"
    assert run_cli("report", "--artefacts", *files, "--figures", *figures, "--out", page) == 0
    return root, files, figures, page


def test_report_holds_every_section_figure_and_hash(run):
    root, files, figures, page = run
    text = page.read_text()
    for heading in ("The paper against this run", "Robust minus nonrobust", "Designs", "Trial batches",
                    "Statistics of each batch", "Figures", "Provenance"):
        assert f"<h2>{heading}</h2>" in text
    assert text.count('<img alt="') == len(figures) == 5
    for path in files:
        assert artefacts.file_hash(path) in text
    paper = artefacts.read(root / "paper.parquet", "paper_claims").frame
    assert text.count('class="holds">holds') == paper["holds"].sum()
    assert text.count('class="fails">does not hold') == (~paper["holds"]).sum()
    assert "rest_band: 0.02" in text and "samples: 500" in text  # the config the stages used
    assert not re.search(r"20\d\d-\d\d-\d\d", text)  # no timestamps


def test_same_inputs_give_identical_bytes(run, tmp_path):
    _, files, figures, page = run
    again = tmp_path / "again.html"
    assert run_cli("report", "--artefacts", *files, "--figures", *figures, "--out", again) == 0
    assert again.read_bytes() == page.read_bytes()


def test_bad_report_input_is_one_line_error_and_no_page(run, tmp_path, capsys):
    root, files, figures, _ = run
    out = tmp_path / "index.html"
    assert run_cli("report", "--artefacts", *files, files[0], "--figures", *figures, "--out", out) == 2
    assert "a second design artefact of nonrobust" in capsys.readouterr().err
    assert run_cli("report", "--artefacts", *files, "--figures", files[0], "--out", out) == 2
    assert "not a .png figure file" in capsys.readouterr().err
    simulation = tmp_path / "sim.parquet"
    artefacts.write(simulation, "simulation", artefacts.read(files[1]).frame.head(), {}, {})
    assert run_cli("report", "--artefacts", simulation, "--figures", *figures, "--out", out) == 2
    err = capsys.readouterr().err
    assert "does not know artefacts of this kind" in err and err.count("\n") == 1
    assert not out.exists()


def test_figures_refuse_statistics_of_another_batch(run, tmp_path, capsys):
    root, files, _, _ = run
    stats = root / "stats"
    out = tmp_path / "f.png"
    assert run_cli("plot-positions", "--positions", stats / "robust/positions.parquet", "--outliers",
                   stats / "nonrobust/outliers.parquet", "--out", out) == 2
    assert "the outliers of another batch" in capsys.readouterr().err
    assert run_cli("plot-extremes", "--trials", files[1], "--stats", stats / "robust/trials.parquet", "--out", out) == 2
    assert "none of the trial statistics given was computed from this batch" in capsys.readouterr().err
    assert run_cli("plot-spring", "--spring", stats / "robust/spring.parquet", "--out", tmp_path / "f.svg") == 2
    assert "figures are written as .png" in capsys.readouterr().err
    assert not out.exists() and not (tmp_path / "f.svg").exists()


def test_every_figure_loads_in_headless_chromium(run, tmp_path):
    """Needs the Debian package chromium (apt-get install -y chromium): not skipped when it is missing."""
    chromium = shutil.which("chromium")
    assert chromium, "chromium not found: apt-get update && apt-get install -y chromium"
    _, _, figures, page = run
    proc = subprocess.run([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}", "--dump-dom",
                           page.as_uri()], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f'data-figures="ok {len(figures)}"' in proc.stdout
