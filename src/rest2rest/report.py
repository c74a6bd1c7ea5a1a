"""The run's report: one self-contained HTML page (reports/index.html) built from the artefacts.

Everything on the page comes from the artefacts and figures handed in: the provenance each
stage recorded (package version, the config subset it used, its inputs' hashes), the designs'
key numbers, the statistics, the paper-vs-this-run table and the figures, embedded as base64
PNG.  No timestamps or paths outside the run, so the same inputs give the same bytes.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

import pandas as pd
import yaml

from . import artefacts
from .errors import Rest2restError
from .design.spec import VARIANTS
from .plant import TABLE1

# Order of the stages on the page, with the heading each kind gets in the provenance table.
KIND_ORDER = ("plant", "design", "trials", "position_stats", "outliers", "trial_stats", "spring_stats",
              "comparison", "paper_claims", "sensitivity_curves", "sensitivity_map", "insensitivity", "pareto")
DESIGN_FIGURES = ("N", "dt", "tf", "rigid_body_tf", "umax", "xf", "epsilon", "objective", "status",
                  "terminal_position_residual", "terminal_velocity_residual", "terminal_sensitivity_residual",
                  "min_w1_samples", "min_w1_between", "reverses_between_samples", "max_spring_torque", "lp_solves")
TRIAL_FIGURES = (("err1_pct", "% of xf"), ("err2_pct", "% of xf"), ("th1_ss", "rad"), ("th2_ss", "rad"),
                 ("residual_energy", "J"), ("residual_energy_true", "J"), ("residual_vibration", "rad"),
                 ("time_to_rest", "s"), ("w1_sign_changes", "-"), ("w1_sign_changes_true", "-"),
                 ("max_spring_torque", "N m"))
# Table 1 of Kased & Singh (2010), method.md; beta is not in it.
CAPTIONS = {
    "identification_residuals": "Identification fit residuals: per pulse log, the encoder angles simulated on the "
                                "identified plant minus the measured ones, counts.",
    "input_profiles": "Fig. 4 equivalent: the LP input profiles u(t), N m; Umax, fs and the design tf marked.",
    "extreme_trials": "Figs. 5-6 equivalent: per design and disk, the trials with the largest (solid) and smallest "
                      "(dashed) |steady-state error|, encoder positions in rad.",
    "positions": "Figs. 7-8 equivalent: box plots of each disk's position across the trials (box: quartiles, "
                 "whiskers: most extreme sample within 1.5 IQR, red dots: outliers), mean, max and min curves; "
                 "inset: every sample of the first 0.2 s.",
    "spring_torque": "Figs. 9-10 equivalent: max (solid) and mean (dashed) |spring torque| k |th1 - th2| across "
                     "the trials, N m, each design's tf marked.",
    "sensitivity_curves": "How each design degrades with one model error (exact simulator, from rest): disk 1's "
                          "final error (% of xf) and the residual vibration energy (J) against the relative error "
                          "of one parameter; the tolerances shaded.",
    "sensitivity_map": "Disk 1's final error (% of xf) with two model errors at once; the tolerance band bold.",
}
# Why friction error moves the stop point (stated when this run finds fc dominant).
WHY_FRICTION = ("With positive pulses only, friction alone brings the structure to rest: by momentum balance "
                "the impulse of any profile is fc tf, and while both disks coast the stopping distance scales "
                "with 1/fc, so an error in fc moves the stop point nearly in proportion. No design here "
                "constrains that: the robust LP zeroes the terminal sensitivity to k only, and an fc error "
                "also changes when disk 1 sticks, which the designs' sliding model does not see.")
# Sets data-figures on <body> once every image has decoded: the headless-browser test reads it.
CHECK_SCRIPT = """<script>
window.addEventListener('load', function () {
  var imgs = Array.from(document.images);
  var bad = imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); }).map(function (i) { return i.alt; });
  document.body.dataset.figures = bad.length ? 'broken: ' + bad.join(', ') : 'ok ' + imgs.length;
});
</script>"""
STYLE = """<style>
body { font-family: sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: right; }
th { background: #f3f3f3; } td.text, th.text { text-align: left; }
td.holds { background: #dff0d8; } td.fails { background: #f2dede; }
figure { margin: 1em 0 2em; } figure img { max-width: 100%; border: 1px solid #eee; }
pre { background: #f7f7f7; padding: 0.7em; font-size: 0.8em; overflow-x: auto; }
</style>"""


def _e(value) -> str:
    return html.escape(str(value))


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return "n/a" if value != value else f"{value:.4g}"
    return str(value)


def html_table(frame: pd.DataFrame) -> str:
    """A DataFrame as an HTML table: numbers right-aligned with 4 significant digits, text left."""
    head = "".join(f'<th class="{"text" if frame[c].dtype == object else ""}">{_e(c)}</th>' for c in frame.columns)
    rows = []
    for _, row in frame.iterrows():
        cells = []
        for c in frame.columns:
            v = row[c]
            cls = "text" if isinstance(v, str) else ""
            if c == "holds":
                cls, v = ("holds", "holds") if v else ("fails", "does not hold")
            cells.append(f'<td class="{cls}">{_e(_fmt(v))}</td>')
        rows.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(rows)}</table>"


def load(paths) -> list[tuple[Path, artefacts.Artefact]]:
    """Every artefact, sorted by stage, variant and name; refuses a file that is not one."""
    loaded = [(Path(p), artefacts.read(p)) for p in paths]
    unknown = [str(p) for p, a in loaded if a.kind not in KIND_ORDER]
    if unknown:
        raise Rest2restError(f"{unknown[0]}: the report does not know artefacts of this kind")
    return sorted(loaded, key=lambda pa: (KIND_ORDER.index(pa[1].kind), str(pa[1].meta.get("variant", "")), pa[0].name))


def _one(loaded, kind: str) -> dict[str, artefacts.Artefact]:
    """Artefacts of one kind by variant; refuses a variant given twice or, for per-variant kinds, missing."""
    found: dict[str, artefacts.Artefact] = {}
    for path, art in loaded:
        if art.kind == kind:
            key = art.meta.get("variant", kind)
            if key in found:
                raise Rest2restError(f"{path}: a second {kind} artefact of {key}")
            found[key] = art
    return found


def provenance_section(loaded) -> str:
    versions = sorted({a.provenance["package_version"] for _, a in loaded})
    configs = {str(path): art.provenance["config"] for path, art in loaded}  # per artefact: no merging
    rows = pd.DataFrame([{"file": str(p), "kind": a.kind, "schema": a.schema_version,
                          "sha256": artefacts.file_hash(p)} for p, a in loaded])
    return ("<h2>Provenance</h2>"
            f"<p>rest2rest package version: {_e(', '.join(versions))}</p>"
            "<h3>Configuration each artefact's stage used (from its provenance)</h3>"
            f"<pre>{_e(yaml.safe_dump(configs, sort_keys=True))}</pre>"
            "<h3>Artefacts</h3>" + html_table(rows))


def design_section(designs: dict[str, artefacts.Artefact]) -> str:
    rows = [{"variant": v, **{k: designs[v].meta.get(k, float("nan")) for k in DESIGN_FIGURES}} for v in sorted(designs)]
    plants = {v: designs[v].meta["plant"] for v in sorted(designs)}
    return ("<h2>Designs</h2><p>Times in s, torques in N m, angles in rad, velocities in rad/s.</p>"
            + html_table(pd.DataFrame(rows).set_index("variant").T.reset_index(names="figure"))
            + "<h3>Nominal plant each design used</h3>"
            + html_table(pd.DataFrame(plants).reset_index(names="parameter")))


def plant_section(plants: dict[str, artefacts.Artefact]) -> str:
    """The plant the designs used, with its standard errors and 95 % intervals, beside Table 1."""
    parts = []
    for art in plants.values():
        f = art.frame.copy()
        table1 = [getattr(TABLE1, n) if n != "beta" else float("nan") for n in f["name"]]  # beta is not in Table 1
        f.insert(1, "Table 1", table1)
        f["vs Table 1 (%)"] = 100.0 * (f["estimate"] / f["Table 1"] - 1.0)
        source = art.meta.get("source", "nominal")
        if source == "identified":
            m = art.meta
            note = (f"Identified from {len(m['logs'])} encoder logs ({_e(', '.join(m['logs']))}) at "
                    f"{m['counts_per_rev']} counts/rev; torque offset u0 = {m['u0']:.4g} +- {m['u0_std_error']:.2g} N m; "
                    f"fs of each breakaway log (N m): "
                    f"{_e(', '.join(f'{k} {v:.4g}' for k, v in sorted(m['breakaway_fs'].items())))}; rms fit residual "
                    f"(counts): {_e(', '.join(f'{k} {v:.3g}' for k, v in sorted(m['rms_residual_counts'].items())))}.")
        else:
            note = "The nominal plant of config.yaml (plant:), no uncertainty stated."
        parts.append(f"<h2>Plant ({_e(source)})</h2><p>{note}</p>" + html_table(f))
    return "".join(parts)


def batch_section(batches: dict[str, artefacts.Artefact]) -> str:
    """The batches' settings; for rig batches also their late ticks and every failed attempt."""
    keys = ("backend", "count", "seed", "settle", "dt", "N", "tf", "samples_per_trial")
    rows = [{"variant": v, **{k: batches[v].meta.get(k) for k in keys}} for v in sorted(batches)]
    html = "<h2>Trial batches</h2>" + html_table(pd.DataFrame(rows))
    rig = {v: a for v, a in sorted(batches.items()) if a.meta.get("backend") == "rig"}
    if rig:
        late = [{"variant": v, "late ticks": int(a.frame["late"].sum()), "failed attempts": len(a.meta["failures"])}
                for v, a in rig.items()]
        html += "<p>Rig batches: ticks sent late, and attempts that failed (each was run again).</p>" + html_table(pd.DataFrame(late))
        failed = [{"variant": v, **f} for v, a in rig.items() for f in a.meta["failures"]]
        if failed:
            html += "<p>Failed attempts:</p>" + html_table(pd.DataFrame(failed))
    return html


def statistics_section(trial_stats: dict[str, artefacts.Artefact], positions: dict[str, artefacts.Artefact]) -> str:
    parts = ["<h2>Statistics of each batch</h2>"]
    for v in sorted(trial_stats):
        art = trial_stats[v]
        m, f = art.meta, art.frame
        summary = pd.DataFrame([{"figure": c, "unit": u, "min": f[c].min(), "median": f[c].median(), "max": f[c].max(),
                                 "trials counted": int(f[c].notna().sum())} for c, u in TRIAL_FIGURES])
        ext = ", ".join(f"{d}: worst trial {e['worst']}, best trial {e['best']}" for d, e in sorted(m["extreme_trials"].items()))
        left = m["not_at_rest"]
        parts.append(
            f"<h3>{_e(v)}: {m['count']} trials</h3>"
            f"<p>Every trial enters every statistic. Steady state: mean over the record's last ringing period "
            f"{m['steady_window']:.3f} s. Extreme trials by |steady-state error|: {_e(ext)}.</p>"
            f"<p>Left out of the time-to-rest figure (not within {m['rest_band']:g} rad of the steady state by the "
            f"record's end, stated as n/a): {_e(', '.join(map(str, left)) if left else 'none')}.</p>"
            + html_table(summary))
        if v in positions:
            p = positions[v].frame
            tf, end = positions[v].meta["tf"], p["t"].max()
            at = p[(p["t"] - tf).abs().lt(1e-9) | (p["t"] - end).abs().lt(1e-9)]
            parts.append("<p>Box statistics of the positions (rad) at tf and at the record's end:</p>" + html_table(at))
        parts.append(f"<details><summary>every trial of {_e(v)}</summary>{html_table(f)}</details>")
    return "".join(parts)


def _slopes(curves: pd.DataFrame) -> pd.DataFrame:
    """Per (design, parameter): the final-error slope at e = 0, % of xf per % of error (central
    difference over the grid's neighbours of e = 0)."""
    rows = []
    for (design, parameter), g in curves.groupby(["design", "parameter"], sort=False):
        g = g.sort_values("rel_error")
        i = int(g["rel_error"].abs().to_numpy().argmin())
        e, f = g["rel_error"].to_numpy(), g["th1_final_err_pct"].to_numpy()
        rows.append({"design": design, "parameter": parameter,
                     "slope": (f[i + 1] - f[i - 1]) / (100.0 * (e[i + 1] - e[i - 1]))})
    return pd.DataFrame(rows)


def robustness_section(curves: dict[str, artefacts.Artefact], widths: dict[str, artefacts.Artefact]) -> str:
    """Each design's tf beside its insensitivity widths, and which parameter dominates the spread."""
    if not widths:
        return ""
    w = widths["insensitivity"].frame
    tol = widths["insensitivity"].meta["tolerance"]
    tf = w.drop_duplicates("design").set_index("design")[["N", "tf"]]
    tf = tf.loc[sorted(tf.index, key=lambda v: VARIANTS.index(v) if v in VARIANTS else len(VARIANTS))]
    table = tf.copy()
    if curves:
        c = curves["sensitivity_curves"].frame
        at_zero = c[c["rel_error"] == 0.0].drop_duplicates("design").set_index("design")
        table["final error at zero error (% of xf)"] = at_zero["th1_final_err_pct"]
        table["residual vibration energy at zero error (J)"] = at_zero["residual_vibration_energy"]
    if "nonrobust" in tf.index:
        table["time penalty over nonrobust (%)"] = 100.0 * (tf["tf"] / tf.loc["nonrobust", "tf"] - 1.0)
    for row in w.itertuples(index=False):
        table.loc[row.design, f"{row.parameter} (%)"] = (
            "n/a" if row.width_low != row.width_low else
            f"{100 * row.width_low:+.0f}{'<' if row.low_at_edge else ''} .. {100 * row.width_high:+.0f}"
            f"{'>' if row.high_at_edge else ''}")
    html = ("<h2>Robustness to model error</h2>"
            f"<p>Insensitivity: the widest interval of relative error in one parameter, containing 0, over which "
            f"disk 1's final error stays within {tol['position_pct']:g} % of xf and the residual vibration energy "
            f"within {tol['energy']:g} J (exact simulator, from rest, the model plant with that one parameter in "
            f"error; fs scales with fc). n/a: already outside the tolerances at zero error, on the model plant itself: "
            "the columns at zero error say by how much (the LP designs' model has no damping beta; the baselines' "
            "rigid body has no spring); &lt; or &gt;: the interval "
            "reaches the grid's edge and may extend further.</p>"
            + html_table(table.reset_index(names="design")))
    if curves:
        slopes = _slopes(curves["sensitivity_curves"].frame)
        pivot = slopes.pivot(index="parameter", columns="design", values="slope")
        ranked = pivot.abs().mean(axis=1).sort_values(ascending=False)
        top, second = ranked.index[0], ranked.index[1] if len(ranked) > 1 else None
        per = ", ".join(f"{pivot.loc[top, d]:+.2f} ({_e(d)})" for d in pivot.columns)
        html += (f"<p><b>{_e(top)} dominates the spread in this run</b>: a 1 % error in {_e(top)} moves disk 1's "
                 f"final position by {per} % of xf"
                 + (f", against {ranked.iloc[1]:.2f} % (mean over the designs) for {_e(second)}, the next" if second else "")
                 + f". {WHY_FRICTION if top == 'fc' else ''}</p>"
                 "<p>Final-error slope at zero error, % of xf per % of parameter error:</p>"
                 + html_table(pivot.reset_index()))
    return html


def figure_html(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode()
    caption = next((c for key, c in CAPTIONS.items() if path.stem.startswith(key)), path.stem)
    return (f'<figure><img alt="{_e(path.stem)}" src="data:image/png;base64,{data}">'
            f"<figcaption><b>{_e(path.stem)}</b>: {_e(caption)}</figcaption></figure>")


def render(artefact_paths, figure_paths) -> str:
    """The report page as a string."""
    loaded = load(artefact_paths)
    figures = [Path(p) for p in figure_paths]
    for path in figures:
        if path.suffix != ".png" or not path.is_file():
            raise Rest2restError(f"{path}: not a .png figure file")
    comparison, paper = _one(loaded, "comparison"), _one(loaded, "paper_claims")
    body = ["<h1>rest2rest: rest-to-rest LP designs, trial statistics and the paper</h1>",
            "<p>Reproduction of Kased &amp; Singh (ASME J. Vib. Acoust. 132, 2010) on the two-mass torsional "
            "oscillator. SI units: rad, s, N m, J.</p>"]
    if paper:
        body.append("<h2>The paper against this run</h2>" + html_table(paper["paper_claims"].frame))
    if comparison:
        c = comparison["comparison"]
        body.append(f"<h2>Robust minus nonrobust</h2><p>Bootstrap 95 % percentile CIs, {c.meta['samples']} resamples "
                    f"of the trials of each batch, seed {c.meta['seed']}.</p>" + html_table(c.frame))
    body.append(plant_section(_one(loaded, "plant")))
    body.append(design_section(_one(loaded, "design")))
    body.append(batch_section(_one(loaded, "trials")))
    body.append(statistics_section(_one(loaded, "trial_stats"), _one(loaded, "position_stats")))
    body.append(robustness_section(_one(loaded, "sensitivity_curves"), _one(loaded, "insensitivity")))
    body.append("<h2>Figures</h2>" + "".join(figure_html(p) for p in figures))
    body.append(provenance_section(loaded))
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>rest2rest report</title>"
            f"{STYLE}</head><body>{''.join(body)}{CHECK_SCRIPT}</body></html>\n")


def write_report(artefact_paths, figure_paths, out) -> None:
    """`rest2rest report`: render and write the page atomically."""
    page = render(artefact_paths, figure_paths)
    with artefacts.atomic_path(out) as tmp:
        Path(tmp).write_text(page, encoding="utf-8")

