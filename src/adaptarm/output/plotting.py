"""Consistent matplotlib figures: labelled axes with units, legends, degrees at the edges."""

from __future__ import annotations

from pathlib import Path

import matplotlib as mpl
import numpy as np
from matplotlib.figure import Figure

from adaptarm.base.units import DEG_PER_RAD

__all__ = [
    "estimate_groups",
    "figure",
    "fit_titles",
    "parameter_unit",
    "PARAMETER_UNITS",
    "plot_result",
    "result_canvas",
    "save",
    "PNG_COMPRESS_LEVEL",
    "SAVE_DPI",
    "STYLE",
    "text_extents_px",
]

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


SAVE_DPI = 110
# zlib level of saved PNGs: 3 instead of PIL's 6 saves a tenth of adaptarm run's figure time
# (98 against 109 ms for the 4-panel figure) for files 5 % larger.
PNG_COMPRESS_LEVEL = 3


def _renderer(fig):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = fig.canvas if hasattr(fig.canvas, "get_renderer") else FigureCanvasAgg(fig)
    return canvas.get_renderer()


def _texts(fig):
    """The texts a reader reads: the figure's own, titles, axis labels and legend entries."""
    texts = list(fig.texts)
    for leg in fig.legends:
        texts += [*leg.get_texts(), leg.get_title()]
    for ax in fig.axes:
        texts += [ax.title, ax.xaxis.label, ax.yaxis.label]
        leg = ax.get_legend()
        if leg is not None:
            texts += [*leg.get_texts(), leg.get_title()]
    return [t for t in texts if t.get_visible() and t.get_text().strip()]


def fit_titles(fig, margin_px: float = 2.0) -> None:
    """Wrap every text wider than the figure (titles above all) onto more lines until it fits.

    A title longer than its figure is otherwise clipped at both edges of the saved image.
    """
    import textwrap

    width = fig.bbox.width
    for text in _texts(fig):
        for _ in range(6):
            box = text.get_window_extent(_renderer(fig))
            if box.width <= width - 2 * margin_px:
                break
            flat = " ".join(text.get_text().split())
            chars = max(12, int(len(flat) * (width - 2 * margin_px) / box.width * 0.92))
            text.set_text(textwrap.fill(flat, chars))


def text_extents_px(fig) -> list[tuple[float, float]]:
    """Left and right edge, in saved-image pixels, of every text drawn on the figure."""
    renderer = _renderer(fig)
    scale = SAVE_DPI / fig.dpi
    return [(b.x0 * scale, b.x1 * scale) for b in (t.get_window_extent(renderer) for t in _texts(fig))]


def save(fig, path: str | Path | None) -> None:
    """Fit the titles, lay out, and save atomically (if ``path``).

    The PNG carries the horizontal extents of its texts (``adaptarm:text_extents_px``), so that
    a reader of the image (the report's browser test) can check that no title is clipped.
    """
    if path is not None:
        import json

        from adaptarm.output.io import atomic_savefig

        fit_titles(fig)
        fig.tight_layout()
        # tight_layout leaves a placeholder layout engine behind, for which savefig draws the
        # whole figure once more before it draws it for the file: the same image, twice the cost.
        fig.set_layout_engine(None)
        fit_titles(fig)
        extents = json.dumps([[round(a, 1), round(b, 1)] for a, b in text_extents_px(fig)])
        extra = {"pil_kwargs": {"compress_level": PNG_COMPRESS_LEVEL}} if Path(path).suffix == ".png" else {}
        atomic_savefig(fig, Path(path), dpi=SAVE_DPI, metadata={"adaptarm:text_extents_px": extents}, **extra)


PARAMETER_UNITS = (("_kgm", "kg m"), ("_kg", "kg"), ("I", "kg m²"))


def parameter_unit(name: str) -> str:
    """The unit of a payload parameter by its name (``m_kg`` -> kg, ``mcx_kgm`` -> kg m, ``Ixx`` -> kg m²)."""
    for key, unit in PARAMETER_UNITS:
        if name.endswith(key) or (key == "I" and name.startswith("I")):
            return unit
    return "-"


def _joint_labels(result) -> list[str]:
    names = getattr(result.robot, "joint_names", None)
    n = result.q.shape[1]
    return list(names) if names is not None and len(names) == n else [f"joint {i + 1}" for i in range(n)]


def _legend(ax, title: str | None = None) -> None:
    """A legend outside the panel, on its right, so that it never covers a curve."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, title=title, title_fontsize=7)


def _plot_tracking(ax, result, labels, colors) -> None:
    prismatic = np.asarray(getattr(result.robot, "prismatic", np.zeros(len(labels), bool)), bool)
    scale = np.where(prismatic, 1.0, DEG_PER_RAD)
    t = result.t
    for i, label in enumerate(labels):
        c = colors[i % len(colors)]
        unit = " [m]" if prismatic[i] and not prismatic.all() else ""
        ax[0].plot(t, result.q[:, i] * scale[i], color=c, label=label + unit)
        ax[0].plot(t, result.q_ref[:, i] * scale[i], color=c, ls="--", lw=0.8)
        ax[1].plot(t, result.error[:, i] * scale[i], color=c, label=label)
    unit = "m" if prismatic.all() else ("deg" if not prismatic.any() else "deg or m")
    ax[0].set_ylabel(f"joint position [{unit}]")
    _legend(ax[0], title="solid: plant\ndashed: reference")
    ax[1].set_ylabel(f"error q_ref - q [{unit}]")
    _legend(ax[1])


def _plot_torque(ax, result, labels, colors) -> None:
    """Torques with their limits (dashed); the limits of joints far from them do not set the scale."""
    tau = result.tau
    limits = np.asarray(result.robot.torque_limits_Nm, float)
    peak = np.max(np.abs(tau), axis=0) if len(tau) else np.zeros(len(labels))
    for i, label in enumerate(labels):
        c = colors[i % len(colors)]
        ax.plot(result.t, tau[:, i], color=c, label=label)
    near = np.isfinite(limits) & (peak >= 0.5 * limits)
    for i in range(len(labels)):
        if np.isfinite(limits[i]) and limits[i] > 0:
            c = colors[i % len(colors)]
            for sign in (1.0, -1.0):
                ax.axhline(sign * limits[i], color=c, ls=(0, (4, 3)), lw=0.7, alpha=0.8)
    top = max(float(np.max(peak, initial=0.0)), float(np.max(limits[near], initial=0.0))) * 1.12
    if top > 0 and np.isfinite(top):
        ax.set_ylim(-top, top)
    ax.set_ylabel("torque [N m]")
    _legend(ax, title="dashed: limits")


def _plot_estimates(axes, result, groups, colors) -> None:
    th, tr = result.signals["theta_hat"], result.signals["theta_true"]
    for ax, (unit, idx) in zip(axes, groups.items(), strict=True):
        for k, i in enumerate(idx):
            c = colors[k % len(colors)]
            name = result.parameter_names[i]
            ax.plot(result.t, th[:, i], color=c, label=f"{name} estimate")
            ax.plot(result.t, tr[:, i], color=c, ls=":", lw=1.2)
        ax.set_ylabel(f"estimate [{unit}]")
        _legend(ax, title="dotted: true")


def estimate_groups(parameter_names) -> dict[str, list[int]]:
    """The estimate panels of :func:`plot_result`: the parameters' indices by unit."""
    groups: dict[str, list[int]] = {}
    for i, name in enumerate(parameter_names):
        groups.setdefault(parameter_unit(name), []).append(i)
    return groups


def result_canvas(panels: int):
    """The empty figure and axes of :func:`plot_result` with ``panels`` panels.

    It depends on no result, so a caller can build it while the simulation runs (the native
    loop frees the GIL) and pass it to :func:`plot_result` as ``canvas``.
    """
    return panels, *figure(panels, 1, sharex=True, width=8.5)


def plot_result(result, path=None, *, title: str | None = None, canvas=None):
    """The standard figure of a :class:`~adaptarm.sim.results.SimResult`.

    Panels: joint positions against the reference, tracking errors, torques with their
    limits, and (for an adaptive run) the estimates beside the true payload, one panel per
    unit. Joints carry the robot's joint names; every axis has its unit. ``canvas``, from
    :func:`result_canvas`, is used if it has the panels this result needs (else it is let go).
    """
    groups = estimate_groups(result.parameter_names) if "theta_hat" in result.signals else {}
    panels = 3 + len(groups)
    fig, axes = canvas[1:] if canvas is not None and canvas[0] == panels else result_canvas(panels)[1:]
    ax = axes[:, 0]
    labels = _joint_labels(result)
    colors = mpl.rcParams["axes.prop_cycle"].by_key()["color"]
    _plot_tracking(ax, result, labels, colors)
    _plot_torque(ax[2], result, labels, colors)
    if groups:
        _plot_estimates(ax[3:], result, groups, colors)
    ax[-1].set_xlabel("time [s]")
    fig.suptitle(title or f"{result.controller_name} on {result.robot.name}", fontsize=10)
    save(fig, path)
    return fig
