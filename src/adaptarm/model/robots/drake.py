"""Rotor inertia from Drake's URDF extensions.

Drake (``drake:rotor_inertia`` and ``drake:gear_ratio`` inside a ``<transmission>``'s
``<actuator>``) describes the motor's rotor; reflected to the joint it is the armature
``I_rotor * N^2`` (Pinocchio ``model.armature``), the inertia the joint feels on top of the
links'. Read with the standard library's XML parser (the ``drake`` namespace must be declared, as
for any URDF parser).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

__all__ = ["drake_armature"]


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1].split(":")[-1]


def drake_armature(urdf: str | Path, joint_names) -> np.ndarray | None:
    """Per-joint ``drake:rotor_inertia * drake:gear_ratio^2`` [kg m^2], or ``None`` if the file has none.

    A joint without the tags gets 0; a missing gear ratio is 1.
    """
    text = Path(urdf).read_text(encoding="utf-8")
    if "rotor_inertia" not in text:
        return None
    root = ET.fromstring(text)
    out = np.zeros(len(joint_names))
    for tr in root.iter():
        if _local(tr.tag) != "transmission":
            continue
        joint = next((e.get("name") for e in tr if _local(e.tag) == "joint"), None)
        vals = {_local(e.tag): e.get("value") for e in tr.iter()}
        if joint in joint_names and vals.get("rotor_inertia") is not None:
            ratio = float(vals.get("gear_ratio") or 1.0)
            out[list(joint_names).index(joint)] = float(vals["rotor_inertia"]) * ratio**2
    return out
