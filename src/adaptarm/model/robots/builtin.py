"""The built-in arms: ``puma600``, ``puma560``, ``puma560-3`` and ``egeland3``.

Sources and conventions are documented in ``docs/robots.md``; every number below is quoted
there with its origin.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from adaptarm.base.units import RAD_PER_DEG
from adaptarm.model.robots.dh import DHLink, build_dh_model
from adaptarm.model.robots.robot import Robot, check_link_inertias

__all__ = ["egeland3", "puma560", "puma560_3", "puma600", "second_moments_to_inertia_about_com"]


def _diag(*v: float) -> np.ndarray:
    return np.diag(np.asarray(v, dtype=float))


def second_moments_to_inertia_about_com(mass_kg, com_m, second_moments) -> np.ndarray:
    """Kim & Shin's Table I columns to an inertia about the centre of mass.

    Table I's "Ix, Iy, Iz" are the diagonal of Paul's pseudo-inertia matrix, i.e. the
    second moments ``Sigma = diag(int x^2 dm, int y^2 dm, int z^2 dm)`` about the link-frame
    origin. The inertia about the origin is ``tr(Sigma) I - Sigma``; the parallel-axis
    theorem then moves it to the centre of mass.
    """
    sigma = np.diag(np.asarray(second_moments, dtype=float))
    i_origin = np.trace(sigma) * np.eye(3) - sigma
    c = np.asarray(com_m, dtype=float)
    return i_origin - mass_kg * (float(c @ c) * np.eye(3) - np.outer(c, c))


def puma600() -> Robot:
    """First three joints of Kim & Shin's (1983) PUMA 600, Table I."""
    table = [  # mass, com, second moments (Table I)
        (2.27, (0.0, 0.0, 0.075), (0.00376, 0.00376, 0.0169)),
        (15.91, (-0.216, 0.0, 0.0), (0.9897, 0.1237, 0.1237)),
        (11.36, (0.0, 0.0, 0.216), (0.0074, 0.0074, 0.7067)),
    ]
    geometry = [
        (0.0, -90 * RAD_PER_DEG, 0.0),
        (0.432, 0.0, 0.149),
        (0.0, 90 * RAD_PER_DEG, 0.0),
    ]  # a, alpha, d
    links = [
        DHLink(
            a,
            al,
            d,
            mass_kg=m,
            com_m=c,
            inertia_about_com_kgm2=second_moments_to_inertia_about_com(m, c, s),
        )
        for (a, al, d), (m, c, s) in zip(geometry, table, strict=True)
    ]
    model, last = build_dh_model(links, name="puma600")
    return Robot(
        name="puma600",
        model=model,
        tool_joint_id=3,
        tool_placement=last * pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.432])),
        position_limits_rad=np.array([[-160, 160], [-225, 45], [-45, 225]]) * RAD_PER_DEG,
        torque_limits_Nm=np.array([97.6, 186.4, 89.4]),
        poses={
            "zero": np.zeros(3),
            "flat": np.array([-60, -180, 90]) * RAD_PER_DEG,
            "raised": np.array([-120, -135, 135]) * RAD_PER_DEG,
        },
        rated_payload_kg=2.5,
        description="Kim & Shin (1983) PUMA 600, joints 1-3, Table I inertias; tool at the wrist centre",
    )


# Armstrong, Khatib & Burdick (1986) with Corke & Armstrong-Helouvry (1994) motor data,
# as in the Robotics Toolbox model (standard DH).
_P560_DH = [  # a, alpha, d
    (0.0, 90 * RAD_PER_DEG, 0.0),
    (0.4318, 0.0, 0.0),
    (0.0203, -90 * RAD_PER_DEG, 0.15005),
    (0.0, 90 * RAD_PER_DEG, 0.4318),
    (0.0, -90 * RAD_PER_DEG, 0.0),
    (0.0, 0.0, 0.0),
]
_P560_MASS = [0.0, 17.4, 4.8, 0.82, 0.34, 0.09]
_P560_COM = [
    (0.0, 0.0, 0.0),
    (-0.3638, 0.006, 0.2275),
    (-0.0203, -0.0141, 0.070),
    (0.0, 0.019, 0.0),
    (0.0, 0.0, 0.0),
    (0.0, 0.0, 0.032),
]
_P560_I = [  # diagonal about the centre of mass
    (0.0, 0.35, 0.0),
    (0.13, 0.524, 0.539),
    (0.066, 0.086, 0.0125),  # violates the triangle inequality; kept as published
    (1.8e-3, 1.3e-3, 1.8e-3),
    (0.3e-3, 0.4e-3, 0.3e-3),
    (0.15e-3, 0.15e-3, 0.04e-3),
]
_P560_JM = [200e-6, 200e-6, 200e-6, 33e-6, 33e-6, 33e-6]
_P560_G = [-62.6111, 107.815, -53.7063, 76.0364, 71.923, 76.686]
_P560_B = [1.48e-3, 0.817e-3, 1.38e-3, 71.2e-6, 82.6e-6, 36.7e-6]  # motor side
_P560_TC = [0.395, 0.126, 0.132, 11.2e-3, 9.26e-3, 3.96e-3]  # motor side, positive direction
_P560_QLIM = (
    np.array([[-160, 160], [-45, 225], [-225, 45], [-110, 170], [-100, 100], [-266, 266]]) * RAD_PER_DEG
)
_P560_TAU = np.array([97.6, 186.4, 89.4, 24.2, 20.1, 21.3])
_P560_POSES = {
    "qz": np.zeros(6),
    "qr": np.array([0.0, 90, -90, 0, 0, 0]) * RAD_PER_DEG,
    "qs": np.array([0.0, 0, -90, 0, 0, 0]) * RAD_PER_DEG,
    # The toolbox writes q3 = +180 deg; -180 deg is the same configuration inside the limits.
    "qn": np.array([0.0, 45, -180, 0, 45, 0]) * RAD_PER_DEG,
}


def _p560_links() -> list[DHLink]:
    g = np.asarray(_P560_G)
    return [
        DHLink(a, al, d, mass_kg=m, com_m=c, inertia_about_com_kgm2=_diag(*i), armature_kgm2=gi**2 * jm)
        for (a, al, d), m, c, i, gi, jm in zip(
            _P560_DH, _P560_MASS, _P560_COM, _P560_I, g, _P560_JM, strict=True
        )
    ]


def _p560_friction(k: int) -> tuple[np.ndarray, np.ndarray]:
    g = np.abs(np.asarray(_P560_G[:k]))
    return g**2 * np.asarray(_P560_B[:k]), g * np.asarray(_P560_TC[:k])


def puma560(*, friction: bool = False) -> Robot:
    """The classic six-joint PUMA 560 (Armstrong et al. 1986; Corke & Armstrong-Helouvry 1994)."""
    links = _p560_links()
    model, last = build_dh_model(links, name="puma560")
    check_link_inertias(model, "puma560")
    visc, coul = _p560_friction(6)
    return Robot(
        name="puma560",
        model=model,
        tool_joint_id=6,
        tool_placement=last,
        position_limits_rad=_P560_QLIM,
        torque_limits_Nm=_P560_TAU,
        poses=_P560_POSES,
        viscous_friction_Nms=visc,
        coulomb_friction_Nm=coul,
        friction=friction,
        rated_payload_kg=2.5,
        description="PUMA 560, 6 joints, Armstrong/Corke parameters, rotor inertia as armature",
    )


def puma560_3(*, friction: bool = False) -> Robot:
    """Joints 1-3 of the PUMA 560 with the wrist (links 4-6 at q = 0) as one rigid tool body."""
    links = _p560_links()
    full, _ = build_dh_model(links, name="puma560")
    model, last3 = build_dh_model(links[:3], name="puma560-3")
    data = full.createData()
    pin.forwardKinematics(full, data, np.zeros(6))
    o_m_3 = data.oMi[3]
    wrist = pin.Inertia.Zero()
    for j in (4, 5, 6):
        wrist += (o_m_3.inverse() * data.oMi[j]).act(full.inertias[j])
    model.inertias[3] = model.inertias[3] + wrist
    visc, coul = _p560_friction(3)
    tool = last3 * pin.SE3(np.eye(3), np.array([0.0, 0.0, _P560_DH[3][2]]))  # wrist centre
    return Robot(
        name="puma560-3",
        model=model,
        tool_joint_id=3,
        tool_placement=tool,
        position_limits_rad=_P560_QLIM[:3],
        torque_limits_Nm=_P560_TAU[:3],
        poses={k: v[:3] for k, v in _P560_POSES.items()},
        viscous_friction_Nms=visc,
        coulomb_friction_Nm=coul,
        friction=friction,
        rated_payload_kg=2.5,
        description="PUMA 560 joints 1-3, wrist lumped into link 3; tool at the wrist centre",
    )


def egeland3() -> Robot:
    """The three-joint positioning arm of Egeland's (1987) simulation (numbers are ours).

    Joint 1 turns about the vertical z0; joints 2 and 3 about horizontal axes. The shoulder
    is 0.3 m above the base frame, links 2 and 3 are 0.5 m uniform rods (10 kg and 6 kg), the
    joint-1 body is 20 kg with inertia diag(0.5, 0.5, 1.0) kg m^2 (vertical axis last) about a
    centre of mass on the axis. ``q = (0, -90 deg, 90 deg)`` puts link 2 vertical and link 3
    horizontal, tip 0.8 m above the base.
    """
    rod = lambda m, length: _diag(0.0, m * length**2 / 12, m * length**2 / 12)  # noqa: E731
    links = [
        # frame 1 axes are (x0, -z0, y0): the vertical moment of inertia is I_yy here.
        DHLink(
            0.0,
            -90 * RAD_PER_DEG,
            0.3,
            mass_kg=20.0,
            com_m=(0.0, 0.15, 0.0),
            inertia_about_com_kgm2=_diag(0.5, 1.0, 0.5),
        ),
        DHLink(
            0.5,
            0.0,
            0.0,
            mass_kg=10.0,
            com_m=(-0.25, 0.0, 0.0),
            inertia_about_com_kgm2=rod(10.0, 0.5),
        ),
        DHLink(
            0.5,
            0.0,
            0.0,
            mass_kg=6.0,
            com_m=(-0.25, 0.0, 0.0),
            inertia_about_com_kgm2=rod(6.0, 0.5),
        ),
    ]
    model, last = build_dh_model(links, name="egeland3")
    return Robot(
        name="egeland3",
        model=model,
        tool_joint_id=3,
        tool_placement=last,
        position_limits_rad=np.array([[-180, 180], [-180, 0], [-170, 170]]) * RAD_PER_DEG,
        torque_limits_Nm=np.array([200.0, 400.0, 200.0]),
        poses={"zero": np.zeros(3), "start": np.array([0.0, -90.0, 90.0]) * RAD_PER_DEG},
        rated_payload_kg=2.0,
        description="Egeland (1987) positioning arm, 3 joints (numbers documented in docs/robots.md)",
    )
