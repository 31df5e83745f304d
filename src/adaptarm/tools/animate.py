"""``adaptarm animate RUN_DIR``: a stick-figure animation of a saved run.

Reads ``scenario.json`` and ``timeseries.csv`` written by ``adaptarm run``, rebuilds the
robot, and draws a side view (x-z) and a top view (x-y) of the links, the tool path so far,
the reference tool point, the payload while it is carried, and the time.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pinocchio as pin

from adaptarm.base.errors import ConfigError
from adaptarm.output.outputs import check_output_file

__all__ = ["animate", "load_run"]


def _read_timeseries(path: Path, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``t``, ``q`` and ``q_ref`` from a run's CSV; a bad file is a one-line error naming the row."""
    need = ["t_s", *(f"q_rad_{i + 1}" for i in range(n)), *(f"q_ref_rad_{i + 1}" for i in range(n))]
    try:
        with path.open(newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if not header:
                raise ConfigError(str(path), "is empty; give a folder written by `adaptarm run`")
            col = {name: i for i, name in enumerate(header)}
            missing = [c for c in need if c not in col]
            if missing:
                raise ConfigError(str(path), f"has no column {missing[0]!r} (a run of another robot?)")
            idx = [col[c] for c in need]
            rows = []
            for line_no, row in enumerate(reader, start=2):
                if len(row) != len(header):
                    raise ConfigError(
                        str(path), f"row {line_no} has {len(row)} fields, the header {len(header)}"
                    )
                try:
                    rows.append([float(row[i]) for i in idx])
                except ValueError:
                    raise ConfigError(
                        str(path), f"row {line_no} holds a value that is not a number"
                    ) from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ConfigError(str(path), f"cannot read: {exc}") from None
    data = np.array(rows, dtype=float).reshape(-1, len(need))
    finite = np.all(np.isfinite(data), axis=1)  # a diverged run's last rows may be non-finite
    data = data[finite]
    if len(data) < 2:
        raise ConfigError(str(path), f"has {len(data)} finite rows; an animation needs at least two")
    if np.any(np.diff(data[:, 0]) <= 0):
        raise ConfigError(str(path), "t_s is not increasing")
    return data[:, 0], data[:, 1 : n + 1], data[:, n + 1 :]


def load_run(run_dir: Path):
    from adaptarm.scenario.build import build_payload, build_robot
    from adaptarm.scenario.record import load_record

    ts_path = run_dir / "timeseries.csv"
    sc = load_record(run_dir)
    if not ts_path.is_file():
        raise ConfigError("animate", f"{ts_path} not found; give a folder written by `adaptarm run`")
    robot = build_robot(sc)
    initial, events = build_payload(sc)
    t, q, q_ref = _read_timeseries(ts_path, robot.n)
    carried = np.full(len(t), initial is not None and initial.mass_kg > 0)
    for ev in sorted(events, key=lambda e: e.t_s):
        carried[t >= ev.t_s] = ev.payload is not None and ev.payload.mass_kg > 0
    return sc, robot, t, q, q_ref, carried


def _points(robot, q: np.ndarray) -> np.ndarray:
    """World positions of the base, every joint origin and the tool point, shape (n + 2, 3)."""
    model = robot.bare_model
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    pts = [np.zeros(3)] + [np.array(data.oMi[j].translation) for j in range(1, model.njoints)]
    pts.append(np.array((data.oMi[robot.tool_joint_id] * robot.tool_placement).translation))
    return np.array(pts)


def _stick_figure(sc, robot, t, pts, ref_tool, frames, dpi: int):
    """The figure, its static background, and the per-frame artists of the two views."""
    from adaptarm.output.plotting import figure

    fig, axes = figure(1, 2, width=10.0, height_per_row=4.2)
    fig.set_dpi(dpi)
    views = (
        (axes[0, 0], (0, 2), "side view: x [m]", "z [m]"),
        (axes[0, 1], (0, 1), "top view: x [m]", "y [m]"),
    )
    reach = float(np.abs(pts).max()) * 1.1 + 0.05
    artists = []
    for ax, (i, j), xl, yl in views:
        ax.set_xlim(-reach, reach)
        ax.set_ylim(-reach if j == 1 else min(-0.1, float(pts[..., 2].min()) - 0.1), reach)
        ax.set_aspect("equal")
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        style = {"animated": True}
        (links,) = ax.plot([], [], "o-", lw=3, color="0.25", ms=5, label="links", **style)
        (path,) = ax.plot([], [], "-", lw=1, color="tab:blue", label="tool path", **style)
        (refp,) = ax.plot([], [], "x", ms=9, mew=2, color="tab:red", label="reference tool point", **style)
        (load,) = ax.plot([], [], "s", ms=11, color="tab:orange", label="payload", **style)
        artists.append((ax, i, j, links, path, refp, load))
    # the legend sits outside the views, under them, so that it never covers the arm
    fig.legend(handles=[a for a in artists[0][3:]], loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.subplots_adjust(bottom=0.2, top=0.88, wspace=0.25)
    stamp = fig.text(0.5, 0.95, "", ha="center", fontsize=10, animated=True)
    return fig, artists, stamp


def _frames(sc, robot, t, pts, ref_tool, carried, frames, dpi: int, progress=None):
    """RGB frames drawn by blitting: the axes once, then only the moving artists per frame."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image

    fig, artists, stamp = _stick_figure(sc, robot, t, pts, ref_tool, frames, dpi)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for f in range(len(frames)):
        canvas.restore_region(background)
        for ax, i, j, links, path, refp, load in artists:
            p = pts[f]
            links.set_data(p[:, i], p[:, j])
            path.set_data(pts[: f + 1, -1, i], pts[: f + 1, -1, j])
            refp.set_data([ref_tool[f, i]], [ref_tool[f, j]])
            load.set_data(([p[-1, i]], [p[-1, j]]) if carried[frames[f]] else ([], []))
            for artist in (path, links, refp, load):
                ax.draw_artist(artist)
        stamp.set_text(f"{sc.name}: {robot.name}, t = {t[frames[f]]:.2f} s")
        fig.draw_artist(stamp)
        images.append(
            Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba()).convert("RGB")
        )
        if progress is not None:
            progress(f + 1, len(frames))
    return images


def _save_gif(images, out: Path, fps: int) -> None:
    """One palette for the whole GIF (from the first and last frames), mapped without dithering.

    A figure has few colours; quantising every frame on its own costs most of the time.
    """
    from PIL import Image

    from adaptarm.output.io import atomic_file

    w, h = images[0].size
    sample = Image.new("RGB", (w, 2 * h))
    sample.paste(images[0], (0, 0))
    sample.paste(images[-1], (0, h))
    palette = sample.quantize(colors=64, method=Image.Quantize.MEDIANCUT)
    frames = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
    with atomic_file(out) as f:
        frames[0].save(
            f, format="GIF", save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0
        )


def _save_mp4(images, out: Path, fps: int) -> None:
    import matplotlib.animation as animation

    if not animation.FFMpegWriter.isAvailable():
        raise ConfigError("--out", "writing .mp4 needs ffmpeg on the PATH; use a .gif instead")
    import subprocess

    w, h = images[0].size
    tmp = out.with_name(f".{out.stem}.tmp{out.suffix}")
    cmd = ["ffmpeg", "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}"]
    cmd += [
        "-r",
        str(fps),
        "-i",
        "-",
        "-pix_fmt",
        "yuv420p",
        "-vf",
        "pad=ceil(iw/2)*2:ceil(ih/2)*2",
        str(tmp),
    ]
    try:
        subprocess.run(cmd, input=b"".join(im.tobytes() for im in images), check=True, capture_output=True)
        tmp.replace(out)
    except (OSError, subprocess.CalledProcessError) as exc:
        tmp.unlink(missing_ok=True)
        raise ConfigError("--out", f"ffmpeg could not write {out}: {exc}") from None


def animate(
    run_dir: str | Path,
    out: str | Path | None = None,
    *,
    fps: int = 20,
    max_frames: int = 100,
    dpi: int = 72,
    progress=None,
) -> Path:
    """Write a GIF (or MP4, if ffmpeg is available) of the run; returns its path.

    Parameters
    ----------
    run_dir : str or Path
        A folder written by ``adaptarm run``.
    out : str or Path, optional
        ``.gif`` or ``.mp4`` (default ``RUN_DIR/animation.gif``).
    fps, max_frames, dpi : int
        Frame rate, number of frames (evenly spaced over the run) and resolution.
    progress : callable, optional
        Called as ``progress(done, total)`` after each frame.
    """
    run_dir = Path(run_dir)
    out = Path(out) if out else run_dir / "animation.gif"
    if out.suffix not in (".gif", ".mp4"):
        raise ConfigError("--out", f"expected a .gif, .mp4 (or, with --3d, .html) file, got {out.name}")
    if out.suffix == ".mp4":  # before any figure exists
        import matplotlib.animation as animation

        if not animation.FFMpegWriter.isAvailable():
            raise ConfigError("--out", "writing .mp4 needs ffmpeg on the PATH; use a .gif instead")
    sc, robot, t, q, q_ref, carried = load_run(run_dir)
    check_output_file(out)
    frames = np.unique(np.linspace(0, len(t) - 1, min(max_frames, len(t))).astype(int))
    pts = np.array([_points(robot, q[k]) for k in frames])
    ref_tool = np.array([_points(robot, q_ref[k])[-1] for k in frames])
    images = _frames(sc, robot, t, pts, ref_tool, carried, frames, dpi, progress)
    out.parent.mkdir(parents=True, exist_ok=True)
    (_save_gif if out.suffix == ".gif" else _save_mp4)(images, out, fps)
    return out
