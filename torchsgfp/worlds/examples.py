"""The ready-made scenes: the paper's Fig. 1 world and the Panda tabletop, and their scene files."""
from __future__ import annotations

import os

from .primitives import Box, Circle, Cylinder, Rectangle
from .scene import Scene
from .scene_file import SceneFile


FIG1_START = (1.0, 5.0)
FIG1_GOAL = (9.0, 5.0)
FIG1_VIEWPOINTS = ((1.0, 5.0), (9.0, 5.0), (5.0, 3.2))
#: Hilbert map of the Fig. 1 scans (about 35 000 labelled points): 0.1 m sparse features, trained
#: long enough (20 epochs of 2048 points) that free space reads about 0.02 and hits about 0.99;
#: with the library's Intel-sized defaults (2 epochs of 32 768) it takes only 4 steps and free
#: space stays near 0.3.
FIG1_MAP_OPTIONS = {"resolution": 0.1, "batch_size": 2048, "epochs": 20}


def fig1_scene() -> Scene:
    """The 10 m x 10 m planar world of the paper's Figs. 1 and 2: obstacles between a start and a goal.

    The straight line from :data:`FIG1_START` (1, 5) to :data:`FIG1_GOAL` (9, 5) crosses a
    rectangle (x 2.9-4.1, y 4.9-6.9) near its lower face and a disc (centre (6.5, 4.5), radius 1)
    0.5 m above its centre; a rectangle above and a disc below bound the detours. Both crossings
    are off-centre on purpose: inside each crossed obstacle the exact signed distance then points
    across the line, not along it, so a gradient planner started on the line is pushed out on a
    precomputed cost map (the paper's premise that STOMP and the RKHS planner succeed there). A
    line through an obstacle's medial axis would stall every gradient method, cost map or not.
    Scanned by the 360 degree laser at :data:`FIG1_VIEWPOINTS`, the obstacles' interiors and far
    sides stay unobserved (a Hilbert map keeps its 0.5 prior there).
    """
    return Scene(
        [
            Rectangle((3.5, 5.9), (1.2, 2.0)),
            Circle((6.5, 4.5), 1.0),
            Rectangle((5.0, 8.4), (3.0, 0.8)),
            Circle((5.0, 1.6), 0.7),
        ],
        bounds=[[0.0, 0.0], [10.0, 10.0]],
    )


TABLETOP_VIEWPOINTS = ((-0.3, -0.7, 1.1), (-0.3, 0.9, 1.1), (1.05, -0.7, 1.1))
TABLETOP_TARGET = (0.6, 0.1, 0.25)  # where depth cameras at the viewpoints look (fov about 1.2 rad)


def tabletop_scene() -> Scene:
    """A table with a box on it and a three-board shelf beside it, in front of a Panda at the origin.

    The robot's base stands at ``(0, 0, 0)`` facing ``+x`` (the robot itself is not in the scene,
    and there is no floor). Table top ``x 0.3-0.8, y -0.5-0.2`` at ``z 0.16-0.2`` on four legs;
    the box ``0.1 x 0.16 x 0.2`` stands on it; the shelf (``x 0.6-0.9, y 0.3-0.8, z 0-0.8``, open
    towards the robot) has boards at ``z = 0``, ``0.4`` and ``0.8``. Depth cameras at
    :data:`TABLETOP_VIEWPOINTS` looking at :data:`TABLETOP_TARGET` leave the space under the
    table and behind the box unobserved.
    """
    legs = [Cylinder((x, y, 0.08), 0.025, 0.16) for x in (0.33, 0.77) for y in (-0.47, 0.17)]
    boards = [Box((0.75, 0.55, z), (0.3, 0.46, 0.02)) for z in (0.01, 0.4, 0.79)]
    return Scene(
        [
            Box((0.55, -0.15, 0.18), (0.5, 0.7, 0.04)),  # table top
            *legs,
            Box((0.5, -0.2, 0.3), (0.1, 0.16, 0.2)),  # box on the table
            Box((0.75, 0.31, 0.4), (0.3, 0.02, 0.8)),  # shelf sides
            Box((0.75, 0.79, 0.4), (0.3, 0.02, 0.8)),
            Box((0.89, 0.55, 0.4), (0.02, 0.46, 0.8)),  # shelf back
            *boards,
        ],
        bounds=[[-0.4, -0.8, 0.0], [1.1, 1.0, 1.2]],
    )


def example_scene_files() -> dict[str, SceneFile]:
    """The ready-made scene files shipped in ``scenes/``, by name: ``fig1`` (2D, a 360 degree laser
    at :data:`FIG1_VIEWPOINTS`) and ``tabletop`` (3D, depth cameras at :data:`TABLETOP_VIEWPOINTS`
    looking at :data:`TABLETOP_TARGET`)."""
    return {
        "fig1": SceneFile(fig1_scene(), FIG1_VIEWPOINTS, {"num_beams": 360, "max_range": 10.0, "free_spacing": 0.1},
                          FIG1_MAP_OPTIONS),
        "tabletop": SceneFile(tabletop_scene(), TABLETOP_VIEWPOINTS,
                              {"num_beams": 3000, "max_range": 3.0, "fov": 1.2, "look_at": TABLETOP_TARGET,
                               "free_spacing": 0.05, "hit_margin": 0.03}, {"resolution": 0.05}),
    }


def write_example_scenes(folder: str | os.PathLike) -> list[str]:
    """Write :func:`example_scene_files` as ``<folder>/<name>.json``; returns the paths written."""
    os.makedirs(folder, exist_ok=True)
    paths = []
    for name, scene_file in example_scene_files().items():
        paths.append(os.path.join(os.fspath(folder), f"{name}.json"))
        scene_file.save(paths[-1])
    return paths
