"""The CHOMP cost map lives in :mod:`torchsgfp.maps.costmap`; imported here for the baselines that descend it."""
from ..maps.costmap import CostMap, chomp_cost, distance_to, grid_signed_distance

__all__ = ["CostMap", "chomp_cost", "grid_signed_distance", "distance_to"]
