"""The numbers the docs quote are the default run's.

`check_docs(run)` computes, from the artefacts of a run of the default config, every sentence of
the docs that quotes one of its numbers, and lists each that the docs do not hold word for word
(the docs drifted from the run), every number of a checked paragraph that no such sentence
covers (a number nobody checks), and every statement whose condition the run no longer meets.
tests/test_workflow.py calls it on its end-to-end run (`test_docs_quote_the_default_run`). The
suite's duration is a measured figure in README, not a test: a test must pass on a busy machine.
The tests here check the checker itself; they need no run.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from rest2rest import artefacts
from rest2rest.design.spec import BASELINES
from rest2rest.plant_io import load_plant
from rest2rest.report import _slopes, rest_reasons

ROOT = Path(__file__).resolve().parents[1]
DOCS = ("README.md", "config/README.md", "docs/method.md", "docs/results.md")
# The paragraphs whose every number must be checked, by the text they start with; and every row of
# README's quick-start tables (`quick_start_rows`), its only checked table rows.
COVERED = {("docs/results.md", "With the default config"), ("docs/results.md", "Friction error, not stiffness error"),
           ("docs/results.md", "The `minimax` design answers it"),
           ("docs/method.md", "With the identified plant, the default box")}
NUMBER = re.compile(r"(?<![\w.])[-+]?\d+(?:[ .]\d+)*(?![\w])")


def normal(text: str) -> str:
    return " ".join(text.split())


def block(text: str, start: str) -> str:
    """The paragraph (up to a blank line; a table row alone) of text that begins with start."""
    lines = text.splitlines()
    hits = [i for i, line in enumerate(lines) if normal(line).startswith(start)]
    if len(hits) != 1:
        return ""
    i = hits[0]
    if lines[i].lstrip().startswith("|"):
        return normal(lines[i])
    end = next((j for j in range(i, len(lines)) if not lines[j].strip()), len(lines))
    return normal(" ".join(lines[i:end]))


def numbers(text: str) -> set[str]:
    """The numbers of a text, not those inside names (J2, th1) or code (`...`)."""
    text = re.sub(r"`[^`]*`", " ", text)
    return {m.group().lstrip("+-").replace(" ", "") for m in NUMBER.finditer(text)}


def _read(run: Path, path: str):
    return artefacts.read(run / path)


def _range(row) -> str:
    if row.width_low != row.width_low:
        return "n/a"
    return f"{100 * row.width_low:+.0f} .. {100 * row.width_high:+.0f} %"


def expected(run: Path) -> tuple[dict[tuple[str, str], list[str]], list[str]]:
    """From the artefacts of a default run: per (doc, paragraph start) the sentences it must hold,
    and the statements the run contradicts."""
    wrong: list[str] = []
    comparison = _read(run, "results/stats/comparison.parquet")
    cmp = comparison.frame.set_index(["quantity", "measured_on"])
    paper = _read(run, "results/stats/paper.parquet").frame.set_index("claim")
    stats = {v: _read(run, f"results/stats/{v}/trials.parquet") for v in ("nonrobust", "robust")}
    batch = _read(run, "results/trials/sim/nonrobust.parquet").meta
    design = {v: _read(run, f"results/design/{v}.parquet").meta for v in ("nonrobust", "robust")}
    count, seed, samples = batch["count"], batch["seed"], comparison.meta["samples"]
    if any(d["plant"] != load_plant(run / "results/identification/parameters.parquet").as_dict() for d in design.values()):
        wrong.append("the designs do not use the identified plant")

    # ---- docs/results.md: the headline numbers.
    true = {q: cmp.loc[(q, "true states")] for q in ("max_spring_torque", "residual_energy", "residual_vibration",
                                                     "steady_state_error_spread")}
    enc = {q: cmp.loc[(q, "encoder")] for q in true}
    torque, energy, vib, spread = (true[q] for q in true)
    holds = int(paper["holds"].sum())
    rev = paper.loc["nonrobust: occasional sign changes of w1"]
    rev_true, rev_enc = (int(rev[c].split(" of ")[0]) for c in ("this_run", "encoder"))
    left = {v: len(s.meta["not_at_rest"]) for v, s in stats.items()}
    ends = {v: (_read(run, f"results/trials/sim/{v}.parquet").meta["samples_per_trial"] - 1) * design[v]["dt"]
            for v in stats}
    reasons = {v: rest_reasons(s, ends[v]) for v, s in stats.items()}
    headline = [
        f"With the default config (the identified plant, seed {seed}, {count} trials of each design, "
        f"{format(samples, ',').replace(',', ' ')} bootstrap resamples), on the simulator's true states,",
        f"the robust design has a {-torque['relative_pct']:.1f} % lower max spring torque than the nonrobust one "
        f"(95 % CI {-torque['relative_ci_high']:.1f} to {-torque['relative_ci_low']:.1f} % lower),",
        f"{-energy['relative_pct']:.1f} % less residual energy at tf and {-vib['relative_pct']:.1f} % less residual "
        f"vibration (CI {-vib['relative_ci_high']:.1f} to {-vib['relative_ci_low']:.1f} % less);",
        f"its steady-state error spread is {-spread['difference']:.1f} pp lower, but with {count} trials that "
        f"difference is not significant (CI {spread['ci_low']:+.1f} to {spread['ci_high']:+.1f} pp).",
        "On the encoders, as a rig batch would measure them, the same figures are "
        f"{enc['max_spring_torque']['relative_pct']:+.1f} %, {enc['residual_energy']['relative_pct']:+.1f} %, "
        f"{enc['residual_vibration']['relative_pct']:+.1f} % and {enc['steady_state_error_spread']['difference']:+.1f} pp.",
        f"{holds} of the paper's {len(paper)} claims hold (`results/stats/paper.parquet`):",
        f"the true velocity of disk 1 reverses in {rev_true} of the {count} nonrobust trials, more than half (the "
        f"encoders, which miss a reversal of less than one count, see it in {rev_enc}).",
        f"{left['nonrobust']} of the {count} nonrobust trials and {left['robust']} of the robust ones are not at rest "
        "within the record, all because disk 2 still rings.",
    ]
    failing = set(paper.index[~paper["holds"]])
    if failing != {"robust: trajectories closer together", "nonrobust: occasional sign changes of w1"}:
        wrong.append(f"the claims that do not hold are {sorted(failing)}")
    if not spread["difference"] < 0 < spread["ci_high"] or not spread["ci_low"] < 0:
        wrong.append("the spread difference is not negative with a CI around 0")
    if not rev_true > count / 2:
        wrong.append("the true reversals are not more than half the nonrobust trials")
    if any(reason != "disk 2 still rings about its steady state by more than the rest band"
           for v in reasons for reason, _, _ in reasons[v]):
        wrong.append(f"not every LP trial that is not at rest is so because disk 2 rings: {reasons}")

    # ---- docs/results.md: how the statistics are computed (resolution, ringing period, ringing decay).
    counts = batch["spread"]["encoder_counts"]
    plant = design["nonrobust"]["plant"]
    step = 2 * math.pi / counts
    period = stats["nonrobust"].meta["steady_window"]
    tau = 2 * plant["J2"] / plant["beta"]
    band = stats["nonrobust"].meta["rest_band"]
    worst = max(float(s.frame.loc[s.frame["time_to_rest"].isna(), "ringing_at_end"].max()) for s in stats.values())
    method = [
        f"so their resolution is one count / (2 dt) = {step / (2 * design['nonrobust']['dt']):.3f} rad/s.",
        f"so a reversal smaller than one count ({1e3 * step:.2f} mrad) is not seen;",
        f"last ringing period 2 pi sqrt(J2/k) = {period:.2f} s,",
        f"with the time constant 2 J2/beta = {tau:.0f} s on the identified plant:",
        f"the largest ringing of the nonrobust and robust trials would need about {tau * math.log(worst / band):.0f} s "
        "more to enter the band,",
    ]

    # ---- docs/results.md: robustness to model error.
    curves = _read(run, "results/robustness/curves.parquet").frame
    widths = _read(run, "results/robustness/insensitivity.parquet")
    tol = widths.meta["tolerance"]
    w = widths.frame.set_index(["design", "parameter"])
    slopes = _slopes(curves).pivot(index="parameter", columns="design", values="slope")
    ranked = slopes.abs().mean(axis=1).sort_values(ascending=False)
    top, second = ranked.index[0], ranked.index[1]
    zero = curves[curves["rel_error"] == 0.0].drop_duplicates("design").set_index("design")
    tf = widths.frame.drop_duplicates("design").set_index("design")["tf"]
    penalty = 100 * (tf / tf["nonrobust"] - 1)
    pos, mj = tol["position_pct"], 1e3 * tol["energy"]
    ranges = [f"{_range(w.loc[('robust', p)])} of {p}" for p in ("k", "fc", "J1", "J2")]
    robust_ranges = ", ".join(ranges[:-1]) + " and " + ranges[-1]
    rigid, zv, zvd = (zero.loc[d] for d in ("rigid", "zv", "zvd"))
    robustness = [
        "Friction error, not stiffness error, dominates the spread.",
        f"a 1 % error in fc moves disk 1's final position by {slopes.loc['fc', 'nonrobust']:.1f} % of xf for the "
        f"nonrobust design and {slopes.loc['fc', 'robust']:.1f} % for the robust one;",
        f"the next parameter is {second} ({slopes.loc[second, 'robust']:.1f} % robust, "
        f"{slopes.loc[second, 'nonrobust']:.1f} % nonrobust per %),",
        f"the robust design's slope in k is {slopes.loc['k', 'robust']:.2f} % per %",
        f"The robust design stays within {pos:g} % of xf and {mj:g} mJ of residual vibration over {robust_ranges}, "
        f"for {penalty['robust']:.1f} % more time than the nonrobust one.",
        f"The nonrobust design already misses the tolerance on its own model plant "
        f"({zero.loc['nonrobust', 'th1_final_err_pct']:.1f} %:",
        f"none lands within {pos:g} % and {mj:g} mJ:",
        f"`rigid` (tf {-penalty['rigid']:.0f} % shorter) overshoots by {rigid['th1_final_err_pct']:.0f} % with disk 1 "
        f"reversing, `zv` ({penalty['zv']:+.0f} %) ends at {zv['th1_final_err_pct']:.1f} %, `zvd` "
        f"({penalty['zvd']:+.0f} %) at {zvd['th1_final_err_pct']:.1f} % with "
        f"{1e3 * zvd['residual_vibration_energy']:.1f} mJ of ringing.",
        "docs/method.md (section 9) explains why friction error moves the stop point.",
    ]
    if top != "fc":
        wrong.append(f"{top}, not fc, dominates the spread")
    if not bool(rigid["reverses"]) or not penalty["rigid"] < 0:
        wrong.append("rigid does not reverse, or is not faster than nonrobust")
    within = [d for d in BASELINES if d in zero.index and abs(zero.loc[d, "th1_final_err_pct"]) <= pos
              and zero.loc[d, "residual_vibration_energy"] <= tol["energy"]]
    if within:
        wrong.append(f"the baselines {within} land within the tolerances")

    # ---- docs/results.md: the minimax design against the paper's, measured over its box.
    front = _read(run, "results/robustness/pareto.parquet")
    mm = _read(run, "results/design/minimax.parquet").meta["minimax"]
    pf = front.frame.set_index("design")
    ours = front.frame[front.frame["design"] == "minimax"].set_index("tf_factor")
    at = ours.loc[mm["tf_factor"]]
    near = ours[ours.index <= 1.2 + 1e-9]["worst_th1_err_pct"]
    cp = front.meta["check_points"]
    minimax = [
        "The `minimax` design answers it within what open loop allows (docs/method.md, section 10):",
        f"over k +-{100 * mm['box']['k']:g} % and fc +-{100 * mm['box']['fc']:g} % (a {mm['points']} x {mm['points']} "
        "grid of scenario plants)",
        f"on a {cp} x {cp} grid over that box, its worst final error of disk 1 is {at['worst_th1_err_pct']:.1f} % at tf "
        f"{100 * (at['tf'] / design['nonrobust']['tf'] - 1):.0f} % longer than nonrobust, against "
        f"{pf.loc['nonrobust', 'worst_th1_err_pct']:.1f} % (nonrobust) and {pf.loc['robust', 'worst_th1_err_pct']:.1f} % (robust);",
        f"has the whole front ({near.min():.1f} to {near.max():.1f} % up to 20 % more time, worse beyond).",
    ]
    energy = 1e3 * ours[ours.index <= 1.2 + 1e-9]["worst_residual_energy"]
    worst = ours["worst_th1_err_pct"]
    best = worst.idxmin()
    method_front = [
        f"With the identified plant, the default box and a {mm['points']} x {mm['points']} scenario grid, the worst "
        f"final error of disk 1 over the box is {worst[best]:.1f} % at tf_factor {best:g} ($t_f$ "
        f"{100 * (ours.loc[best, 'tf'] / design['nonrobust']['tf'] - 1):.0f} % longer than nonrobust).",
        f"Nonrobust gives {pf.loc['nonrobust', 'worst_th1_err_pct']:.1f} % and robust "
        f"{pf.loc['robust', 'worst_th1_err_pct']:.1f} %.",
        f"The minimax design stays between {near.min():.1f} % and {near.max():.1f} % from tf_factor 1.0 to 1.2, with "
        f"{energy.min():.1f} to {energy.max():.1f} mJ of worst residual energy against robust's "
        f"{1e3 * pf.loc['robust', 'worst_residual_energy']:.1f} mJ.",
        f"It degrades beyond 1.2 ({worst[1.3]:.1f} % at 1.3, {worst[1.5]:.1f} % at 1.5):",
        f"The default tf_factor {mm['tf_factor']:g} is the best point of that front;",
        "($-t_f$ above)",
    ]
    if best != mm["tf_factor"]:
        wrong.append(f"the default tf_factor {mm['tf_factor']} is not the best point of the front ({best})")
    if not at["worst_th1_err_pct"] < min(pf.loc["nonrobust", "worst_th1_err_pct"], pf.loc["robust", "worst_th1_err_pct"]):
        wrong.append("the minimax design's worst case over its box is not below both of the paper's designs'")
    if not (ours[ours.index > 1.2 + 1e-9]["worst_th1_err_pct"] > near.max()).all():
        wrong.append("the minimax front is not worse beyond tf factor 1.2")

    # ---- config/README.md: the trials not at rest; docs/method.md: the LP designs' N and tf.
    rest_row = [f"With seed {seed} and the default identified plant, {left['nonrobust']} of the {count} nonrobust "
                f"trials and {left['robust']} of the robust ones are not at rest by the end of the record;",
                f"(each time disk 2 still ringing by more than the band: with disk 1 stuck only beta damps it, time "
                f"constant 2 J2/beta, about {tau:.0f} s)"]
    wrong += corrections_rows(run, design["nonrobust"]["tf"])[1]
    lp = [f"project's nonrobust design has $N = {design['nonrobust']['N']}$, $t_f = {design['nonrobust']['tf']:.3f}$ s; "
          f"the robust design has $N = {design['robust']['N']}$, $t_f = {design['robust']['tf']:.3f}$ s."]
    return ({("docs/results.md", "With the default config"): headline,
             ("docs/results.md", "- Velocities are central differences"): method,
             ("docs/results.md", "Friction error, not stiffness error"): robustness,
             ("docs/results.md", "The `minimax` design answers it"): minimax,
             **quick_start_rows(run),
             ("docs/method.md", "With the identified plant, the default box"): method_front,
             ("config/README.md", "| `statistics.rest_band`"): rest_row,
             ("docs/method.md", "- **$t_f = 0.572$ s is not a multiple of $\\Delta t$.**"): lp}, wrong)


def quick_start_rows(run: Path) -> dict[tuple[str, str], list[str]]:
    """README's quick-start tables, row by row: each design's N, tf, final error and residual
    vibration energy on the plant and worst final error over the minimax box, and each claim of the
    paper with this run's figure and verdict."""
    zero = _read(run, "results/robustness/curves.parquet").frame
    zero = zero[zero["rel_error"] == 0.0].drop_duplicates("design").set_index("design")
    front = _read(run, "results/robustness/pareto.parquet").frame
    factor = _read(run, "results/design/minimax.parquet").meta["minimax"]["tf_factor"]
    at = front[(front["design"] != "minimax") | (front["tf_factor"] == factor)]
    worst = at.set_index("design")["worst_th1_err_pct"]
    tf0 = _read(run, "results/design/nonrobust.parquet").meta["tf"]
    rows = {}
    for v in zero.index:
        m = _read(run, f"results/design/{v}.parquet").meta
        longer = "-" if v == "nonrobust" else f"{100 * (m['tf'] / tf0 - 1):+.1f} %"
        box = f"{worst[v]:.1f}" if v in worst.index else "n/a"
        rows[("README.md", f"| `{v}` |")] = [
            f"| `{v}` | {m['N']} | {m['tf']:.3f} | {longer} | {zero.loc[v, 'th1_final_err_pct']:+.1f} | "
            f"{1e3 * zero.loc[v, 'residual_vibration_energy']:.2g} | {box} |"]
    for r in _read(run, "results/stats/paper.parquet").frame.itertuples(index=False):
        rows[("README.md", f"| {r.claim} |")] = [
            f"| {r.claim} | {r.this_run} | {'holds' if r.holds else 'does not hold'} |"]
    return rows | corrections_rows(run, tf0)[0]


CORRECTED = ("nonrobust", "robust", "minimax")  # the corrections grids of the default run (robustness.smk)


def corrections_rows(run: Path, tf0: float) -> tuple[dict[tuple[str, str], list[str]], list[str]]:
    """README's corrections table, row by row: each corrected design's open-loop floor, its worst
    final error over the box open loop and after each number of corrections, its longest total time
    and that over the nonrobust tf; and what the sentence before the table says of them."""
    rows, wrong = {}, []
    for v in CORRECTED:
        grid = _read(run, f"results/robustness/corrections/{v}.parquet")
        m, f = grid.meta, grid.frame
        worst, time = m["worst_pct"], m["max_time"][-1]
        rows[("README.md", f"| `{v}` with corrections |")] = [
            f"| `{v}` with corrections | {m['floor_pct']:.1f} | {worst[0]:.1f} | "
            + " | ".join(f"{w:.2f}" for w in worst[1:]) + f" | {time:.2f} | {time / tf0:.2f} |"]
        if not (max(worst[1:]) <= 1.0 and time <= 3 * tf0 and worst[0] > m["floor_pct"]):
            wrong.append(f"{v}: corrections not within 1 % of xf and 3 x the nonrobust tf, or open loop below its floor")
        once, twice = (f[f["corrections"] == c]["th1_err_pct"].to_numpy() for c in (1, 2))
        if (once != twice).any():
            wrong.append(f"{v}: a grid plant made a second correction")
    return rows, wrong


def check(texts: dict[str, str], sentences: dict[tuple[str, str], list[str]]) -> list[str]:
    """Every sentence missing from its paragraph, every paragraph not found, every uncovered number."""
    problems = []
    for (doc, start), wanted in sentences.items():
        paragraph = block(texts[doc], start)
        if not paragraph:
            problems.append(f"{doc}: no single paragraph starting {start!r}")
            continue
        problems += [f"{doc}, paragraph {start!r}: expected {normal(s)!r}" for s in wanted if normal(s) not in paragraph]
        if (doc, start) in COVERED or (doc == "README.md" and start.startswith("| ")):
            loose = numbers(paragraph) - numbers(" ".join(wanted))
            if loose:
                problems.append(f"{doc}, paragraph {start!r}: numbers no check covers: {sorted(loose)}")
    return problems


def check_docs(run: Path) -> list[str]:
    """What the docs quote that the default run in `run` does not give (empty: the docs match)."""
    sentences, wrong = expected(run)
    return check({doc: (ROOT / doc).read_text() for doc in DOCS}, sentences) + [f"the run: {w}" for w in wrong]


# --------------------------------------------------------------------------- the checker itself


def test_block_finds_one_paragraph_or_table_row():
    text = "a\n\nWith the default config x,\ny 1.5 %.\n\n| `statistics.rest_band` | 0.02 | 3 of 25 |\n| next | 1 |\n"
    assert block(text, "With the default config") == "With the default config x, y 1.5 %."
    assert block(text, "| `statistics.rest_band`") == "| `statistics.rest_band` | 0.02 | 3 of 25 |"
    assert block(text + "\nWith the default config again\n", "With the default config") == ""


def test_numbers_skip_names_and_code():
    assert numbers("J2 and th1 at -19.8 % (CI 18.3 to 21.2), 10 000 resamples, `0.5 s`, 2 J2/beta") == {
        "19.8", "18.3", "21.2", "10000", "2"}


def test_check_reports_a_drifted_number_and_an_uncovered_one():
    texts = {"docs/results.md": "With the default config the torque is -19.7 % lower and 7 of 8 hold.\n"}
    wanted = {("docs/results.md", "With the default config"): ["the torque is -19.8 % lower"]}
    problems = check(texts, wanted)
    assert problems[0] == ("docs/results.md, paragraph 'With the default config': "
                           "expected 'the torque is -19.8 % lower'")
    assert problems[1].endswith("numbers no check covers: ['19.7', '7', '8']")
    assert check(texts, {("docs/results.md", "With the default config"): ["-19.7 % lower and 7 of 8 hold"]}) == []
    assert check(texts, {("docs/results.md", "Nowhere"): []}) == [
        "docs/results.md: no single paragraph starting 'Nowhere'"]
    # README's quick-start rows are covered too: a number beside the checked ones is reported.
    row = {"README.md": "| `robust` | 120 | 0.600 | 9 |\n"}
    assert check(row, {("README.md", "| `robust` |"): ["| `robust` | 120 | 0.600 |"]})[0].endswith(
        "numbers no check covers: ['9']")
