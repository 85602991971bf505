"""Reading URDF files into a plain kinematic model: links, their collision shapes, and joints.

The reader accepts what the common tools accept: an XML declaration with an encoding, unknown
tags (Gazebo, transmissions), ``package://`` and relative mesh paths, and leftover xacro text in
numeric attributes (``$(optenv VAR default)`` takes the default, as xacro does with the variable
unset; any other ``$(...)``/``${...}`` expression leaves the attribute at its URDF default, as
pybullet does). A file that is not XML, has no ``<robot>``, or whose joints do not form a tree
over its links raises :class:`RobotDescriptionError` naming the file and the element.
"""

from __future__ import annotations

import logging
import math
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import torch

from ..errors import RobotDescriptionError

log = logging.getLogger(__name__)

JOINT_TYPES = ("fixed", "revolute", "continuous", "prismatic", "planar", "floating")
_XACRO = re.compile(r"\$[({]")
_OPTENV = re.compile(r"^\s*\$\(optenv\s+\S+\s*(.*)\)\s*$")


@dataclass(frozen=True)
class Origin:
    """A URDF origin: ``xyz`` metres and fixed-axis roll-pitch-yaw ``rpy`` radians."""

    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Shape:
    """One collision shape of a link, in the link frame through ``origin``.

    ``kind`` is ``box`` (``size``: 3 edge lengths), ``cylinder`` / ``capsule`` (``size``: radius,
    length along z), ``sphere`` (``size``: radius) or ``mesh`` (``filename`` as written in the file,
    ``scale`` per axis); metres.
    """

    kind: str
    origin: Origin
    size: tuple[float, ...] = ()
    filename: str | None = None
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class Joint:
    """A URDF joint. ``limits`` (lower, upper) is ``None`` where the joint has no position limit."""

    name: str
    type: str
    parent: str
    child: str
    origin: Origin
    axis: tuple[float, float, float]
    limits: tuple[float, float] | None
    mimic: tuple[str, float, float] | None  # (master joint, multiplier, offset)


@dataclass
class URDFModel:
    """The kinematic tree of a URDF: ``links`` (name -> collision shapes), ``joints`` in file order."""

    name: str
    path: Path
    links: dict[str, list[Shape]]
    joints: list[Joint]
    root: str = ""
    children: dict[str, list[Joint]] = field(default_factory=dict)

    def joint(self, name: str) -> Joint | None:
        """The joint called ``name``, or None."""
        return next((j for j in self.joints if j.name == name), None)


def rpy_matrix(xyz: Sequence[float], rpy: Sequence[float]) -> torch.Tensor:
    """URDF origin (``xyz`` metres, fixed-axis roll-pitch-yaw radians) -> ``(4, 4)`` float64 transform."""
    import pytorch_kinematics as pk  # here, not at import: 1-2 s that a 2D plan never needs

    out = torch.eye(4, dtype=torch.float64)
    roll, pitch, yaw = (float(a) for a in rpy)
    out[:3, :3] = pk.euler_angles_to_matrix(torch.tensor([yaw, pitch, roll], dtype=torch.float64), "ZYX")
    out[:3, 3] = torch.tensor([float(v) for v in xyz], dtype=torch.float64)
    return out


def read_urdf(path: str | Path) -> URDFModel:
    """Parse a URDF file; :class:`RobotDescriptionError` naming the file and element on a real fault."""
    path = Path(path)
    if not path.is_file():
        raise RobotDescriptionError(f"URDF file not found: {path}")
    try:
        root = ET.fromstring(path.read_bytes())  # bytes: the XML declaration's encoding is honoured
    except ET.ParseError as e:
        raise RobotDescriptionError(f"{path}: malformed URDF (not XML: {e})") from e
    if root.tag != "robot":
        raise RobotDescriptionError(f"{path}: malformed URDF: the root element is <{root.tag}>, not <robot>")
    where = _Where(path)
    links: dict[str, list[Shape]] = {}
    for el in root.findall("link"):
        name = where.name(el, "link")
        if name in links:
            raise RobotDescriptionError(f"{path}: malformed URDF: link {name!r} is defined twice")
        links[name] = [s for c in el.findall("collision") if (s := _shape(c, where, name)) is not None]
    if not links:
        raise RobotDescriptionError(f"{path}: malformed URDF: no <link> elements")
    joints = [_joint(el, where, links) for el in root.findall("joint")]
    model = URDFModel(root.get("name", path.stem), path, links, joints)
    _build_tree(model)
    return model


class _Where:
    """Error messages that name the file and the element."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, element: str, problem: str) -> RobotDescriptionError:
        return RobotDescriptionError(f"{self.path}: malformed URDF: {element}: {problem}")

    def name(self, el: ET.Element, tag: str) -> str:
        name = el.get("name")
        if not name:
            raise self.fail(f"<{tag}>", "missing its name attribute")
        return name


def _numbers(text: str | None, count: int, default: tuple[float, ...], element: str, where: _Where):
    """``count`` floats from an attribute; xacro leftovers tolerated (see the module docstring)."""
    if text is None:
        return default
    if _XACRO.search(text):
        match = _OPTENV.match(text)
        if match is None or not match.group(1).strip():
            log.debug("%s: %s: unexpanded xacro %r, using the default", where.path.name, element, text)
            return default
        text = match.group(1)
    try:
        out = tuple(float(v) for v in text.split())
    except ValueError:
        raise where.fail(element, f"{text!r} is not {count} number(s)") from None
    if len(out) != count or not all(math.isfinite(v) for v in out):
        raise where.fail(element, f"{text!r} is not {count} finite number(s)")
    return out


def _origin(parent: ET.Element, element: str, where: _Where) -> Origin:
    el = parent.find("origin")
    if el is None:
        return Origin()
    xyz = _numbers(el.get("xyz"), 3, (0.0, 0.0, 0.0), f"{element} origin xyz", where)
    rpy = _numbers(el.get("rpy"), 3, (0.0, 0.0, 0.0), f"{element} origin rpy", where)
    return Origin(xyz, rpy)


def _shape(collision: ET.Element, where: _Where, link: str) -> Shape | None:
    """A collision element's shape; None (logged) for an empty or unknown geometry, as pybullet skips it."""
    element = f"link {link!r} collision"
    geometry = collision.find("geometry")
    kids = list(geometry) if geometry is not None else []
    if not kids:
        log.debug("%s: %s has no geometry; skipped", where.path.name, element)
        return None
    el = kids[0]
    origin = _origin(collision, element, where)

    def number(attr: str) -> float:
        value = _numbers(el.get(attr), 1, (math.nan,), f"{element} {el.tag} {attr}", where)[0]
        if not value >= 0:
            raise where.fail(f"{element} {el.tag}", f"{attr} must be a number >= 0, got {el.get(attr)!r}")
        return value

    if el.tag == "box":
        size = _numbers(el.get("size"), 3, (math.nan,) * 3, f"{element} box size", where)
        if not all(v >= 0 for v in size):
            raise where.fail(f"{element} box", f"size must be 3 numbers >= 0, got {el.get('size')!r}")
        return Shape("box", origin, size)
    if el.tag in ("cylinder", "capsule"):
        return Shape(el.tag, origin, (number("radius"), number("length")))
    if el.tag == "sphere":
        return Shape("sphere", origin, (number("radius"),))
    if el.tag == "mesh":
        filename = el.get("filename")
        if not filename:
            raise where.fail(f"{element} mesh", "missing its filename attribute")
        scale = _numbers(el.get("scale"), 3, (1.0, 1.0, 1.0), f"{element} mesh scale", where)
        return Shape("mesh", origin, filename=filename, scale=scale)
    log.debug("%s: %s: unknown geometry <%s>; skipped", where.path.name, element, el.tag)
    return None


def _joint(el: ET.Element, where: _Where, links: dict) -> Joint:
    name = where.name(el, "joint")
    element = f"joint {name!r}"
    kind = el.get("type")
    if kind not in JOINT_TYPES:
        raise where.fail(element, f"type {kind!r} is not one of {', '.join(JOINT_TYPES)}")
    ends = []
    for tag in ("parent", "child"):
        sub = el.find(tag)
        link = sub.get("link") if sub is not None else None
        if not link:
            raise where.fail(element, f"missing <{tag} link=...>")
        if link not in links:
            raise where.fail(element, f"{tag} link {link!r} is not defined")
        ends.append(link)
    axis_el = el.find("axis")
    axis = _numbers(axis_el.get("xyz") if axis_el is not None else None, 3, (1.0, 0.0, 0.0), f"{element} axis", where)
    norm = math.sqrt(sum(v * v for v in axis))
    if kind in ("revolute", "continuous", "prismatic", "planar"):
        if norm == 0:
            raise where.fail(element, "axis is the zero vector")
        axis = tuple(v / norm for v in axis)
    return Joint(name, kind, ends[0], ends[1], _origin(el, element, where), axis, _limits(el, kind, element, where),
                 _mimic(el, element, where))


def _limits(el: ET.Element, kind: str, element: str, where: _Where) -> tuple[float, float] | None:
    """Position limits. Revolute and prismatic joints take ``lower``/``upper`` (default 0 each, as
    in the URDF spec); a continuous joint is unbounded unless both are given with lower < upper;
    a revolute or prismatic joint without ``<limit>`` is unbounded (pybullet's reading)."""
    if kind not in ("revolute", "continuous", "prismatic"):
        return None
    limit = el.find("limit")
    if limit is None:
        return None
    if kind == "continuous" and (limit.get("lower") is None or limit.get("upper") is None):
        return None
    lo = _numbers(limit.get("lower"), 1, (0.0,), f"{element} limit lower", where)[0]
    hi = _numbers(limit.get("upper"), 1, (0.0,), f"{element} limit upper", where)[0]
    if kind == "continuous" and not lo < hi:
        return None
    if lo > hi:
        raise where.fail(element, f"limit lower {lo} > upper {hi}")
    return lo, hi


def _mimic(el: ET.Element, element: str, where: _Where) -> tuple[str, float, float] | None:
    mimic = el.find("mimic")
    if mimic is None:
        return None
    master = mimic.get("joint")
    if not master:
        raise where.fail(f"{element} mimic", "missing its joint attribute")
    multiplier = _numbers(mimic.get("multiplier"), 1, (1.0,), f"{element} mimic multiplier", where)[0]
    offset = _numbers(mimic.get("offset"), 1, (0.0,), f"{element} mimic offset", where)[0]
    return master, multiplier, offset


def _build_tree(model: URDFModel) -> None:
    """Set ``root`` and ``children``; the joints must make a tree over the links."""
    where = _Where(model.path)
    parent_of: dict[str, str] = {}
    names = set()
    for j in model.joints:
        if j.name in names:
            raise where.fail(f"joint {j.name!r}", "defined twice")
        names.add(j.name)
        if j.child in parent_of:
            raise where.fail(f"joint {j.name!r}", f"link {j.child!r} already has parent joint {parent_of[j.child]!r}")
        parent_of[j.child] = j.name
        model.children.setdefault(j.parent, []).append(j)
    for j in model.joints:
        if j.mimic is not None and j.mimic[0] not in names:
            raise where.fail(f"joint {j.name!r} mimic", f"master joint {j.mimic[0]!r} is not defined")
    roots = [name for name in model.links if name not in parent_of]
    if len(roots) != 1:
        raise where.fail(
            "the joints", f"must form one tree over the links; root links: {roots or 'none (a cycle)'}"
        )
    model.root = roots[0]
    seen, stack = set(), [model.root]
    while stack:
        link = stack.pop()
        seen.add(link)
        stack += [j.child for j in model.children.get(link, [])]
    if len(seen) != len(model.links):
        raise where.fail("the joints", f"links {sorted(set(model.links) - seen)} are in a cycle")


def resolve_mesh(filename: str, urdf_path: Path, package_dirs: Sequence[str | Path] = ()) -> Path:
    """The file a mesh ``filename`` of a URDF names.

    ``package://PKG/rest`` is looked up as ``DIR/PKG/rest`` and ``DIR/rest`` (``DIR`` itself the
    package) for each ``DIR`` of ``package_dirs`` then of ``ROS_PACKAGE_PATH``, then in the folders
    above the URDF named ``PKG``, then relative to the URDF's folder (pybullet's reading);
    ``file://`` paths and plain paths are absolute or relative to the URDF's folder.
    Raises :class:`RobotDescriptionError` listing where it looked.
    """
    base = urdf_path.parent
    if filename.startswith("package://"):
        package, _, rest = filename[len("package://"):].partition("/")
        dirs = [Path(d) for d in package_dirs]
        dirs += [Path(d) for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]
        candidates = [c for d in dirs for c in (d / package / rest, d / rest)]
        candidates += [p / rest for p in urdf_path.resolve().parents if p.name == package]
        candidates.append(base / package / rest)
    else:
        plain = filename[len("file://"):] if filename.startswith("file://") else filename
        candidates = [base / plain]
    for c in candidates:
        if c.is_file():
            return c
    raise RobotDescriptionError(
        f"{urdf_path}: mesh {filename!r} not found; looked at {[str(c) for c in candidates]} "
        f"(pass package_dirs= or set ROS_PACKAGE_PATH)"
    )


__all__ = ["URDFModel", "Joint", "Shape", "Origin", "read_urdf", "resolve_mesh", "rpy_matrix", "JOINT_TYPES"]
