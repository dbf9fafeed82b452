"""Reading URDF files as users have them: checks, mesh paths (ROS conventions), SRDF collision exclusions.

``read_urdf`` parses the file once with the standard library and refuses, with ``URDFError`` naming the element,
what pinocchio would load silently or fail on obscurely: a non-positive radius, length or box size, lower >
upper joint limits, a zero or negative velocity limit, a mesh file that cannot be found. Mesh file names are
resolved and written back as absolute paths, so pinocchio reads the returned XML without search paths:

- ``package://NAME/rest``: ``DIR/NAME/rest`` for each DIR of ``package_dirs``, then of the URDF's folder and its
  parents (a ROS workspace layout: ``share/NAME/...`` beside the file's package), then ``DIR/rest`` for a
  ``DIR`` whose last component is ``NAME``;
- ``file:///abs`` and absolute paths as they are; relative paths from the URDF's folder.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from .exceptions import URDFError


@dataclass
class URDFText:
    """A checked URDF: its robot name, the XML with absolute mesh paths, the search folders used."""

    name: str
    xml: str
    folders: list[Path]
    meshes: list[Path]


def search_folders(path: Path, package_dirs: list[str | Path] | None) -> list[Path]:
    """The folders searched for ``package://`` meshes: ``package_dirs``, then the URDF's folder and its parents."""
    given = [Path(p).expanduser().resolve() for p in (package_dirs or [])]
    for folder in given:
        if not folder.is_dir():
            raise URDFError(f"package_dirs entry {str(folder)!r} is not a folder")
    parents = [path.parent, *path.parent.parents]
    return given + [p for p in parents if p not in given]


def resolve_mesh(filename: str, urdf: Path, folders: list[Path]) -> Path:
    """The file a ``<mesh filename=...>`` names (module docstring); URDFError lists the folders searched."""
    if filename.startswith("package://"):
        package, _, rest = filename[len("package://"):].partition("/")
        for folder in folders:
            for candidate in (folder / package / rest, folder / rest if folder.name == package else None):
                if candidate is not None and candidate.is_file():
                    return candidate
        searched = ", ".join(str(f) for f in folders)
        raise URDFError(f"{urdf.name}: mesh {filename!r} not found; package {package!r} searched in: {searched} "
                        "(pass package_dirs=[folder holding the package])")
    local = Path(filename[len("file://"):] if filename.startswith("file://") else filename).expanduser()
    candidate = local if local.is_absolute() else urdf.parent / local
    if not candidate.is_file():
        raise URDFError(f"{urdf.name}: mesh {filename!r} not found (looked for {candidate})")
    return candidate.resolve()


def _positive(element: ET.Element, attribute: str, where: str, count: int = 1) -> None:
    text = element.get(attribute)
    if text is None:
        raise URDFError(f"{where}: <{element.tag}> has no {attribute!r} attribute")
    try:
        values = [float(v) for v in text.split()]
    except ValueError:
        raise URDFError(f"{where}: <{element.tag} {attribute}={text!r}> is not a number") from None
    if len(values) != count or not all(v > 0.0 for v in values):
        raise URDFError(f"{where}: <{element.tag} {attribute}={text!r}> must be {count} positive number(s)")


def read_urdf(path: Path, package_dirs: list[str | Path] | None = None) -> URDFText:
    """Parse and check ``path`` (module docstring); the XML returned has absolute mesh paths."""
    try:
        tree = ET.parse(path)
    except (ET.ParseError, OSError) as exc:
        raise URDFError(f"cannot parse URDF {path}: {exc}") from None
    robot = tree.getroot()
    if robot.tag != "robot":
        raise URDFError(f"{path.name}: the root element is <{robot.tag}>, expected <robot>")
    folders = search_folders(path, package_dirs)
    meshes: list[Path] = []
    for link in robot.iter("link"):
        for kind in ("collision", "visual"):
            for k, block in enumerate(link.iter(kind)):
                where = f"{path.name}: link {link.get('name')!r} <{kind}> #{k}"
                for shape in block.iter("cylinder"):
                    _positive(shape, "radius", where)
                    _positive(shape, "length", where)
                for shape in block.iter("sphere"):
                    _positive(shape, "radius", where)
                for shape in block.iter("box"):
                    _positive(shape, "size", where, 3)
                for shape in block.iter("mesh"):
                    name = shape.get("filename")
                    if not name:
                        raise URDFError(f"{where}: <mesh> has no filename")
                    try:
                        resolved = resolve_mesh(name, path, folders)
                    except URDFError as exc:
                        raise URDFError(f"link {link.get('name')!r} <{kind}>: {exc}") from None
                    shape.set("filename", str(resolved))
                    if kind == "collision":
                        meshes.append(resolved)
    for joint in robot.iter("joint"):
        kind = joint.get("type", "")
        limit = joint.find("limit")
        where = f"{path.name}: joint {joint.get('name')!r} ({kind})"
        if kind not in ("revolute", "prismatic", "continuous") or limit is None:
            continue
        try:
            lower, upper = float(limit.get("lower", "0")), float(limit.get("upper", "0"))
            velocity = float(limit.get("velocity", "nan"))
        except ValueError:
            raise URDFError(f"{where}: <limit> attributes must be numbers") from None
        if kind != "continuous" and lower > upper:
            raise URDFError(f"{where}: <limit lower={lower} upper={upper}>: lower must not exceed upper")
        if not velocity > 0.0:
            raise URDFError(f"{where}: <limit velocity={limit.get('velocity')!r}>: the velocity limit must be "
                            "positive (rad/s or m/s)")
    return URDFText(robot.get("name") or path.stem, ET.tostring(robot, encoding="unicode"), folders, meshes)


def srdf_disabled_pairs(path: str | Path) -> set[frozenset[str]]:
    """Link pairs of an SRDF's ``<disable_collisions link1=... link2=...>`` elements."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise URDFError(f"cannot read SRDF {path}: {exc}") from None
    pairs = set()
    for element in root.iter("disable_collisions"):
        first, second = element.get("link1"), element.get("link2")
        if not first or not second:
            raise URDFError(f"{path.name}: <disable_collisions> needs link1 and link2")
        pairs.add(frozenset((first, second)))
    return pairs
