"""Figures of the run, in one consistent style (the paper's figure numbers in docstrings)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; no display on CI or the rig's PC
import matplotlib.pyplot as plt  # noqa: E402

from .artefacts import Artefact  # noqa: E402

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
COLOURS = {"nonrobust": "tab:blue", "robust": "tab:orange"}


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


def save(fig, path: str | Path) -> None:
    """Save a figure atomically (temporary file + rename), without timestamps inside."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, metadata={"Software": None})
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
    finally:
        plt.close(fig)
