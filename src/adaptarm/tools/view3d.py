"""``adaptarm animate RUN_DIR --3d``: a self-contained HTML page with a 3D animation of a run.

The scene is built with Pinocchio's :class:`~pinocchio.visualize.MeshcatVisualizer` on a
MeshCat ``Visualizer`` whose window records the drawing commands instead of sending them to a
server; the page inlines MeshCat's viewer script and replays the commands, so it opens from
disk with no server and no network. The arm is drawn with the URDF's visual meshes when its
file has them and they load, else with capsules along the links (and a sphere for the
payload while one is carried).
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

import numpy as np
import pinocchio as pin

from adaptarm.base.errors import ConfigError
from adaptarm.output.outputs import check_output_file

__all__ = ["capsule_geometry", "scene_html", "write_3d"]

LINK_RADIUS_FRACTION = 0.04  # capsule radius as a fraction of the arm's reach


class _RecordingWindow:
    """A MeshCat window that keeps the packed commands, in order, instead of sending them."""

    def __init__(self) -> None:
        self.packets: list[bytes] = []

    def send(self, command) -> None:
        import umsgpack

        self.packets.append(umsgpack.packb(command.lower()))


def _segment_placement(v: np.ndarray) -> pin.SE3:
    """The placement of a capsule (axis z, centred) that spans the segment from 0 to ``v``."""
    length = float(np.linalg.norm(v))
    z = v / length
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    return pin.SE3(np.column_stack([x, np.cross(z, x), z]), v / 2)


def capsule_geometry(robot) -> pin.GeometryModel:
    """Capsules from each joint's origin to its children's (and to the tool point), a sphere per joint."""
    import coal

    model = robot.bare_model
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    reach = max(float(np.max([np.linalg.norm(m.translation) for m in data.oMi])), 0.1)
    radius = LINK_RADIUS_FRACTION * reach
    geom = pin.GeometryModel()
    segments = [
        (model.parents[j], model.jointPlacements[j].translation, f"link_{j}") for j in range(1, model.njoints)
    ]
    segments.append((robot.tool_joint_id, robot.tool_placement.translation, "tool"))
    for parent, v, name in segments:
        v = np.asarray(v, float)
        if float(np.linalg.norm(v)) > 1e-6:
            shape = coal.Capsule(radius, float(np.linalg.norm(v)))
            obj = pin.GeometryObject(name, int(parent), _segment_placement(v), shape)
            obj.meshColor = np.array([0.55, 0.6, 0.68, 1.0])
            geom.addGeometryObject(obj)
    for j in range(1, model.njoints):
        obj = pin.GeometryObject(f"joint_{j}", j, pin.SE3.Identity(), coal.Sphere(1.3 * radius))
        obj.meshColor = np.array([0.25, 0.25, 0.28, 1.0])
        geom.addGeometryObject(obj)
    return geom, radius


def _visual_geometry(robot) -> tuple[pin.GeometryModel, str]:
    """The URDF's visual meshes when they load against the robot's model, else capsules."""
    src = Path(getattr(robot, "source", "") or "")
    if src.suffix == ".urdf" and src.is_file():
        try:
            geom = pin.buildGeomFromUrdf(
                robot.bare_model, str(src), pin.GeometryType.VISUAL, [str(src.parent)]
            )
            if geom.ngeoms > 0:
                return geom, "meshes"
        except Exception:  # noqa: BLE001 - a mesh that does not load falls back to capsules
            pass
    geom, _ = capsule_geometry(robot)
    return geom, "capsules"


def _payload_geometry(robot, geom: pin.GeometryModel) -> str:
    import coal

    _, radius = capsule_geometry(robot)
    obj = pin.GeometryObject("payload", robot.tool_joint_id, robot.tool_placement, coal.Sphere(2.2 * radius))
    obj.meshColor = np.array([1.0, 0.55, 0.1, 1.0])
    geom.addGeometryObject(obj)
    return "payload"


def scene_html(
    robot, t: np.ndarray, q: np.ndarray, carried: np.ndarray, *, fps: int = 25, progress=None
) -> tuple[str, str]:
    """The self-contained page and what the arm is drawn with (``"meshes"`` or ``"capsules"``)."""
    import meshcat
    import meshcat.animation
    from pinocchio.visualize import MeshcatVisualizer

    geom, drawn = _visual_geometry(robot)
    with_payload = bool(np.any(carried))
    if with_payload:
        _payload_geometry(robot, geom)
    window = _RecordingWindow()
    vis = meshcat.Visualizer(window=window)
    viz = MeshcatVisualizer(robot.bare_model, geom, geom)
    viz.initViewer(viewer=vis)
    viz.loadViewerModel(rootNodeName=robot.name or "robot")
    payload_node = (
        viz.getViewerNodeName(geom.geometryObjects[geom.getGeometryId("payload")], pin.GeometryType.VISUAL)
        if with_payload
        else None
    )
    anim = meshcat.animation.Animation(default_framerate=fps)
    for k in range(len(t)):
        with anim.at_frame(vis, k) as frame:
            viz.viewer = frame
            viz.display(q[k])
            if payload_node is not None:
                frame[payload_node].set_property("visible", "boolean", bool(carried[k]))
        if progress is not None:
            progress(k + 1, len(t))
    viz.viewer = vis
    vis.set_animation(anim, play=True, repetitions=1000)
    return _page(window.packets, title=f"{robot.name}: adaptarm run"), drawn


def _page(packets: list[bytes], *, title: str) -> str:
    from importlib import resources

    script = (resources.files("meshcat") / "viewer" / "dist" / "main.min.js").read_text(encoding="utf-8")
    data = ",".join(f'"{base64.b64encode(p).decode("ascii")}"' for p in packets)
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body {{ margin: 0; }} #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}</style>
</head><body><div id="meshcat-pane"></div>
<script>{script}</script>
<script>
const viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
const commands = [{data}];
for (const c of commands) {{
  const bytes = Uint8Array.from(atob(c), ch => ch.charCodeAt(0));
  viewer.handle_command_bytearray(bytes);
}}
</script></body></html>
"""


def write_3d(
    run_dir: str | Path, out: str | Path, *, max_frames: int = 250, fps: int = 25, progress=None
) -> tuple[Path, str]:
    """Write the 3D page of a run folder; returns its path and what the arm is drawn with."""
    from adaptarm.output.io import atomic_write_text
    from adaptarm.tools.animate import load_run

    out = Path(out)
    if out.suffix != ".html":
        raise ConfigError("--out", f"a 3D view is an .html page, got {out.name}")
    _sc, robot, t, q, _q_ref, carried = load_run(Path(run_dir))
    check_output_file(out)
    idx = np.unique(np.linspace(0, len(t) - 1, min(max_frames, len(t))).astype(int))
    text, drawn = scene_html(robot, t[idx], q[idx], carried[idx], fps=fps, progress=progress)
    atomic_write_text(out, text)
    return out, drawn
