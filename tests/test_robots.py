"""Robot models: known gravity values, poses, the DH builder, URDF, immutability."""

import re
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from adaptarm.base.errors import ConfigError
from adaptarm.model import robots
from adaptarm.model.payload import Payload
from adaptarm.model.robots.dh import DHLink, build_dh_model, dh_forward_kinematics
from adaptarm.sim.verdict import is_failure

DEG = np.pi / 180


def test_puma600_gravity_stretched_flat_matches_hand_calculation():
    r = robots.get("puma600")
    g = r.gravity(np.array([0.0, -180.0, 90.0]) * DEG)
    # joint 2: 9.81 (15.91 * 0.216 + 11.36 * 0.648); joint 3: 9.81 * 11.36 * 0.216
    assert g == pytest.approx([0.0, 105.93, 24.07], abs=0.01)


def test_puma600_poses_geometry():
    r = robots.get("puma600")
    flat = r.tool_position(r.poses["flat"])
    assert flat[2] == pytest.approx(0.0, abs=1e-12)  # stretched horizontally: wrist at shoulder height
    # Upper arm raised 45 deg, forearm vertical: wrist at 0.432 sin 45 + 0.432 above the shoulder.
    raised = r.tool_position(r.poses["raised"])
    assert raised[2] == pytest.approx(0.432 * np.sin(np.pi / 4) + 0.432, abs=1e-12)


def test_puma600_table1_second_moments_convert_to_physical_inertias():
    r = robots.get("puma600")
    for j in range(1, 4):
        eig = np.linalg.eigvalsh(np.asarray(r.model.inertias[j].inertia))
        assert eig[0] > 0 and eig[0] + eig[1] >= eig[2]


def test_egeland3_tip_height_and_link_2_vertical():
    r = robots.get("egeland3")
    q = np.array([0.0, -90.0, 90.0]) * DEG
    assert r.tool_position(q) == pytest.approx([0.5, 0.0, 0.8], abs=1e-12)
    data = r.model.createData()
    pin.forwardKinematics(r.model, data, q)
    elbow = data.oMi[3].translation  # joint 3 sits at the elbow
    assert elbow == pytest.approx([0.0, 0.0, 0.8], abs=1e-12)


def test_puma560_gravity_at_qn_matches_robotics_toolbox():
    r = robots.get("puma560")
    g = r.gravity(r.poses["qn"])
    assert g == pytest.approx([0.0, 31.6399, 6.0351, 0.0, 0.0283, 0.0], abs=1e-3)


def test_puma560_3_equals_puma560_with_wrist_locked():
    full, three = robots.get("puma560"), robots.get("puma560-3")
    for q3 in ([0.1, 0.5, -1.0], [-0.7, 1.2, -2.0]):
        q6 = np.concatenate([q3, np.zeros(3)])
        assert three.gravity(np.array(q3)) == pytest.approx(full.gravity(q6)[:3], abs=1e-10)
        assert three.mass_matrix(np.array(q3)) == pytest.approx(full.mass_matrix(q6)[:3, :3], abs=1e-10)
        assert three.tool_position(np.array(q3)) == pytest.approx(full.tool_position(q6), abs=1e-12)


def test_puma560_rotor_inertia_is_armature():
    r = robots.get("puma560")
    assert r.model.armature[0] == pytest.approx(62.6111**2 * 200e-6)


@pytest.mark.parametrize("n", [2, 3, 5, 6])
def test_dh_builder_matches_hand_forward_kinematics(n, rng):
    links = [
        DHLink(
            rng.uniform(-0.5, 0.5),
            rng.uniform(-np.pi, np.pi),
            rng.uniform(-0.3, 0.3),
            offset_rad=rng.uniform(-1, 1),
            mass_kg=1.0,
        )
        for _ in range(n)
    ]
    model, last = build_dh_model(links)
    data = model.createData()
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, n)
        pin.forwardKinematics(model, data, q)
        pose = data.oMi[n] * last
        hand = dh_forward_kinematics(links, q)
        assert pose.homogeneous == pytest.approx(hand, abs=1e-12)


def test_with_payload_returns_new_robot_and_leaves_original_untouched():
    r = robots.get("puma600")
    before = r.mass_matrix(r.poses["flat"]).copy()
    loaded = r.with_payload(Payload.point_mass(2.5))
    assert loaded is not r and loaded.model is not r.model
    assert r.payload is None and loaded.payload.mass_kg == 2.5
    assert r.mass_matrix(r.poses["flat"]) == pytest.approx(before, abs=0)
    assert not np.allclose(loaded.mass_matrix(r.poses["flat"]), before)
    # Replacing, not stacking: with_payload on a loaded robot starts from the bare one.
    again = loaded.with_payload(Payload.point_mass(2.5))
    assert again.mass_matrix(r.poses["flat"]) == pytest.approx(loaded.mass_matrix(r.poses["flat"]), abs=1e-14)
    assert loaded.with_payload(None).mass_matrix(r.poses["flat"]) == pytest.approx(before, abs=1e-14)


def test_with_payload_equals_the_replaced_robot_field_by_field():
    import dataclasses

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        r = robots.get("puma560", friction=True)
    payload = Payload(1.5, np.array([0.01, 0.0, 0.04]), np.diag([1e-3, 2e-3, 2.5e-3]))
    fast = r.with_payload(payload)
    checked = dataclasses.replace(r, model=fast.model, payload=payload)  # through __post_init__
    assert fast.model.saveToString() != r.model.saveToString()
    assert fast.payload is payload and fast.bare_model is r.bare_model and fast.friction
    for f in dataclasses.fields(r):
        a, b = getattr(fast, f.name), getattr(checked, f.name)
        if isinstance(a, np.ndarray):
            assert np.array_equal(a, b) and not a.flags.writeable
        elif f.name == "poses":
            assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
        elif f.name not in ("friction_model",):
            assert a is b or a == b, f.name
    assert fast.friction_model is r.friction_model
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.payload = None


def test_robot_arrays_are_read_only():
    r = robots.get("puma600")
    with pytest.raises(ValueError):
        r.torque_limits_Nm[0] = 1.0
    with pytest.raises(TypeError):
        r.poses["new"] = np.zeros(3)


def test_unknown_robot_is_a_clear_error():
    with pytest.raises(ConfigError, match="unknown robot 'puma'"):
        robots.get("puma")


def test_configuration_outside_limits_is_rejected():
    r = robots.get("puma600")
    with pytest.raises(ConfigError, match=r"joint 1 \(joint1\) at 200.00 deg is outside"):
        r.check_configuration("q", np.array([200.0, -90.0, 90.0]) * DEG)


URDF = """<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0.25 0 0"/><mass value="2.0"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0.2 0 0"/><mass value="1.0"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial></link>
  <link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="50" velocity="5"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.5 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="30" velocity="5"/></joint>
  <joint name="jt" type="fixed"><parent link="l2"/><child link="tool"/><origin xyz="0.4 0 0"/></joint>
</robot>
"""


def test_urdf_builder_loads_a_two_link_arm(tmp_path):
    path = tmp_path / "two_link.urdf"
    path.write_text(URDF)
    r = robots.from_urdf(path, tool_frame="tool")
    assert r.n == 2
    assert list(r.torque_limits_Nm) == [50.0, 30.0]
    # Horizontal arm along x: gravity torques in closed form (about +y; sign from the axis).
    g = r.gravity(np.zeros(2))
    expected_j2 = 1.0 * 9.81 * 0.2
    expected_j1 = 2.0 * 9.81 * 0.25 + 1.0 * 9.81 * 0.7
    assert np.abs(g) == pytest.approx([expected_j1, expected_j2], rel=1e-3)
    assert r.tool_position(np.zeros(2)) == pytest.approx([0.9, 0.0, 0.0], abs=1e-12)
    loaded = r.with_payload(Payload.point_mass(1.0))
    assert np.abs(loaded.gravity(np.zeros(2)) - g) == pytest.approx([9.81 * 0.9, 9.81 * 0.4], rel=1e-3)


def test_urdf_errors_are_clear(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        robots.from_urdf(tmp_path / "missing.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot")
    with pytest.raises(ConfigError, match="robot.urdf"):
        robots.from_urdf(bad)
    ok = tmp_path / "ok.urdf"
    ok.write_text(URDF)
    with pytest.raises(ConfigError, match="no frame named 'nope'"):
        robots.from_urdf(ok, tool_frame="nope")


# ---------------------------------------------------------------- robot files as they come
FIX = Path(__file__).resolve().parent / "fixtures" / "robots"
XACRO = FIX / "xacro_ws" / "arm3_description" / "urdf" / "arm3.urdf.xacro"
Q3 = np.array([0.3, -0.4, 0.9])


def _arm3():
    return robots.from_file(FIX / "arm3.urdf")


def test_xacro_with_find_include_and_args_gives_the_urdf_arm():
    """$(find arm3_description) resolves by the ancestor holding package.xml; args change the tool."""
    urdf, xacro = _arm3(), robots.from_file(XACRO)
    assert xacro.name == "arm3_xacro" and xacro.joint_names == urdf.joint_names
    np.testing.assert_allclose(xacro.mass_matrix(Q3), urdf.mass_matrix(Q3), atol=1e-14)
    np.testing.assert_allclose(xacro.gravity(Q3), urdf.gravity(Q3), atol=1e-12)
    np.testing.assert_allclose(xacro.tool_position(Q3), urdf.tool_position(Q3), atol=1e-14)
    np.testing.assert_allclose(xacro.viscous_friction_Nms, [0.1, 0.1, 0.1])
    longer = robots.from_file(XACRO, xacro_args={"tool_length": "0.35"})
    # The tool moves 0.15 m further along link3's z axis.
    pose = urdf.tool_pose(Q3)
    np.testing.assert_allclose(
        longer.tool_position(Q3) - urdf.tool_position(Q3), pose.rotation[:, 2] * 0.15, atol=1e-12
    )
    with pytest.raises(ConfigError, match=r"robot.tool_frame: .*\(tool0, camera_mount\).*--tool-frame"):
        robots.from_file(XACRO, xacro_args={"camera": True})


def test_xacro_packages_resolve_explicit_then_ancestor_then_environment(tmp_path, monkeypatch):
    from adaptarm.model.robots.xacro_files import find_package

    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    here = tmp_path / "ws" / "pkg_a" / "urdf"
    here.mkdir(parents=True)
    (tmp_path / "ws" / "pkg_a" / "package.xml").write_text("<package><name>pkg_a</name></package>")
    named = tmp_path / "ws" / "pkg_b"  # an ancestor named after the package, no package.xml
    (named / "x").mkdir(parents=True)
    elsewhere = tmp_path / "elsewhere" / "pkg_a"
    elsewhere.mkdir(parents=True)
    assert find_package("pkg_a", here / "a.xacro") == here.parent
    assert find_package("pkg_b", named / "x" / "b.xacro") == named
    assert find_package("pkg_a", here / "a.xacro", {"pkg_a": elsewhere}) == elsewhere
    with pytest.raises(ConfigError, match=r"needs ROS package 'pkg_c'.*robot.package_dirs = \{pkg_c ="):
        find_package("pkg_c", here / "a.xacro")
    ros = tmp_path / "ros" / "src" / "pkg_c"
    ros.mkdir(parents=True)
    (ros / "package.xml").write_text("<package><name>pkg_c</name></package>")
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "ros"))
    assert find_package("pkg_c", here / "a.xacro") == ros
    monkeypatch.delenv("ROS_PACKAGE_PATH")
    ament = tmp_path / "install" / "share" / "pkg_c"
    ament.mkdir(parents=True)
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "install"))
    assert find_package("pkg_c", here / "a.xacro") == ament


def test_xacro_outside_its_package_needs_package_dirs(tmp_path, monkeypatch):
    import shutil

    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    copy = tmp_path / "arm3.urdf.xacro"
    shutil.copy(XACRO, copy)
    with pytest.raises(ConfigError, match="needs ROS package 'arm3_description'"):
        robots.from_file(copy)
    r = robots.from_file(copy, package_dirs={"arm3_description": XACRO.parents[1]})
    np.testing.assert_allclose(r.mass_matrix(Q3), _arm3().mass_matrix(Q3), atol=1e-14)
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(XACRO.parents[2]))
    assert robots.from_file(copy).n == 3


def test_mjcf_reads_armature_damping_frictionloss_and_actuator_force_ranges():
    urdf, mj = _arm3(), robots.from_file(FIX / "arm3.xml")
    assert mj.joint_names == urdf.joint_names and mj.name == "arm3_mjcf"
    # Rotor inertia adds to the diagonal of M: M_mjcf = M_urdf + diag(armature).
    np.testing.assert_allclose(
        mj.mass_matrix(Q3), urdf.mass_matrix(Q3) + np.diag([0.1, 0.1, 0.05]), atol=1e-12
    )
    np.testing.assert_allclose(mj.gravity(Q3), urdf.gravity(Q3), atol=1e-12)
    np.testing.assert_allclose(mj.tool_position(Q3), urdf.tool_position(Q3), atol=1e-12)  # site tool0
    np.testing.assert_allclose(mj.torque_limits_Nm, [80.0, 80.0, 40.0])  # elbow: gear 2 x 20 N
    np.testing.assert_allclose(mj.viscous_friction_Nms, [0.1, 0.1, 0.1])
    np.testing.assert_allclose(mj.coulomb_friction_Nm, [0.02, 0.02, 0.02])
    # Keyframes are named poses; "home" is the home pose; one outside the limits is dropped.
    np.testing.assert_allclose(mj.home_pose, [0.1, -0.2, 0.3])
    assert set(mj.poses) == {"home", "zero"}


def test_mjcf_without_actuators_asks_for_torque_limits(tmp_path):
    text = (FIX / "arm3.xml").read_text()
    bare = text[: text.index("<actuator>")] + "</mujoco>\n"
    path = tmp_path / "bare.mjcf"
    path.write_text(bare)
    with pytest.raises(ConfigError, match=r"no positive effort limit for shoulder_pan, shoulder_lift, elbow"):
        robots.from_file(path)
    assert list(robots.from_file(path, torque_limits_Nm=[1, 2, 3]).torque_limits_Nm) == [1, 2, 3]


def test_sdf_gives_the_urdf_arm():
    """arm3.sdf (SDF 1.7) by Pinocchio's SDF parser, or without SDFormat by adaptarm's translation."""
    urdf, sdf = _arm3(), robots.from_file(FIX / "arm3.sdf")
    assert sdf.joint_names == urdf.joint_names and sdf.name == "arm3_sdf"
    np.testing.assert_allclose(sdf.mass_matrix(Q3), urdf.mass_matrix(Q3), atol=1e-12)
    np.testing.assert_allclose(sdf.gravity(Q3), urdf.gravity(Q3), atol=1e-12)
    np.testing.assert_allclose(sdf.torque_limits_Nm, urdf.torque_limits_Nm)
    np.testing.assert_allclose(sdf.viscous_friction_Nms, urdf.viscous_friction_Nms)
    if not pin.WITH_SDFORMAT:  # the translation reads <frame name="tool0" attached_to="link3">
        np.testing.assert_allclose(sdf.tool_position(Q3), urdf.tool_position(Q3), atol=1e-12)


def test_unknown_file_type_is_refused(tmp_path):
    path = tmp_path / "arm.dae"
    path.write_text("<COLLADA/>")
    with pytest.raises(ConfigError, match=r"unknown robot file type '.dae'.*\.urdf, \.xacro"):
        robots.from_file(path)


def test_mimic_before_its_primary_loads_with_the_gripper_locked():
    """Pinocchio refuses a mimic visited before its primary; the group is locked instead."""
    with pytest.raises((RuntimeError, ValueError), match="mimic"):
        pin.buildModelFromUrdf(str(FIX / "arm3_mimic_gripper.urdf"), mimic=True)
    with pytest.warns(UserWarning, match=r"mimic=False and locked .*finger_joint at 0 \(zero\)"):
        r = robots.from_file(FIX / "arm3_mimic_gripper.urdf")
    assert r.joint_names == ("shoulder_pan", "shoulder_lift", "elbow") and not r.has_mimic
    arm = _arm3()
    # The gripper's 0.5 + 2 x (0.05 + 0.03) kg and the camera mount's 0.2 kg ride on link3.
    assert sum(i.mass for i in r.model.inertias) == pytest.approx(
        sum(i.mass for i in arm.model.inertias) + 0.66 + 0.2
    )
    # The arm chain ends at the gripper (its grasp_frame), not on the camera branch beside it.
    assert r.tool_placement.isApprox(
        r.model.frames[r.model.getFrameId("grasp_frame")].placement
    ) and r.tool_joint_id == r.model.getJointId("elbow")
    # Locked at finger_joint = 0.4: the mimics follow multiplier * 0.4 (+1 left, -1 right).
    with pytest.warns(UserWarning, match=r"finger_joint at 0.4 \(robot.locked_joints\)"):
        closed = robots.from_file(FIX / "arm3_mimic_gripper.urdf", locked_joints={"finger_joint": 0.4})
    data = closed.model.createData()
    pin.framesForwardKinematics(closed.model, data, np.zeros(3))
    base = data.oMf[closed.model.getFrameId("gripper_base")]
    for link, angle in (("left_inner_knuckle", 0.4), ("right_outer_knuckle", -0.4)):
        rel = base.actInv(data.oMf[closed.model.getFrameId(link)]).rotation
        np.testing.assert_allclose(rel, pin.AngleAxis(angle, np.array([1.0, 0, 0])).matrix(), atol=1e-12)


def _mimic_variant(tmp_path, old, new):
    text = (FIX / "arm3_mimic_gripper.urdf").read_text()
    assert old in text
    path = tmp_path / "variant.urdf"
    path.write_text(text.replace(old, new, 1))
    return path


def test_a_mimic_chain_or_a_mimic_of_a_missing_joint_is_refused_naming_the_joints(tmp_path):
    chain = _mimic_variant(
        tmp_path,
        '<mimic joint="finger_joint" multiplier="-1" offset="0"/></joint>\n  <joint name="ab_right',
        '<mimic joint="a_left_inner_knuckle_joint" multiplier="-1" offset="0"/></joint>\n  <joint name="ab_right',
    )
    with pytest.raises(
        ConfigError,
        match="mimic chain 'aa_right_outer_knuckle_joint' -> 'a_left_inner_knuckle_joint' -> 'finger_joint'",
    ):
        robots.from_file(chain)
    missing = _mimic_variant(tmp_path, '<mimic joint="finger_joint"', '<mimic joint="thumb_joint"')
    with pytest.raises(
        ConfigError, match="'a_left_inner_knuckle_joint' mimics 'thumb_joint', which is not a joint"
    ):
        robots.from_file(missing)


def test_links_without_inertials_on_the_moving_chain_are_refused_naming_them():
    with pytest.raises(ConfigError, match=r"links link1, link2, link3 moved by a joint have no <inertial>"):
        robots.from_file(FIX / "arm3_no_inertials.urdf")


def test_a_singular_mass_matrix_is_refused_naming_the_joints(tmp_path, capsys):
    text = (FIX / "arm3.urdf").read_text()
    # A massless tip: link3 weighs nothing, so the elbow moves no mass.
    start = text.index('<link name="link3">')
    tip = (
        text[:start]
        + '<link name="link3"><inertial><mass value="0"/><inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial></link>'
        + text[text.index("</link>", start) + 7 :]
    )
    (tmp_path / "tip.urdf").write_text(tip)
    with pytest.raises(
        ConfigError, match=r"mass matrix is singular at the home pose .*joints elbow move no mass"
    ):
        robots.from_file(tmp_path / "tip.urdf")
    code, out, _ = _inspect([tmp_path / "tip.urdf", "--scenario-out", tmp_path / "s.toml"], capsys)
    assert code == 2 and not (tmp_path / "s.toml").exists()
    assert re.match(r"CANNOT BE SIMULATED: tip.urdf: the mass matrix is singular .*joints elbow", out)
    # A zero joint axis: the elbow turns about nothing.
    axis = text.replace(
        '<origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>', '<origin xyz="0 0 0.3"/><axis xyz="0 0 0"/>'
    )
    assert axis != text
    (tmp_path / "axis.urdf").write_text(axis)
    with pytest.raises(
        ConfigError, match=r"joint 'elbow' <axis xyz> is '0 0 0': an axis needs a non-zero direction"
    ):
        robots.from_file(tmp_path / "axis.urdf")  # refused by the file's own checks, before the mass matrix


def test_an_ambiguous_tool_frame_is_refused_with_the_candidates_and_how_to_choose():
    with pytest.raises(
        ConfigError,
        match=r"robot.tool_frame: .*2 leaf links \(tool0, camera_mount\).*set robot.tool_frame .*--tool-frame NAME.*"
        r"one of: link3, camera_mount, tool0",
    ):
        robots.from_file(FIX / "arm3_two_tools.urdf")
    assert robots.from_file(FIX / "arm3_two_tools.urdf", tool_frame="tool0").n == 3


def test_builtin_robots_take_torque_limit_overrides_or_refuse_them():
    from adaptarm.scenario import build, scenarios

    sc = scenarios.from_dict({"robot": {"name": "puma560", "torque_limits_Nm": [90, 90, 90, 10, 10, 10]}})
    np.testing.assert_allclose(build.build_robot(sc).torque_limits_Nm, [90, 90, 90, 10, 10, 10])
    bad = scenarios.from_dict({"robot": {"name": "puma560", "torque_limits_Nm": [90, 90]}})
    with pytest.raises(
        ConfigError, match=r"robot.torque_limits_Nm: puma560 has 6 joints; expected 6 positive"
    ):
        build.build_robot(bad)


# ---------------------------------------------------------------- inspect and its starters
STARTER_FILES = [
    "arm3.urdf",
    "xacro_ws/arm3_description/urdf/arm3.urdf.xacro",
    "arm3.xml",
    "arm3_posed.sdf",
    "arm3_mimic_gripper.urdf",
]


def _inspect(args, capsys):
    from adaptarm.cli import main

    code = main(["inspect", *map(str, args)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize("name", STARTER_FILES)
def test_the_starter_of_every_file_type_runs_unedited_with_every_controller(name, tmp_path, capsys):
    from adaptarm.scenario import build, scenarios

    starter = tmp_path / "starter.toml"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the mimic fallback warns; inspect prints it as a note
        code, out, _ = _inspect([FIX / name, "--scenario-out", starter], capsys)
    assert code == 0 and starter.is_file()
    sc = scenarios.load(starter)
    assert sc.reference.type == "quintic" and sc.robot.tool_frame
    for controller in scenarios.CONTROLLERS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = build.run(sc.with_overrides({"controller.type": controller, "simulation.duration_s": 0.6}))
        assert not is_failure(res.status), (name, controller, res.message)  # exit 0: ok, limited, unsettled
        assert np.abs(res.q[-1] - res.q[0]).max() > 0.02  # the arm moved (a quintic, not a hold)


def test_inspect_locks_the_mimic_gripper_and_says_so(tmp_path, capsys):
    starter = tmp_path / "s.toml"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code, out, _ = _inspect([FIX / "arm3_mimic_gripper.urdf", "--scenario-out", starter], capsys)
    assert code == 0
    assert re.search(
        r"note: Pinocchio refuses the mimic joints .*locked the mimic groups: finger_joint at 0", out
    )
    assert "> grasp_frame" in out and "joints (3 coordinates)" in out
    text = starter.read_text()
    assert 'locked_joints = {"finger_joint" = 0}' in text and 'tool_frame = "grasp_frame"' in text


def test_inspect_locks_prismatic_fingers_open_for_the_starter(tmp_path, capsys):
    from adaptarm.model.robots.arms import PANDA_URDF, erd_urdf
    from adaptarm.scenario import build, scenarios

    starter = tmp_path / "panda.toml"
    code, out, _ = _inspect([erd_urdf(PANDA_URDF), "--scenario-out", starter], capsys)
    assert code == 0
    assert (
        "gripper joints locked for the starter (robot.locked_joints): panda_finger_joint1 at 0.04 (open"
        in out
    )
    sc = scenarios.load(starter, {"simulation.duration_s": 0.3})
    assert sc.robot.locked_joints == {"panda_finger_joint1": 0.04}
    assert build.build_robot(sc).n == 7


def test_inspect_refuses_in_its_first_line_and_writes_no_starter(tmp_path, capsys):
    starter = tmp_path / "s.toml"
    code, out, err = _inspect([FIX / "arm3_no_inertials.urdf", "--scenario-out", starter], capsys)
    assert code == 2 and not starter.exists()
    assert out.splitlines()[0].startswith(
        "CANNOT BE SIMULATED: arm3_no_inertials.urdf: links link1, link2, link3"
    )
    assert err.count("\n") == 1 and err.startswith("adaptarm: error: robot: cannot be simulated")
    ok_code, ok_out, _ = _inspect([FIX / "arm3.urdf"], capsys)
    assert ok_code == 0 and ok_out.startswith("robot arm3 (")


def test_inspect_refuses_an_ambiguous_tool_frame_and_takes_tool_frame(tmp_path, capsys):
    starter = tmp_path / "s.toml"
    code, out, err = _inspect([FIX / "arm3_two_tools.urdf", "--scenario-out", starter], capsys)
    assert code == 2 and not starter.exists()
    assert re.search(r"--tool-frame NAME.*one of: link3, camera_mount, tool0", err) and err.count("\n") == 1
    code, out, _ = _inspect(
        [FIX / "arm3_two_tools.urdf", "--tool-frame", "tool0", "--scenario-out", starter], capsys
    )
    assert code == 0 and 'tool_frame = "tool0"' in starter.read_text()


def test_friction_is_on_when_the_starter_runs_with_it_and_off_said_so_when_not(tmp_path, capsys):
    from adaptarm.scenario import build, scenarios

    on, off = tmp_path / "on.toml", tmp_path / "off.toml"
    code, out, _ = _inspect([FIX / "arm3.urdf", "--scenario-out", on], capsys)
    # on when its trial runs do not fail with it; else off, and the note says which run failed and how
    assert code == 0 and re.search(
        r"note: friction (on in the starter|OFF in the starter: .*trial run ended)", out
    )
    from adaptarm.tools.inspection import inspect_file, starter_scenario

    with_friction = tmp_path / "with.toml"
    with_friction.write_text(starter_scenario(inspect_file(FIX / "arm3.urdf"), with_friction, trial=False))
    sc = scenarios.load(with_friction)
    robot = build.build_robot(sc)
    assert robot.friction and np.allclose(robot.coulomb_friction_Nm, 0.02)
    # The step keeps RK4 inside its stability limit under the file's friction.
    from adaptarm.sim.plant import friction_step_limit_s

    assert (sc.simulation.plant_step_s or sc.simulation.sample_period_s) < friction_step_limit_s(robot)
    # Coulomb 10 N m: the friction-free controllers fail with it, so the starter leaves it off.
    code, out, _ = _inspect([FIX / "arm3_sticky.urdf", "--scenario-out", off], capsys)
    assert code == 0 and re.search(
        r"note: friction OFF in the starter: .*a trial run ended '\w+' \(payload", out
    )
    sc_off = scenarios.load(off)
    assert sc_off.robot.friction is False and not is_failure(build.run(sc_off).status)

    forced = tmp_path / "forced.toml"
    forced.write_text(starter_scenario(inspect_file(FIX / "arm3_sticky.urdf"), forced, trial=False))
    sc_on = scenarios.load(forced)
    ends = [
        build.run(sc_on.with_overrides({"payload.mass_kg": m})).status for m in (sc_on.payload.mass_kg, 0.0)
    ]
    assert isinstance(sc_on.robot.friction, dict) and any(
        map(is_failure, ends)
    )  # the trial's verdict, reproduced
    # Coulomb 10 N m smoothed over 1e-3 rad/s needs h < 2 us: the starter widens the smoothing
    # to the smallest value stable at T / 10 (RK4's limit 2.78 M_ii / (B + Fc / s), 90 % of it).
    sticky = build.build_robot(sc_on)
    assert sc_on.simulation.plant_step_s == pytest.approx(1e-4)
    assert sticky.friction_model.coulomb_smoothing_rad_s.min() > 1e-3
    assert 1e-4 < friction_step_limit_s(sticky) < 1e-4 / 0.85


def test_long_joint_names_keep_the_inspect_table_aligned(capsys):
    code, out, _ = _inspect([FIX / "arm3_long_names.urdf"], capsys)
    assert code == 0
    lines = out.splitlines()
    start = lines.index("joints (3 coordinates):") + 1
    rows = lines[start : start + 4]
    cols = {row.index(" revolute") for row in rows[1:]}
    assert len(cols) == 1 and rows[0].index("type") == cols.pop() + 1  # one column for every row


def test_a_payload_sweep_in_three_commands(tmp_path, monkeypatch, capsys):
    """inspect --scenario-out --sweep-out, run, sweep: 0 to the payload range, every run ok."""
    import json

    from adaptarm.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["inspect", str(XACRO), "--scenario-out", "arm.toml", "--sweep-out", "sweep.toml"]) == 0
    out = capsys.readouterr().out
    top = float(re.search(r"payload range of the starter sweep: 0 to ([\d.]+) kg", out).group(1))
    assert main(["run", "arm.toml", "--out", "run"]) == 0
    record = json.loads((tmp_path / "run" / "scenario.json").read_text())
    assert record["robot"]["name"] == "arm3_xacro"  # the file's robot, not the built-in default
    assert main(["run", "--from", "run", "--out", "again"]) == 0
    assert main(["sweep", "sweep.toml", "--out", "sw", "--workers", "1"]) == 0
    sweep_out = capsys.readouterr().out
    assert "status: ok 5" in sweep_out
    from adaptarm.studies.sweep import load_sweep

    masses = load_sweep(tmp_path / "sweep.toml").grid["payload.mass_kg"]
    assert masses[0] == 0.0 and masses[-1] == pytest.approx(top) and len(masses) == 5


def test_payload_range_is_the_largest_load_the_limits_hold():
    """At the returned mass the worst joint uses <= PAYLOAD_TORQUE_SHARE of its limit; 10 % more would not."""
    from adaptarm.tools.inspection import PAYLOAD_TORQUE_SHARE, payload_range

    r = _arm3()
    poses = [np.zeros(3), Q3]
    m, how = payload_range(r.model, "tool0", poses, r.torque_limits_Nm)
    assert "not" not in how and m > 0

    def share(mass):
        loaded = r.with_payload(Payload.point_mass(mass))
        return max(np.max(np.abs(loaded.gravity(q)) / r.torque_limits_Nm) for q in poses)

    arm_mass = sum(i.mass for i in r.model.inertias)
    assert share(m) <= PAYLOAD_TORQUE_SHARE + 1e-12
    assert m == pytest.approx(arm_mass / 3, rel=0.05) or share(m * 1.1) > PAYLOAD_TORQUE_SHARE


def test_robots_path_prints_a_file_a_tutorial_can_use(capsys):
    from adaptarm.cli import main

    assert main(["robots", "--path", "xarm7"]) == 0
    path = Path(capsys.readouterr().out.strip())
    assert path.name == "xarm7.urdf" and path.is_file()
    assert main(["robots", "--path", "puma600"]) == 2
    assert "built from DH tables" in capsys.readouterr().err


def test_inspect_passes_xacro_args_and_package_dirs_into_the_starter(tmp_path, monkeypatch, capsys):
    import shutil

    from adaptarm.scenario import build, scenarios

    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    monkeypatch.chdir(tmp_path)
    shutil.copy(XACRO, tmp_path / "arm.urdf.xacro")  # outside its package: $(find) needs the folder
    pkg = XACRO.parents[1]
    args = ["arm.urdf.xacro", "--xacro-arg", "camera=true", "--package-dir", f"arm3_description={pkg}"]
    code, _, err = _inspect([*args, "--scenario-out", "s.toml"], capsys)
    assert code == 2 and "(tool0, camera_mount)" in err  # the argument took effect
    code, out, _ = _inspect([*args, "--tool-frame", "tool0", "--scenario-out", "s.toml"], capsys)
    assert code == 0
    sc = scenarios.load(tmp_path / "s.toml", {"simulation.duration_s": 0.3})
    assert sc.robot.xacro_args == {"camera": "true"}
    assert Path(sc.robot.package_dirs["arm3_description"]).is_absolute() or (
        (tmp_path / sc.robot.package_dirs["arm3_description"]).resolve() == pkg.resolve()
    )
    assert not is_failure(build.run(sc).status)
    code, _, err = _inspect(["arm.urdf.xacro", "--xacro-arg", "camera"], capsys)
    assert code == 2 and "--xacro-arg: expected NAME=VALUE" in err


def test_a_moving_link_whose_inertial_sits_on_a_fixed_child_is_simulated(tmp_path):
    """UR's ROS 2 files put some inertials on fixed children: the rigid body has its mass."""
    text = (FIX / "arm3.urdf").read_text()
    start = text.index('<link name="link3">')
    end = text.index("</link>", start) + len("</link>")
    inertial = text[start + len('<link name="link3">') : end - len("</link>")]
    moved = (
        text[:start]
        + '<link name="link3"/>\n  <link name="link3_inertia">'
        + inertial
        + '</link>\n  <joint name="link3_inertia_joint" type="fixed"><parent link="link3"/>'
        '<child link="link3_inertia"/></joint>' + text[end:]
    )
    (tmp_path / "moved.urdf").write_text(moved)
    r = robots.from_file(tmp_path / "moved.urdf", tool_frame="tool0")
    np.testing.assert_allclose(r.mass_matrix(Q3), _arm3().mass_matrix(Q3), atol=1e-14)


def test_docs_state_the_starter_constants_of_the_code():
    from adaptarm.tools.inspection import PAYLOAD_TORQUE_SHARE, TARGET_RANGE_SHARE, TARGET_STEP_MAX_RAD

    doc = (Path(__file__).resolve().parents[1] / "docs" / "robots.md").read_text()
    assert f"`PAYLOAD_TORQUE_SHARE` = {PAYLOAD_TORQUE_SHARE * 100:.0f} %" in doc
    assert (
        f"min({TARGET_RANGE_SHARE * 100:.0f} % of the range, {np.degrees(TARGET_STEP_MAX_RAD):.0f}°)" in doc
    )


def test_the_deepest_end_is_the_tool_frame_and_inspect_says_so(tmp_path, capsys):
    """UR's ROS 2 files: ft_frame on wrist_3_link, tool0 below flange: tool0 ends the chain."""
    text = (FIX / "arm3.urdf").read_text()
    old = '<joint name="tool_joint" type="fixed"><parent link="link3"/>'
    assert old in text
    ros2 = text.replace(old, '<joint name="tool_joint" type="fixed"><parent link="flange"/>').replace(
        "</robot>",
        '  <link name="flange"/><joint name="flange_joint" type="fixed"><parent link="link3"/>'
        '<child link="flange"/></joint>\n  <link name="ft_frame"/><joint name="ft_joint" type="fixed">'
        '<parent link="link3"/><child link="ft_frame"/></joint>\n</robot>',
    )
    (tmp_path / "ros2.urdf").write_text(ros2)
    r = robots.from_file(tmp_path / "ros2.urdf")
    np.testing.assert_allclose(r.tool_position(Q3), _arm3().tool_position(Q3), atol=1e-14)
    code, out, _ = _inspect([tmp_path / "ros2.urdf"], capsys)
    assert (
        code == 0 and "note: tool frame tool0: the deepest of the arm chain's ends (tool0, ft_frame)" in out
    )


def test_a_jaw_gripper_is_locked_and_ends_the_arm_chain(tmp_path, capsys):
    """SO-101 (example-robot-data): the moving jaw is a finger; the tool is the gripper's frame."""
    from adaptarm.model.robots.arms import robot_file

    path = robot_file("so101")
    code, out, _ = _inspect([path, "--scenario-out", tmp_path / "s.toml"], capsys)
    assert code == 0
    assert (
        "> gripper_frame_link" in out
        and "gripper joints locked for the starter (robot.locked_joints): gripper" in out
    )


def test_a_prismatic_arm_gets_a_quintic_move_in_metres(tmp_path, capsys):
    """No more 'hold' for sliders: target_joints moves the slider by 10 % of its travel."""
    from adaptarm.scenario import build, scenarios

    text = (FIX / "arm3.urdf").read_text()
    old = '<joint name="elbow" type="revolute">'
    assert old in text
    slider = text.replace(old, '<joint name="elbow" type="prismatic">').replace(
        '<origin xyz="0 0 0.3"/><axis xyz="0 1 0"/><limit lower="-2.5" upper="2.5"',
        '<origin xyz="0 0 0.3"/><axis xyz="0 0 1"/><limit lower="0.0" upper="0.2"',
    )
    (tmp_path / "slider.urdf").write_text(slider)
    code, _, _ = _inspect([tmp_path / "slider.urdf", "--scenario-out", tmp_path / "s.toml"], capsys)
    assert code == 0
    sc = scenarios.load(tmp_path / "s.toml")
    assert sc.reference.type == "quintic"
    assert sc.reference.target_joints["elbow"] == pytest.approx(0.0 + 0.02)  # home (0 m) + 10 % of 0.2 m
    assert not is_failure(build.run(sc.with_overrides({"simulation.duration_s": 0.5})).status)


def test_run_from_refuses_a_xacro_whose_include_changed_since_the_run(tmp_path, monkeypatch, capsys):
    """The record hashes the model as loaded, so an edited include (not the top file) is seen."""
    import shutil

    from adaptarm.cli import main

    ws = tmp_path / "xacro_ws"
    shutil.copytree(FIX / "xacro_ws", ws)
    top = ws / "arm3_description" / "urdf" / "arm3.urdf.xacro"
    monkeypatch.chdir(tmp_path)
    assert main(["inspect", str(top), "--scenario-out", "arm.toml"]) == 0
    assert main(["run", "arm.toml", "--no-plot", "--out", "run"]) == 0
    assert main(["run", "--from", "run", "--no-plot", "--out", "same"]) == 0  # nothing changed
    macros = top.parent / "arm3_macros.xacro"
    macros.write_text(macros.read_text().replace('<mass value="${m}"/>', '<mass value="${2 * m}"/>'))
    capsys.readouterr()
    assert main(["run", "--from", "run", "--no-plot", "--out", "again"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "now loads another model" in err and "robot.urdf" in err
    assert not (tmp_path / "again").exists()


def test_mjcf_finger_outside_zero_is_locked_inside_its_range_and_sites_are_candidates(tmp_path, capsys):
    """dm_control's robot_arm.xml family: a finger hinge with range [0.123456789, 0.5] rad is locked
    at its lower limit, written unrounded (not at 0, which the model refuses, nor at 0.123457,
    outside the range), and two equally deep sites on the hand are refused as ambiguous, each of
    them listed and accepted by --tool-frame."""
    from adaptarm.cli import main

    xml = FIX / "arm2_sites.xml"
    assert main(["inspect", str(xml), "--scenario-out", str(tmp_path / "a.toml")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "(gripsite, pinchsite)" in err
    listed = err.split("one of: ")[1].split(", ")
    assert {"gripsite", "pinchsite"} <= set(listed)
    for name in ("gripsite", "pinchsite"):
        out = tmp_path / f"{name}.toml"
        assert main(["inspect", str(xml), "--scenario-out", str(out), "--tool-frame", name]) == 0
        text = out.read_text()
        assert '"finger_joint" = 0.123456789}' in text and f'tool_frame = "{name}"' in text
        assert main(["run", str(out), "--no-plot", "--out", str(tmp_path / f"run_{name}")]) == 0
    robot = robots.from_file(xml, tool_frame="pinchsite", locked_joints={"finger_joint": 0.2})
    grip = robots.from_file(xml, tool_frame="gripsite", locked_joints={"finger_joint": 0.2})
    q = np.array([0.3, -0.5])
    # The two sites sit 0.03 m apart along the hand's z axis: the tool positions differ by that.
    assert np.linalg.norm(robot.tool_position(q) - grip.tool_position(q)) == pytest.approx(0.03, abs=1e-12)
