"""``PlanOptions``: every setting of :func:`torchsgfp.plan` in one frozen, validated object.

``PlanOptions()`` holds the defaults of a mobile base (or the default disc / point);
:meth:`PlanOptions.for_robot` chooses the preset for a robot (arms get :data:`ARM_PRESET` on top);
:meth:`PlanOptions.replace` gives a copy with some fields changed, validated again. A bad value or
an unknown name raises one :class:`~torchsgfp.errors.InvalidInputError` naming the field.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch

from . import validate
from .errors import InvalidInputError
from .maps.observed import UNKNOWN
from .offset import ROUTE_CLEARANCE_M
from .optim import P_SAFE, RobbinsMonro  # P_SAFE: the default occupancy threshold of a safe body point
from .path import TIME_FEATURES

FEATURE_REACH_M = 24.0  # metres of a mobile base's route that ``num_features`` time features cover
OFFSETS = ("auto", "search", "line", "via")  # the named offsets (or a waypoint tensor)
DEFAULT_LR = RobbinsMonro(0.01, tau=50.0, kappa=0.6)
ARM_LR = RobbinsMonro(2e-4, tau=50.0, kappa=0.6)


@dataclass(frozen=True)
class PlanOptions:
    """The settings of :func:`torchsgfp.plan` (the query itself, ``start``, ``goal``, ``robot`` and
    ``seed``, is not among them); the defaults are a mobile base's.

    Attributes:
        p_safe: occupancy at or under which a body point is safe, in ``(0, 1)`` (default
            :data:`P_SAFE`): samples above it are rejected, and a success's dense check and
            footprint certificate are at or under it.
        unknown: ``"blocked"`` (default): space the map's data did not observe reads unknown (0.5,
            above ``p_safe``) to the verdict, so no path through it succeeds (a map from a log,
            :class:`~torchsgfp.maps.ObservedMap`); ``"free"``: the verdict ignores where the data
            reached and judges the Hilbert map's occupancy alone (exploration plans in maps being
            built with ``OptimisticMap`` instead).
        clearance: metres beyond the robot's footprint (>= 0, default 0): a success keeps the robot
            grown by ``clearance`` (:meth:`~torchsgfp.Robot.inflated`) safe: its start and goal, its
            dense check and its footprint certificate; the path is planned for the grown robot.
        offset: ``"search"`` (fit ``xi0`` to a shortest route on a coarse grid of the map, averaged
            over up to :data:`~torchsgfp.planner.ROUTE_WINDOW_M` of its length where that stays on
            the grid's free cells (:func:`~torchsgfp.offset.safe_smooth_route`), then pushed out to
            :data:`~torchsgfp.offset.ROUTE_MARGIN_M` from obstacles where there is room; a restart
            fits it averaged over up to :data:`~torchsgfp.planner.RESTART_WINDOW_M`; mobile bases
            only, whose first ``d`` coordinates are their position), ``"line"`` (the straight line
            in configuration space), ``"via"`` (:func:`~torchsgfp.arm_offset.via_offset`'s route
            through via configurations of a lazy roadmap, each query seeded by its own seed; the
            search counts in the plan's time), ``"auto"`` (default: search for mobile bases, via for
            arms), or waypoints ``(B, K, D)`` / ``(K, D)`` of your own (metres / radians, from start
            to goal: a warm start, e.g. a network's proposal).
        features, num_features, lengthscale: the path's time features (``"nystroem"`` or
            ``"fourier"``; ``num_features >= 1``; lengthscale > 0 in path time, the path running over
            ``[0, 1]``), for a mobile base's route of up to ``feature_reach`` metres.
        samples_per_iteration: times ``t ~ U[0, 1]`` drawn per path and iteration (>= 1).
        lr: the Robbins-Monro step sizes (:class:`~torchsgfp.optim.RobbinsMonro`), or a first step
            ``eta0 > 0`` (held as ``RobbinsMonro(eta0)``).
        smoothness: ``lambda >= 0``, weight of the dynamics gradient ``-xi''``; a query of feature
            scale ``s`` (``feature_reach``) uses ``lambda / 4^s``: its path is ``2^s`` times as long
            in the same path time.
        metric_inverse: ``M^{-1}`` over the features kept (``(M, M)``, ``M = path.num_features``);
            default ``(I + step_smoothing R)^{-1}`` per feature scale, ``R`` the features' roughness
            Gram (:func:`~torchsgfp.optim.smoothing_metric_inverse`).
        step_smoothing: how strongly (>= 0) each step is smoothed when no ``metric_inverse`` is
            given: a sample's gradient is a bump around its time, and the sum of such bumps makes
            the path wiggle; the metric damps the bending part of each step and keeps the broad
            moves. 0: the identity, the paper's plain step; ``None`` (default):
            :data:`~torchsgfp.planner.STEP_SMOOTHING` for mobile bases, 0 for arms (whose few broad
            features, ``lengthscale`` 0.2 in :data:`ARM_PRESET`, need their bending moves to get
            around obstacles). A path restarted as stuck takes plain steps.
        max_iterations: the iteration limit of each path (>= 1).
        check_every: iterations between convergence tests (>= 1).
        tolerance: a path at or under ``p_safe`` converges when no configuration at the test times
            moved more than this (> 0; metres for a base, radians for a joint) since the last test.
        grid_cell: metres a cell of the coarse grid for ``offset="search"`` (> 0; ``None``: 0.1 in
            2D, 0.25 in 3D).
        route_clearance: metres (>= 0) past the robot's radius within which the searched route pays
            for nearing obstacles (keeping it to corridor middles); 0 for the shortest route.
        feature_reach: metres (> 0) of offset route that ``num_features`` features cover: a query
            whose route is longer gets ``2^s`` times as many, of lengthscale ``lengthscale / 2^s``,
            for the least ``s`` (at most :data:`~torchsgfp.planner.MAX_FEATURE_SCALE`) that makes
            them reach, chosen from each query's own route (:func:`~torchsgfp.planner.fitted_scales`).
            ``None`` (and arms, and a given ``metric_inverse``): the same features for every query.
        progress: show a progress bar.
        record_samples: keep every sample's position for pictures (``accepted``/``rejected``);
            off by default, since it costs memory in proportion to batch x samples.
        compile: run the per-iteration step (:func:`~torchsgfp.planner.compiled_sample_costs`) and
            the map's occupancy query (:func:`torchsgfp.maps.compiled`) under ``torch.compile``,
            with dynamic shapes: compiled once per process. Pays off for long runs and large
            batches; the first call compiles (tens of seconds on a CPU).
        check_offset: dense-check every path once before the first iteration: one whose offset
            (pulled inside the joint limits) already passes the dense check, the self-collision
            sweep and the footprint certificate returns as it is, after 0 iterations.
        min_waypoints: the dense checks read each path at this many (>= 2) evenly spaced times, and
            more where a body point would move over 5 cm between them
            (:func:`~torchsgfp.planner.sample_path`): the waypoints that the checks and the result use.
    """

    p_safe: float = P_SAFE
    unknown: str = "blocked"
    clearance: float = 0.0
    offset: str | torch.Tensor = "auto"
    features: str = "nystroem"
    num_features: int = 64
    lengthscale: float = 0.05
    samples_per_iteration: int = 20
    lr: RobbinsMonro | float = DEFAULT_LR
    smoothness: float = 1e-3
    metric_inverse: torch.Tensor | None = None
    step_smoothing: float | None = None
    max_iterations: int = 500
    check_every: int = 3
    tolerance: float = 0.05
    grid_cell: float | None = None
    route_clearance: float = ROUTE_CLEARANCE_M
    feature_reach: float | None = FEATURE_REACH_M
    progress: bool = False
    record_samples: bool = False
    compile: bool = False
    check_offset: bool = False
    min_waypoints: int = 256

    def __post_init__(self):
        def put(name, value):
            object.__setattr__(self, name, value)

        put("p_safe", validate.real(self.p_safe, "p_safe", gt=0, lt=1))
        for name, allowed in (("unknown", UNKNOWN), ("features", TIME_FEATURES)):
            if getattr(self, name) not in allowed:
                raise InvalidInputError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        offset = self.offset
        if not (isinstance(offset, torch.Tensor) or (isinstance(offset, str) and offset in OFFSETS)):
            raise InvalidInputError(f"offset must be one of {OFFSETS} or a waypoint tensor, got {offset!r}")
        for name, bound in (("clearance", "ge"), ("lengthscale", "gt"), ("smoothness", "ge"), ("tolerance", "gt"),
                            ("route_clearance", "ge")):
            put(name, validate.real(getattr(self, name), name, **{bound: 0}))
        for name in ("step_smoothing", "grid_cell", "feature_reach"):
            if getattr(self, name) is not None:
                put(name, validate.real(getattr(self, name), name, **{"ge" if name == "step_smoothing" else "gt": 0}))
        for name, least in (("num_features", 1), ("samples_per_iteration", 1), ("max_iterations", 1),
                            ("check_every", 1), ("min_waypoints", 2)):
            put(name, validate.integer(getattr(self, name), name, ge=least))
        if not isinstance(self.lr, RobbinsMonro):
            put("lr", RobbinsMonro(validate.real(self.lr, "lr", gt=0)))
        if self.metric_inverse is not None and not (isinstance(self.metric_inverse, torch.Tensor)
                                                    and self.metric_inverse.ndim == 2):
            raise InvalidInputError(f"metric_inverse must be None or an (M, M) tensor, got "
                                    f"{type(self.metric_inverse).__name__}")
        for name in ("progress", "record_samples", "compile", "check_offset"):
            if not isinstance(getattr(self, name), bool):
                raise InvalidInputError(f"{name} must be True or False, got {getattr(self, name)!r}")

    def replace(self, **changes) -> PlanOptions:
        """A copy with ``changes`` (field names) applied, validated; an unknown name raises
        :class:`InvalidInputError` naming it."""
        unknown = sorted(set(changes) - FIELDS)
        if unknown:
            raise InvalidInputError(f"unknown plan option{'s' * (len(unknown) > 1)} {', '.join(unknown)} "
                                    f"(PlanOptions fields: {', '.join(sorted(FIELDS))})")
        return dataclasses.replace(self, **changes) if changes else self

    @classmethod
    def for_robot(cls, robot=None) -> PlanOptions:
        """The preset for ``robot``: ``PlanOptions()`` for a mobile base, a point, a disc or ``None``
        (the default robot); :data:`ARM_PRESET` on top of it for arms (robots whose configuration is
        not their position, e.g. URDF robots, a mobile manipulator too)."""
        return cls() if robot is None or robot.mobile_base else cls(**ARM_PRESET)

    def as_dict(self) -> dict:
        """The fields as a ``{name: value}`` dict (values as held: ``lr`` a :class:`RobbinsMonro`)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


FIELDS = frozenset(f.name for f in dataclasses.fields(PlanOptions))

ARM_PRESET = {"lr": ARM_LR, "lengthscale": 0.2, "check_offset": True, "min_waypoints": 32, "p_safe": P_SAFE}
"""What :meth:`PlanOptions.for_robot` changes for arms, found on the Panda tabletop and planar 3-link
tasks (``experiments/panda_tabletop.py``, ``experiments/planar_arm.py``, ``experiments/bench_arms.py``),
with ``offset="auto"`` meaning :func:`~torchsgfp.arm_offset.via_offset`'s route for an arm. The
obstacle gradient sums over every body point (315 for the Panda, 9 for the default disc) and moves
joints through lever arms of up to a metre, so the mobile base's ``eta0 = 0.01`` throws an arm's path
far outside its joint limits in one step; ``2e-4`` converges in a few iterations. Wider time features
(0.2 of path time) move the whole arm smoothly instead of denting the path where a sample was drawn.
An arm's offset (the via route, or a clear straight line) is often safe as drawn: ``check_offset``
returns it after 0 iterations when the dense check, the self-collision sweep and the footprint
certificate pass. The dense checks start from 32 waypoints rather than 256 (``min_waypoints``; more
where a body point would move over 5 cm): every waypoint costs all the arm's body points three times."""


def plan_options(robot, options: PlanOptions | None, overrides: dict) -> PlanOptions:
    """``options`` (default :meth:`PlanOptions.for_robot`) with ``overrides`` applied: the options of
    a call that takes ``options=None, **overrides``. Raises :class:`InvalidInputError` for an
    ``options`` that is not a :class:`PlanOptions`, an unknown override or a bad value."""
    if options is None:
        options = PlanOptions.for_robot(robot)
    elif not isinstance(options, PlanOptions):
        raise InvalidInputError(f"options must be a PlanOptions (or None for the robot's preset), got "
                                f"{type(options).__name__}")
    return options.replace(**overrides)


__all__ = ["PlanOptions", "P_SAFE", "ARM_PRESET", "plan_options"]
