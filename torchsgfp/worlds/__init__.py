"""Scenes built from simple obstacles, for experiments and ground truth.

A :class:`Scene` (:mod:`.scene`) is a union of primitives (:mod:`.primitives`: axis-aligned
:class:`Box` / :class:`Rectangle`, :class:`Sphere` / :class:`Circle`, z-aligned
:class:`Cylinder`) inside axis-aligned bounds. It gives the exact signed distance (the CHOMP-style
cost map baseline, test ground truth), exact vectorised ray casting, simulated 2D laser / 3D lidar
scans (:mod:`.sensors`), and from those the labelled points a Hilbert map is trained on: only what
the sensors saw becomes known, occluded space stays unknown. For experiments it also gives the
precomputed cost map of the scene (:meth:`Scene.cost_map`), the ground-truth clearance of planned
paths (:meth:`Scene.path_clearance`) and, in 2D, the obstacle borders to draw
(:meth:`Scene.outlines`). A :class:`CulledDistance` (:mod:`.culled`) is the exact distance near
obstacles and a voxel lower bound far from them, for cost maps that only look near.

Primitives hold plain floats (JSON-ready, :meth:`Scene.to_dict`); every tensor method works in
the dtype and on the device of its input. Units are metres and radians.

A :class:`SceneFile` (:mod:`.scene_file`; :func:`save_scene`, :func:`load_scene`) is a scene with
its viewpoints and sensor settings in one JSON file, which :func:`torchsgfp.load_map` turns into a
trained Hilbert map; :mod:`.examples` holds the ready-made scenes and
:func:`write_example_scenes` writes their files in the repository's ``scenes/``.
"""
from .examples import (
    FIG1_GOAL,
    FIG1_MAP_OPTIONS,
    FIG1_START,
    FIG1_VIEWPOINTS,
    TABLETOP_TARGET,
    TABLETOP_VIEWPOINTS,
    example_scene_files,
    fig1_scene,
    tabletop_scene,
    write_example_scenes,
)
from .culled import CulledDistance
from .primitives import PRIMITIVES, Box, Circle, Cylinder, Primitive, Rectangle, Sphere
from .scene import PathClearance, Scene
from .scene_file import MAP_KEYS, SCENE_FORMAT, SCENE_VERSION, SENSOR_KEYS, SceneFile, load_scene, save_scene
from .sensors import Scans

__all__ = [
    "Primitive", "Box", "Rectangle", "Sphere", "Circle", "Cylinder", "PRIMITIVES", "Scans", "PathClearance",
    "Scene", "CulledDistance", "SceneFile", "save_scene", "load_scene", "SCENE_FORMAT", "SCENE_VERSION", "SENSOR_KEYS", "MAP_KEYS",
    "FIG1_START", "FIG1_GOAL", "FIG1_VIEWPOINTS", "FIG1_MAP_OPTIONS", "fig1_scene", "TABLETOP_VIEWPOINTS",
    "TABLETOP_TARGET", "tabletop_scene", "example_scene_files", "write_example_scenes",
]
