"""Reading robot description files (YAML) with specific errors."""

from __future__ import annotations

from pathlib import Path

import yaml

from ..errors import RobotDescriptionError


def read_yaml(path: str | Path) -> dict:
    """Read a robot description file into a dict; :class:`RobotDescriptionError` on any problem."""
    path = Path(path)
    if not path.is_file():
        raise RobotDescriptionError(f"robot description not found: {path}")
    try:
        desc = yaml.safe_load(path.read_text())
    except UnicodeDecodeError as e:
        raise RobotDescriptionError(f"{path}: not a text file (byte {e.start} is not UTF-8)") from e
    except yaml.YAMLError as e:  # one line: the problem and where, not the parser's drawing of it
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise RobotDescriptionError(f"{path}: malformed YAML: {problem}{where}") from e
    if not isinstance(desc, dict):
        raise RobotDescriptionError(f"{path}: expected a mapping at the top level")
    return desc
