"""Robot models: known gravity values, poses, the DH builder, URDF, immutability."""

import numpy as np
import pinocchio as pin
import pytest

from adaptarm.base.errors import ConfigError
from adaptarm.model import robots
from adaptarm.model.payload import Payload
from adaptarm.model.robots.dh import DHLink, build_dh_model, dh_forward_kinematics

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
