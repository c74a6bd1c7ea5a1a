"""The run's report: one self-contained HTML page (reports/index.html) built from the artefacts.

Everything on the page comes from the artefacts and figures handed in: the provenance each
stage recorded (package version, the config subset it used, its inputs' hashes), the designs'
key numbers, the statistics, the paper-vs-this-run table and the figures, embedded as base64
PNG.  No timestamps or paths outside the run, so the same inputs give the same bytes.

Page conventions: tables have a header row, human column names and units; numbers have 3
significant digits (4 for the plant parameters, whose estimates differ from Table 1 in the
fourth); the provenance is collapsed, each config value listed once with the stages that used it.
"""

from __future__ import annotations

import base64
import html
import math
import os
import re
from pathlib import Path
from urllib.parse import quote

import pandas as pd

from . import artefacts
from .design.spec import LP_VARIANTS, VARIANTS
from .errors import Rest2restError
from .plant import TABLE1, display_order
from .statistics import ENCODER, TRUE_STATES, has_true_states

# Order of the stages on the page, with the heading each kind gets in the provenance table.
KIND_ORDER = ("plant", "design", "trials", "position_stats", "outliers", "trial_stats", "spring_stats",
              "comparison", "paper_claims", "sensitivity_curves", "sensitivity_map", "insensitivity", "pareto",
              "corrections")
# The designs' figures (design metadata): name, unit.
DESIGN_FIGURES = (
    ("N", "samples N", "-"), ("dt", "sample period dt", "s"), ("tf", "final time tf = N dt", "s"),
    ("rigid_body_tf", "rigid-body bound on tf", "s"), ("umax", "largest torque Umax", "N m"),
    ("xf", "target xf", "rad"), ("epsilon", "margin epsilon", "N m, rad/s"), ("objective", "secondary objective", "-"),
    ("status", "solver status", "-"), ("terminal_position_residual", "terminal position residual", "rad"),
    ("terminal_velocity_residual", "terminal velocity residual", "rad/s"),
    ("terminal_sensitivity_residual", "terminal sensitivity residual (s2, s2')", "rad^2/(N m), per s"),
    ("min_w1_samples", "least w1 at the samples", "rad/s"), ("min_w1_between", "least w1 between samples", "rad/s"),
    ("reverses_between_samples", "disk 1 reverses between samples", "-"),
    ("max_spring_torque", "peak spring torque |k (th1 - th2)| predicted on the design model", "N m"),
    ("lp_solves", "LPs solved", "-"),
)
# The per-trial figures (trial_stats columns): name, unit, scale applied for display.
TRIAL_FIGURES = {
    "err1_pct": ("disk 1 steady-state error", "% of xf", 1.0),
    "err2_pct": ("disk 2 steady-state error", "% of xf", 1.0),
    "residual_energy": ("energy at tf", "mJ", 1e3),
    "residual_vibration": ("disk 2 residual vibration after tf", "mrad", 1e3),
    "max_spring_torque": ("peak spring torque of the trial (max over t)", "N m", 1.0),
    "w1_sign_changes": ("reversals of disk 1", "-", 1.0),
    "time_to_rest": ("time to rest", "s", 1.0),
    "ringing_at_end": ("disk 2 ringing in the last period", "mrad", 1e3),
}
# A corrected batch's per-trial figures (statistics.correction_table), shown when every batch has them.
CORRECTED_FIGURES = {
    "err1_move0_pct": ("disk 1's landing after the first move", "% of xf", 1.0),
    "moves_used": ("corrections made", "-", 1.0),
    "total_time": ("total time to disk 1's last stick", "s", 1.0),
}
# The compared figures (statistics.COMPARED): name, display unit, scale from the artefact's unit.
COMPARED_NAMES = {
    "steady_state_error_spread": ("spread of disk 1's steady-state error (std across trials)", "pp of xf", 1.0),
    "max_spring_torque": ("peak spring torque of each trial, mean across trials", "N m", 1.0),
    "residual_energy": ("energy at tf (mean across trials)", "mJ", 1e3),
    "residual_vibration": ("disk 2 residual vibration after tf (mean across trials)", "mrad", 1e3),
}
MEASURED_ON = {TRUE_STATES: "true states (simulator)", ENCODER: "encoders", "design": "design"}
CAPTIONS = {
    "identification_residuals": (
        "Identification fit residuals: per pulse log, the encoder angles simulated on the identified plant (with its "
        "torque offset u0) minus the measured ones, in counts; the rms of each disk is in the panel's title. "
        "Quantisation alone would leave 0.29 counts rms. What is left is the friction the model does not have: the "
        "logs' brake has a once-per-revolution ripple and drifts over the session, while the plant has one Coulomb "
        "friction fc, the session mean. Each stop of disk 1 therefore comes a few counts off and a little early or "
        "late (the flat stretches of disk 1's residual), and the simulation, run open loop over the whole log, "
        "carries that offset and timing into the next pulse: the residual grows along the log, and where the "
        "simulated and the measured twist ring out of phase it oscillates at the flexible mode (about 30 rad/s); "
        "disk 2 follows disk 1's offset. The fit itself frees fc in each half of a log and starts the backward half "
        "from the measured state."),
    "input_profiles": (
        "The paper's Fig. 4: the input profile u(t) of each design, N m, held over each sample, one panel per design on "
        "shared axes. Dotted: Umax; dashed: the static friction fs, which the first sample must exceed; dash-dotted: "
        "the design's final time tf. Positive pulses only: friction, not negative torque, stops the motion."),
    "extreme_trials": (
        "The paper's Figs. 5-6: for each design and disk, the trial with the largest |steady-state error| (solid) and "
        "the one with the smallest (dashed), encoder positions in rad; trial numbers and errors in the panel titles. "
        "Nonrobust and robust share their y-limits and are overlaid in a steady-state zoom (right-hand axis: % of xf); "
        "the other designs follow, on the same limits unless their trials leave them (wider scale)."),
    "positions": (
        "The paper's Figs. 7-8: box plots of each disk's encoder position across the trials over time (box: "
        "quartiles, and the median as a black bar; whiskers: the most extreme trial within 1.5 IQR; red dots: "
        "outliers), with the mean (magenta, dashed) and the max and min (grey) across the trials. Left: the first "
        "0.2 s, a box every 10 ms; middle: the whole record, a box every 50 ms; right: the steady state from 0.1 s before tf, zoomed (right-hand axis: % of xf). The "
        "y-limits are the same for every design whose trials stay within them."),
    "spring_torque": (
        "The paper's Figs. 9-10: the maximum (solid) and mean (dashed) spring torque magnitude |k (th1 - th2)| across "
        "the trials at each sample, N m, from the encoder positions and the design plant's k, one panel per design on "
        "shared axes (nonrobust and robust, the paper's comparison, first); dash-dotted: the design's final time tf. "
        "A panel's title gives the highest value of its maximum, which is the largest of the trials' peaks (the "
        "statistics' max; their mean is the comparison's figure, the design model's prediction the design table's)."),
    "sensitivity_curves": (
        "How each design degrades with one model error (exact simulator, from rest, the model plant with one parameter "
        "scaled by 1 + e; fs scales with fc): top, disk 1's final error, % of xf; bottom, the residual vibration "
        "energy, mJ (log scale; gaps where disk 1 has not stopped for good). Shaded: the tolerances of the "
        "insensitivity widths. The curves jump where a perturbed plant sticks mid-manoeuvre and breaks away again, "
        "which the designs' sliding model does not see."),
    "sensitivity_map": (
        "Disk 1's final error, % of xf, with two model errors at once (exact simulator, from rest); within the "
        "position tolerance between the bold lines; +: the model plant itself."),
    "pareto": (
        "The minimax design's time-robustness trade-off: for each tf factor (×), the worst |final error| of disk 1 "
        "and the worst residual vibration energy the exact simulator finds on a dense grid over the design's box of "
        "model errors, against tf; nonrobust and robust measured on the same grid."),
    "corrections": (
        "What measurement buys: for each design, the worst |final error| of disk 1 (% of xf, log scale) over the grid "
        "of the box of k and fc errors against the longest total time to disk 1's last stick, open loop (0) and with "
        "1, 2 corrections of the trial of trials.correction (exact simulator, quantised encoders; numbers: "
        "corrections, shared where a further correction changed nothing). Dashed: each design's open-loop floor "
        "tf^2 dfc / (2 Jt), which no open-loop profile beats; dotted: 1 % of xf."),
}
# Why a corrected trial stopped correcting (corrections.stop_kind of trials/sim.py's reasons).
STOP_KINDS = {
    "within": "within the stop rule's encoder counts of the target",
    "overshot by": "overshot (positive torque cannot move back)",
    "no correction move": "no correction LP for the distance left (shorter than the least move that breaks disk 1 away "
                          "and brings the ringing disk 2 to rest)",
    "predicted error": "the correction's predicted error not below the distance left",
    "all": "every allowed correction made",
    "disk": "disk 1 did not stick in time",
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
body { font-family: sans-serif; max-width: 1240px; margin: 2em auto; padding: 0 1em; color: #222; line-height: 1.4; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 0.85em; }
div.scroll { overflow-x: auto; max-width: 100%; } /* a table wider than the window scrolls on its own */
th, td { border: 1px solid #ccc; padding: 0.25em 0.5em; text-align: right; vertical-align: top; }
th { background: #f3f3f3; } td.text, th.text { text-align: left; }
td.holds { background: #dff0d8; text-align: center; } td.fails { background: #f2dede; text-align: center; }
td small { color: #555; }
figure { margin: 1em 0 2.5em; overflow-x: auto; } figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { max-width: 60em; font-size: 0.9em; }
details { margin: 0.5em 0 1em; } summary { cursor: pointer; }
.note { max-width: 60em; }
</style>"""


def _e(value) -> str:
    return html.escape(str(value))


def num(value, sig: int = 3) -> str:
    """A number for the page: integers as they are, floats with `sig` significant digits (trailing
    zeros kept: 0.600), in scientific notation outside 0.001 .. 100000, NaN as n/a."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "n/a"
        if value == 0.0:
            return "0"
        if 1e-3 <= abs(value) < 1e5:
            return f"{value:.0f}" if abs(value) >= 10 ** sig else f"{value:#.{sig}g}".rstrip(".")
        return f"{value:.{sig - 1}e}"
    return str(value)


def plain(value: float, sig: int = 3) -> str:
    """A number in a sentence: `sig` significant digits without trailing zeros (a band of 20 mrad)."""
    return f"{value:.{sig}g}"


def _shorten(text: str) -> str:
    """Long decimals inside a text (e.g. a solver status) to 4 significant digits."""
    return re.sub(r"\d+\.\d{5,}", lambda m: f"{float(m.group()):.4g}", text)


def html_table(frame: pd.DataFrame, sig: int = 3, raw: tuple = ()) -> str:
    """A DataFrame as an HTML table with a header row: numbers right-aligned with `sig` significant
    digits, text left; a `holds` column as coloured holds / does not hold; columns in `raw` hold HTML."""
    # Column by column, not iterrows: a row of ints and floats would turn trial 1 into 1.00.
    columns = [(c, frame[c].tolist()) for c in frame.columns]
    head = "".join(f'<th class="{"text" if values and all(isinstance(v, str) for v in values) else ""}">{_e(c)}</th>'
                   for c, values in columns)
    rows = []
    for i in range(len(frame)):
        cells = []
        for c, values in columns:
            v = values[i]
            if c == "holds":
                cells.append('<td class="holds">holds</td>' if v else '<td class="fails">does not hold</td>')
                continue
            if v is pd.NA:  # a count column with a missing value (pandas Int64)
                v = float("nan")
            cls = "text" if isinstance(v, str) else ""
            cells.append(f'<td class="{cls}">{v if c in raw else _e(num(v, sig))}</td>')
        rows.append("<tr>" + "".join(cells) + "</tr>")
    return f'<div class="scroll"><table><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table></div>'


def load(paths) -> list[tuple[Path, artefacts.Artefact]]:
    """Every artefact, sorted by stage, variant and name; refuses a file that is not one."""
    loaded = [(Path(p), artefacts.read(p)) for p in paths]
    unknown = [str(p) for p, a in loaded if a.kind not in KIND_ORDER]
    if unknown:
        raise Rest2restError(f"{unknown[0]}: the report does not know artefacts of this kind")
    return sorted(loaded, key=lambda pa: (KIND_ORDER.index(pa[1].kind), _rank(pa[1].meta.get("variant", "")),
                                          pa[0].name))


def _rank(variant: str) -> tuple:
    """Sort key of a variant: the order of design.spec.VARIANTS (the paper's pair first)."""
    return (VARIANTS.index(variant) if variant in VARIANTS else len(VARIANTS), variant)


def _ordered(variants) -> list[str]:
    return sorted(variants, key=_rank)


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


# --------------------------------------------------------------------------- sections


def paper_section(paper: artefacts.Artefact) -> str:
    f = paper.frame
    if "measured_on" not in f.columns:  # a table from before claims said what they are measured on
        f = f.assign(measured_on=ENCODER, encoder="")
    sim = (f["measured_on"] == TRUE_STATES).any()
    table = pd.DataFrame({
        "claim of the paper": f["claim"],
        "measured on": f["measured_on"].map(lambda b: MEASURED_ON.get(b, b)),
        "this run": f["this_run"],
        **({"encoders (what a rig sees)": f["encoder"].replace("", "-")} if sim else {}),
        "criterion": f["criterion"],
        "holds": f["holds"],
    })
    how = ("These batches are simulated, so the simulator's true states decide each claim about the trials; the "
           "encoders' figure, what the rig would measure, stands beside it. " if sim else
           "These batches come from the rig, so each claim is decided on what the encoders measured. ")
    return ("<h2>The paper against this run</h2>"
            f"<p class=\"note\">{how}\"About\" allows ±{plain(paper.meta.get('about_pp', 2.0))} percentage points "
            f"(±10 pp for the -20 % spring torque). {int(f['holds'].sum())} of {len(f)} claims hold.</p>"
            + html_table(table))


def comparison_section(c: artefacts.Artefact) -> str:
    f = c.frame
    rows = []
    for _, r in f.iterrows():
        name, unit, scale = COMPARED_NAMES.get(r["quantity"], (r["quantity"], r["unit"], 1.0))
        rows.append({
            "figure": f"{name}, {unit}",
            "measured on": MEASURED_ON.get(r.get("measured_on", ENCODER), r.get("measured_on", ENCODER)),
            "nonrobust": num(scale * r["nonrobust"]), "robust": num(scale * r["robust"]),
            "robust - nonrobust [95 % CI]": f"{num(scale * r['difference'])} "
                                           f"[{num(scale * r['ci_low'])}, {num(scale * r['ci_high'])}]",
            "relative [95 % CI], %": f"{r['relative_pct']:+.1f} [{r['relative_ci_low']:+.1f}, "
                                     f"{r['relative_ci_high']:+.1f}]",
        })
    return ("<h2>Robust minus nonrobust</h2>"
            f"<p class=\"note\">The paper's comparison, on the {c.meta['count'].get('nonrobust', '?')} and "
            f"{c.meta['count'].get('robust', '?')} trials of the two batches: bootstrap 95 % percentile CIs from "
            f"{c.meta['samples']} resamples of each batch's trials, seed {c.meta['seed']}; the true-state and the "
            "encoder row of a figure use the same resamples. Relative: robust over nonrobust, minus 1. "
            "The other designs are compared in the robustness section.</p>"
            + html_table(pd.DataFrame(rows)))


def plant_section(plants: dict[str, artefacts.Artefact]) -> str:
    """The plant the designs used, with its standard errors and 95 % intervals, beside Table 1."""
    parts = []
    for art in plants.values():
        f = art.frame
        table1 = [getattr(TABLE1, n) if n != "beta" else float("nan") for n in f["name"]]  # beta is not in Table 1
        table = pd.DataFrame({
            "parameter": f["name"], "unit": f["unit"].str.replace("^2", "²", regex=False), "Table 1": table1,
            "estimate": f["estimate"], "std error": f["std_error"],
            "95 % interval": [f"{num(lo, 4)} .. {num(hi, 4)}" if lo == lo else "n/a"
                              for lo, hi in zip(f["ci_low"], f["ci_high"])],
            "estimate vs Table 1, %": [100.0 * (e / t - 1.0) if t == t else float("nan")
                                       for e, t in zip(f["estimate"], table1)],
        })
        source = art.meta.get("source", "nominal")
        if source == "identified":
            m = art.meta
            note = (f"Identified from {len(m['logs'])} encoder logs ({_e(', '.join(m['logs']))}) at "
                    f"{m['counts_per_rev']} counts/rev; torque offset u0 = {num(m['u0'])} ± {num(m['u0_std_error'], 2)} N m. "
                    f"fs of each breakaway log, N m: "
                    f"{_e(', '.join(f'{k} {num(v)}' for k, v in sorted(m['breakaway_fs'].items())))}. rms fit residual "
                    f"of each pulse log, counts: "
                    f"{_e(', '.join(f'{k} {num(v)}' for k, v in sorted(m['rms_residual_counts'].items())))} "
                    "(the figure identification_residuals says what is left in them). beta is not in Table 1.")
        else:
            note = "The nominal plant of config.yaml (plant:), no uncertainty stated; beta is not in Table 1."
        parts.append(f"<h2>Plant ({_e(source)})</h2><p class=\"note\">{note}</p>" + html_table(table, sig=4)
                     + (fit_diagnostics(art.meta["fit_diagnostics"]) if "fit_diagnostics" in art.meta else ""))
    return "".join(parts)


def fit_diagnostics(d: dict) -> str:
    """The identification's fit diagnostics (estimator.diagnostics): the fitted segments' residuals against
    the encoder's quantisation, the parameters' correlation matrix and its condition number."""
    segs = pd.DataFrame([{"log": s["log"], "spans, s": ", ".join(f"{num(a)} .. {num(b)}" for a, b in s["spans_s"]),
                          "rms th1, counts": s["rms_th1_counts"], "rms th2, counts": s["rms_th2_counts"],
                          "rms / quantisation": s["rms_quantisation_steps"]} for s in d["segments"]])
    corr = pd.DataFrame(d["correlation"], columns=d["parameters"]).assign(parameter=d["parameters"])
    return (f"<p class=\"note\">Fit diagnostics: the {len(d['segments'])} fitted segments (stretches with disk 1 at "
            "rest are cut out; the plant's metadata says why each was chosen) and their rms residuals, against the "
            "rms of the encoder's quantisation (1/&radic;12 count); the parameters' correlation matrix from the fits' "
            f"sensitivities, condition number {num(d['condition_number'])}.</p>"
            + html_table(segs) + html_table(corr[["parameter", *d["parameters"]]], sig=2))


def design_section(designs: dict[str, artefacts.Artefact]) -> str:
    order = _ordered(designs)
    rows = []
    for key, name, unit in DESIGN_FIGURES:
        values = {v: designs[v].meta.get(key, float("nan")) for v in order}
        if key == "status":
            values = {v: _shorten(str(x)) for v, x in values.items()}
        rows.append({"figure": name, "unit": unit, **values})
    plants = pd.DataFrame({v: designs[v].meta["plant"] for v in order})
    same = all(plants[v].equals(plants[order[0]]) for v in order)
    plant_note = ("Every design used the same plant, the one above." if same else
                  "The designs used different plants:" + html_table(plants.reset_index(names="parameter"), sig=4))
    return ("<h2>Designs</h2><p class=\"note\">The design stage's figures: its validation on the design model "
            "(terminal residuals, the least w1) and the search. The baselines rigid, zv and zvd are closed-form "
            "pulses, so their terminal residuals are what the rigid-body model leaves on the flexible plant.</p>"
            + html_table(pd.DataFrame(rows)) + f"<p class=\"note\">{plant_note}</p>")


def batch_section(batches: dict[str, artefacts.Artefact]) -> str:
    """The batches' settings; for rig batches also their late ticks and every failed attempt."""
    keys = (("backend", "backend"), ("count", "trials"), ("seed", "seed"), ("settle", "settle window (s)"),
            ("dt", "dt (s)"), ("N", "N"), ("tf", "tf (s)"), ("samples_per_trial", "samples per trial"))
    rows = [{"design": v, **{label: batches[v].meta.get(k) for k, label in keys}} for v in _ordered(batches)]
    for row in rows:  # a rig batch draws nothing
        if row["seed"] is None:
            row["seed"] = "n/a (rig)"
    out = "<h2>Trial batches</h2>" + html_table(pd.DataFrame(rows))
    rig = {v: a for v, a in sorted(batches.items()) if a.meta.get("backend") == "rig"}
    if rig:
        late = [{"design": v, "late ticks": int(a.frame["late"].sum()), "failed attempts": len(a.meta["failures"])}
                for v, a in rig.items()]
        out += "<p>Rig batches: ticks sent late, and attempts that failed (each was run again).</p>" + html_table(pd.DataFrame(late))
        from .trials.rig import link_summary  # issue 14: the link probe and the loop's scheduling
        out += "<p>Rig links, measured before the batch, and the loop's scheduling:</p>" + html_table(
            pd.DataFrame([{"design": v, **link_summary(a.meta)} for v, a in rig.items()]))
        failed = [{"design": v, **f} for v, a in rig.items() for f in a.meta["failures"]]
        if failed:
            out += "<p>Failed attempts:</p>" + html_table(pd.DataFrame(failed))
    return out


def _cell(values: pd.Series, scale: float) -> str:
    """Median over min .. max of a per-trial figure, with how many trials it counts if not all."""
    x = scale * values.dropna().astype(float)
    if x.empty:
        return "n/a<br><small>no trial</small>"
    counted = "" if len(x) == len(values) else f"; {len(x)} of {len(values)} trials"
    counts = bool((x == x.round()).all())  # counts stay counts: 2, not 2.00

    def fmt(v) -> str:
        return str(int(v)) if counts and float(v).is_integer() else num(float(v))

    return f"{_e(fmt(x.median()))}<br><small>{_e(fmt(x.min()))} .. {_e(fmt(x.max()))}{counted}</small>"


def rest_reasons(art: artefacts.Artefact, end: float) -> list[tuple[str, list[int], str]]:
    """Why the trials that are not at rest are not, from their trial statistics and the record's end
    time end (s): (reason, trials, the figures behind it), one group per reason."""
    m, f = art.meta, art.frame.set_index("trial")
    band, hold, left = m["rest_band"], m["steady_window"], list(m["not_at_rest"])
    if not left:
        return []
    if not {"disk1_last_step", "ringing_at_end"} <= set(f.columns):
        return [("not within the rest band for one ringing period at the record's end", left, "")]
    last, ring = f["disk1_last_step"], f["ringing_at_end"]
    moving = [i for i in left if last[i] > end - hold + 1e-9]
    ringing = [i for i in left if i not in moving and ring[i] > band]
    other = [i for i in left if i not in moving and i not in ringing]
    groups = []
    if ringing:
        amp = 1e3 * ring[ringing]
        groups.append(("disk 2 still rings about its steady state by more than the rest band", ringing,
                       f"{plain(float(amp.min()))} to {plain(float(amp.max()))} mrad in the last ringing period, "
                       f"against a band of {plain(1e3 * band)} mrad"))
    if moving:
        groups.append(("disk 1 still moved within the last ringing period", moving,
                       f"its last encoder step at {plain(float(last[moving].min()))} to "
                       f"{plain(float(last[moving].max()))} s, the record ends at {plain(end)} s"))
    if other:
        groups.append(("a disk left the rest band within the last ringing period", other, ""))
    return groups


def _trials_list(trials: list[int]) -> str:
    return ", ".join(map(str, trials))


def _ringing_note(art: artefacts.Artefact, end: float, worst: float) -> str:
    """Why disk 2 can still ring at the record's end: its decay time constant on the design plant."""
    p = art.meta["plant"]
    if not p.get("beta"):
        return ""
    tau = 2.0 * p["J2"] / p["beta"]
    more = tau * math.log(worst / art.meta["rest_band"]) if worst > art.meta["rest_band"] else 0.0
    return (f"Once disk 1 has stuck, disk 2 rings on the spring about it, and only the damping beta takes that "
            f"energy out: the amplitude decays as exp(-t / tau) with tau = 2 J2 / beta = {plain(tau)} s on the design "
            f"plant, against a record that ends {plain(end - art.meta['tf'])} s after tf (trials.settle). At that rate "
            f"the largest ringing would take about {plain(more)} s more to enter the band. Time to rest is therefore "
            "given only for the trials at rest within the record; no claim of the paper table uses it.")


def statistics_section(trial_stats: dict[str, artefacts.Artefact], positions: dict[str, artefacts.Artefact],
                       batches: dict[str, artefacts.Artefact]) -> str:
    order = _ordered(trial_stats)
    if not order:
        return ""
    first = trial_stats[order[0]].meta
    sim = any(has_true_states(trial_stats[v].frame) for v in order)
    rows = []
    corrected = all("moves_used" in trial_stats[v].frame.columns for v in order)
    for column, (name, unit, scale) in {**TRIAL_FIGURES, **(CORRECTED_FIGURES if corrected else {})}.items():
        if column == "ringing_at_end":
            continue
        for basis, col in ((ENCODER, column), (TRUE_STATES, f"{column}_true")):
            if basis == TRUE_STATES and not (sim and all(col in trial_stats[v].frame.columns for v in order)):
                continue
            rows.append({"figure": name, "unit": unit, "measured on": MEASURED_ON[basis],
                         **{v: _cell(trial_stats[v].frame[col], scale) if has_true_states(trial_stats[v].frame)
                            or basis == ENCODER else "n/a" for v in order}})
    parts = ["<h2>Statistics of each batch</h2>",
             f"<p class=\"note\">Every trial enters every figure (median, and min .. max across the trials). Steady "
             f"state: each disk's mean over the record's last ringing period 2 pi sqrt(J2/k) = "
             f"{plain(first['steady_window'])} s; energy at tf from central-difference velocities; residual vibration: "
             f"disk 2's largest excursion from its steady state after tf; reversals: sign changes of disk 1's encoder "
             f"steps" + ("; the true-state rows are the same figures from the simulator's states (for reversals, "
                         "its true velocity, which sees reversals smaller than one encoder count)." if sim else ".")
             + f" Time to rest: from t = 0 until disk 1 has stopped and both disks stay within "
             f"{plain(first['rest_band'])} rad of their steady state for at least one ringing period; n/a otherwise.</p>",
             html_table(pd.DataFrame(rows), raw=tuple(order))]
    parts.append("<h3>Trials not at rest within the record</h3>")
    notes = []
    worst = 0.0
    for v in order:
        art = trial_stats[v]
        end = (batches[v].meta["samples_per_trial"] - 1) * batches[v].meta["dt"] if v in batches else float("nan")
        groups = rest_reasons(art, end)
        if not groups:
            notes.append(f"<li>{_e(v)}: every trial is at rest.</li>")
            continue
        text = "; ".join(f"{_e(reason)} (trials {_e(_trials_list(trials))}{': ' + _e(figs) if figs else ''})"
                         for reason, trials, figs in groups)
        notes.append(f"<li>{_e(v)}, {len(art.meta['not_at_rest'])} of {art.meta['count']}: {text}.</li>")
        if "ringing_at_end" in art.frame.columns and v in LP_VARIANTS:
            worst = max(worst, float(art.frame.loc[art.frame["time_to_rest"].isna(), "ringing_at_end"].max()))
    parts.append("<ul>" + "".join(notes) + "</ul>")
    nr = next((v for v in LP_VARIANTS if v in trial_stats and v in batches), None)
    if nr is not None and worst > 0:
        end = (batches[nr].meta["samples_per_trial"] - 1) * batches[nr].meta["dt"]
        parts.append(f"<p class=\"note\">{_e(_ringing_note(trial_stats[nr], end, worst))}</p>")
    for v in order:
        parts.append(_trial_details(v, trial_stats[v], positions.get(v)))
    return "".join(parts)


def _trial_details(v: str, art: artefacts.Artefact, positions: artefacts.Artefact | None) -> str:
    """Every trial of one batch, and the box statistics of the positions at tf and at the end, collapsed."""
    f = art.frame
    sim = has_true_states(f)
    ext = art.meta["extreme_trials"]
    columns = {"trial": ("trial", 1.0)}
    for c in ("err1_pct", "err2_pct", "residual_energy", "residual_vibration", "max_spring_torque", "w1_sign_changes",
              "time_to_rest", "ringing_at_end"):
        name, unit, scale = TRIAL_FIGURES[c]
        columns[c] = (f"{name}, {unit}" if unit != "-" else name, scale)
        if sim and c in ("err1_pct", "w1_sign_changes"):
            columns[f"{c}_true"] = (f"{name} (true states)" + (f", {unit}" if unit != "-" else ""), scale)
    table = pd.DataFrame({label: (f[c] * scale if c not in ("trial", "w1_sign_changes", "w1_sign_changes_true")
                                  else f[c].astype("Int64"))
                          for c, (label, scale) in columns.items() if c in f.columns})
    out = (f"<details><summary>{_e(v)}: every trial, and the positions at tf and at the end</summary>"
           f"<p>Extreme trials by |steady-state error| (the figure extreme_trials): disk 1 worst {ext['disk1']['worst']}, "
           f"best {ext['disk1']['best']}; disk 2 worst {ext['disk2']['worst']}, best {ext['disk2']['best']}.</p>"
           + html_table(table))
    if positions is not None:
        p = positions.frame
        tf, end = positions.meta["tf"], p["t"].max()
        at = p[(p["t"] - tf).abs().lt(1e-9) | (p["t"] - end).abs().lt(1e-9)]
        names = {"disk": "disk", "t": "t, s", "q1": "q1, rad", "median": "median, rad", "q3": "q3, rad",
                 "whisker_low": "lower whisker, rad", "whisker_high": "upper whisker, rad", "mean": "mean, rad",
                 "min": "min, rad", "max": "max, rad", "n_outliers": "outliers"}
        at = at[[c for c in names if c in at.columns]].rename(columns=names)
        out += "<p>Box statistics of the positions across the trials at tf and at the record's end:</p>" + html_table(at)
    return out + "</details>"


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
    tf = tf.loc[_ordered(tf.index)]
    table = pd.DataFrame({"design": tf.index, "N": tf["N"].to_numpy(), "tf, s": tf["tf"].to_numpy()}).set_index("design")
    if "nonrobust" in tf.index:
        table["tf over nonrobust's, %"] = 100.0 * (tf["tf"] / tf.loc["nonrobust", "tf"] - 1.0)
    if curves:
        c = curves["sensitivity_curves"].frame
        at_zero = c[c["rel_error"] == 0.0].drop_duplicates("design").set_index("design")
        table["final error at zero error, % of xf"] = at_zero["th1_final_err_pct"]
        table["residual vibration energy at zero error, mJ"] = 1e3 * at_zero["residual_vibration_energy"]
    parameters = display_order(w["parameter"])
    w = w.assign(rank=w["parameter"].map(parameters.index)).sort_values(["rank"], kind="stable")
    for row in w.itertuples(index=False):
        table.loc[row.design, f"insensitive range in {row.parameter}, %"] = (
            "n/a" if row.width_low != row.width_low else
            f"{100 * row.width_low:+.0f}{'<' if row.low_at_edge else ''} .. {100 * row.width_high:+.0f}"
            f"{'>' if row.high_at_edge else ''}")
    out = ("<h2>Robustness to model error</h2>"
           f"<p class=\"note\">Insensitivity: the widest interval of relative error in one parameter ({_e(', '.join(parameters))}), "
           f"containing 0, over which disk 1's final error stays within {plain(tol['position_pct'])} % of xf and the "
           f"residual vibration energy within {plain(1e3 * tol['energy'])} mJ (exact simulator, from rest, the model "
           "plant with that one parameter in error; fs scales with fc). n/a: already outside the tolerances at zero "
           "error, on the model plant itself: the columns at zero error say by how much (the LP designs' model has no "
           "damping beta; the baselines' rigid body has no spring); &lt; or &gt;: the interval reaches the grid's "
           "edge and may extend further.</p>"
           + html_table(table.reset_index()))
    if curves:
        slopes = _slopes(curves["sensitivity_curves"].frame)
        pivot = slopes.pivot(index="parameter", columns="design", values="slope")
        pivot = pivot[_ordered(pivot.columns)].loc[[p for p in parameters if p in pivot.index]]
        ranked = pivot.abs().mean(axis=1).sort_values(ascending=False)
        top, second = ranked.index[0], ranked.index[1] if len(ranked) > 1 else None
        per = ", ".join(f"{pivot.loc[top, d]:+.2f} ({_e(d)})" for d in pivot.columns)
        shown = pivot.reset_index().rename(columns={"parameter": "parameter in error"})
        out += (f"<p class=\"note\"><b>{_e(top)} dominates the spread in this run</b>: a 1 % error in {_e(top)} moves "
                f"disk 1's final position by {per} % of xf"
                + (f", against {ranked.iloc[1]:.2f} % (mean over the designs) for {_e(second)}, the next" if second else "")
                + f". {WHY_FRICTION if top == 'fc' else ''}</p>"
                "<p>Final-error slope at zero error, % of xf per % of parameter error (central difference over the "
                "grid's neighbours of 0):</p>"
                + '<div class="scroll"><table><thead><tr>'
                + "".join(f'<th class="{"text" if c == "parameter in error" else ""}">{_e(c)}</th>'
                          for c in shown.columns) + "</tr></thead><tbody>"
                + "".join("<tr>" + "".join(f'<td class="text">{_e(r[c])}</td>' if c == "parameter in error" else
                                           f"<td>{r[c]:+.2f}</td>" for c in shown.columns) + "</tr>"
                          for _, r in shown.iterrows())
                + "</tbody></table></div>")
    return out


def pareto_section(fronts: dict[str, artefacts.Artefact]) -> str:
    """The minimax design's front against the paper's designs, measured by the simulator over its box."""
    if not fronts:
        return ""
    art = fronts["pareto"]
    f, m = art.frame, art.meta
    box = ", ".join(f"{p} ±{plain(100 * e)} %" for p, e in sorted(m["minimax"]["box"].items()))
    mm = f[f["design"] == "minimax"]
    best = mm.loc[mm["worst_th1_err_pct"].idxmin()]
    others = {r.design: r.worst_th1_err_pct for r in f[f["design"] != "minimax"].itertuples(index=False)}
    nonrobust_tf = f.loc[f["design"] == "nonrobust", "tf"]
    longer = (f", {plain(100 * (best['tf'] / nonrobust_tf.iloc[0] - 1))} % longer than nonrobust's"
              if len(nonrobust_tf) else "")
    table = pd.DataFrame({
        "design": f["design"], "tf factor": f["tf_factor"], "N": f["N"], "tf, s": f["tf"],
        "LP bound, mrad": 1e3 * f["bound_rad"], "worst |final error|, % of xf": f["worst_th1_err_pct"],
        "worst residual vibration energy, mJ": 1e3 * f["worst_residual_energy"],
        "grid points not stopped": f["not_stopped"]})
    against = ", ".join(f"{plain(e)} % ({_e(d)})" for d, e in others.items())
    verdict = ("lower than" if others and best["worst_th1_err_pct"] < min(others.values()) else "not lower than")
    return ("<h2>Designs robust to more than stiffness</h2>"
            f"<p class=\"note\">The minimax design minimises the worst terminal error of its scenario plants over the box "
            f"{_e(box)} (docs/method.md, section 10). Measured by the exact simulator on a {m['check_points']} x "
            f"{m['check_points']} grid over that box, its worst final error of disk 1 is {plain(best['worst_th1_err_pct'])} % "
            f"of xf at tf factor {plain(best['tf_factor'])} (tf {plain(best['tf'])} s{longer}), {verdict} "
            f"{against}. The LP's bound is the sliding model's; the simulator sees perturbed plants stick, so the "
            "bound is not the worst case, and beyond some tf the worst case grows again (a longer manoeuvre gives the "
            "friction error longer to act).</p>"
            + html_table(table))


ORDINALS = ("first", "second", "third", "fourth", "fifth")  # of corrections (trials.correction.MAX_MOVES)


def corrections_section(grids: dict[str, artefacts.Artefact]) -> str:
    """The open-loop floor, where each design's worst case sits open loop and corrected, and what
    measurement bought, from the corrections grids (rest2rest corrections)."""
    if not grids:
        return ""
    variants = _ordered(grids)
    first = grids[variants[0]].meta
    moves = len(first["worst_pct"]) - 1
    box = ", ".join(f"{p} ±{plain(100 * e)} %" for p, e in sorted(first["box"].items()))
    c = first["correction"]
    nonrobust_tf = grids["nonrobust"].meta["tf"] if "nonrobust" in grids else None
    rows, sentences, made_last, stops = [], [], 0, {}
    for v in variants:
        m, f = grids[v].meta, grids[v].frame
        worst, times = m["worst_pct"], m["max_time"]
        by = {k: g.sort_values(["e_k", "e_fc"])["th1_err_pct"].to_numpy() for k, g in f.groupby("corrections")}
        made_last += int((by[moves] != by[moves - 1]).sum()) if moves > 1 else 0
        for kind, n in m.get("stopped", {}).items():
            stops[kind] = stops.get(kind, 0) + n
        rows.append({"design": v, "tf, s": m["tf"], "open-loop floor, % of xf": m["floor_pct"],
                     **{f"worst after {i} correction(s), % of xf" if i else "worst open loop, % of xf": worst[i]
                        for i in range(moves + 1)},
                     "longest total time, s": times[-1],
                     **({"total time / nonrobust tf": times[-1] / nonrobust_tf} if nonrobust_tf else {})})
        sentences.append(f"{_e(v)} {plain(worst[0])} % open loop (floor {plain(m['floor_pct'])} %), "
                         f"{plain(worst[1])} % after one correction, disk 1's last stick at most {plain(times[-1])} s")
    best_open = min(variants, key=lambda v: grids[v].meta["worst_pct"][0])
    corrected = max(grids[v].meta["worst_pct"][-1] for v in variants)
    longest = max(grids[v].meta["max_time"][-1] for v in variants)
    bo = grids[best_open].meta
    points = first["points"]
    text = (f"No open-loop design lands better over the box's fc errors than the floor tf² Δfc / (2 Jt) (docs/method.md, "
            f"sections 10 and 11): Δfc is the box's fc error, so the floor grows with tf. Measured by the exact simulator "
            f"on a {points} x {points} grid over {_e(box)}, with quantised encoders and the trial of trials.correction "
            f"(first move aimed at {plain(c['aim'])} xf, estimator {_e(c['estimator'])}, observation "
            f"{plain(c['observe'])} s, correction variant {_e(c['variant'])}, at most {moves} corrections): "
            + "; ".join(sentences) + ". "
            f"Open loop the best is {_e(best_open)}, {plain(bo['worst_pct'][0])} %, "
            f"{plain(100 * (bo['worst_pct'][0] / bo['floor_pct'] - 1))} % above its floor of {plain(bo['floor_pct'])} %. "
            f"What measurement bought: with corrections no design's worst case exceeds {plain(corrected)} % of xf "
            f"({'within' if corrected <= 1 else 'above'} the 1 % target), "
            f"{'below' if corrected < min(grids[v].meta['floor_pct'] for v in variants) else 'not below'} every "
            "design's floor, for a total time of "
            f"at most {plain(longest)} s"
            + (f", {plain(longest / nonrobust_tf)} times the nonrobust tf (target: at most 3)" if nonrobust_tf else "")
            + ".")
    if moves > 1:
        text += (f" {made_last} of the grids' {points * points * len(variants)} plants made a {ORDINALS[moves - 1]} "
                 "correction" + (": the stop rule ended the others before it." if made_last else
                                 f": the stop rule ended every trial before it, so the points of {moves - 1} and "
                                 f"{moves} corrections coincide."))
    total = sum(stops.values())
    if total:
        text += " Why the trials stopped correcting: " + "; ".join(
            f"{STOP_KINDS.get(kind, kind)}, {n} of {total}" for kind, n in sorted(stops.items(), key=lambda kv: -kv[1])
        ) + "."
    return ("<h2>Past the open-loop floor: corrections</h2>"
            f"<p class=\"note\">{text}</p>" + html_table(pd.DataFrame(rows)))


def caption(path: Path) -> str:
    """The caption of a figure file, by its name; a per-design figure names its design."""
    stem = path.stem
    for key, text in CAPTIONS.items():
        if stem == key:
            return text
        if stem.startswith(key + "_"):
            return f"Design {stem[len(key) + 1:]}. {text}"
    return stem


def physical_width(png: bytes) -> int:
    """The width, CSS px (96 per inch), at which a PNG shows at the size it was drawn: pixels over
    the dpi of its pHYs chunk (96 dpi if it has none).  Shown no narrower, a figure's text is at
    least the point size it was drawn at (8 pt, the smallest of the figures)."""
    width = int.from_bytes(png[16:20], "big")  # IHDR, right after the signature
    at = png.find(b"pHYs")
    per_metre = int.from_bytes(png[at + 4:at + 8], "big") if at > 0 and png[at + 12] == 1 else 0
    return math.ceil(width * 96 / (per_metre * 0.0254)) if per_metre else width


def figure_html(path: Path, text: str | None = None) -> str:
    """A figure, embedded, with its caption (by its name unless given); it scrolls in its own box
    rather than shrink below its drawn size in a narrow window."""
    png = path.read_bytes()
    data = base64.b64encode(png).decode()
    return (f'<figure id="{_e(path.stem)}"><img alt="{_e(path.stem)}" style="min-width: {physical_width(png)}px" '
            f'src="data:image/png;base64,{data}">'
            f"<figcaption><b>{_e(path.stem)}</b>: {_e(caption(path) if text is None else text)}</figcaption></figure>")


def _flatten(config: dict, prefix: str = "") -> dict[str, object]:
    out = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            out.update(_flatten(value, name + "."))
        else:
            out[name] = value
    return out


def provenance_section(loaded, figures: list[Path]) -> str:
    """Collapsed: the package version, each config value once with the stages that used it, and the
    sha256 of every artefact and figure."""
    versions = sorted({a.provenance["package_version"] for _, a in loaded})
    used: dict[str, dict[str, list[str]]] = {}
    for path, art in loaded:
        for key, value in _flatten(art.provenance.get("config", {})).items():
            text = value if isinstance(value, str) else repr(value) if isinstance(value, float) else str(value)
            used.setdefault(key, {}).setdefault(text, [])
            if art.kind not in used[key][text]:
                used[key][text].append(art.kind)
    config_rows = [{"config key": key, "value": value, "used by (artefact kinds)": ", ".join(kinds)}
                   for key in sorted(used) for value, kinds in used[key].items()]
    files = [{"file": str(p), "kind": a.kind, "schema": a.schema_version, "sha256": artefacts.file_hash(p)}
             for p, a in loaded]
    files += [{"file": str(p), "kind": "figure", "schema": "-", "sha256": artefacts.file_hash(p)} for p in figures]
    return ("<h2>Provenance</h2>"
            "<details><summary>Package version, the configuration the stages used, and the sha256 of every artefact "
            "and figure</summary>"
            f"<p>rest2rest package version: {_e(', '.join(versions))}. Each artefact records the config subset its "
            "stage used; every value is listed once, with the kinds of the artefacts that used it (a key with "
            "several values, such as design.variant, has one row per value).</p>"
            + html_table(pd.DataFrame(config_rows))
            + html_table(pd.DataFrame(files)) + "</details>")


def sweeps_section(sweeps, out) -> str:
    """Links to the sweep pages run beside this report (docs/sweeps.md)."""
    if not sweeps:
        return ""
    # quote: a blank, # or ? in a sweep's name is part of the file name, not of the URL's syntax.
    links = "".join(f'<li><a href="{_e(quote(os.path.relpath(p, Path(out).parent)))}">{_e(Path(p).stem.removeprefix("sweep_"))}'
                    "</a></li>" for p in sweeps)
    return ("<h2>Sweeps</h2><p>Parameter sweeps run beside this report (docs/sweeps.md), each on "
            f"its own page:</p><ul>{links}</ul>")


def render(artefact_paths, figure_paths, sweeps=(), out="reports/index.html") -> str:
    """The report page as a string; sweeps: sweep pages to link (relative to out's folder)."""
    loaded = load(artefact_paths)
    figures = [Path(p) for p in figure_paths]
    for path in figures:
        if path.suffix != ".png" or not path.is_file():
            raise Rest2restError(f"{path}: not a .png figure file")
    comparison, paper = _one(loaded, "comparison"), _one(loaded, "paper_claims")
    body = ["<h1>rest2rest: rest-to-rest LP designs, trial statistics and the paper</h1>",
            "<p class=\"note\">Reproduction of Kased &amp; Singh (ASME J. Vib. Acoust. 132, 2010) on the two-mass "
            "torsional oscillator: the paper's claims against this run, the robust-minus-nonrobust comparison, the "
            "plant, the designs, the trial batches and their statistics, the robustness to model error, the figures "
            "and the provenance. SI units: rad, s, N m; energies in mJ everywhere, small angles in mrad where "
            "marked.</p>"]
    if paper:
        body.append(paper_section(paper["paper_claims"]))
    if comparison:
        body.append(comparison_section(comparison["comparison"]))
    body.append(plant_section(_one(loaded, "plant")))
    body.append(design_section(_one(loaded, "design")))
    batches = _one(loaded, "trials")
    body.append(batch_section(batches))
    body.append(statistics_section(_one(loaded, "trial_stats"), _one(loaded, "position_stats"), batches))
    body.append(robustness_section(_one(loaded, "sensitivity_curves"), _one(loaded, "insensitivity")))
    body.append(pareto_section(_one(loaded, "pareto")))
    body.append(corrections_section(_one(loaded, "corrections")))
    body.append("<h2>Figures</h2>" + "".join(figure_html(p) for p in figures))
    body.append(sweeps_section(sweeps, out))
    body.append(provenance_section(loaded, figures))
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>rest2rest report</title>"
            f"{STYLE}</head><body>{''.join(body)}{CHECK_SCRIPT}</body></html>\n")


def write_report(artefact_paths, figure_paths, out, sweeps=()) -> None:
    """`rest2rest report`: render and write the page atomically."""
    page = render(artefact_paths, figure_paths, sweeps, out)
    with artefacts.atomic_path(out) as tmp:
        Path(tmp).write_text(page, encoding="utf-8")
