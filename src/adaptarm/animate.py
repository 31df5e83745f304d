"""``adaptarm animate RUN_DIR``: a stick-figure animation of a saved run.

Reads ``scenario.json`` and ``timeseries.csv`` written by ``adaptarm run``, rebuilds the
robot, and draws a side view (x-z) and a top view (x-y) of the links, the tool path so far,
the reference tool point, the payload while it is carried, and the time.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pinocchio as pin

from .errors import ConfigError


def _load_run(run_dir: Path):
    from . import scenarios
    from .build import build_payload, build_robot

    sc_path, ts_path = run_dir / "scenario.json", run_dir / "timeseries.csv"
    for p in (sc_path, ts_path):
        if not p.is_file():
            raise ConfigError("animate", f"{p} not found; give a folder written by `adaptarm run`")
    raw = json.loads(sc_path.read_text())
    source = raw.pop("source", "")
    sc = scenarios.from_dict(raw, source=source)
    robot = build_robot(sc)
    initial, events = build_payload(sc)
    with ts_path.open() as f:
        reader = csv.reader(f)
        header = next(reader)
        data = np.array([[float(x) for x in row] for row in reader])
    col = {name: i for i, name in enumerate(header)}
    n = robot.n
    t = data[:, col["t_s"]]
    q = data[:, [col[f"q_rad_{i + 1}"] for i in range(n)]]
    q_ref = data[:, [col[f"q_ref_rad_{i + 1}"] for i in range(n)]]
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


def animate(
    run_dir: str | Path, out: str | Path | None = None, *, fps: int = 20, max_frames: int = 100, dpi: int = 72
) -> Path:
    """Write a GIF (or MP4, if ffmpeg is available) of the run; returns its path."""
    import matplotlib.animation as animation

    from .plotting import figure

    run_dir = Path(run_dir)
    out = Path(out) if out else run_dir / "animation.gif"
    if out.suffix not in (".gif", ".mp4"):
        raise ConfigError("--out", f"expected a .gif or .mp4 file, got {out.name}")
    sc, robot, t, q, q_ref, carried = _load_run(run_dir)
    if len(t) < 2:
        raise ConfigError("animate", "the run has fewer than two samples")
    frames = np.unique(np.linspace(0, len(t) - 1, min(max_frames, len(t))).astype(int))
    pts = np.array([_points(robot, q[k]) for k in frames])
    ref_tool = np.array([_points(robot, q_ref[k])[-1] for k in frames])
    fig, axes = figure(1, 2, width=9.0, height_per_row=4.2)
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
        (links,) = ax.plot([], [], "o-", lw=3, color="0.25", ms=5, label="links")
        (path,) = ax.plot([], [], "-", lw=1, color="tab:blue", label="tool path")
        (refp,) = ax.plot([], [], "x", ms=9, mew=2, color="tab:red", label="reference tool point")
        (load,) = ax.plot([], [], "s", ms=11, color="tab:orange", label="payload")
        artists.append((ax, i, j, links, path, refp, load))
    axes[0, 0].legend(loc="lower left", fontsize=7)
    stamp = fig.suptitle("")

    def draw(f):
        for _ax, i, j, links, path, refp, load in artists:
            p = pts[f]
            links.set_data(p[:, i], p[:, j])
            path.set_data(pts[: f + 1, -1, i], pts[: f + 1, -1, j])
            refp.set_data([ref_tool[f, i]], [ref_tool[f, j]])
            if carried[frames[f]]:
                load.set_data([p[-1, i]], [p[-1, j]])
            else:
                load.set_data([], [])
        stamp.set_text(f"{sc.name}: {robot.name}, t = {t[frames[f]]:.2f} s")
        return []

    anim = animation.FuncAnimation(fig, draw, frames=len(frames), blit=False)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.tmp{out.suffix}")
    if out.suffix == ".gif":
        writer = animation.PillowWriter(fps=fps)
        kwargs = {"dpi": dpi}
    else:
        if not animation.FFMpegWriter.isAvailable():
            raise ConfigError("--out", "writing .mp4 needs ffmpeg on the PATH; use a .gif instead")
        writer = animation.FFMpegWriter(fps=fps)
        kwargs = {"dpi": dpi}
    anim.save(tmp, writer=writer, **kwargs)
    tmp.replace(out)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return out
