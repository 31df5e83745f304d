"""Checks of a URDF's XML before Pinocchio builds it, and urdfdom's own reasons in the one line.

- :func:`check_tree`: at most :data:`MAX_LINKS` links (deeper trees overflow the C stack of
  urdfdom's and Pinocchio's recursive parsers: a 5000-link chain ends in a segfault), unique link and joint names, joints between existing links, one root,
  no link with two parents, no cycle (urdfdom would say only "not a valid URDF model", or,
  for a cycle, build a model without the looped joints).
- :func:`check_magnitudes`: every number a URDF gives is finite and of a physical magnitude
  (:data:`BOUNDS`, with the unit in the message): a 1e300 kg link, a 1e300 m offset or a
  mimic multiplier of 1e300 is a typo, not a robot.
- :func:`urdfdom_reasons`: runs a parse with the process's stderr (file descriptor 2)
  captured, so that urdfdom's ``Error:`` lines become part of adaptarm's one-line error
  instead of stray lines on the terminal.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator
from typing import Any

from adaptarm.base.errors import ConfigError

__all__ = ["BOUNDS", "check_magnitudes", "check_tree", "MAX_LINKS", "urdfdom_reasons"]

# (element, attribute) -> (largest magnitude, unit); values are also required to be finite
BOUNDS: dict[tuple[str, str], tuple[float, str]] = {
    ("mass", "value"): (1e5, "kg"),
    **{("inertia", k): (1e5, "kg m^2") for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")},
    ("origin", "xyz"): (1e3, "m"),
    ("origin", "rpy"): (1e3, "rad"),
    ("axis", "xyz"): (1e3, ""),
    ("limit", "lower"): (1e6, "rad or m"),
    ("limit", "upper"): (1e6, "rad or m"),
    ("limit", "effort"): (1e7, "N m or N"),
    ("limit", "velocity"): (1e5, "rad/s or m/s"),
    ("mimic", "multiplier"): (1e3, ""),
    ("mimic", "offset"): (1e3, "rad or m"),
    ("dynamics", "damping"): (1e6, "N m s/rad"),
    ("dynamics", "friction"): (1e6, "N m"),
}


def _owner(parents: dict[ET.Element, ET.Element], el: ET.Element) -> str:
    while el is not None and el.tag not in ("link", "joint", "robot"):
        el = parents.get(el)
    return "the robot" if el is None or el.tag == "robot" else f"{el.tag} {el.get('name', '')!r}"


def check_magnitudes(root: ET.Element, file: str) -> None:
    """Refuse a non-finite or absurd number anywhere in the URDF (see :data:`BOUNDS`)."""
    parents = {c: p for p in root.iter() for c in p}
    for el in root.iter():
        for attr, text in el.attrib.items():
            bound = BOUNDS.get((el.tag, attr))
            if bound is None:
                continue
            cap, unit = bound
            where = f"{file}: {_owner(parents, el)} <{el.tag} {attr}>"
            try:
                values = [float(x) for x in text.split()]
            except ValueError:
                continue  # parse_urdf and urdfdom name a word where a number belongs
            for v in values:
                if not math.isfinite(v):
                    raise ConfigError(
                        "robot.urdf", f"{where} is {text!r}: a non-finite {el.tag} must be finite"
                    )
                if abs(v) > cap:
                    shown = f" {unit}" if unit else ""
                    raise ConfigError("robot.urdf", f"{where} is {v:.6g}{shown}: beyond +-{cap:g}{shown}")
            moving = parents.get(el) is not None and parents[el].get("type") not in (
                "fixed",
                "floating",
                None,
            )
            if (el.tag, attr) == ("axis", "xyz") and values and not any(values) and moving:
                raise ConfigError("robot.urdf", f"{where} is {text!r}: an axis needs a non-zero direction")


MAX_LINKS = 2000  # urdfdom and Pinocchio recurse once per level: a 5000-link chain overflows the C stack


def check_tree(root: ET.Element, file: str) -> None:
    """Refuse more than :data:`MAX_LINKS` links, duplicate names, joints to missing links, a link
    with two parents and cycles."""
    count = len(root.findall("link"))
    if count > MAX_LINKS:
        raise ConfigError(
            "robot.urdf", f"{file} has {count} links; adaptarm reads URDFs of at most {MAX_LINKS} links"
        )
    links: set[str] = set()
    for el in root.findall("link"):
        name = el.get("name", "")
        if name in links:
            raise ConfigError("robot.urdf", f"{file}: link {name!r} is defined twice")
        links.add(name)
    parent_of: dict[str, str] = {}
    joints: set[str] = set()
    for el in root.findall("joint"):
        name = el.get("name", "")
        if name in joints:
            raise ConfigError("robot.urdf", f"{file}: joint {name!r} is defined twice")
        joints.add(name)
        p, c = el.find("parent"), el.find("child")
        ends = {
            "parent": p.get("link", "") if p is not None else "",
            "child": c.get("link", "") if c is not None else "",
        }
        for role, link in ends.items():
            if link not in links:
                raise ConfigError(
                    "robot.urdf", f"{file}: joint {name!r} has {role} link {link!r}, which is not defined"
                )
        if ends["child"] in parent_of:
            raise ConfigError(
                "robot.urdf", f"{file}: link {ends['child']!r} is the child of two joints (a URDF is a tree)"
            )
        parent_of[ends["child"]] = ends["parent"]
    for start in parent_of:
        seen, link = {start}, start
        while link in parent_of:
            link = parent_of[link]
            if link in seen:
                raise ConfigError("robot.urdf", f"{file}: the joints form a cycle through link {link!r}")
            seen.add(link)
    roots = sorted(links - set(parent_of))
    if len(roots) > 1:
        raise ConfigError(
            "robot.urdf",
            f"{file}: {len(roots)} links have no parent ({', '.join(map(repr, roots[:4]))}); a URDF has one root",
        )


@contextlib.contextmanager
def _captured_fd2() -> Iterator[list[str]]:
    lines: list[str] = []
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        saved = os.dup(2)
        try:
            os.dup2(tmp.fileno(), 2)
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            lines += tmp.read(1 << 16).decode("utf-8", "replace").splitlines()


def urdfdom_reasons(build: Callable[[], Any], file: str) -> Any:
    """``build()`` with stderr captured; a failure becomes one ConfigError with urdfdom's reasons."""
    failure: Exception | None = None
    with _captured_fd2() as lines:
        try:
            return build()
        except (RuntimeError, ValueError) as exc:
            failure = exc
    reasons = [ln.split("Error:", 1)[1].strip() for ln in lines if "Error:" in ln]
    reasons = [r for r in reasons if r and "not initialized correctly" not in r]
    first = str(failure).strip().splitlines()[0] if str(failure).strip() else type(failure).__name__
    detail = "; ".join(dict.fromkeys(reasons[:3])) or first
    raise ConfigError("robot.urdf", f"cannot parse {file}: {detail}")
