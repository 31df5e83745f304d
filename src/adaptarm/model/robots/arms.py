"""Real arms as built-ins: ``ur5`` and ``panda`` from ``example-robot-data``, ``iiwa14`` from Drake.

The UR5 and Panda URDFs come from the PyPI package ``example-robot-data`` (extra ``robots``;
installed by ``make install``); its files are located through the installed distribution's
metadata (``importlib.metadata``), never by a fixed path.

No version of ``example-robot-data`` (4.1.0, 5.0.0, 6.0.0) ships a KUKA iiwa. ``iiwa14`` is
Drake's ``iiwa14_no_collision.urdf``, copied unchanged (BSD-3-Clause, licences beside it) from
the ``drake`` 1.20.0 wheel on PyPI into ``adaptarm/robots/models/iiwa14/`` (README there:
origin and SHA-256). It is the iiwa 14 model the field simulates with most; Drake adjusted its
masses and inertias from iiwa_stack's. Sources, rated payloads and named poses are documented
in docs/robots.md.
"""

from __future__ import annotations

import importlib.metadata
from functools import cache
from pathlib import Path

import numpy as np

from adaptarm.base.errors import ConfigError
from adaptarm.model.robots.friction import GAZ2019_PANDA, FrictionModel
from adaptarm.model.robots.loader import from_file as from_urdf
from adaptarm.model.robots.robot import Robot

__all__ = [
    "erd_urdf",
    "example_robot_data_dir",
    "example_robot_data_version",
    "H",
    "iiwa14",
    "IIWA14_URDF",
    "MODELS",
    "panda",
    "PANDA_URDF",
    "robot_file",
    "ur5",
    "UR5_URDF",
]

_ERD = "example-robot-data"
_ERD_ROBOTS = "cmeel.prefix/share/example-robot-data/robots"


@cache
def example_robot_data_dir() -> Path:
    """The ``robots`` folder of the installed ``example-robot-data`` distribution."""
    try:
        dist = importlib.metadata.distribution(_ERD)
    except importlib.metadata.PackageNotFoundError:
        raise ConfigError(
            "robot.name", f"needs the package {_ERD}: pip install 'adaptarm[robots]' (make install does)"
        ) from None
    path = Path(str(dist.locate_file(_ERD_ROBOTS)))
    if not path.is_dir():
        raise ConfigError("robot.name", f"{_ERD} {dist.version} has no {_ERD_ROBOTS} folder")
    return path


def example_robot_data_version() -> str:
    return importlib.metadata.version(_ERD)


def robot_file(name: str) -> Path:
    """The file behind ``name``: a built-in's URDF, or an ``example-robot-data`` URDF.

    ``name`` is ``ur5``, ``panda``, ``iiwa14``, a URDF's stem in example-robot-data (``xarm7``
    gives ``xarm_description/urdf/xarm7.urdf``) or a path inside it. ``adaptarm robots --path``
    prints it, so that tutorials never need to know where packages are installed.
    """
    builtin = {"iiwa14": IIWA14_URDF, "ur5": UR5_URDF, "panda": PANDA_URDF}
    if name in builtin:
        return builtin[name] if isinstance(builtin[name], Path) else erd_urdf(builtin[name])
    if "/" in name:
        return erd_urdf(name)
    found = sorted(example_robot_data_dir().glob(f"*/urdf/{name}.urdf")) or sorted(
        example_robot_data_dir().glob(f"**/{name}.urdf")
    )
    if not found:
        raise ConfigError(
            "--path",
            f"no robot file named {name!r}: give ur5, panda, iiwa14 or a URDF name of {_ERD} "
            "(puma600, puma560, puma560-3 and egeland3 are built from DH tables, without a file)",
        )
    return found[0]


def erd_urdf(relative: str) -> Path:
    """Path of a URDF inside example-robot-data, e.g. ``ur_description/urdf/ur5_robot.urdf``."""
    path = example_robot_data_dir() / relative
    if not path.is_file():
        raise ConfigError("robot.name", f"{_ERD} has no {relative}")
    return path


H = np.pi / 2
MODELS = Path(__file__).resolve().parent / "models"
IIWA14_URDF = MODELS / "iiwa14" / "iiwa14_no_collision.urdf"

UR5_URDF = "ur_description/urdf/ur5_robot.urdf"
PANDA_URDF = "panda_description/urdf/panda.urdf"


def ur5(*, friction: bool = False) -> Robot:
    """Universal Robots UR5 (example-robot-data ``ur5_robot.urdf``); payload at ``tool0``."""
    if friction:
        raise ConfigError(
            "robot.friction",
            "ur5 has no published friction model in adaptarm; give a [robot.friction] table",
        )
    return from_urdf(
        erd_urdf(UR5_URDF),
        tool_frame="tool0",
        name="ur5",
        rated_payload_kg=5.0,
        poses={
            "home": np.array([0.0, -H, 0.0, -H, 0.0, 0.0]),  # upright
            "ready": np.array([0.0, -H, H, -H, -H, 0.0]),  # elbow up, tool pointing down
            "reach": np.array([H / 2, -H / 2, H / 2, -H, -H, 0.0]),
        },
        description="Universal Robots UR5, 6 joints, URDF of example-robot-data; tool at tool0",
        source=f"{_ERD} {example_robot_data_version()}: {UR5_URDF}",
    )


def panda(*, friction: bool = False) -> Robot:
    """Franka Emika Panda arm (example-robot-data ``panda.urdf``), fingers locked at 0.

    ``friction=True`` applies Gaz et al.'s (2019) identified sigmoid friction.
    """
    n = 7
    fm = FrictionModel.create(
        "sigmoid", n, source="Gaz et al. (2019), IEEE RA-L 4(4), identified Panda friction", **GAZ2019_PANDA
    )
    return from_urdf(
        erd_urdf(PANDA_URDF),
        tool_frame="panda_hand_tcp",
        name="panda",
        locked_joints={"panda_finger_joint1": 0.0},
        rated_payload_kg=3.0,
        friction=friction,
        friction_model=fm if friction else None,
        poses={
            # Franka's "ready" pose (panda.srdf group_state "default"; libfranka's examples)
            "ready": np.array([0.0, -H / 2, 0.0, -3 * H / 2, 0.0, H, H / 2]),
            "reach": np.array([H, -H / 3, 0.0, -H, 0.0, 2 * H / 3, H / 2]),
            "low": np.array([-H / 2, H / 2, 0.0, -H, 0.0, 2 * H / 3, 0.0]),
        },
        description="Franka Emika Panda arm, 7 joints, fingers locked; URDF of example-robot-data; tool at panda_hand_tcp",
        source=f"{_ERD} {example_robot_data_version()}: {PANDA_URDF} (fingers locked)",
    )


def iiwa14(*, friction: bool = False) -> Robot:
    """KUKA LBR iiwa 14 R820 (Drake's ``iiwa14_no_collision.urdf``); payload at ``iiwa_link_ee``.

    ``friction=True`` makes the plant apply the URDF's ``<dynamics damping="0.5">``, a viscous
    0.5 N m s/rad on every joint (the only friction the model publishes).
    """
    return from_urdf(
        IIWA14_URDF,
        tool_frame="iiwa_link_ee",
        name="iiwa14",
        rated_payload_kg=14.0,  # KUKA LBR iiwa 14 R820 data sheet
        friction=friction,
        poses={
            "home": np.zeros(7),  # upright
            "ready": np.array([0.0, H / 3, 0.0, -H, 0.0, 2 * H / 3, 0.0]),  # elbow bent, tool down
            "reach": np.array([H / 2, H / 2, 0.0, -H / 2, 0.0, H / 2, 0.0]),
        },
        description="KUKA LBR iiwa 14 R820, 7 joints; Drake's URDF; tool at iiwa_link_ee",
        source="drake 1.20.0 (PyPI wheel): manipulation/models/iiwa_description/urdf/iiwa14_no_collision.urdf",
    )
