"""Figures of the run, in one consistent style (the paper's figure numbers in docstrings).

Conventions, so that a figure reads the same wherever it appears:
- no legend or annotation inside the axes: legends sit above the panels (figure legends) or to
  the right of them, and per-panel numbers go in the panel titles;
- numbers in labels with 3 significant digits (times in ms steps: 3 decimals of s);
- each design has one colour in every figure (COLOURS); the paper's pair, nonrobust and robust,
  comes first and is drawn heavier than the other designs;
- positions share fixed y-limits in units of xf (POSITION_RANGE, STEADY_RANGE), widened only for
  a design whose trials leave them, so the figures of different designs compare at a glance.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; no display on CI or the rig's PC
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

import numpy as np  # noqa: E402

from .artefacts import Artefact, atomic_path  # noqa: E402
from .design.spec import LP_VARIANTS, VARIANTS  # noqa: E402
from .errors import Rest2restError  # noqa: E402
from .plant import display_order  # noqa: E402

STYLE = {
    "figure.dpi": 110,
    "savefig.dpi": 110,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "font.size": 10,
    "axes.titlesize": 10,
    "axes.labelsize": 10,
    "legend.fontsize": 9,
    "xtick.labelsize": 9,
    "ytick.labelsize": 9,
    "legend.frameon": False,
}
COLOURS = {"nonrobust": "tab:blue", "robust": "tab:orange", "minimax": "tab:brown", "rigid": "tab:gray",
           "zv": "tab:green", "zvd": "tab:purple"}
BOX_STRIDE = 0.05  # s between the boxes of the whole-record and steady-state panels
START_SPAN, START_STRIDE = 0.2, 0.01  # s: the start panel shows the first 0.2 s, a box every 10 ms
# y-limits of the position panels, as fractions of xf: the whole move, and the steady state (the
# paper's nonrobust band 0.9 to 1.2 xf with a margin). Widened only where a design's trials leave them.
POSITION_RANGE = (-0.05, 1.25)
STEADY_RANGE = (0.85, 1.25)
STEADY_LEAD = 0.1  # s shown before tf in the steady-state panels
LINE = {"xf": {"color": "0.35", "ls": ":", "lw": 1.2}, "fs": {"color": "0.35", "ls": "--", "lw": 1.0},
        "umax": {"color": "0.35", "ls": (0, (1, 3)), "lw": 1.2}, "tf": {"ls": "-.", "lw": 1.1}}
# The box plots' median bar and the mean line: told apart by colour and dash, not by width alone.
MEDIAN = {"color": "k", "lw": 2.0}
MEAN = {"color": "#e6007e", "lw": 1.2, "ls": (0, (4, 2))}  # magenta: no design has it


def colour(variant: str) -> str:
    return COLOURS.get(variant, "k")


def _order(variants) -> list[str]:
    """Variants in the order of design.spec.VARIANTS (the paper's pair first), unknown ones last."""
    rank = {v: i for i, v in enumerate(VARIANTS)}
    return sorted(variants, key=lambda v: (rank.get(v, len(rank)), v))


def _weight(variant: str) -> float:
    return 1.6 if variant in LP_VARIANTS else 1.0


def _g(x: float) -> str:
    """A number with 3 significant digits, as in the labels."""
    return f"{x:.3g}"


def _widen(limits: tuple[float, float], lo: float, hi: float) -> tuple[float, float]:
    """Fixed limits widened, with a 3 % margin, where the data [lo, hi] leave them."""
    a, b = limits
    margin = 0.03 * (max(b, hi) - min(a, lo))
    return (a if lo >= a else lo - margin), (b if hi <= b else hi + margin)


def _percent_axis(ax, xf: float) -> None:
    """A right-hand axis in % of xf beside an axis of positions in rad."""
    ax.secondary_yaxis("right", functions=(lambda y: 100.0 * (y / xf - 1.0), lambda e: xf * (1.0 + e / 100.0))) \
        .set_ylabel("error (% of xf)")


def input_profiles(designs: list[Artefact]):
    """Fig. 4: the input profiles u(t), one panel per design (shared axes), Umax, fs and tf marked."""
    designs = sorted(designs, key=lambda a: _order([d.meta["variant"] for d in designs]).index(a.meta["variant"]))
    fs = {round(a.meta["plant"]["fs"], 12) for a in designs}
    umax = {a.meta["umax"] for a in designs}
    end = max(a.meta["tf"] for a in designs)
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(len(designs), 1, figsize=(9.0, 1.9 * len(designs) + 0.8), sharex=True, sharey=True,
                                 squeeze=False, layout="constrained")
        for ax, art in zip(axes[:, 0], designs):
            m, f = art.meta, art.frame
            v = m["variant"]
            ax.step(f["t"], f["u"], where="post", color=colour(v), lw=1.4)
            ax.axhline(m["umax"], **LINE["umax"])
            ax.axhline(m["plant"]["fs"], **LINE["fs"])
            ax.axvline(m["tf"], color="k", **LINE["tf"])
            ax.set_title(f"{v}: N = {m['N']} samples of {m['dt'] * 1e3:g} ms, tf = {m['tf']:.3f} s", loc="left")
            ax.set_ylabel("u (N m)")
            ax.set_ylim(-0.05 * max(umax), 1.12 * max(umax))
        axes[-1, 0].set_xlim(-0.01, end + 0.03)
        axes[-1, 0].set_xlabel("time t (s)")
        handles = [Line2D([], [], color="0.2", lw=1.4, label="motor torque u(t), held over each sample"),
                   Line2D([], [], **LINE["umax"], label=f"Umax = {_g(next(iter(umax)))} N m" if len(umax) == 1 else "Umax"),
                   Line2D([], [], **LINE["fs"], label=f"fs = {_g(next(iter(fs)))} N m" if len(fs) == 1 else "fs of each design's plant"),
                   Line2D([], [], color="k", **LINE["tf"], label="design final time tf")]
        fig.legend(handles=handles, loc="outside upper center", ncol=4)
    return fig


def _extreme_panel(ax, batch: Artefact, st: Artefact, disk: int, lw: float) -> str:
    """The worst (solid) and best (dashed) trial of one disk; returns their description for the title."""
    table = st.frame.set_index("trial")
    v = st.meta["variant"]
    parts = []
    for which, ls in (("worst", "-"), ("best", "--")):
        i = st.meta["extreme_trials"][f"disk{disk}"][which]
        trial = batch.frame[batch.frame["trial"] == i]
        ax.plot(trial["t"], trial[f"th{disk}"], ls=ls, color=colour(v), lw=lw)
        parts.append(f"{which} #{i} ({table.loc[i, f'err{disk}_pct']:+.1f} %)")
    return ", ".join(parts)


def extreme_trials(batches: list[Artefact], stats: list[Artefact]):
    """Figs. 5-6: per design and disk, the trials with the largest and smallest |steady-state error|,
    th (rad) from the encoders against t (s), xf and tf marked. The paper's pair (nonrobust, robust)
    share their y-limits and are overlaid once more in a steady-state zoom; every other design has
    its own row and scale."""
    by_variant = {s.meta["variant"]: s for s in stats}
    batch_of = {b.meta["variant"]: b for b in batches}
    order = _order(batch_of)
    paired = [v for v in order if v in LP_VARIANTS]
    rows = [*paired, *(["zoom"] if paired else []), *(v for v in order if v not in LP_VARIANTS)]
    xf = by_variant[order[0]].meta["xf"]
    count = by_variant[order[0]].meta["count"]
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(len(rows), 2, figsize=(10.0, 2.5 * len(rows) + 0.7), squeeze=False,
                                 layout="constrained")
        end = max(b.frame["t"].max() for b in batches)
        for r, (row, pair) in enumerate(zip(rows, axes)):
            for d, ax in zip((1, 2), pair):
                if row == "zoom":
                    tf0 = min(by_variant[v].meta["tf"] for v in paired)
                    for v in paired:
                        _extreme_panel(ax, batch_of[v], by_variant[v], d, _weight(v))
                        ax.axvline(by_variant[v].meta["tf"], color=colour(v), **LINE["tf"])
                    late = [batch_of[v].frame.loc[batch_of[v].frame["t"] >= tf0 - STEADY_LEAD, f"th{d}"] for v in paired]
                    ax.set_xlim(tf0 - STEADY_LEAD, end)
                    ax.set_ylim(*_widen(tuple(xf * np.array(STEADY_RANGE)), min(x.min() for x in late),
                                        max(x.max() for x in late)))
                    _percent_axis(ax, xf)
                    ax.set_title(f"{' and '.join(paired)}, disk {d}: steady state (zoom)", loc="left")
                else:
                    st, batch = by_variant[row], batch_of[row]
                    text = _extreme_panel(ax, batch, st, d, _weight(row))
                    ax.axvline(st.meta["tf"], color="k", **LINE["tf"])
                    ax.set_xlim(-0.02, end)
                    th = batch.frame[f"th{d}"]
                    ax.set_ylim(*_widen(tuple(xf * np.array(POSITION_RANGE)), th.min(), th.max()))
                    fixed = tuple(xf * np.array(POSITION_RANGE))
                    scale = " (wider scale)" if ax.get_ylim() != fixed else ""
                    ax.set_title(f"{row}, disk {d}{scale}: {text}", loc="left", fontsize=9)
                ax.axhline(xf, **LINE["xf"])
                ax.set_ylabel(f"th{d} (rad)")
            if r == len(rows) - 1:
                for ax in pair:
                    ax.set_xlabel("time t (s)")
        if len(paired) > 1:
            for d in (0, 1):
                lims = [axes[i, d].get_ylim() for i in range(len(paired))]
                for i in range(len(paired)):
                    axes[i, d].set_ylim(min(a for a, _ in lims), max(b for _, b in lims))
        handles = [Line2D([], [], color="0.2", ls="-", lw=1.4, label="worst trial #i: largest |steady-state error|"),
                   Line2D([], [], color="0.2", ls="--", lw=1.4, label="best trial: smallest"),
                   Line2D([], [], **LINE["xf"], label=f"target xf = {_g(xf)} rad"),
                   Line2D([], [], color="k", **LINE["tf"], label="design final time tf"),
                   *(Line2D([], [], color=colour(v), lw=3, label=v) for v in order)]
        fig.legend(handles=handles, loc="outside lower center", ncol=4)
        fig.suptitle(f"Encoder positions of the extreme trials among the {count} of each design", x=0.01, ha="left")
    return fig


def _boxes(frame, stride: int) -> list[dict]:
    rows = frame.iloc[::stride]
    return [{"med": r.median, "q1": r.q1, "q3": r.q3, "whislo": r.whisker_low, "whishi": r.whisker_high,
             "fliers": r.fliers} for r in rows.itertuples()]


def _box_panel(ax, f, stride: int, width: float, c: str) -> None:
    ax.bxp(_boxes(f, stride), positions=f["t"].iloc[::stride], widths=width, manage_ticks=False,
           boxprops={"color": c}, medianprops=MEDIAN, whiskerprops={"color": c},
           capprops={"color": c}, flierprops={"marker": ".", "markersize": 4, "markerfacecolor": "tab:red",
                                              "markeredgecolor": "tab:red"})
    ax.plot(f["t"], f["mean"], **MEAN)
    ax.plot(f["t"], f["max"], color="0.55", lw=0.9)
    ax.plot(f["t"], f["min"], color="0.55", lw=0.9)


def _fliers(t: np.ndarray, out) -> list[np.ndarray]:
    """The outliers' th (rad) at each sample time t (s), in their table's order: one comparison of
    every outlier time with every sample time (np.isclose's tolerance), not one table scan per sample."""
    th = out["th"].to_numpy()
    return list(map(th.__getitem__, np.isclose(out["t"].to_numpy()[None, :], t[:, None])))


def _extent(f) -> tuple[float, float]:
    """Lowest and highest position of the panel's data: min and max curves and the outliers."""
    values = np.concatenate([f["min"].to_numpy(), f["max"].to_numpy(), *f["fliers"]])
    return float(values.min()), float(values.max())


def positions(stats: Artefact, outliers: Artefact):
    """Figs. 7-8: box plots of each disk's position (rad) across the trials over time, with the
    mean, min and max curves and the outliers as dots. Per disk: the first 0.2 s (a box every
    10 ms), the whole record (every 50 ms) and the steady state from just before tf, zoomed."""
    m = stats.meta
    c, dt, xf, tf = colour(m["variant"]), m["dt"], m["xf"], m["tf"]
    step = max(1, round(BOX_STRIDE / dt))
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(2, 3, figsize=(11.0, 7.2), width_ratios=(1.0, 2.0, 1.5), layout="constrained")
        for d, (start, whole, steady) in zip((1, 2), axes):
            f = stats.frame[stats.frame["disk"] == d].reset_index(drop=True)
            f["fliers"] = _fliers(f["t"].to_numpy(), outliers.frame[outliers.frame["disk"] == d])
            first = f[f["t"] <= START_SPAN + 1e-9]
            _box_panel(start, first, max(1, round(START_STRIDE / dt)), 0.6 * START_STRIDE, c)
            start.set_xlim(-dt, START_SPAN + dt)
            start.set_xticks(np.linspace(0.0, START_SPAN, 5))
            start.set_title(f"disk {d}: first {START_SPAN:g} s", loc="left")
            _box_panel(whole, f, step, 0.6 * BOX_STRIDE, c)
            whole.set_ylim(*_widen(tuple(xf * np.array(POSITION_RANGE)), *_extent(f)))
            whole.set_xlim(-0.02, f["t"].max() + 0.02)
            whole.set_title(f"disk {d}: whole record", loc="left")
            late = f[f["t"] >= tf - STEADY_LEAD - 1e-9]
            _box_panel(steady, late, step, 0.6 * BOX_STRIDE, c)
            steady.set_xlim(tf - STEADY_LEAD - 0.02, f["t"].max() + 0.02)
            steady.set_ylim(*_widen(tuple(xf * np.array(STEADY_RANGE)), *_extent(late)))
            _percent_axis(steady, xf)
            steady.set_title(f"disk {d}: steady state (zoom)", loc="left")
            for ax in (start, whole, steady):
                ax.set_ylabel(f"th{d} (rad)")
                if ax is not start or tf <= START_SPAN:
                    ax.axvline(tf, color="k", **LINE["tf"])
                if ax is not start:
                    ax.axhline(xf, **LINE["xf"])
        for ax in axes[-1]:
            ax.set_xlabel("time t (s)")
        handles = [Patch(facecolor="none", edgecolor=c, label="quartiles (box) and whiskers (1.5 IQR)"),
                   Line2D([], [], **MEDIAN, label="median (bar in the box)"),
                   Line2D([], [], **MEAN, label="mean (line through the boxes)"),
                   Line2D([], [], color="0.55", lw=0.9, label="max and min"),
                   Line2D([], [], ls="none", marker=".", color="tab:red", label="outliers"),
                   Line2D([], [], **LINE["xf"], label=f"target xf = {_g(xf)} rad"),
                   Line2D([], [], color="k", **LINE["tf"], label=f"design tf = {tf:.3f} s")]
        fig.legend(handles=handles, loc="outside lower center", ncol=4)
        fig.suptitle(f"{m['variant']}: each disk's encoder position across {m['count']} trials", x=0.01, ha="left")
    return fig


def spring_torque(stats: list[Artefact]):
    """Figs. 9-10: the max and mean spring torque magnitude |k (th1 - th2)| (N m) across the trials
    at each sample, one panel per design on shared axes (small multiples: two lines and tf per panel),
    the paper's pair in the first row."""
    by_variant = {s.meta["variant"]: s for s in stats}
    order = _order(by_variant)
    count = by_variant[order[0]].meta["count"]
    ncols = 1 if len(order) == 1 else 2
    nrows = -(-len(order) // ncols)
    top = 1.05 * max(s.frame["max"].max() for s in stats)
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(nrows, ncols, figsize=(10.0, 2.4 * nrows + 1.0), sharex=True, sharey=True,
                                 squeeze=False, layout="constrained")
        for ax in axes.flat[len(order):]:
            ax.set_visible(False)
        for ax, v in zip(axes.flat, order):
            st = by_variant[v]
            f, c = st.frame, colour(v)
            ax.plot(f["t"], f["max"], color=c, lw=1.5)
            ax.plot(f["t"], f["mean"], color=c, lw=1.0, ls="--")
            ax.axvline(st.meta["tf"], color="k", **LINE["tf"])
            ax.set_ylim(0.0, top)
            ax.set_title(f"{v}: highest {f['max'].max():.3f} N m, tf = {st.meta['tf']:.3f} s", loc="left")
        for ax in axes[:, 0]:
            ax.set_ylabel("|k (th1 - th2)| (N m)")
        for ax in axes[-1]:
            ax.set_xlabel("time t (s)")
        if len(order) % ncols:  # the last row's empty slot: the panel above it carries the time axis
            axes[-2, -1].xaxis.set_tick_params(labelbottom=True)
            axes[-2, -1].set_xlabel("time t (s)")
        handles = [Line2D([], [], color="0.2", lw=1.5, label="max across the trials at each sample "
                          "(its highest value: the largest per-trial peak)"),
                   Line2D([], [], color="0.2", lw=1.0, ls="--", label="mean across the trials"),
                   Line2D([], [], color="k", **LINE["tf"], label="design final time tf")]
        fig.legend(handles=handles, loc="outside lower center", ncol=3)
        fig.suptitle(f"Spring torque |k (th1 - th2)| from the encoders, across the {count} trials of each design",
                     x=0.01, ha="left")
    return fig


def sensitivity_curves(curves: Artefact):
    """How each design degrades with one model error: per parameter (columns), disk 1's final
    error (% of xf) and the residual vibration energy (mJ, log scale; gaps where disk 1 had not
    stopped for good) against the relative error e, one line per design, the tolerances shaded."""
    f, m = curves.frame, curves.meta
    parameters = display_order(f["parameter"])
    designs = _order(set(f["design"]))
    tol = m["tolerance"]
    limit = max(30.0, 3 * tol["position_pct"])  # % of xf: the top row's scale
    off_scale = {d for d, g in f.groupby("design") if (g["th1_final_err_pct"].abs() > limit).all()}
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(2, len(parameters), figsize=(2.7 * len(parameters) + 0.6, 6.0), sharex=True,
                                 sharey="row", squeeze=False, layout="constrained")
        for j, p in enumerate(parameters):
            top, bottom = axes[0, j], axes[1, j]
            top.axhspan(-tol["position_pct"], tol["position_pct"], color="0.88", lw=0)
            bottom.axhspan(1e-9, 1e3 * tol["energy"], color="0.88", lw=0)
            for ax in (top, bottom):
                ax.axvline(0.0, color="0.5", lw=0.8)
            for design in designs:
                g = f[(f["parameter"] == p) & (f["design"] == design)].sort_values("rel_error")
                top.plot(100 * g["rel_error"], g["th1_final_err_pct"], color=colour(design), lw=_weight(design))
                bottom.plot(100 * g["rel_error"], 1e3 * g["residual_vibration_energy"], color=colour(design),
                            lw=_weight(design))
            top.set_title(f"true {p} = model {p} x (1 + e)", loc="left")
            bottom.set_xlabel(f"e, error in {p} (%)")
            bottom.set_yscale("log")
        axes[0, 0].set_ylabel("disk 1 final error (% of xf)")
        axes[1, 0].set_ylabel("residual vibration energy (mJ)")
        axes[0, 0].set_ylim(-limit, limit)
        axes[1, 0].set_ylim(1e-6, 1e3)
        handles = [Line2D([], [], color=colour(d), lw=_weight(d),
                          label=f"{d} (final error off the scale)" if d in off_scale else d) for d in designs]
        handles.append(Patch(color="0.88", label=f"tolerance: ±{_g(tol['position_pct'])} % of xf, "
                                                 f"{_g(tol['energy'] * 1e3)} mJ"))
        fig.legend(handles=handles, loc="outside upper center", ncol=min(len(handles), 7))
    return fig


def sensitivity_map(surface: Artefact):
    """Disk 1's final error (% of xf) with two model errors at once, one panel per design:
    contours, the tolerance band bold, the model plant (no error) marked."""
    f, m = surface.frame, surface.meta
    designs = _order(set(f["design"]))
    px, py = f["parameter_x"].iloc[0], f["parameter_y"].iloc[0]
    tol = m["tolerance"]["position_pct"]
    levels = np.arange(-30.0, 30.0 + 1e-9, 5.0)
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(1, len(designs), figsize=(4.3 * len(designs) + 1.2, 4.6), sharey=True, squeeze=False,
                                 layout="constrained")
        for ax, design in zip(axes[0], designs):
            g = f[f["design"] == design].sort_values(["rel_error_x", "rel_error_y"])
            n = int(round(np.sqrt(len(g))))
            ex = 100 * g["rel_error_x"].to_numpy().reshape(n, n)
            ey = 100 * g["rel_error_y"].to_numpy().reshape(n, n)
            err = np.clip(g["th1_final_err_pct"].to_numpy().reshape(n, n), levels[0], levels[-1])
            filled = ax.contourf(ex, ey, err, levels=levels, cmap="RdBu_r")
            ax.contour(ex, ey, err, levels=[-tol, tol], colors="k", linewidths=1.6, linestyles="solid")
            ax.plot([0], [0], marker="+", color="k", markersize=10, mew=1.6)
            ax.set_title(design, loc="left")
            ax.set_xlabel(f"error in {px} (%)")
            ax.set_aspect("equal")
        axes[0, 0].set_ylabel(f"error in {py} (%)")
        fig.colorbar(filled, ax=axes[0].tolist(), label="disk 1 final error (% of xf; beyond ±30 shown as ±30)")
        fig.suptitle(f"Within ±{_g(tol)} % of xf between the bold lines; +: the model plant (no error)", x=0.01,
                     ha="left")
    return fig


def _label_away(ax, xs, ys, labels, colour_: str, gap: float = 10.0) -> None:
    """Label each point of a polyline off the line (in display space, after layout): an inner point
    on the side away from both neighbours, an end point (or one the line runs straight through)
    square to the line, upwards; never down into the x axis."""
    ax.figure.canvas.draw()  # the constrained layout fixes the axes' final transform
    pts = ax.transData.transform(np.column_stack([xs, ys]))
    bottom = ax.transAxes.transform((0.0, 0.0))[1]
    for i, (text, p) in enumerate(zip(labels, pts)):
        units = [(q - p) / np.hypot(*(q - p)) for q in (pts[j] for j in (i - 1, i + 1) if 0 <= j < len(pts))
                 if np.hypot(*(q - p)) > 0]
        towards = sum(units, np.zeros(2))
        if len(units) == 2 and np.hypot(*towards) > 0.3:
            away = -towards / np.hypot(*towards)
        else:
            normal = np.array([-units[0][1], units[0][0]]) if units else np.array([0.0, 1.0])
            away = normal if normal[1] >= 0 else -normal
        if away[1] < 0 and p[1] - bottom < gap + 16:  # no room below: the mirror image above
            away = np.array([away[0], -away[1]])
        ax.annotate(text, (xs[i], ys[i]), textcoords="offset points", xytext=tuple(gap * away),
                    ha="left" if away[0] > 0.3 else "right" if away[0] < -0.3 else "center",
                    va="bottom" if away[1] > 0.3 else "top" if away[1] < -0.3 else "center",
                    fontsize=8, color=colour_)


def pareto(front: Artefact):
    """The time-robustness trade-off over the minimax box: each design's worst final error of disk 1
    (% of xf) and worst residual vibration energy (mJ) on the check grid, against its tf (s); the
    minimax designs as one line over their tf factors, each point labelled with its factor."""
    f, m = front.frame, front.meta
    box = ", ".join(f"{p} ±{100 * e:g} %" for p, e in sorted(m["minimax"]["box"].items()))
    mm = f[f["design"] == "minimax"].sort_values("tf")
    panels = ((0, "worst_th1_err_pct", 1.0, "worst |final error| of disk 1 (% of xf)"),
              (1, "worst_residual_energy", 1e3, "worst residual vibration energy (mJ)"))
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(1, 2, figsize=(10.0, 4.4), sharex=True, layout="constrained")
        for i, column, scale, label in panels:
            ax = axes[i]
            ax.plot(mm["tf"], scale * mm[column], color=colour("minimax"), marker="o", lw=1.4, label="minimax")
            for design, g in f[f["design"] != "minimax"].groupby("design"):  # hollow: a minimax point may lie inside
                ax.plot(g["tf"], scale * g[column], color=colour(design), marker="s", ls="none", markersize=10,
                        mfc="none", mew=1.8, label=design)
            ax.set_xlabel("design tf (s)")
            ax.set_ylabel(label)
            ax.margins(x=0.08, y=0.12)
            ax.set_ylim(bottom=0)
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncol=len(labels))
        fig.suptitle(f"Worst case on a {m['check_points']} x {m['check_points']} grid over {box} (exact simulator); "
                     "×: the minimax tf factor", x=0.01, ha="left")
        for i, column, scale, _ in panels:
            _label_away(axes[i], mm["tf"].to_numpy(), scale * mm[column].to_numpy(),
                        [f"×{x:g}" for x in mm["tf_factor"]], colour("minimax"))
    return fig


def save(fig, path: str | Path) -> None:
    """Save a figure atomically (temporary file + rename), without timestamps inside."""
    if Path(path).suffix != ".png":
        plt.close(fig)
        raise Rest2restError(f"{path}: figures are written as .png")
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, metadata={"Software": None})
    finally:
        plt.close(fig)


def identification_residuals(residuals: dict):
    """Fit residuals of the identification: per pulse log, the encoder angle simulated on the
    identified plant minus the measured one (counts) of disk 1 and disk 2 against t (s), with the
    rms of each in the panel's title."""
    disks = (("th1", "disk 1", "tab:blue"), ("th2", "disk 2", "tab:orange"))
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(len(residuals), 1, figsize=(9.0, 2.0 * len(residuals) + 0.8), sharex=True,
                                 squeeze=False, layout="constrained")
        for ax, (name, r) in zip(axes[:, 0], residuals.items()):
            rms = []
            for attr, label, c in disks:
                x = np.asarray(getattr(r, attr), dtype=float)
                ax.plot(r.t, x, lw=0.9, color=c)
                rms.append(f"{label} {np.sqrt(np.nanmean(x ** 2)):.1f}")  # NaN: a long log's samples not fitted
            ax.axhline(0.0, color="0.4", lw=0.8)
            ax.set_title(f"{name}: rms {', '.join(rms)} counts", loc="left")
        axes[-1, 0].set_xlabel("time t (s)")
        fig.supylabel("simulated minus measured\nencoder angle (counts)")  # two lines: fits one panel
        fig.legend(handles=[Line2D([], [], color=c, lw=1.2, label=label) for _, label, c in disks],
                   loc="outside upper center", ncol=2)
    return fig


def corrections(grids: list[Artefact]):
    """What measurement buys: per design, the worst |final error| of disk 1 (% of xf) over its box
    grid against the longest total time to disk 1's last stick (s), open loop (0) and with 1, 2 ...
    corrections, and the design's open-loop floor tf^2 dfc / (2 Jt) as a dashed line."""
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(8.0, 4.6), layout="constrained")
        for art in sorted(grids, key=lambda a: VARIANTS.index(a.meta["variant"])):
            m, c = art.meta, colour(art.meta["variant"])
            robust = m["correction"]["variant"] == "robust"
            label = m["variant"] + (", robust corrections" if robust else "")
            ax.plot(m["max_time"], m["worst_pct"], color=c, marker="s" if robust else "o", ls=":" if robust else "-",
                    lw=1.4, label=label)
            points: dict = {}  # equal points (a second correction that changed nothing) share one label
            for i, xy in enumerate(zip(m["max_time"], m["worst_pct"])):
                points.setdefault(xy, []).append(str(i))
            for xy, names in points.items():
                ax.annotate(", ".join(names), xy, textcoords="offset points", xytext=(5, 5), fontsize=8, color=c)
            ax.axhline(m["floor_pct"], color=c, ls="--", lw=0.9)
        ax.axhline(1.0, color="0.5", ls=":", lw=0.9)  # the issue's target: 1 % of xf
        ax.set_yscale("log")
        ax.set_xlabel("longest total time to disk 1's last stick over the grid (s)")
        ax.set_ylabel("worst |final error| of disk 1 (% of xf)")
        ax.legend(loc="upper right")
        m = grids[0].meta
        box = ", ".join(f"{p} ±{100 * e:g} %" for p, e in sorted(m["box"].items()))
        ax.set_title(f"{m['points']} x {m['points']} grid over {box} (exact simulator); numbers: corrections\n"
                     "dashed: each design's open-loop floor tf² Δfc / (2 Jt); dotted: 1 % of xf", loc="left", fontsize=9)
    return fig
