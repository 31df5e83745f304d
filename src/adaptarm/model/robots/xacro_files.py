"""Expand a xacro file to URDF text without ROS (``xacrodoc``, which vendors ``xacro``).

``$(find pkg)`` is resolved, in this order, by

1. ``package_dirs = {pkg = "path"}`` (``robot.package_dirs``; relative paths are relative to
   the scenario file, or to the working folder from Python);
2. an ancestor folder of the xacro file named ``pkg``, or holding a ``package.xml`` whose
   ``<name>`` is ``pkg``;
3. ``ROS_PACKAGE_PATH`` (folders searched, recursively two levels deep, for a ``package.xml``
   naming ``pkg`` or a folder named ``pkg``), then ``AMENT_PREFIX_PATH`` (``PREFIX/share/pkg``).

A package found nowhere is a :class:`ConfigError` naming it and the places tried. Xacro
arguments (``<xacro:arg>``) come from ``args`` (``robot.xacro_args = {hand = "true"}``).
``package://`` mesh paths are left as they are: adaptarm does not read meshes.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path

from adaptarm.base.errors import ConfigError

__all__ = ["expand_xacro", "find_package", "is_xacro"]

_MISSING = re.compile(r"Package not found: (\S+)")


def is_xacro(path: Path) -> bool:
    """``*.xacro`` (``arm.urdf.xacro`` too)."""
    return path.name.lower().endswith(".xacro")


def _package_xml_name(folder: Path) -> str | None:
    xml = folder / "package.xml"
    if not xml.is_file():
        return None
    try:
        el = ET.parse(xml).getroot().find("name")
    except ET.ParseError:
        return None
    return el.text.strip() if el is not None and el.text else None


def _in_ros_package_path(pkg: str) -> Path | None:
    for root in filter(None, os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep)):
        base = Path(root)
        for folder in [base, *base.glob("*"), *base.glob("*/*")]:
            if folder.is_dir() and (folder.name == pkg or _package_xml_name(folder) == pkg):
                return folder
    return None


def _in_ament_prefix_path(pkg: str) -> Path | None:
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        folder = Path(prefix) / "share" / pkg
        if folder.is_dir():
            return folder
    return None


def find_package(pkg: str, start: Path, package_dirs: Mapping[str, str | Path] | None = None) -> Path:
    """The folder of ROS package ``pkg`` for a xacro file at ``start`` (order in the module doc)."""
    if package_dirs and pkg in package_dirs:
        folder = Path(package_dirs[pkg]).expanduser()
        if not folder.is_dir():
            raise ConfigError(f"robot.package_dirs.{pkg}", f"{folder} is not a folder")
        return folder.resolve()
    for folder in Path(start).resolve().parents:
        if folder.name == pkg or _package_xml_name(folder) == pkg:
            return folder
    found = _in_ros_package_path(pkg) or _in_ament_prefix_path(pkg)
    if found is None:
        raise ConfigError(
            "robot.package_dirs",
            f"{Path(start).name} needs ROS package {pkg!r}, found in no ancestor folder, ROS_PACKAGE_PATH "
            f'or AMENT_PREFIX_PATH; set robot.package_dirs = {{{pkg} = "path/to/{pkg}"}} '
            f"(adaptarm inspect: --package-dir {pkg}=PATH)",
        )
    return found.resolve()


def expand_xacro(
    path: str | Path,
    *,
    package_dirs: Mapping[str, str | Path] | None = None,
    args: Mapping[str, object] | None = None,
) -> str:
    """The URDF text of the xacro file ``path``.

    Parameters
    ----------
    path : path-like
        The ``.xacro`` file.
    package_dirs : mapping, optional
        Package name -> folder, tried before any search.
    args : mapping, optional
        Values of the file's ``<xacro:arg>`` (converted to text; booleans as ``true``/``false``).
    """
    from xacrodoc import XacroDoc, packages

    path = Path(path)
    subargs = {str(k): (str(v).lower() if isinstance(v, bool) else str(v)) for k, v in (args or {}).items()}
    found: dict[str, str] = {}
    saved = {k: os.environ.pop(k) for k in ("ROS_PACKAGE_PATH",) if k in os.environ}
    try:
        for _ in range(64):  # one more package per pass; a file needs only a few
            packages.reset()  # xacrodoc's own search (rospkg) is replaced by find_package
            packages.update_package_cache(found)
            chatter = io.StringIO()  # xacro prints its warnings to stderr: kept out of the one-line errors
            try:
                with contextlib.redirect_stderr(chatter):
                    doc = XacroDoc.from_file(path, walk_up=False, subargs=subargs, resolve_packages=False)
                return doc.to_urdf_string()
            except Exception as exc:  # xacro raises XacroException or plain Exception subclasses
                missing = _MISSING.search(str(exc))
                if missing is None or missing.group(1) in found:
                    first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                    raise ConfigError("robot.urdf", f"cannot expand {path.name}: {first}") from None
                os.environ.update(saved)
                pkg = missing.group(1)
                found[pkg] = str(find_package(pkg, path, package_dirs))
                for k in saved:
                    os.environ.pop(k, None)
        raise ConfigError("robot.urdf", f"cannot expand {path.name}: too many packages")
    finally:
        os.environ.update(saved)
        packages.reset()
