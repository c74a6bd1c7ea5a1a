"""Figures of the run, in one consistent style (the paper's figure numbers in docstrings)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; no display on CI or the rig's PC
import matplotlib.pyplot as plt  # noqa: E402

import numpy as np  # noqa: E402

from .artefacts import Artefact, atomic_path  # noqa: E402
from .errors import Rest2restError  # noqa: E402

STYLE = {
    "figure.dpi": 110,
    "savefig.dpi": 110,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "font.size": 10,
    "legend.frameon": False,
}
COLOURS = {"nonrobust": "tab:blue", "robust": "tab:orange", "rigid": "tab:gray", "zv": "tab:green", "zvd": "tab:purple"}
BOX_STRIDE = 0.05  # s between the boxes of the main box-plot axes (every sample in the inset)
INSET_SPAN = 0.2  # s: the inset shows the first 0.2 s, where the trials have not yet spread


def input_profiles(designs: list[Artefact]):
    """Fig. 4: the LP input profiles u(t), one panel per design, Umax, fs and tf marked."""
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(len(designs), 1, figsize=(7.0, 2.4 * len(designs)), sharex=True, squeeze=False)
        for ax, art in zip(axes[:, 0], designs):
            m, f = art.meta, art.frame
            variant = m["variant"]
            ax.step(f["t"], f["u"], where="post", color=COLOURS.get(variant, "k"), lw=1.2, label="u(t)")
            ax.axhline(m["umax"], color="0.4", ls=":", lw=1, label=f"Umax = {m['umax']:g} N m")
            ax.axhline(m["plant"]["fs"], color="0.4", ls="--", lw=1, label=f"fs = {m['plant']['fs']:g} N m")
            ax.axvline(m["tf"], color="k", ls="-.", lw=1, label=f"tf = {m['tf']:.3f} s")
            ax.set_ylabel("torque u (N m)")
            ax.set_title(f"{variant}: N = {m['N']}, dt = {m['dt'] * 1e3:g} ms", loc="left")
            ax.set_ylim(-0.05 * m["umax"], 1.1 * m["umax"])
            ax.legend(loc="center right", ncol=2, fontsize=8)
        axes[-1, 0].set_xlabel("time t (s)")
        fig.tight_layout()
    return fig


def _mark_tf(ax, tf: float, colour="k", label=True) -> None:
    ax.axvline(tf, color=colour, ls="-.", lw=1, label=f"design tf = {tf:.3f} s" if label else None)


def extreme_trials(batches: list[Artefact], stats: list[Artefact]):
    """Figs. 5-6: per variant (rows) and disk (columns), the trials with the largest and smallest
    |steady-state error|, th (rad) from the encoders against t (s), xf and tf marked."""
    by_variant = {s.meta["variant"]: s for s in stats}
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(len(batches), 2, figsize=(9.0, 2.8 * len(batches)), sharex=True, squeeze=False)
        for row, batch in zip(axes, batches):
            st = by_variant[batch.meta["variant"]]
            table = st.frame.set_index("trial")
            for d, ax in zip((1, 2), row):
                for which, ls in (("worst", "-"), ("best", "--")):
                    i = st.meta["extreme_trials"][f"disk{d}"][which]
                    trial = batch.frame[batch.frame["trial"] == i]
                    ax.plot(trial["t"], trial[f"th{d}"], ls=ls, color=COLOURS.get(st.meta["variant"], "k"), lw=1.3,
                            label=f"{which}: trial {i} ({table.loc[i, f'err{d}_pct']:+.1f} %)")
                ax.axhline(st.meta["xf"], color="0.4", ls=":", lw=1, label=f"xf = {st.meta['xf']:g} rad")
                _mark_tf(ax, st.meta["tf"])
                ax.set_title(f"{st.meta['variant']}: disk {d}", loc="left")
                ax.set_ylabel(f"th{d} (rad)")
                ax.legend(loc="lower right", fontsize=8)
        for ax in axes[-1]:
            ax.set_xlabel("time t (s)")
        fig.tight_layout()
    return fig


def _boxes(frame, stride: int) -> list[dict]:
    rows = frame.iloc[::stride]
    return [{"med": r.median, "q1": r.q1, "q3": r.q3, "whislo": r.whisker_low, "whishi": r.whisker_high,
             "fliers": r.fliers} for r in rows.itertuples()]


def positions(stats: Artefact, outliers: Artefact):
    """Figs. 7-8: box plots of each disk's position (rad) across the trials at the sample times,
    mean, min and max curves, outliers as dots; an inset shows every sample of the first 0.2 s."""
    m = stats.meta
    colour = COLOURS.get(m["variant"], "k")
    dt = m["dt"]
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(2, 1, figsize=(8.0, 7.0), sharex=True)
        for d, ax in zip((1, 2), axes):
            f = stats.frame[stats.frame["disk"] == d].reset_index(drop=True)
            out = outliers.frame[outliers.frame["disk"] == d]
            f["fliers"] = [out.loc[np.isclose(out["t"], t), "th"].to_numpy() for t in f["t"]]
            for target, stride, width in ((ax, max(1, round(BOX_STRIDE / dt)), 0.6 * BOX_STRIDE), (None, 1, 0.6 * dt)):
                if target is None:
                    target = ax.inset_axes([0.58, 0.07, 0.4, 0.42])
                    f = f[f["t"] <= INSET_SPAN + 1e-9]
                target.bxp(_boxes(f, stride), positions=f["t"].iloc[::stride], widths=width, manage_ticks=False,
                           boxprops={"color": colour}, medianprops={"color": "k"}, whiskerprops={"color": colour},
                           capprops={"color": colour}, flierprops={"marker": ".", "markersize": 4, "markerfacecolor": "tab:red",
                                       "markeredgecolor": "tab:red"})
                target.plot(f["t"], f["mean"], color="k", lw=1, label="mean")
                target.plot(f["t"], f["max"], color="0.5", lw=0.8, ls="--", label="max / min")
                target.plot(f["t"], f["min"], color="0.5", lw=0.8, ls="--")
            target.set_xlim(-dt, INSET_SPAN + dt)
            target.set_xticks(np.linspace(0.0, INSET_SPAN, 5))
            target.set_title(f"first {INSET_SPAN:g} s", fontsize=8)
            target.tick_params(labelsize=7)
            _mark_tf(ax, m["tf"])
            ax.axhline(m["xf"], color="0.4", ls=":", lw=1, label=f"xf = {m['xf']:g} rad")
            ax.set_ylabel(f"th{d} (rad)")
            ax.set_title(f"{m['variant']}: disk {d}, {m['count']} trials (boxes every {BOX_STRIDE * 1e3:g} ms)", loc="left")
            ax.legend(loc="upper left", fontsize=8)
        axes[-1].set_xlabel("time t (s)")
        fig.tight_layout()
    return fig


def spring_torque(stats: list[Artefact]):
    """Figs. 9-10: max and mean |spring torque| k |th1 - th2| (N m) across the trials over time,
    each variant's design tf marked."""
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(8.0, 3.6))
        for st in stats:
            v, colour = st.meta["variant"], COLOURS.get(st.meta["variant"], "k")
            ax.plot(st.frame["t"], st.frame["max"], color=colour, lw=1.4, label=f"{v}: max")
            ax.plot(st.frame["t"], st.frame["mean"], color=colour, lw=1.0, ls="--", label=f"{v}: mean")
            ax.axvline(st.meta["tf"], color=colour, ls="-.", lw=1, label=f"{v}: design tf = {st.meta['tf']:.3f} s")
        ax.set_xlabel("time t (s)")
        ax.set_ylabel("|spring torque| k |th1 - th2| (N m)")
        ax.set_title(f"across {stats[0].meta['count']} trials of each design", loc="left")
        ax.legend(loc="upper right", fontsize=8)
        fig.tight_layout()
    return fig


def sensitivity_curves(curves: Artefact):
    """How each design degrades with one model error: per parameter (columns), disk 1's final
    error (% of xf) and the residual vibration energy (J, log scale; gaps where disk 1 had not
    stopped for good) against the relative error e, one line per design, the tolerances shaded."""
    f, m = curves.frame, curves.meta
    parameters = list(dict.fromkeys(f["parameter"]))
    tol = m["tolerance"]
    limit = max(30.0, 3 * tol["position_pct"])  # % of xf: the top row's scale
    off_scale = {d for d, g in f.groupby("design") if (g["th1_final_err_pct"].abs() > limit).all()}
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(2, len(parameters), figsize=(3.2 * len(parameters), 5.6), sharex=True,
                                 sharey="row", squeeze=False)
        for j, p in enumerate(parameters):
            top, bottom = axes[0, j], axes[1, j]
            top.axhspan(-tol["position_pct"], tol["position_pct"], color="0.9", lw=0)
            bottom.axhspan(1e-12, tol["energy"], color="0.9", lw=0)
            for design, g in f[f["parameter"] == p].groupby("design", sort=False):
                colour = COLOURS.get(design, "k")
                label = f"{design} (final error off the scale)" if design in off_scale else design
                top.plot(100 * g["rel_error"], g["th1_final_err_pct"], color=colour, lw=1.2, label=label)
                bottom.plot(100 * g["rel_error"], g["residual_vibration_energy"], color=colour, lw=1.2)
            top.set_title(f"true {p} = model {p} x (1 + e)", loc="left", fontsize=9)
            bottom.set_xlabel(f"e, error in {p} (%)")
            bottom.set_yscale("log")
        axes[0, 0].set_ylabel("disk 1 final error (% of xf)")
        axes[1, 0].set_ylabel("residual vibration energy (J)")
        axes[0, 0].set_ylim(-limit, limit)
        axes[1, 0].set_ylim(1e-9, 1.0)
        handles, labels = axes[0, 0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8)
        fig.tight_layout(rect=(0, 0.05, 1, 1))
    return fig


def sensitivity_map(surface: Artefact):
    """Disk 1's final error (% of xf) with two model errors at once, one panel per design:
    contours, the tolerance band bold."""
    f, m = surface.frame, surface.meta
    designs = list(dict.fromkeys(f["design"]))
    px, py = f["parameter_x"].iloc[0], f["parameter_y"].iloc[0]
    tol = m["tolerance"]["position_pct"]
    levels = np.arange(-30.0, 30.0 + 1e-9, 5.0)
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(1, len(designs), figsize=(4.4 * len(designs), 4.2), sharey=True, squeeze=False,
                                 layout="constrained")
        for ax, design in zip(axes[0], designs):
            g = f[f["design"] == design]
            n = int(round(np.sqrt(len(g))))
            ex = 100 * g["rel_error_x"].to_numpy().reshape(n, n)
            ey = 100 * g["rel_error_y"].to_numpy().reshape(n, n)
            err = np.clip(g["th1_final_err_pct"].to_numpy().reshape(n, n), levels[0], levels[-1])
            filled = ax.contourf(ex, ey, err, levels=levels, cmap="RdBu_r")
            ax.contour(ex, ey, err, levels=[-tol, tol], colors="k", linewidths=1.4, linestyles="solid")
            ax.set_title(design, loc="left")
            ax.set_xlabel(f"error in {px} (%)")
        axes[0, 0].set_ylabel(f"error in {py} (%)")
        fig.colorbar(filled, ax=axes[0].tolist(), label="disk 1 final error (% of xf, clipped at +-30)")
        fig.suptitle(f"Within +-{tol:g} % of xf between the bold lines", x=0.02, ha="left", fontsize=10)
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
    """Fit residuals of the identification: per pulse log, simulated minus measured encoder angle
    (counts) of disk 1 and disk 2 against t (s)."""
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(len(residuals), 1, figsize=(8.0, 1.6 * len(residuals)), sharex=True, squeeze=False)
        for ax, (name, r) in zip(axes[:, 0], residuals.items()):
            ax.plot(r.t, r.th1, lw=0.8, label="disk 1")
            ax.plot(r.t, r.th2, lw=0.8, label="disk 2")
            ax.set_title(name, loc="left", fontsize=9)
            ax.set_ylabel("counts")
        axes[0, 0].legend(loc="upper right", ncol=2, fontsize=8)
        axes[-1, 0].set_xlabel("time t (s)")
        fig.tight_layout()
    return fig
