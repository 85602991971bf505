"""Occupancy maps (differentiable ``nn.Module`` classes) and the readers that build them."""
from ..validate import check_points
from .base import OccupancyMap
from .compiled import CompiledMap, compiled
from .costmap import CostMap
from .carmen import LaserScans, read_carmen, training_points
from .datasets import (cache_dir, cached_hilbert_map, carmen_map, intel_log, load_map, octomap_map, scene_map,
                       scene_hilbert_map)
from .grid import OccupancyGrid
from .hilbert import HilbertMap
from .octomap import OctoMapData, octomap_training_points, read_octomap
from .rosmap import read_pgm, read_ros_map
from .verdict import VerdictMap
from .observed import ObservedMap, observed_space

__all__ = [
    "OccupancyMap", "check_points", "CompiledMap", "compiled", "CostMap", "HilbertMap", "OccupancyGrid", "LaserScans", "read_carmen",
    "training_points", "read_ros_map", "read_pgm", "load_map", "carmen_map", "intel_log", "cache_dir",
    "OctoMapData", "read_octomap", "octomap_training_points", "octomap_map", "scene_map", "scene_hilbert_map", "cached_hilbert_map",
    "VerdictMap", "ObservedMap", "observed_space",
]
