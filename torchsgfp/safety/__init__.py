"""Safety in one room: what decides that a configuration is valid and that a path succeeds.

- :mod:`~torchsgfp.safety.checker`: :class:`ValidityChecker`, the rule every planner asks;
- :mod:`~torchsgfp.safety.dense`: the dense check (no body point moving more than 1 cm between checks);
- :mod:`~torchsgfp.safety.certificate`: the footprint certificate (the whole swept body, by branch and bound);
- :mod:`~torchsgfp.safety.witness`: the points the certificate refused, fed back to the optimiser;
- :mod:`~torchsgfp.safety.self_collision`: self-collision as the verdict reads it;
- :mod:`~torchsgfp.safety.limits`: joint limits.
"""
from .certificate import Certificate, certify_path, footprint_verdict, standing_footprint, uncertifiable
from .checker import ConfigurationVerdict, PathVerdict, Sweep, ValidityChecker
from .dense import WAYPOINT_STEP_M, DenseCheck, check_step, dense_check, densify, path_length
from .limits import LIMIT_TOLERANCE, clamp_to_limits, limit_excess
from .self_collision import configuration_depth, self_collision_depth
from .witness import Witnesses

__all__ = [
    "ValidityChecker", "ConfigurationVerdict", "PathVerdict", "Sweep",
    "DenseCheck", "dense_check", "densify", "check_step", "path_length", "WAYPOINT_STEP_M",
    "Certificate", "certify_path", "footprint_verdict", "standing_footprint", "uncertifiable",
    "Witnesses", "configuration_depth", "self_collision_depth", "limit_excess", "clamp_to_limits", "LIMIT_TOLERANCE",
]
