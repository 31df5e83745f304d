"""SDF files through adaptarm's SDF-to-URDF translation: the same arm as a URDF written by hand.

``arm3_posed.sdf`` (SDF 1.6) has rotated link poses, a joint pose offset from its child link, a
rotated non-diagonal inertial, an unnormalised axis off z and a model pose in the world;
``arm3_posed.urdf`` is that arm derived by hand (its comment shows the frame algebra), and
``arm3_posed_relative.sdf`` is it again in SDF 1.7 with ``relative_to``, ``expressed_in`` and a
``<frame>`` for the tool.
"""

import json
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from adaptarm.base.errors import ConfigError
from adaptarm.cli import main
from adaptarm.model import robots

FIX = Path(__file__).resolve().parent / "fixtures" / "robots"
POSED, RELATIVE = FIX / "arm3_posed.sdf", FIX / "arm3_posed_relative.sdf"
HALF_PI = "1.5707963267948966"

pytestmark = pytest.mark.skipif(
    bool(getattr(pin, "WITH_SDFORMAT", False)), reason="Pinocchio's own SDF parser reads SDF here"
)


def _hand_urdf():
    return robots.from_file(FIX / "arm3_posed.urdf")


def _variant(tmp_path, source: Path, *edits: tuple[str, str]) -> Path:
    text = source.read_text()
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / source.name
    path.write_text(text)
    return path


def _assert_same_arm(a, b, rng, tol=1e-10) -> float:
    """Mass matrix, gravity torque and tool pose agree at 8 random q; returns the largest gap."""
    assert a.joint_names == b.joint_names
    worst = 0.0
    for _ in range(8):
        q = rng.uniform(-2.5, 2.5, a.n)
        gaps = (
            np.abs(a.mass_matrix(q) - b.mass_matrix(q)).max(),
            np.abs(a.gravity(q) - b.gravity(q)).max(),
            np.abs(a.tool_pose(q).homogeneous - b.tool_pose(q).homogeneous).max(),
        )
        worst = max(worst, *gaps)
    assert worst < tol
    return worst


@pytest.mark.parametrize("sdf", [POSED, RELATIVE], ids=["sdf-1.6", "sdf-1.7-relative_to"])
def test_posed_sdf_is_the_hand_written_urdf(sdf, rng):
    hand, arm = _hand_urdf(), robots.from_file(sdf)
    _assert_same_arm(arm, hand, rng)
    assert arm.name == "arm3_posed" and arm.n == 3
    np.testing.assert_allclose(arm.position_limits_rad, hand.position_limits_rad)
    np.testing.assert_allclose(arm.torque_limits_Nm, [80.0, 80.0, 40.0])
    np.testing.assert_allclose(arm.viscous_friction_Nms, [0.1, 0.1, 0.05])  # <dynamics> reaches the friction
    np.testing.assert_allclose(arm.coulomb_friction_Nm, [0.02, 0.02, 0.01])
    assert sum(i.mass for i in arm.model.inertias) == pytest.approx(8.0)


def test_link_frames_stay_where_the_sdf_places_them(rng):
    """link2's URDF frame is the elbow_lift joint frame; its Pinocchio frame is the SDF link2 frame."""
    arm, hand = robots.from_file(POSED), _hand_urdf()
    model_in_world = pin.SE3(pin.rpy.rpyToMatrix(0, 0, np.pi / 2), np.array([0.2, -0.1, 0.0]))
    link2_in_model = pin.SE3(pin.rpy.rpyToMatrix(np.pi / 2, 0, 0), np.array([0.0, 0.0, 0.35]))
    link2_in_joint = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.05]))  # the joint is 5 cm below link2
    for q in [np.zeros(3), *rng.uniform(-2.5, 2.5, (4, 3))]:
        frames = {}
        for name, robot in (("sdf", arm), ("urdf", hand)):
            data = robot.model.createData()
            pin.framesForwardKinematics(robot.model, data, q)
            frames[name] = data.oMf[robot.model.getFrameId("link2", pin.FrameType.BODY)]
        expected = frames["urdf"] * link2_in_joint
        assert np.abs(frames["sdf"].homogeneous - expected.homogeneous).max() < 1e-12
        if not q.any():  # at q = 0: the file's own numbers, model pose times link pose
            np.testing.assert_allclose(
                frames["sdf"].homogeneous, (model_in_world * link2_in_model).homogeneous, atol=1e-12
            )


@pytest.mark.parametrize(
    "edits",
    [
        [(f"<pose>0 0 0.15 0 0 {HALF_PI}</pose>", '<pose degrees="true">0 0 0.15 0 0 90</pose>')],
        [
            (
                f"<pose>0 0 0.35 {HALF_PI} 0 0</pose>",
                '<pose rotation_format="quat_xyzw">0 0 0.35 0.7071067811865476 0 0 0.7071067811865476</pose>',
            )
        ],
        [("<xyz>0 3 4</xyz>", "<xyz>0 -0.8 0.6</xyz><use_parent_model_frame>true</use_parent_model_frame>")],
        [
            ('<model name="arm3_posed">', '<world name="w"><model name="arm3_posed">'),
            ("</sdf>", "</world></sdf>"),
        ],
        [('<joint name="fix_base" type="fixed"><parent>world</parent><child>base_link</child></joint>', "")],
    ],
    ids=["degrees", "quaternion", "axis-in-model-frame", "in-a-world", "fixed-to-nothing"],
)
def test_other_spellings_of_the_same_arm_give_the_same_model(tmp_path, rng, edits):
    _assert_same_arm(robots.from_file(_variant(tmp_path, POSED, *edits)), _hand_urdf(), rng)


LINK2_INERTIAL = (
    "<inertial><pose>0 0 0.1 0.3 -0.2 0.5</pose><mass>2</mass>\n        <inertia><ixx>0.02</ixx><iyy>0.025</iyy>"
    "<izz>0.008</izz><ixy>0.001</ixy><ixz>0</ixz><iyz>0.0005</iyz></inertia></inertial>"
)
LAUGHS = (
    '<?xml version="1.0"?><!DOCTYPE l [<!ENTITY a "aaaaaaaaaa">'
    + "".join(f'<!ENTITY {chr(98 + i)} "{("&" + chr(97 + i) + ";") * 10}">' for i in range(9))
    + ']>\n<sdf version="1.6">&j;</sdf>'
)


@pytest.mark.parametrize(
    "source, edits, message",
    [
        (
            POSED,
            [("</model>\n</sdf>", '<model name="gripper"><link name="finger"/></model></model></sdf>')],
            r"model 'arm3_posed' nests model 'gripper'; .*move the nested model's links and joints",
        ),
        (
            POSED,
            [('<link name="tool0">', '<include><uri>model://gripper</uri></include><link name="tool0">')],
            r"<include> of model://gripper is not resolved .*gz sdf -p FILE",
        ),
        (
            POSED,
            [('name="wrist" type="revolute"', 'name="wrist" type="ball"')],
            r"joint 'wrist' has type 'ball'",
        ),
        (
            RELATIVE,
            [('relative_to="elbow_mount"', 'relative_to="elbow_mnt"')],
            r"link 'link3' <pose relative_to='elbow_mnt'>: no link, joint or frame .* is named 'elbow_mnt'",
        ),
        (
            RELATIVE,
            [('<pose relative_to="link1">0.05', "<pose>0.05")],
            r"goes round a cycle: (link2 -> elbow_lift -> link2|elbow_lift -> link2 -> elbow_lift)$",
        ),
        (POSED, [(LINK2_INERTIAL, "")], r"link link2 moved by a joint has no <inertial>"),
        (
            POSED,
            [("<inertia><ixx>0.005</ixx><iyy>0.005</iyy><izz>0.001</izz>", "<inertia><ixx>0.005</ixx>")],
            r"link 'link3' <inertial> lacks <mass> or <inertia> ixx iyy izz: SDF's defaults",
        ),
        (
            POSED,
            [
                (
                    '<model name="arm3_posed">',
                    '<world name="w"><model name="ground"/><model name="arm3_posed">',
                ),
                ("</sdf>", "</world></sdf>"),
            ],
            r"2 models \('ground', 'arm3_posed'\); adaptarm reads one arm",
        ),
        (
            POSED,
            [('<?xml version="1.0"?>', LAUGHS)],
            r"limit on input amplification factor",
        ),
    ],
    ids=[
        "nested-model",
        "include",
        "ball-joint",
        "unknown-relative_to",
        "pose-cycle",
        "no-inertial",
        "no-izz",
        "two-models",
        "billion-laughs",
    ],
)
def test_what_the_translation_cannot_hold_is_refused_in_one_line(tmp_path, source, edits, message):
    path = _variant(tmp_path, source, *edits)
    with pytest.raises(ConfigError, match=rf"^robot.urdf: (cannot parse )?{path.name}:? .*{message}") as err:
        robots.from_file(path)
    assert "\n" not in str(err.value)


def test_sdf_mimic_limits_and_efforts_map_to_the_urdf_ones(tmp_path, rng):
    """A mimic follows ``multiplier (q - reference) + offset``; no limits: continuous; effort -1: none."""
    link4 = (
        '<link name="link4"><pose>0 0 0.7 0 0 0</pose><inertial><mass>0.5</mass><inertia><ixx>0.001</ixx>'
        "<iyy>0.001</iyy><izz>0.001</izz></inertia></inertial></link>\n"
        '    <joint name="wrist_mimic" type="revolute"><parent>link3</parent><child>link4</child><axis><xyz>0 1 0</xyz>'
        "<limit><lower>-9</lower><upper>9</upper><effort>5</effort><velocity>1</velocity></limit>"
        '<mimic joint="elbow"><multiplier>2</multiplier><offset>0.1</offset><reference>0.05</reference></mimic>'
        "</axis></joint>\n  </model>"
    )
    path = _variant(
        tmp_path,
        FIX / "arm3.sdf",
        ("<lower>-2.5</lower><upper>2.5</upper><effort>80</effort>", "<effort>80</effort>"),  # shoulder_pan
        ("<effort>40</effort>", "<effort>-1</effort>"),  # elbow: SDF's "no limit"
        ("</model>", link4),
    )
    with pytest.raises(ConfigError, match=r"no positive effort limit for elbow"):
        robots.from_file(path, tool_frame="tool0")
    arm = robots.from_file(path, tool_frame="tool0", torque_limits_Nm=[80, 80, 40])
    assert arm.n == 3 and arm.has_mimic
    assert tuple(arm.position_limits_rad[0]) == (-np.inf, np.inf)  # a revolute joint without limits
    data = arm.model.createData()
    for q in rng.uniform(-2.0, 2.0, (4, 3)):
        pin.framesForwardKinematics(arm.model, data, q)
        link3, link4 = (data.oMf[arm.model.getFrameId(n, pin.FrameType.BODY)] for n in ("link3", "link4"))
        angle = 2.0 * (q[2] - 0.05) + 0.1
        np.testing.assert_allclose(link3.actInv(link4).rotation, pin.rpy.rpyToMatrix(0, angle, 0), atol=1e-12)


def test_inspect_an_sdf_then_run_its_starter(tmp_path, capsys):
    starter, out = tmp_path / "s.toml", tmp_path / "run"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["inspect", str(POSED), "--scenario-out", str(starter)]) == 0
        printed = capsys.readouterr().out
        assert (
            "> tool0  (on wrist)" in printed and "note: read by adaptarm's SDF-to-URDF translation" in printed
        )
        assert main(["run", str(starter), "--out", str(out), "--set", "simulation.duration_s=0.3"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["robot"] == "arm3_posed" and np.all(np.isfinite(metrics["tool_position_final_m"]))
