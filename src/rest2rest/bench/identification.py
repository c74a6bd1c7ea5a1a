"""The identification's validation study: identify synthetic logs of random truths and measure
the errors and the coverage of the stated 95 % intervals (`rest2rest bench identification`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from .. import artefacts
from ..identification.estimator import identify
from ..identification.excitation import Imperfections, synthetic_logs
from ..identification.logs import frame_log
from ..plant import PARAMETERS, TABLE1, Plant
from ..trials.batch import check_integer


def random_truth(rng: np.random.Generator, spread: float = 0.3) -> Plant:
    """A plant with every parameter uniform within +-spread of Table 1 (fs kept >= 1.05 fc)."""
    v = {p: getattr(TABLE1, p) * rng.uniform(1 - spread, 1 + spread) for p in PARAMETERS}
    v["fs"] = max(v["fs"], 1.05 * v["fc"])
    return Plant(**v)


def validation_study(n_truths: int, seed: int) -> pd.DataFrame:
    """Identify synthetic logs of n_truths random truths (default imperfections, offset uniform in
    +-0.01 N m): one row per (truth, parameter) with the relative error (%) and interval coverage."""
    check_integer("--truths", n_truths, 1)
    check_integer("--seed", seed, 0)
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n_truths):
        truth = random_truth(rng)
        imp = Imperfections(offset=float(rng.uniform(-0.01, 0.01)))
        logs = [frame_log(name, frame, imp.counts_per_rev) for name, frame in synthetic_logs(truth, imp, seed + i).items()]
        result = identify(logs, imp.counts_per_rev)
        for p in PARAMETERS:
            true = getattr(truth, p)
            rows.append({"truth": i, "parameter": p, "true": true, "estimate": result.estimate[p],
                         "error_pct": 100.0 * (result.estimate[p] - true) / true,
                         "se_pct": 100.0 * result.std_error[p] / true,
                         "covered": bool(result.ci[p][0] <= true <= result.ci[p][1])})
    return pd.DataFrame(rows)


TARGETS = {"J1": 2.0, "J2": 2.0, "k": 2.0, "fc": 3.0, "fs": 5.0}  # % of the truth (issue 5)


def study_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Per parameter: mean and max |error| (%), rms error, mean stated se (%), coverage of the 95 % interval."""
    g = table.groupby("parameter", sort=False)
    return pd.DataFrame({
        "target_pct": [TARGETS.get(p, float("nan")) for p in g.groups],
        "mean_abs_error_pct": g["error_pct"].apply(lambda e: e.abs().mean()),
        "max_abs_error_pct": g["error_pct"].apply(lambda e: e.abs().max()),
        "rms_error_pct": g["error_pct"].apply(lambda e: float(np.sqrt(np.mean(e**2)))),
        "mean_se_pct": g["se_pct"].mean(),
        "coverage_95": g["covered"].mean(),
    }).reindex(list(PARAMETERS)).reset_index(names="parameter")


def _verdict(summary: pd.DataFrame, n: int) -> str:
    """Whether each target is met: max |error| within the target on every truth, and coverage at least
    the binomial 2.5 % quantile of n truths at 95 % (what an honest 95 % interval gives 97.5 % of the time)."""
    low = stats.binom.ppf(0.025, n, 0.95) / n
    lines = [f"**Targets** (accuracy: |error| within the target on all {n} truths; coverage: at least "
             f"{low:.3g}, the binomial 2.5 % quantile of {n} truths at 95 %):", ""]
    for row in summary.itertuples(index=False):
        cov = "met" if row.coverage_95 >= low else "NOT met"
        if math.isnan(row.target_pct):
            lines.append(f"- {row.parameter}: no accuracy target; coverage {row.coverage_95:.3g} ({cov})")
            continue
        acc = "met" if row.max_abs_error_pct <= row.target_pct else "NOT met"
        lines.append(f"- {row.parameter}: within {row.target_pct:g} %: {acc} (max {row.max_abs_error_pct:.3g} %); "
                     f"coverage {row.coverage_95:.3g} ({cov})")
    return "\n".join(lines)


def write_study(table: pd.DataFrame, out) -> None:
    """The validation study as markdown (summary and every truth) and its table as .csv beside it."""
    out = Path(out)
    summary = study_summary(table)
    n = table["truth"].nunique()
    imp = Imperfections()
    text = ("# Identification accuracy on random truths\n\n"
            f"`rest2rest bench identification`: {n} truths, every parameter uniform within +-30 % of Table 1; "
            f"synthetic logs of the excitation protocol (data/README.md) with {imp.counts_per_rev} counts/rev "
            f"quantisation, counter wrap, {100 * imp.ripple:g} % friction ripple over {imp.sectors} sectors, "
            f"{100 * imp.drift:g} % friction drift over the session, beta, "
            "and a torque offset uniform in +-0.01 N m. Errors are estimate minus truth in % of the truth; "
            "coverage is the share of truths inside the stated 95 % interval.\n\n"
            + _verdict(summary, n) + "\n\n"
            + summary.to_markdown(index=False, floatfmt=".3g") + "\n\n## Every truth\n\n"
            + table.to_markdown(index=False, floatfmt=".4g") + "\n")
    with artefacts.together():  # both or neither; an `out` ending in .csv is refused
        with artefacts.atomic_path(out) as tmp:
            Path(tmp).write_text(text)
        with artefacts.atomic_path(out.with_suffix(".csv")) as tmp:
            table.to_csv(tmp, index=False)
