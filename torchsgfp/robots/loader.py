"""One entry point for every robot description file in ``robots/``: :func:`load_robot`."""

from __future__ import annotations

import re
from pathlib import Path

from .. import bundled
from ..errors import InvalidInputError, RobotDescriptionError
from .base import DiscRobot, PointRobot, Robot
from .description import read_yaml
from .se2 import SE2Robot
from .urdf import URDFRobot


def load_robot(path: str | Path) -> Robot:
    """Build the robot a YAML description names with its ``type`` key (``robots/README.md``).

    ``path``: a description file, or the name of a bundled one (``"panda"``: ``robots/panda.yaml``,
    listed by ``torchsgfp list``); a file of that name in the working directory comes first.

    ``type: point`` (``dim``), ``disc`` (``radius``, ``num_rim``): :class:`PointRobot`, :class:`DiscRobot`;
    ``se2`` (``footprint`` ...): :class:`SE2Robot`; ``urdf`` (``urdf``, a path relative to the YAML
    file, and the body-point keys of :meth:`URDFRobot.from_urdf`): :class:`URDFRobot`.
    Raises :class:`RobotDescriptionError` for a missing or malformed file, an unknown type or key.
    """
    path = Path(bundled.locate(path, "robots", RobotDescriptionError))
    if path.suffix.lower() == ".urdf" and path.is_file():
        raise RobotDescriptionError(f"{path}: a URDF is not a robot description: write a YAML file with "
                                    f"'type: urdf' and 'urdf: {path.name}' (robots/README.md)")
    desc = read_yaml(path)
    kind = desc.get("type")
    args = {k: v for k, v in desc.items() if k != "type"}
    try:
        if kind == "point":
            return PointRobot(**args)
        if kind == "disc":
            return DiscRobot(**args)
        if kind == "se2":
            return SE2Robot.from_description(args)
        if kind == "urdf":
            if "urdf" not in args:
                raise RobotDescriptionError(
                    "type urdf needs a 'urdf' key: the URDF path, relative to this file"
                )
            return URDFRobot.from_urdf(path.parent / args["urdf"], body_points=desc)
    except TypeError as e:  # unknown or missing constructor keys
        raise RobotDescriptionError(f"{path}: type {kind}: {_key_problem(e)}") from e
    except InvalidInputError as e:
        raise RobotDescriptionError(f"{path}: {e}") from e
    except RobotDescriptionError as e:
        raise RobotDescriptionError(f"{path}: {e}") from e
    raise RobotDescriptionError(f"{path}: type must be one of point, disc, se2, urdf; got {kind!r}")


def _key_problem(error: TypeError) -> str:
    """A constructor's complaint about its keyword arguments, in the words of a description file."""
    text = str(error)
    match = re.search(r"unexpected keyword argument '(\w+)'", text)
    if match:
        return f"unknown key {match.group(1)!r}"
    match = re.search(r"missing \d+ required (?:positional|keyword-only) arguments?: (.*)", text)
    if match:
        return f"missing key(s) {match.group(1)}"
    return text.split(") ", 1)[-1]


__all__ = ["load_robot"]
