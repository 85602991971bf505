"""torchsgfp: stochastic functional-gradient path planning in occupancy maps.

Data flows one way: laser data -> map; ``t`` -> path -> robot -> map -> optimiser -> path.
"""
from . import errors
from .safety import dense_check, path_length
from .errors import (
    InvalidInputError,
    InvalidQueryError,
    MapFormatError,
    RobotDescriptionError,
    ScheduleError,
    TorchSGFPError,
)
from .features import FourierFeatures, NystroemFeatures, SparseRBFFeatures
from . import worlds
from .maps import (
    HilbertMap,
    OccupancyGrid,
    OccupancyMap,
    load_map,
    read_carmen,
    read_octomap,
    read_ros_map,
    training_points,
)
from .layer import LayerResult, PlanningLayer
from .objective import path_energy, surrogate_cost
from .optim import RobbinsMonro, StochasticFunctionalGradient
from .options import P_SAFE, PlanOptions
from .path import KernelPath, time_features
from .planner import plan
from .queries import sample_queries
from .result import PlanResult, PlanStatus
from .robots import DiscRobot, PointRobot, Robot, SE2Robot, SphereRobot, URDFRobot, load_robot

__version__ = "0.1.0"

__all__ = [
    "errors", "TorchSGFPError", "InvalidInputError", "InvalidQueryError", "MapFormatError",
    "RobotDescriptionError", "ScheduleError", "FourierFeatures", "NystroemFeatures", "SparseRBFFeatures",
    "OccupancyMap", "HilbertMap", "OccupancyGrid", "load_map", "read_carmen", "read_ros_map",
    "training_points", "read_octomap", "worlds", "KernelPath", "time_features", "Robot", "PointRobot",
    "DiscRobot", "SphereRobot", "SE2Robot", "URDFRobot", "load_robot",
    "StochasticFunctionalGradient", "RobbinsMonro", "surrogate_cost", "plan", "PlanOptions", "P_SAFE", "sample_queries", "PlanResult",
    "PlanStatus",
    "dense_check", "path_length", "PlanningLayer", "LayerResult", "path_energy",
]
