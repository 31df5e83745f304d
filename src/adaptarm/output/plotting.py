"""Consistent matplotlib figures: labelled axes with units, legends, degrees at the edges."""

from __future__ import annotations

from pathlib import Path

import matplotlib as mpl
from matplotlib.figure import Figure

from adaptarm.base.units import DEG_PER_RAD

__all__ = ["figure", "plot_result", "save", "STYLE"]

STYLE = {
    "figure.dpi": 110,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.frameon": False,
    "font.size": 9,
}


def figure(nrows: int = 1, ncols: int = 1, *, width: float = 7.0, height_per_row: float = 2.2, **kw):
    """A figure in the house style.

    A plain :class:`matplotlib.figure.Figure`, not a pyplot one: importing or using adaptarm
    neither selects a backend nor registers figures with pyplot, so notebooks keep their own
    backend and long sweeps keep no figures alive.
    """
    with mpl.rc_context(STYLE):
        fig = Figure(figsize=(width, height_per_row * nrows + 0.6))
        axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
        ax.spines["top"].set_visible(False)
        ax.spines["right"].set_visible(False)
    return fig, axes


def save(fig, path: str | Path | None) -> None:
    """Save atomically (if ``path``)."""
    if path is not None:
        from adaptarm.output.io import atomic_savefig

        fig.tight_layout()
        atomic_savefig(fig, Path(path), dpi=110)


def plot_result(result, path=None, *, title: str | None = None):
    """Standard four-panel figure of a :class:`~adaptarm.sim.results.SimResult`."""
    has_theta = "theta_hat" in result.signals
    rows = 4 if has_theta else 3
    fig, axes = figure(rows, 1, sharex=True)
    ax = axes[:, 0]
    t = result.t
    n = result.q.shape[1]
    colors = mpl.rcParams["axes.prop_cycle"].by_key()["color"]
    for i in range(n):
        c = colors[i % len(colors)]
        ax[0].plot(t, result.q[:, i] * DEG_PER_RAD, color=c, label=f"q{i + 1}")
        ax[0].plot(t, result.q_ref[:, i] * DEG_PER_RAD, color=c, ls="--", lw=0.8)
        ax[1].plot(t, result.error[:, i] * DEG_PER_RAD, color=c, label=f"joint {i + 1}")
        ax[2].plot(t, result.tau[:, i], color=c, label=f"tau{i + 1}")
    ax[0].set_ylabel("joint angle [deg]")
    ax[0].legend(ncol=min(n, 6), fontsize=7, title="solid: plant, dashed: reference", title_fontsize=7)
    ax[1].set_ylabel("error q_ref - q [deg]")
    ax[2].set_ylabel("torque [N m]")
    if has_theta:
        th, tr = result.signals["theta_hat"], result.signals["theta_true"]
        for i, name in enumerate(result.parameter_names):
            c = colors[i % len(colors)]
            ax[3].plot(t, th[:, i], color=c, label=f"{name} estimate")
            ax[3].plot(t, tr[:, i], color=c, ls=":", lw=1.0)
        ax[3].set_ylabel("parameter")
        ax[3].legend(fontsize=7, ncol=min(len(result.parameter_names), 5))
    ax[-1].set_xlabel("time [s]")
    fig.suptitle(title or f"{result.controller_name} on {result.robot.name}", fontsize=10)
    save(fig, path)
    return fig
