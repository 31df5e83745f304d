"""Build a Pinocchio model from a standard or modified (Craig) Denavit-Hartenberg table.

Pinocchio has no DH builder. In standard DH, link frame ``i`` follows from frame ``i-1`` by

    T_{i-1,i} = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i),   theta_i = q_i + offset_i,

and body ``i`` moves with frame ``i``. Pinocchio's joint ``i`` frame is frame ``i-1`` rotated
by ``q_i`` about its z axis, so the constant part ``X_i = Tz(d_i) Tx(a_i) Rx(alpha_i)`` becomes
the placement of joint ``i+1`` in joint ``i``, and the body's inertia (given in frame ``i``) is
moved into joint ``i``'s frame by ``X_i``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

__all__ = [
    "build_dh_model",
    "build_mdh_model",
    "dh_forward_kinematics",
    "DHLink",
    "LinkBody",
    "mdh_forward_kinematics",
    "MDHLink",
]


@dataclass(frozen=True, kw_only=True)
class LinkBody:
    """The joint offset and the inertial data of one link (either DH convention).

    Parameters
    ----------
    offset_rad : float
        Added to the joint variable: ``theta = q + offset``.
    mass_kg : float
    com_m : array_like, shape (3,)
        Centre of mass in link frame ``i``.
    inertia_about_com_kgm2 : array_like, shape (3, 3)
        About the centre of mass, frame-``i`` axes.
    armature_kgm2 : float
        Reflected rotor inertia ``G^2 J_m``.
    """

    offset_rad: float = 0.0
    mass_kg: float = 0.0
    com_m: Sequence[float] = (0.0, 0.0, 0.0)
    inertia_about_com_kgm2: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    armature_kgm2: float = 0.0

    def inertia(self) -> pin.Inertia:
        """The body's spatial inertia in link frame ``i``."""
        return pin.Inertia(
            float(self.mass_kg),
            np.asarray(self.com_m, dtype=float),
            np.asarray(self.inertia_about_com_kgm2, dtype=float),
        )


@dataclass(frozen=True)
class DHLink(LinkBody):
    """One row of a standard DH table plus the link's inertial data (:class:`LinkBody`, by keyword).

    Parameters
    ----------
    a_m, alpha_rad, d_m : float
        DH link length, twist and offset.
    """

    a_m: float
    alpha_rad: float
    d_m: float

    def transform(self, q: float = 0.0) -> np.ndarray:
        """Homogeneous 4x4 transform ``T_{i-1,i}`` for joint value ``q``."""
        th = q + self.offset_rad
        ct, st = np.cos(th), np.sin(th)
        ca, sa = np.cos(self.alpha_rad), np.sin(self.alpha_rad)
        return np.array(
            [
                [ct, -st * ca, st * sa, self.a_m * ct],
                [st, ct * ca, -ct * sa, self.a_m * st],
                [0.0, sa, ca, self.d_m],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )


def _constant_part(link: DHLink) -> pin.SE3:
    rot = pin.utils.rotate("x", link.alpha_rad)
    return pin.SE3(rot, np.array([link.a_m, 0.0, link.d_m]))


def build_dh_model(
    links: Sequence[DHLink],
    *,
    name: str = "dh_robot",
    gravity_mps2: float = 9.81,
    gravity_m_s2: float | None = None,
    base: pin.SE3 | None = None,
    joint_names: Sequence[str] | None = None,
) -> tuple[pin.Model, pin.SE3]:
    """Build the model and return it with the placement of link frame ``n`` in the last joint.

    Parameters
    ----------
    links : sequence of DHLink
        Base to tip.
    gravity_mps2 : float
        Gravity acts along ``-z0``.
    base : pinocchio.SE3, optional
        Pose of frame 0 in the world (default identity).

    Returns
    -------
    model : pinocchio.Model
    last_frame : pinocchio.SE3
        Frame ``n`` (the DH frame of the last link) relative to the last joint.
    """
    model = pin.Model()
    model.name = name
    g = gravity_mps2 if gravity_m_s2 is None else gravity_m_s2
    model.gravity = pin.Motion(np.array([0.0, 0.0, -g]), np.zeros(3))
    parent = 0
    placement = pin.SE3.Identity() if base is None else base
    names = joint_names or [f"joint{i + 1}" for i in range(len(links))]
    for i, link in enumerate(links):
        jp = placement * pin.SE3(pin.utils.rotate("z", link.offset_rad), np.zeros(3))
        jid = model.addJoint(parent, pin.JointModelRZ(), jp, names[i])
        x_i = _constant_part(link)
        model.appendBodyToJoint(jid, x_i.act(link.inertia()), pin.SE3.Identity())
        model.addFrame(pin.Frame(f"link{i + 1}", jid, x_i, pin.FrameType.BODY))
        model.armature[jid - 1] = link.armature_kgm2
        parent, placement = jid, x_i
    return model, placement


def dh_forward_kinematics(links: Sequence[DHLink], q: np.ndarray) -> np.ndarray:
    """Hand product of the DH transforms: pose of frame ``n`` in frame 0 (4x4)."""
    t = np.eye(4)
    for link, qi in zip(links, q, strict=True):
        t = t @ link.transform(float(qi))
    return t


# ---------------------------------------------------------------------------- modified DH (Craig)
@dataclass(frozen=True)
class MDHLink(LinkBody):
    """One row of a modified (Craig 1986) DH table plus the link's inertial data.

    In modified DH, link frame ``i`` sits on joint axis ``i`` and follows from frame ``i-1`` by

        T_{i-1,i} = Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i) Tz(d_i),   theta_i = q_i + offset_i.

    The row holds ``a_{i-1}`` and ``alpha_{i-1}`` (as tables such as Franka's list them).

    Parameters
    ----------
    a_prev_m, alpha_prev_rad : float
        Distance and twist from axis ``i-1`` to axis ``i``, along and about ``x_{i-1}``.
    d_m : float
        Offset along ``z_i``.
    **body
        :class:`LinkBody`'s keys; centre of mass and inertia in frame ``i``.
    """

    a_prev_m: float
    alpha_prev_rad: float
    d_m: float

    def transform(self, q: float = 0.0) -> np.ndarray:
        """Homogeneous 4x4 transform ``T_{i-1,i}`` for joint value ``q``."""
        th = q + self.offset_rad
        ct, st = np.cos(th), np.sin(th)
        ca, sa = np.cos(self.alpha_prev_rad), np.sin(self.alpha_prev_rad)
        return np.array(
            [
                [ct, -st, 0.0, self.a_prev_m],
                [st * ca, ct * ca, -sa, -sa * self.d_m],
                [st * sa, ct * sa, ca, ca * self.d_m],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )


def build_mdh_model(
    links: Sequence[MDHLink],
    *,
    name: str = "mdh_robot",
    gravity_m_s2: float = 9.81,
    base: pin.SE3 | None = None,
    flange: pin.SE3 | None = None,
    joint_names: Sequence[str] | None = None,
) -> tuple[pin.Model, pin.SE3]:
    """Build a Pinocchio model from a modified-DH table.

    Pinocchio's joint ``i`` frame *is* modified-DH frame ``i`` (``Rz(q)`` after the constant
    ``Rx(alpha_{i-1}) Tx(a_{i-1}) Tz(d_i) Rz(offset_i)``; ``Tz`` and ``Rz`` commute), so each
    body's inertia is appended in its own frame unchanged.

    Parameters
    ----------
    flange : pinocchio.SE3, optional
        Pose of the flange (tool) frame in the last link frame, e.g. Franka's ``d = 0.107``.

    Returns
    -------
    model : pinocchio.Model
    flange : pinocchio.SE3
        The flange placement in the last joint (identity if not given).
    """
    model = pin.Model()
    model.name = name
    model.gravity = pin.Motion(np.array([0.0, 0.0, -gravity_m_s2]), np.zeros(3))
    parent = 0
    prefix = pin.SE3.Identity() if base is None else base
    names = joint_names or [f"joint{i + 1}" for i in range(len(links))]
    for i, link in enumerate(links):
        const = pin.SE3(pin.utils.rotate("x", link.alpha_prev_rad), np.array([link.a_prev_m, 0.0, 0.0]))
        const = const * pin.SE3(pin.utils.rotate("z", link.offset_rad), np.array([0.0, 0.0, link.d_m]))
        jid = model.addJoint(parent, pin.JointModelRZ(), prefix * const, names[i])
        model.appendBodyToJoint(jid, link.inertia(), pin.SE3.Identity())
        model.addFrame(pin.Frame(f"link{i + 1}", jid, pin.SE3.Identity(), pin.FrameType.BODY))
        model.armature[jid - 1] = link.armature_kgm2
        parent, prefix = jid, pin.SE3.Identity()
    last = pin.SE3.Identity() if flange is None else flange
    model.addFrame(pin.Frame("flange", parent, last, pin.FrameType.OP_FRAME))
    return model, last


def mdh_forward_kinematics(links: Sequence[MDHLink], q: np.ndarray) -> np.ndarray:
    """Hand product of the modified-DH transforms: pose of frame ``n`` in frame 0 (4x4)."""
    t = np.eye(4)
    for link, qi in zip(links, q, strict=True):
        t = t @ link.transform(float(qi))
    return t
