"""The report page: contents, identical bytes, bad input, and every figure loading in headless Chromium."""

import html
import json
import re
import shutil
import subprocess

import pandas as pd
import pytest

from rest2rest import artefacts, report, statistics
from rest2rest import figures as report_figures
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
    assert "robust - nonrobust [95 % CI]" in text
    assert "peak spring torque of each trial, mean across trials, N m" in text
    assert "residual_energy" not in text[:text.index("<h2>Figures</h2>")]


def _tables(text: str) -> list[tuple[list[str], list[list[str]]]]:
    """Every table of a page: its header cells and its rows' cells, as text."""
    def cells(row: str, tag: str) -> list[str]:
        found = re.findall(rf"<{tag}[^>]*>(.*?)</{tag}>", row)
        return [html.unescape(re.sub(r"<[^>]+>", " ", c)).strip() for c in found]
    found = []
    for table in re.findall(r"<table>(.*?)</table>", text):
        head = cells(re.search(r"<thead>(.*?)</thead>", table).group(1), "th")
        found.append((head, [cells(r, "td") for r in re.findall(r"<tr>(.*?)</tr>", table.split("</thead>", 1)[1])]))
    return found


def test_integers_print_as_integers(run):
    """Trial ids, reversals, disks and outlier counts are counts: 1, not 1.00 (a row of ints and floats)."""
    frame = pd.DataFrame({"trial": [0, 1], "err, %": [1.5, -0.25], "reversals": pd.array([2, None], dtype="Int64")})
    assert _tables(report.html_table(frame))[0][1] == [["0", "1.50", "2"], ["1", "-0.250", "n/a"]]
    text = run[3].read_text()
    columns = {}
    for head, rows in _tables(text):
        for i, name in enumerate(head):
            columns.setdefault(name, []).extend(r[i] for r in rows)
    for name in ("trial", "reversals of disk 1", "reversals of disk 1 (true states)", "disk", "outliers", "trials",
                 "samples per trial", "N"):
        assert columns[name] and all(re.fullmatch(r"\d+", v) for v in columns[name]), (name, columns[name][:5])
    assert sorted(set(columns["trial"]), key=int) == [str(i) for i in range(6)]


def test_a_rig_batch_shows_no_seed():
    meta = {"backend": "rig", "count": 2, "seed": None, "settle": 1.0, "dt": 0.005, "N": 115, "tf": 0.575,
            "samples_per_trial": 316, "failures": [], "variant": "nonrobust"}
    text = report.batch_section({"nonrobust": artefacts.Artefact("trials", 1, pd.DataFrame({"late": [False, True]}),
                                                                 meta, {})})
    head, rows = _tables(text)[0]
    assert rows[0][head.index("seed")] == "n/a (rig)" and rows[0][head.index("trials")] == "2" and "None" not in text


ENERGY = re.compile(r"energy", re.I)
JOULE = re.compile(r"(?<![\w.])J(?![\w.])")  # J as a unit; not J1, mJ, or "ASME J. Vib."


def test_energy_is_in_mj_on_the_page_and_in_the_figures():
    """One unit per quantity: every energy on the page and in the figures is in mJ."""
    curves = pd.DataFrame([{"parameter": p, "design": d, "rel_error": e, "th1_final_err_pct": 10 * e,
                            "residual_vibration_energy": 2e-3 * (1 + e * e)}
                           for p in ("k", "fc") for d in ("nonrobust", "robust") for e in (-0.1, 0.0, 0.1)])
    fig = report_figures.sensitivity_curves(artefacts.Artefact(
        "sensitivity_curves", 1, curves, {"tolerance": {"position_pct": 5.0, "energy": 1e-3}}, {}))
    energy_axes = [ax for ax in fig.axes if ENERGY.search(ax.get_ylabel())]
    assert energy_axes and all("(mJ)" in ax.get_ylabel() for ax in energy_axes)
    plotted = energy_axes[0].get_lines()[1].get_ydata()  # after the zero-error line: nonrobust's curve in k
    assert list(plotted) == pytest.approx([2.02, 2.0, 2.02])  # mJ of 2.02e-3 J
    front = pd.DataFrame([{"design": d, "tf_factor": f, "N": 115, "tf": 0.575 * f, "bound_rad": 0.01,
                           "worst_th1_err_pct": 10.0 / f, "worst_residual_energy": 1e-3 * f, "not_stopped": 0}
                          for d, f in (("minimax", 1.0), ("minimax", 1.1), ("minimax", 1.2), ("nonrobust", 1.0))])
    fig = report_figures.pareto(artefacts.Artefact("pareto", 1, front, {"minimax": {"box": {"k": 0.1}},
                                                                        "check_points": 9}, {}))
    labels = [ax.get_ylabel() for ax in fig.axes if ENERGY.search(ax.get_ylabel())]
    assert labels == ["worst residual vibration energy (mJ)"]
    assert list(fig.axes[1].get_lines()[0].get_ydata()) == pytest.approx([1.0, 1.1, 1.2])
    texts = [report.CAPTIONS[k] for k in report.CAPTIONS] + [report.STYLE]
    for text in texts:
        for sentence in re.split(r"(?<=[.;:])\s", text):
            if ENERGY.search(sentence):
                assert not JOULE.search(sentence), sentence


def test_every_energy_on_the_report_is_in_mj(run):
    text = run[3].read_text()
    body = re.sub(r"<[^>]+>", " ", text[:text.index("<h2>Provenance</h2>")].split("<body>", 1)[1])
    body = re.sub(r"data:image/png;base64,\S+", "", body)
    assert ENERGY.search(body) and not JOULE.search(body), JOULE.search(body)
    for head, rows in _tables(text):
        for name in head:
            assert not ENERGY.search(name) or name.endswith("mJ"), name
        if "figure" in head and "unit" in head:
            for row in rows:
                if ENERGY.search(row[head.index("figure")]):
                    assert row[head.index("unit")] == "mJ", row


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
# A table or figure may be wider than the window inside its own scroll box (div.scroll, figure).
LAYOUT_SCRIPT = """<script>
window.addEventListener('load', function () {
  document.querySelectorAll('details').forEach(function (d) { d.open = true; });
  var width = document.documentElement.clientWidth;
  var wide = Array.from(document.querySelectorAll('body *')).filter(function (e) {
    return !(e.parentElement && e.parentElement.closest('div.scroll, figure'))
      && e.getBoundingClientRect().right > width + 0.5; }).map(function (e) { return e.tagName; });
  var figures = Array.from(document.querySelectorAll('figure'));
  var tables = Array.from(document.querySelectorAll('table'));
  var images = Array.from(document.images);
  document.body.dataset.layout = JSON.stringify({
    width: width, scroll_width: document.documentElement.scrollWidth, wide: wide.slice(0, 5),
    figures: figures.length,
    uncaptioned: figures.filter(function (f) { var c = f.querySelector('figcaption');
      return !(c && c.textContent.trim().length > 40); }).length,
    loose_images: images.filter(function (i) { return !i.closest('figure'); }).length,
    image_scale: Math.min.apply(null, images.map(function (i) { return i.clientWidth / i.naturalWidth; }).concat([1])),
    tables: tables.length,
    unboxed_tables: tables.filter(function (t) { return !t.parentElement.matches('div.scroll'); }).length,
    scrolling_tables: tables.filter(function (t) { var b = t.parentElement;
      return b.scrollWidth > b.clientWidth + 0.5; }).length,
    headless_tables: tables.filter(function (t) { var r = t.rows[0];
      return !(t.tHead && r && r.cells.length && Array.from(r.cells).every(function (c) { return c.tagName === 'TH'; }));
    }).length});
});
</script>"""
# The figures' smallest text (legends, annotations), pt at their dpi: shown at least this large.
SMALLEST_FIGURE_FONT_PT = 8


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


def check_layout(page, tmp_path, figures: int, width: int = 1400) -> dict:
    """At the window width (every <details> open): nothing wider than the window outside a table's or
    figure's own scroll box, every table in one, every figure captioned with its smallest text at
    8 pt or more, every table with a header row.  Returns the measures."""
    got = layout(page, tmp_path, width)
    assert got["width"] == width and got["scroll_width"] <= got["width"] and not got["wide"], got
    assert got["figures"] == figures and got["uncaptioned"] == 0 and got["loose_images"] == 0, got
    dpi = report_figures.STYLE["savefig.dpi"]
    assert SMALLEST_FIGURE_FONT_PT * dpi / 96 * got["image_scale"] >= 8 - 0.05, got  # CSS: 96 px per inch
    assert got["tables"] > 2 and got["unboxed_tables"] == 0 and got["headless_tables"] == 0, got
    return got


def test_every_figure_loads_in_headless_chromium(run, tmp_path):
    """Needs the Debian package chromium (apt-get install -y chromium): not skipped when it is missing."""
    _, _, figures, page = run
    assert f'data-figures="ok {len(figures)}"' in chromium_dom(page, tmp_path)


@pytest.mark.parametrize("width", [1400, 800])
def test_the_page_fits_the_window_with_captions_and_table_headers(run, tmp_path, width):
    _, _, figures, page = run
    got = check_layout(page, tmp_path, len(figures), width)
    if width == 1400:  # at the reading width no figure scrolls: each shows whole, at 8 pt or more
        assert got["image_scale"] <= 1.0 and got["wide"] == [], got


def _grid(variant: str, tf: float, floor: float, worst: list[float], changed: int = 0) -> artefacts.Artefact:
    """A hand-made 2 x 2 corrections grid: |error| worst[m] at one plant per number of corrections m."""
    rows = []
    for m, w in enumerate(worst):
        for i, (ek, efc) in enumerate(((-0.1, -0.05), (-0.1, 0.05), (0.1, -0.05), (0.1, 0.05))):
            moved = m == len(worst) - 1 and 0 < i <= changed
            rows.append({"e_k": ek, "e_fc": efc, "corrections": m, "total_time": tf * (1 + 1.5 * min(m, 1)),
                         "th1_err_pct": -w if i == 0 else (-w / 2 if moved else -w / 4)})
    meta = {"variant": variant, "tf": tf, "xf": 1.0, "box": {"fc": 0.05, "k": 0.1}, "points": 2,
            "correction": {"aim": 0.85, "estimator": "fc_k", "observe": 0.5, "variant": "auto", "moves": len(worst) - 1},
            "floor_pct": floor, "worst_pct": worst, "max_time": [tf * (1 + 1.5 * min(m, 1)) for m in range(len(worst))],
            "stopped": {"within": 3, "no correction move": 1}}
    return artefacts.Artefact("corrections", 1, pd.DataFrame(rows), meta, {})


def test_the_corrections_section_states_the_floor_each_design_and_what_measurement_bought():
    grids = {"nonrobust": _grid("nonrobust", 0.575, 7.24, [17.0, 0.52, 0.52]),
             "minimax": _grid("minimax", 0.635, 8.83, [9.78, 0.35, 0.35], changed=1)}
    text = html.unescape(re.sub(r"<[^>]+>", " ", report.corrections_section(grids)))
    assert "nonrobust 17 % open loop (floor 7.24 %), 0.52 % after one correction" in text
    assert "minimax 9.78 % open loop (floor 8.83 %), 0.35 % after one correction" in text
    assert "Open loop the best is minimax, 9.78 %, 10.8 % above its floor of 8.83 %" in text
    assert "no design's worst case exceeds 0.52 % of xf (within the 1 % target), below every design's floor" in text
    assert "at most 1.59 s, 2.76 times the nonrobust tf" in text
    assert "1 of the grids' 8 plants made a second correction" in text
    assert (f"{report.STOP_KINDS['within']}, 6 of 8; {report.STOP_KINDS['no correction move']}, 2 of 8") in text
    short = {"nonrobust": _grid("nonrobust", 0.575, 7.24, [17.0, 8.0])}
    text = html.unescape(re.sub(r"<[^>]+>", " ", report.corrections_section(short)))
    assert "exceeds 8 % of xf (above the 1 % target), not below every design's floor" in text
    assert "second correction" not in text
    assert report.corrections_section({}) == ""


def test_every_stop_reason_of_a_corrected_trial_has_its_words_on_the_page():
    from rest2rest.corrections import stop_kind
    from rest2rest.trials.moves import stop_reason

    reasons = [stop_reason(1e-4, 7.7e-4, 1), stop_reason(-0.01, 7.7e-4, 1), "all 2 correction move(s) made",
               "no correction move: design: no feasible robust design with tf <= design.max_tf = 0.54 s",
               "predicted error 0.002 rad is not below the remaining 0.001 rad",
               "disk 1 did not stick within 1.0 s after move 0"]
    assert [stop_kind(r) in report.STOP_KINDS for r in reasons] == [True] * len(reasons)
    assert len({stop_kind(r) for r in reasons}) == len(reasons)
