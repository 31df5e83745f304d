"""Real arms (ur5, panda), URDF features, friction models, modified DH and `adaptarm inspect`."""

import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from support import arm_acceptance

from adaptarm.base.errors import ConfigError
from adaptarm.cli import main
from adaptarm.model import robots
from adaptarm.model.robots.arms import PANDA_URDF, UR5_URDF, erd_urdf
from adaptarm.model.robots.dh import MDHLink, build_mdh_model, mdh_forward_kinematics
from adaptarm.model.robots.friction import GAZ2019_PANDA, FrictionModel
from adaptarm.scenario import build, scenarios
from adaptarm.sim.verdict import is_failure

ROOT = Path(__file__).resolve().parents[1]
H = np.pi / 2


def _variant(tmp_path: Path, source: str, name: str, edit) -> Path:
    text = erd_urdf(source).read_text(encoding="utf-8")
    out = tmp_path / name
    out.write_text(edit(text), encoding="utf-8")
    return out


# ---------------------------------------------------------------------------- built-ins
@pytest.mark.parametrize("name", robots.names())
def test_every_named_pose_of_every_builtin_is_inside_the_limits(name):
    r = robots.get(name)
    assert r.poses
    lo, hi = r.position_limits_rad[:, 0], r.position_limits_rad[:, 1]
    for key, q in r.poses.items():
        assert q.shape == (r.n,), key
        assert np.all(q >= lo) and np.all(q <= hi), (name, key)


def test_ur5_and_panda_come_from_example_robot_data():
    ur5, panda = robots.get("ur5"), robots.get("panda")
    assert (ur5.n, panda.n) == (6, 7)
    assert "example-robot-data" in ur5.source and "example-robot-data" in panda.source
    assert panda.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    np.testing.assert_allclose(panda.torque_limits_Nm, [87, 87, 87, 87, 12, 12, 12])
    # The locked fingers' mass stays on the arm: 2 x 0.015 kg more than the arm links.
    full = pin.buildModelFromUrdf(str(erd_urdf(PANDA_URDF)))
    assert sum(i.mass for i in panda.model.inertias) == pytest.approx(
        sum(i.mass for i in full.inertias), abs=1e-12
    )
    # The payload hangs at panda_hand_tcp, 0.1034 m beyond the flange along z7 (Franka's TCP).
    frame = panda.model.frames[panda.model.getFrameId("panda_hand_tcp")]
    assert frame.parentJoint == panda.tool_joint_id == 7
    assert np.linalg.norm(panda.tool_placement.translation) == pytest.approx(0.107 + 0.1034, abs=1e-9)


def test_iiwa14_is_drakes_urdf_unchanged_with_its_published_limits():
    import hashlib

    from adaptarm.model.robots.arms import IIWA14_URDF

    digest = hashlib.sha256(IIWA14_URDF.read_bytes()).hexdigest()
    assert digest == "d80bd99580062f8230b551d54796dfe9cca7dec34d1321a3f6c93760220cb368"  # its README
    r = robots.get("iiwa14")
    assert r.n == 7 and r.joint_names == tuple(f"iiwa_joint_{i}" for i in range(1, 8))
    np.testing.assert_allclose(r.torque_limits_Nm, [320, 320, 176, 176, 110, 40, 40])
    # links 1-7 (5.76 + 6.35 + 3 x 3.5 + 1.8 + 1.2 kg) and link 0 (5 kg) on the fixed base
    assert sum(i.mass for i in r.model.inertias) == pytest.approx(30.61, abs=1e-9)
    assert r.rated_payload_kg == 14.0 and r.tool_joint_id == 7
    # upright, iiwa_link_ee is 0.1575 + 0.2025 + 0.2045 + 0.2155 + 0.1845 + 0.2155 + 0.081 + 0.045 m up
    np.testing.assert_allclose(r.tool_position(np.zeros(7)), [0.0, 0.0, 1.306], atol=1e-12)
    # robot.friction = true applies the URDF's damping, 0.5 N m s/rad per joint
    rf = robots.get("iiwa14", friction=True)
    qd = np.linspace(-1.0, 1.0, 7)
    np.testing.assert_allclose(rf.friction_torque(qd), -0.5 * qd, atol=1e-12)


def test_gravity_setting_scales_gravity_torque():
    base, moon = robots.get("panda"), robots.get("panda", gravity_m_s2=1.62)
    q = base.poses["reach"]
    np.testing.assert_allclose(moon.gravity(q), base.gravity(q) * 1.62 / 9.81, rtol=1e-12, atol=1e-12)
    sc = scenarios.from_dict({"robot": {"name": "puma560", "gravity_m_s2": 0.0}})
    assert np.allclose(build.build_robot(sc).gravity(np.ones(6)), 0.0)


# ---------------------------------------------------------------------------- URDF features
def test_mimic_is_honoured_panda_with_fingers_has_8_coordinates():
    r = robots.from_urdf(erd_urdf(PANDA_URDF), tool_frame="panda_hand_tcp")
    assert (r.model.nq, r.model.nv, r.n) == (8, 8, 8)
    assert r.joint_names[-1] == "panda_finger_joint1"
    assert r.joint_kinds[-1] == "prismatic"
    # The mimic finger follows the first one: its frame moves with it.
    q = r.poses["home"].copy()
    q[7] = 0.03
    data = r.model.createData()
    pin.framesForwardKinematics(r.model, data, q)
    left = data.oMf[r.model.getFrameId("panda_leftfinger")]
    right = data.oMf[r.model.getFrameId("panda_rightfinger")]
    assert np.linalg.norm(left.translation - right.translation) == pytest.approx(0.06, abs=1e-9)
    # Dynamics with the mimic joint: forward (CRBA solve; ABA refuses mimic) inverts RNEA.
    qd, tau = np.linspace(-0.3, 0.3, 8), np.linspace(-2.0, 2.0, 8)
    np.testing.assert_allclose(r.inverse_dynamics(q, qd, r.forward_dynamics(q, qd, tau)), tau, atol=1e-10)
    # It simulates: computed torque on the exact model holds the arm without error.
    raw = {
        "robot": {"urdf": str(erd_urdf(PANDA_URDF)), "tool_frame": "panda_hand_tcp"},
        "controller": {"type": "computed_torque"},
        "simulation": {"duration_s": 0.2},
    }
    res = build.run(scenarios.from_dict(raw))
    assert res.status == "ok" and res.q.shape[1] == 8 and np.abs(res.error).max() < 1e-12
    raw["controller"] = {"type": "egeland"}
    with pytest.raises(
        ConfigError, match="mimic joints, which Pinocchio's joint-torque regressor does not support"
    ):
        build.run(scenarios.from_dict(raw))


def test_locked_joints_give_the_same_dynamics_as_the_full_model_at_that_value():
    full = robots.from_urdf(erd_urdf(PANDA_URDF), tool_frame="panda_hand_tcp")
    locked = robots.from_urdf(
        erd_urdf(PANDA_URDF), tool_frame="panda_hand_tcp", locked_joints={"panda_finger_joint1": 0.02}
    )
    assert locked.n == 7
    q7 = locked.poses["home"] + 0.1
    q8 = np.append(q7, 0.02)
    qd7 = np.linspace(-0.5, 0.5, 7)
    tau_full = full.inverse_dynamics(q8, np.append(qd7, 0.0), np.zeros(8))[:7]
    np.testing.assert_allclose(locked.inverse_dynamics(q7, qd7, np.zeros(7)), tau_full, atol=1e-10)
    with pytest.raises(ConfigError, match=r"robot.locked_joints.nope: .* no joint 'nope'"):
        robots.from_urdf(erd_urdf(PANDA_URDF), tool_frame="panda_hand_tcp", locked_joints={"nope": 0.0})
    with pytest.raises(ConfigError, match="outside the joint's limits"):
        robots.from_urdf(
            erd_urdf(PANDA_URDF), tool_frame="panda_hand_tcp", locked_joints={"panda_finger_joint1": 0.5}
        )


def test_continuous_ur5_variant_is_revolute_without_limits(tmp_path):
    path = _variant(
        tmp_path, UR5_URDF, "ur5_continuous.urdf", lambda t: t.replace('type="revolute"', 'type="continuous"')
    )
    cont = robots.from_urdf(path, tool_frame="tool0")
    ref = robots.get("ur5")
    assert cont.n == 6 and cont.model.nq == 6
    assert np.all(np.isinf(cont.position_limits_rad))
    q = np.array([3.5, -1.0, 0.4, 7.0, -8.0, 0.3])  # beyond +-2 pi is fine without limits
    np.testing.assert_allclose(cont.gravity(q), ref.gravity(q), atol=1e-12)
    np.testing.assert_allclose(cont.mass_matrix(q), ref.mass_matrix(q), atol=1e-12)


def _two_link(tmp_path, joint2: str = "", link2_inertial: str = "", extra: str = "") -> Path:
    inertial2 = link2_inertial or (
        '<inertial><origin xyz="0.2 0 0"/><mass value="1.0"/>'
        '<inertia ixx="0.001" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial>'
    )
    joint2 = joint2 or (
        '<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.5 0 0"/>'
        '<axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="30" velocity="5"/></joint>'
    )
    text = f"""<?xml version="1.0"?>
<robot name="t">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0.25 0 0"/><mass value="2.0"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/></inertial></link>
  <link name="l2">{inertial2}</link>
  <link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="50" velocity="5"/><dynamics damping="0.7" friction="0.2"/></joint>
  {joint2}
  <joint name="jt" type="fixed"><parent link="l2"/><child link="tool"/><origin xyz="0.4 0 0"/></joint>
  {extra}
</robot>"""
    path = tmp_path / "t.urdf"
    path.write_text(text)
    return path


def test_unsupported_joint_lower_above_upper_and_prismatic_without_limits_are_refused(tmp_path):
    floating = _two_link(
        tmp_path, joint2='<joint name="j2" type="floating"><parent link="l1"/><child link="l2"/></joint>'
    )
    with pytest.raises(ConfigError, match=r"joint 'j2' has type 'floating'.*make it 'fixed'"):
        robots.from_urdf(floating)
    swapped = _two_link(
        tmp_path,
        joint2='<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><axis xyz="0 1 0"/>'
        '<limit lower="3" upper="-3" effort="30" velocity="5"/></joint>',
    )
    with pytest.raises(ConfigError, match=r"joint 'j2' has lower limit 3 > upper limit -3; swap them"):
        robots.from_urdf(swapped)
    slider = _two_link(
        tmp_path,
        joint2='<joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/><axis xyz="1 0 0"/>'
        '<limit effort="30" velocity="1"/></joint>',
    )
    with pytest.raises(
        ConfigError, match=r"prismatic joint 'j2' needs <limit lower=... upper=...> in metres"
    ):
        robots.from_urdf(slider)


def test_a_prismatic_arm_moves_between_positions_given_in_metres(tmp_path):
    """reference.start_joints / target_joints: SI values by joint name (m for the slider)."""
    path = _two_link(
        tmp_path,
        joint2='<joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/><axis xyz="1 0 0"/>'
        '<limit lower="0.1" upper="0.3" effort="30" velocity="1"/></joint>',
    )
    raw = {
        "robot": {"urdf": str(path), "tool_frame": "tool"},
        "controller": {"type": "computed_torque"},
        "reference": {
            "type": "quintic",
            "start_joints": {"j2": 0.15},
            "target_joints": {"j1": 0.3, "j2": 0.25},
            "move_time_s": 0.5,
        },
        "simulation": {"duration_s": 1.0},
    }
    res = build.run(scenarios.from_dict(raw))
    assert res.status == "ok"
    np.testing.assert_allclose(res.q_ref[0], [0.0, 0.15], atol=1e-12)  # j1 keeps the default start (home)
    np.testing.assert_allclose(res.q[-1], [0.3, 0.25], atol=1e-3)  # 0.25 m, not 0.25 deg
    raw["reference"]["start_joints"] = {"j3": 0.2}
    with pytest.raises(
        ConfigError, match=r"reference.start_joints.j3: t has no joint 'j3'; its joints are j1, j2"
    ):
        build.build(scenarios.from_dict(raw))
    raw["reference"]["start_joints"] = {"j2": 0.5}
    with pytest.raises(ConfigError, match=r"reference.start_joints: joint 2 \(j2\) at 0.5 m is outside"):
        build.build(scenarios.from_dict(raw))
    raw["reference"] |= {"start_joints": {}, "start_deg": [0.0, 10.0]}
    with pytest.raises(ConfigError, match="reference.start_joints = {NAME = VALUE}"):
        build.build(scenarios.from_dict(raw))


def test_prismatic_joint_keeps_metres_and_refuses_degrees(tmp_path):
    path = _two_link(
        tmp_path,
        joint2='<joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/><axis xyz="1 0 0"/>'
        '<limit lower="0.1" upper="0.3" effort="30" velocity="1"/></joint>',
    )
    r = robots.from_urdf(path)
    assert r.joint_kinds == ("revolute", "prismatic")
    np.testing.assert_allclose(r.position_limits_rad[1], [0.1, 0.3])
    np.testing.assert_allclose(r.poses["home"], [0.0, 0.2])  # zero lies outside: middle of the travel
    assert "zero" not in r.poses
    with pytest.raises(ConfigError, match=r"joint 2 \(j2\) at 0.5 m is outside its limits \[0.1, 0.3\] m"):
        r.check_configuration("q", np.array([0.0, 0.5]))
    sc = scenarios.from_dict(
        {"robot": {"urdf": str(path)}, "reference": {"type": "hold", "start_deg": [0, 10]}}
    )
    with pytest.raises(ConfigError, match=r"reference.start_deg: .*prismatic joints \(j2\).*metres"):
        build.build(sc)


@pytest.mark.parametrize(
    ("inertial", "problem"),
    [
        ('<mass value="-1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/>', "has mass -1 kg"),
        (
            '<mass value="1"/><inertia ixx="nan" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/>',
            "non-finite inertia",
        ),
        (
            '<mass value="1"/><inertia ixx="1" iyy="1" izz="-1" ixy="0" ixz="0" iyz="0"/>',
            "not positive definite",
        ),
    ],
)
def test_bad_inertial_is_refused_naming_the_link(tmp_path, inertial, problem):
    path = _two_link(tmp_path, link2_inertial=f"<inertial>{inertial}</inertial>")
    with pytest.raises(ConfigError, match=rf"link 'l2' .*{problem}"):
        robots.from_urdf(path)


def test_ambiguous_tool_frame_is_refused_with_the_candidates(tmp_path):
    with pytest.raises(
        ConfigError,
        match=r"robot.tool_frame: .*2 leaf links \(ee_link, tool0\).*one of: wrist_3_link, ee_link, tool0",
    ):
        robots.from_urdf(erd_urdf(UR5_URDF))
    # The Panda's leaves are its two fingers and panda_hand_tcp: one end of the arm chain.
    panda = robots.from_urdf(erd_urdf(PANDA_URDF))
    tcp = robots.from_urdf(erd_urdf(PANDA_URDF), tool_frame="panda_hand_tcp")
    assert panda.tool_placement.isApprox(tcp.tool_placement) and panda.tool_joint_id == tcp.tool_joint_id
    # One leaf, not a finger: the default is unambiguous.
    assert robots.from_urdf(_two_link(tmp_path)).tool_joint_id == 2


# ---------------------------------------------------------------------------- friction
def test_sigmoid_friction_matches_the_closed_form_and_the_plant_applies_it():
    fm = FrictionModel.create("sigmoid", 7, **GAZ2019_PANDA)
    a, b, c = (np.array(GAZ2019_PANDA[k]) for k in ("sigmoid_a_Nm", "sigmoid_b_s_per_rad", "sigmoid_c_rad_s"))
    for qd in (np.zeros(7), np.full(7, 0.3), np.linspace(-2, 2, 7)):
        closed = a / (1 + np.exp(-b * (qd + c))) - a / (1 + np.exp(-b * c))
        np.testing.assert_allclose(fm.torque(qd), closed, rtol=1e-14, atol=1e-15)
    assert np.allclose(fm.torque(np.zeros(7)), 0.0)
    r = robots.get("panda", friction=True)
    assert r.friction_model.model == "sigmoid"
    q, qd, qdd = r.poses["ready"], np.linspace(-1, 1, 7), np.linspace(0.5, -0.5, 7)
    tau = r.inverse_dynamics(q, qd, qdd, friction=True)
    np.testing.assert_allclose(tau - r.inverse_dynamics(q, qd, qdd), fm.torque(qd), atol=1e-12)
    np.testing.assert_allclose(r.forward_dynamics(q, qd, tau), qdd, atol=1e-9)  # the plant's law
    from adaptarm.sim.plant import Plant

    np.testing.assert_allclose(Plant(r).acceleration(q, qd, tau), qdd, atol=1e-9)


def test_urdf_damping_and_friction_are_honoured(tmp_path):
    r = robots.from_urdf(_two_link(tmp_path), friction=True)
    assert r.friction_model.model == "viscous_coulomb"
    np.testing.assert_allclose(r.friction_model.viscous_Nms_per_rad, [0.7, 0.0])
    np.testing.assert_allclose(r.friction_model.coulomb_Nm, [0.2, 0.0])
    qd = np.array([0.5, -0.3])
    expected = np.array([0.7 * 0.5 + 0.2 * np.tanh(0.5 / 1e-3), 0.0])
    np.testing.assert_allclose(r.friction_model.torque(qd), expected, rtol=1e-14)
    q = np.array([0.3, -0.2])
    np.testing.assert_allclose(
        r.forward_dynamics(q, qd, np.zeros(2)),
        pin.aba(r.model, r.model.createData(), q, qd, -expected),
        atol=1e-12,
    )
    # Through a scenario: friction = true on a URDF arm means its <dynamics>.
    sc = scenarios.from_dict({"robot": {"urdf": str(tmp_path / "t.urdf"), "friction": True}})
    assert build.build_robot(sc).friction


def test_friction_table_in_a_scenario(tmp_path):
    raw = {
        "robot": {
            "name": "egeland3",
            "friction": {
                "model": "viscous_coulomb",
                "viscous_Nms_per_rad": [1.0, 2.0, 3.0],
                "coulomb_Nm": 0.5,
            },
        }
    }
    r = build.build_robot(scenarios.from_dict(raw))
    assert r.friction and r.friction_model.model == "viscous_coulomb"
    np.testing.assert_allclose(r.viscous_friction_Nms, [1, 2, 3])
    bad = {"robot": {"name": "egeland3", "friction": {"model": "sigmoid", "sigmoid_a_Nm": 1.0}}}
    with pytest.raises(ConfigError, match="robot.friction.sigmoid_b_s_per_rad: is required"):
        build.build_robot(scenarios.from_dict(bad))
    over = scenarios.from_dict({"robot": {"name": "panda"}}).with_overrides(
        {"robot.friction.model": "viscous_coulomb", "robot.friction.viscous_Nms_per_rad": 0.5}
    )
    assert build.build_robot(over).friction_model.describe().startswith("viscous_coulomb: viscous [0.5")
    with pytest.raises(ConfigError, match="robot.friction: ur5 has no published friction"):
        build.build_robot(scenarios.from_dict({"robot": {"name": "ur5", "friction": True}}))


# ---------------------------------------------------------------------------- modified DH
# Franka's published modified-DH table (docs: "Robot and interface specifications"):
# a_{i-1} [m], d_i [m], alpha_{i-1} [rad]; the flange is d = 0.107 m beyond frame 7.
PANDA_MDH = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -H),
    (0.0, 0.316, H),
    (0.0825, 0.0, H),
    (-0.0825, 0.384, -H),
    (0.0, 0.0, H),
    (0.088, 0.0, H),
]


def test_panda_from_its_modified_dh_table_matches_the_urdf_flange():
    links = [MDHLink(a, al, d) for a, d, al in PANDA_MDH]
    flange = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.107]))
    model, _ = build_mdh_model(links, flange=flange)
    urdf = pin.buildModelFromUrdf(str(erd_urdf(PANDA_URDF)), mimic=True)
    rng = np.random.default_rng(1)
    d_mdh, d_urdf = model.createData(), urdf.createData()
    fid, uid = model.getFrameId("flange"), urdf.getFrameId("panda_link8")
    for _ in range(20):
        q = rng.uniform(-2.5, 2.5, 7)
        pin.framesForwardKinematics(model, d_mdh, q)
        pin.framesForwardKinematics(urdf, d_urdf, np.append(q, 0.0))
        hand = mdh_forward_kinematics(links, q) @ flange.homogeneous
        np.testing.assert_allclose(d_mdh.oMf[fid].homogeneous, d_urdf.oMf[uid].homogeneous, atol=1e-9)
        np.testing.assert_allclose(hand, d_urdf.oMf[uid].homogeneous, atol=1e-9)


# ---------------------------------------------------------------------------- gains
def test_bandwidth_form_gives_per_joint_physical_gains_and_explicit_gains_still_win():
    from adaptarm.control.controllers.base import design_inertia
    from adaptarm.control.controllers.pd_gravity import PDGravity

    r = robots.get("panda")
    q = r.poses["ready"]
    m = design_inertia(r, q)
    c = PDGravity(r, bandwidth_rad_s=15.0, damping_ratio=0.8, q_design_rad=q)
    np.testing.assert_allclose(c.kp, 225.0 * np.diag(r.mass_matrix(q)))
    np.testing.assert_allclose(c.kd, 2 * 0.8 * 15.0 * m)
    assert np.allclose(PDGravity(r, kp_Nm_per_rad=100.0, kd_Nms_per_rad=5.0).kd, 5.0)
    sc = scenarios.from_dict(
        {"robot": {"name": "ur5"}, "controller": {"type": "slotine_li", "damping_ratio": 0.7}}
    )
    with pytest.raises(ConfigError, match="controller.damping_ratio: .*needs damping_ratio >= 1"):
        build.build(sc)


def test_acceptance_table_all_controllers_on_the_real_arms_and_docs_in_sync():
    table = arm_acceptance.rows()
    assert len(table) == len(arm_acceptance.ARMS) * len(scenarios.CONTROLLERS)
    for row in table:
        assert row.status in ("ok", "torque_limited"), row
        assert (row.status == "torque_limited") == (row.samples_over_torque_limit > 0), row
        if row.estimate_kg is not None:
            assert abs(row.estimate_kg - arm_acceptance.MASS_KG) <= 0.02 * arm_acceptance.MASS_KG, row
    doc = (ROOT / "docs" / "robots.md").read_text()
    assert arm_acceptance.replace_in(doc, arm_acceptance.markdown(table)) == doc, (
        "docs/robots.md is stale: python -c 'from support.arm_acceptance import write_docs; write_docs()'"
    )


# ---------------------------------------------------------------------------- inspect
@pytest.mark.parametrize("name", robots.names())
def test_inspect_every_builtin_and_its_starter_scenario_runs(name, capsys, tmp_path):
    starter = tmp_path / "starter.toml"
    assert main(["inspect", name, "--scenario-out", str(starter)]) == 0
    out = capsys.readouterr().out
    r = robots.get(name)
    for joint in r.joint_names:
        assert joint in out
    assert "total mass" in out and "gravity torque at home" in out and "rated payload" in out
    mass = sum(i.mass for i in r.bare_model.inertias)
    assert f"total mass: {mass:.4g} kg" in out
    if name == "puma560":
        assert "violate the triangle inequality" in out
    res = build.run(scenarios.load(starter, {"simulation.duration_s": 0.3}))
    assert res.status == "ok"


def test_inspect_warns_on_a_urdf_with_a_violated_triangle_inequality(tmp_path, capsys):
    path = _two_link(
        tmp_path,
        link2_inertial='<inertial><origin xyz="0.2 0 0"/><mass value="1.0"/>'
        '<inertia ixx="0.001" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.05"/></inertial>',
    )
    assert main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out
    assert re.search(r"link 'l2': principal moments .* violate the triangle inequality", out)
    assert "> tool" in out  # the single leaf is the default tool frame


def test_inspect_urdf_with_mimic_and_missing_effort_and_writes_a_runnable_starter(tmp_path, capsys):
    extra = (
        '<link name="f1"><inertial><mass value="0.01"/><inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/>'
        '</inertial></link><link name="f2"><inertial><mass value="0.01"/>'
        '<inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial></link>'
        '<joint name="jf1" type="prismatic"><parent link="l2"/><child link="f1"/><axis xyz="0 0 1"/>'
        '<limit lower="0" upper="0.04" effort="0" velocity="0.2"/></joint>'
        '<joint name="jf2" type="prismatic"><parent link="l2"/><child link="f2"/><axis xyz="0 0 -1"/>'
        '<limit lower="0" upper="0.04" effort="20" velocity="0.2"/><mimic joint="jf1"/></joint>'
    )
    path = _two_link(tmp_path, extra=extra)
    assert main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out
    assert "joint 'jf2' mimics 'jf1'" in out
    assert "joint 'jf1' has no effort limit" in out
    assert "> tool" in out  # the fingers f1, f2 are not ends of the arm chain
    # A robot TOML locks the fingers and picks the tool; the starter scenario then runs.
    robot_toml = tmp_path / "arm.toml"
    robot_toml.write_text('[robot]\nurdf = "t.urdf"\ntool_frame = "tool"\nlocked_joints = {jf1 = 0.01}\n')
    starter = tmp_path / "starter.toml"
    assert main(["inspect", str(robot_toml), "--scenario-out", str(starter)]) == 0
    sc = scenarios.load(starter, {"simulation.duration_s": 0.5})
    res = build.run(sc)
    assert (
        not is_failure(res.status) and res.q.shape[1] == 2
    )  # a run (exit 0), its estimate may still be settling


def test_robots_command_lists_source_rated_payload_poses_and_limits(capsys):
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    for name in robots.names():
        assert re.search(rf"^{re.escape(name)} +n = \d+  rated payload", out, flags=re.M), name
    assert "source: example-robot-data" in out
    assert "panda" in out and "ready = (0, -45, 0, -135, 0, 90, 45) deg" in out
    assert "limits [deg]: [-166, 166], [-101, 101]" in out


@pytest.mark.parametrize("name", [n for n in robots.names() if n not in arm_acceptance.ARMS])
def test_default_gains_are_stable_on_every_other_builtin(name):
    """Every controller with default settings, 2 kg, a quintic between the first two named poses."""
    r = robots.get(name)
    start, target = list(r.poses)[:2]
    for controller in scenarios.CONTROLLERS:
        raw = {
            "robot": {"name": name},
            "payload": {"mass_kg": 2.0},
            "controller": {"type": controller},
            "reference": {"type": "quintic", "start_pose": start, "target_pose": target, "move_time_s": 1.0},
            "simulation": {"duration_s": 1.5},
        }
        res = build.run(scenarios.from_dict(raw))
        assert res.status in ("ok", "torque_limited", "estimate_unsettled"), (name, controller, res.message)
