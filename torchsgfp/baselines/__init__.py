"""The planners the paper compares against, on the same maps, robots and :class:`PlanResult`.

Every planner is ``plan_<name>(occupancy_map, start, goal, robot=None, seed=0, p_safe=P_SAFE,
**options) -> PlanResult`` (:data:`torchsgfp.P_SAFE`, 0.45) with ``start``/``goal`` of shape
``(D,)`` or ``(B, D)``; success is decided as for :func:`torchsgfp.plan`, by
:class:`~torchsgfp.safety.ValidityChecker` (the dense check at or under ``p_safe``, the footprint
certificate, the joint limits and self-collision).

* :func:`plan_gp` -- stochastic GP path planner (Francis et al., ICRA 2017); :func:`time_gp_update`
  times one of its updates at ``N`` observations.
* :func:`plan_stomp` -- STOMP (Kalakrishnan et al., ICRA 2011).
* :func:`plan_rkhs` -- RKHS functional-gradient planner (Marinho et al., RSS 2016).
* :func:`plan_rrtstar` -- RRT* through OMPL's Python bindings (``pip install torchsgfp[ompl]``).
* :class:`CostMap` -- CHOMP cost map (Zucker et al., 2013) from known geometry, usable as a map
  (:mod:`torchsgfp.maps.costmap`).
"""
from ..maps.costmap import CostMap, chomp_cost
from .gp import GPPath, plan_gp, time_gp_update
from .rkhs import RKHSPath, plan_rkhs
from .rrtstar import plan_rrtstar
from .stomp import plan_stomp

__all__ = [
    "plan_gp",
    "plan_stomp",
    "plan_rkhs",
    "plan_rrtstar",
    "time_gp_update",
    "CostMap",
    "chomp_cost",
    "GPPath",
    "RKHSPath",
]
