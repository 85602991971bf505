"""The robot descriptions and scenes that ship with torchsgfp, found by name.

``robots/`` and ``scenes/`` here are links to the repository's top-level folders of the same
names (the source of truth); a built wheel holds copies of their files as package data, so
``load_robot("panda")`` and ``load_map("tabletop")`` work from any directory once installed.
"""
from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parent
SUFFIX = {"robots": ".yaml", "scenes": ".json"}


def names(kind: str) -> list[str]:
    """Bundled names of ``kind`` (``"robots"``: the ``robots/*.yaml`` descriptions; ``"scenes"``:
    the ``scenes/*.json`` files), sorted."""
    return sorted(p.stem for p in (ROOT / kind).glob(f"*{SUFFIX[kind]}"))


def locate(path: str | os.PathLike, kind: str, error: type[Exception]) -> str:
    """``path`` itself when it is a file or has a folder part; else the bundled
    file of ``kind`` it names (``"panda"`` or ``"panda.yaml"`` -> ``.../robots/panda.yaml``).

    Raises:
        error: ``path`` is a bare name that is neither a file nor bundled (the message lists the
            bundled names).
    """
    path = os.fspath(path)
    if os.path.isfile(path) or os.path.dirname(path):
        return path
    for candidate in (ROOT / kind / path, ROOT / kind / f"{path}{SUFFIX[kind]}"):
        if candidate.is_file() and candidate.suffix == SUFFIX[kind]:
            return str(candidate)
    raise error(f"{path}: not found (no such file, nor a bundled {kind[:-1]} of that name: "
                f"{', '.join(names(kind))})")


__all__ = ["names", "locate"]
