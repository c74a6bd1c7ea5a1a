"""The report page: contents, identical bytes, bad input, and every figure loading in headless Chromium."""

import html
import json
import re
import shutil
import subprocess

import pytest

from rest2rest import artefacts, report, statistics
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
    assert text.count('<img alt="') == text.count("<figcaption>") == len(figures) == 5
    for path in [*files, *figures]:  # the sha256 of every artefact and every figure, once
        assert text.count(artefacts.file_hash(path)) == 1, path
    paper = artefacts.read(root / "paper.parquet", "paper_claims").frame
    assert text.count('class="holds">holds') == paper["holds"].sum()
    assert text.count('class="fails">does not hold') == (~paper["holds"]).sum()
    assert f"{paper['holds'].sum()} of 8 claims hold" in text
    assert "true states (simulator)" in text and "encoders (what a rig sees)" in text
    # The provenance is collapsed, and each config value is listed once with the stages that used it.
    provenance = text[text.index("<h2>Provenance</h2>"):]
    assert provenance.startswith("<h2>Provenance</h2><details>") and provenance.count("</details>") == 1
    assert provenance.count(">statistics.rest_band<") == 1 and ">0.02</td>" in provenance
    assert provenance.count(">statistics.bootstrap.samples<") == 1 and ">500</td>" in provenance
    assert provenance.count(">design.variant<") == 2  # one row per value: nonrobust, robust
    assert not re.search(r"20\d\d-\d\d-\d\d", text)  # no timestamps
    # Human column names and units, no raw column names in the comparison and the statistics.
    assert "robust - nonrobust [95 % CI]" in text and "peak spring torque (mean across trials), N m" in text
    assert "residual_energy" not in text[:text.index("<h2>Figures</h2>")]


def test_number_format_keeps_significant_digits():
    assert [report.num(x) for x in (0.6, 0.575, 115, 1.0, 0.0021330, -19.734, 3.2e-15, float("nan"), 12345.6, True)] == [
        "0.600", "0.575", "115", "1.00", "0.00213", "-19.7", "3.20e-15", "n/a", "12346", "yes"]
    assert report.num(0.0021330, 4) == "0.002133"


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


# Injected into a copy of the page: opens every <details>, then measures the page at the window's width.
LAYOUT_SCRIPT = """<script>
window.addEventListener('load', function () {
  document.querySelectorAll('details').forEach(function (d) { d.open = true; });
  var width = document.documentElement.clientWidth;
  var wide = Array.from(document.querySelectorAll('body *')).filter(function (e) {
    return e.getBoundingClientRect().right > width + 0.5; }).map(function (e) { return e.tagName; });
  var figures = Array.from(document.querySelectorAll('figure'));
  var tables = Array.from(document.querySelectorAll('table'));
  document.body.dataset.layout = JSON.stringify({
    width: width, scroll_width: document.documentElement.scrollWidth, wide: wide.slice(0, 5),
    figures: figures.length,
    uncaptioned: figures.filter(function (f) { var c = f.querySelector('figcaption');
      return !(c && c.textContent.trim().length > 40); }).length,
    loose_images: Array.from(document.images).filter(function (i) { return !i.closest('figure'); }).length,
    shrunk_images: Array.from(document.images).filter(function (i) {
      return i.clientWidth < 0.75 * Math.min(i.naturalWidth, width); }).length,
    tables: tables.length,
    headless_tables: tables.filter(function (t) { var r = t.rows[0];
      return !(t.tHead && r && r.cells.length && Array.from(r.cells).every(function (c) { return c.tagName === 'TH'; }));
    }).length});
});
</script>"""


def chromium_dom(page, tmp_path, width=1400) -> str:
    """The DOM of a page after load in headless Chromium at the given window width."""
    chromium = shutil.which("chromium")
    assert chromium, "chromium not found: apt-get update && apt-get install -y chromium"
    proc = subprocess.run([chromium, *CHROMIUM_FLAGS, "--hide-scrollbars", f"--window-size={width},1000",
                           f"--user-data-dir={tmp_path / 'profile'}", "--dump-dom", page.as_uri()],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


def layout(page, tmp_path, width=1400) -> dict:
    """What LAYOUT_SCRIPT measures on a copy of the page in headless Chromium."""
    probe = tmp_path / "layout.html"
    probe.write_text(page.read_text().replace("</body>", LAYOUT_SCRIPT + "</body>"))
    found = re.search(r'data-layout="([^"]*)"', chromium_dom(probe, tmp_path, width))
    assert found, "the layout script did not run"
    return json.loads(html.unescape(found.group(1)))


def check_layout(page, tmp_path, figures: int) -> None:
    """At 1400 px: nothing wider than the window (every <details> open), every figure captioned and
    shown at a readable size, every table with a header row."""
    got = layout(page, tmp_path)
    assert got["width"] == 1400 and got["scroll_width"] <= got["width"] and not got["wide"], got
    assert got["figures"] == figures and got["uncaptioned"] == 0 and got["loose_images"] == 0, got
    assert got["shrunk_images"] == 0, got
    assert got["tables"] > 5 and got["headless_tables"] == 0, got


def test_every_figure_loads_in_headless_chromium(run, tmp_path):
    """Needs the Debian package chromium (apt-get install -y chromium): not skipped when it is missing."""
    _, _, figures, page = run
    assert f'data-figures="ok {len(figures)}"' in chromium_dom(page, tmp_path)


def test_the_page_fits_1400_px_with_captions_and_table_headers(run, tmp_path):
    _, _, figures, page = run
    check_layout(page, tmp_path, len(figures))
