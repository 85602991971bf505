"""The success rule in one place: :class:`ValidityChecker` (after OMPL's ``StateValidityChecker``).

A configuration is valid when it lies inside the joint limits, every body point is inside the map
at or under ``p_safe`` (:meth:`~torchsgfp.maps.OccupancyMap.verdict_occupancy`), the robot does
not touch itself, and its whole footprint is certified at or under ``p_safe`` where the map and
robot offer a bound. A path passes when it is finite, joins its start and goal, its dense check
(:mod:`torchsgfp.safety.dense`) stays at or under ``p_safe``, it stays inside the joint limits
(after the clamp of :func:`~torchsgfp.safety.limits.clamp_to_limits`), its sweep is certified free
of self-collision and its whole swept footprint is certified (:mod:`torchsgfp.safety.certificate`).
The planner's loop, :func:`~torchsgfp.problem.finish`, the replanner's safe prefix, query sampling
and the baselines ask this class; none restates the rule.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..maps.base import OccupancyMap
from ..result import PlanStatus
from ..robots.base import Robot
from .certificate import Certificate, certify_path, footprint_verdict, standing_footprint, uncertifiable
from .dense import WAYPOINT_STEP_M, DenseCheck, check_step, dense_check, densify
from .limits import LIMIT_SLACK, clamp_to_limits, limit_excess
from .self_collision import configuration_depth, self_collision_depth


@dataclass
class ConfigurationVerdict:
    """:meth:`ValidityChecker.configuration_problems` of ``B`` configurations ``q (B, D)``."""

    checker: "ValidityChecker"
    q: torch.Tensor  # (B, D)
    valid: torch.Tensor  # (B,) bool: every rule holds
    outside_limits: torch.Tensor  # (B,) bool: some joint is past its limit (by more than LIMIT_SLACK)
    joint: torch.Tensor  # (B,) long: the first such joint
    inside: torch.Tensor  # (B,) bool: every body point inside the map
    occupancy: torch.Tensor  # (B,) largest verdict occupancy of a body point
    depth: torch.Tensor  # (B,) metres of self-penetration (0: free)
    certified: torch.Tensor  # (B,) bool: the whole footprint at or under p_safe (true where not asked)
    bound: torch.Tensor  # (B,) the footprint's failing bound
    where: torch.Tensor  # (B, d) metres: where it fails

    def status(self, invalid: PlanStatus) -> torch.Tensor:
        """``(B,)`` long on the host: ``SUCCESS`` where valid, ``OUTSIDE_LIMITS`` outside the joint
        limits, ``invalid`` (e.g. ``INVALID_START``) otherwise."""
        status = torch.where(self.outside_limits, int(PlanStatus.OUTSIDE_LIMITS), int(invalid))
        return torch.where(self.valid, int(PlanStatus.SUCCESS), status).cpu().long()

    def reasons(self, name: str | list[str] = "configuration") -> list[str]:
        """Why each configuration is not valid: ``(B,)`` strings, "" when it is. ``name`` labels them
        (``name`` for one, ``name[b]`` in a batch), or is a list of ``B`` labels. One host transfer."""
        B = self.q.shape[0]
        labels = list(name) if not isinstance(name, str) else [name] if B == 1 else [f"{name}[{b}]" for b in range(B)]
        if bool(self.valid.all()):
            return [""] * B
        checker = self.checker
        limits = checker.robot.joint_limits
        lo_hi = limits.tolist() if limits is not None else None
        off_limits, joint, inside = self.outside_limits.tolist(), self.joint.tolist(), self.inside.tolist()
        occ, values, depth = self.occupancy.tolist(), self.q.tolist(), self.depth.tolist()
        certified, bound, spot = self.certified.tolist(), self.bound.tolist(), self.where.tolist()
        p_safe = checker.p_safe
        problems = []
        for b, label in enumerate(labels):
            where = [round(v, 4) for v in values[b]]
            if off_limits[b]:
                j = joint[b]
                problems.append(f"{label} violates the joint limits of joint {j}: {values[b][j]:.4g} not in "
                                f"[{lo_hi[0][j]:.4g}, {lo_hi[1][j]:.4g}]")
            elif not inside[b]:
                problems.append(f"{label} {where} lies outside the map (bounds {checker.map.bounds().tolist()})")
            elif occ[b] > p_safe:
                problems.append(f"{label} {where} is not safe: occupancy {occ[b]:.3f} > p_safe {p_safe}")
            elif depth[b] > 0:
                problems.append(f"{label} {where} is not safe: the robot collides with itself ({depth[b]:.3g} m deep)")
            elif not certified[b]:
                problems.append(f"{label} {where} is not safe for the robot's whole footprint: occupancy bound "
                                f"{bound[b]:.3f} > p_safe {p_safe} at {[round(v, 3) for v in spot[b]]} (its sampled "
                                f"body points read {occ[b]:.3f} at most)")
            else:
                problems.append("")
        return problems


@dataclass
class Sweep:
    """:meth:`ValidityChecker.sweep` of ``R`` paths: the checks along their sweep, limits aside."""

    check: DenseCheck  # the dense check at the planners' waypoint step
    collision: torch.Tensor  # (R,) metres: the self-collision sweep depth (0: certified free)
    tried: torch.Tensor  # (n,) long: the paths whose dense check and self-collision passed, certified
    certificate: Certificate | None  # their footprint certificate; None when none was made (none
    #                                  passed, or the map or robot offers no bound)


@dataclass
class PathVerdict:
    """:meth:`ValidityChecker.path_verdict` of ``B`` paths."""

    waypoints: torch.Tensor  # (B, K, D) the paths judged: those within LIMIT_TOLERANCE of a limit clamped onto it
    success: torch.Tensor  # (B,) bool: every rule holds (and the path was planned)
    status: torch.Tensor  # (B,) long on the host: the first failed check's PlanStatus, SUCCESS where none failed
    problems: list[list[str]]  # (B,) what failed, in order ([] on success and for paths not planned)
    max_occupancy: torch.Tensor  # (B,) the dense check's largest occupancy (NaN for a path that is not finite)
    check: DenseCheck  # the dense check behind it


class ValidityChecker:
    """Is a configuration valid, does a path pass: the rule every planner and tool of torchsgfp shares.

    Args:
        occupancy_map: the map as the user gave it (the verdict reads
            :meth:`~torchsgfp.maps.OccupancyMap.verdict_occupancy` and
            :meth:`~torchsgfp.maps.OccupancyMap.occupancy_bound`).
        robot: the robot as planned (already grown by any clearance: :meth:`Robot.inflated`).
        p_safe: the occupancy at or under which a body point is safe.
    """

    def __init__(self, occupancy_map: OccupancyMap, robot: Robot, p_safe: float):
        self.map, self.robot, self.p_safe = occupancy_map, robot, float(p_safe)

    @property
    def certifiable(self) -> bool:
        """Whether the map offers an occupancy bound and the robot footprint balls (the certificate's needs)."""
        return not uncertifiable(self.map, self.robot)

    def body_occupancy(self, q: torch.Tensor) -> torch.Tensor:
        """The largest verdict occupancy over the body points of configurations ``q (..., D)``: ``(...)``."""
        with torch.no_grad():
            return self.map.verdict_occupancy(self.robot(q)).amax(-1)

    def configuration_problems(self, q: torch.Tensor) -> ConfigurationVerdict:
        """Check starts, goals or sampled configurations ``q (B, D)`` against every rule (module
        doc), the whole batch at once; the footprint is certified (:func:`standing_footprint`) only
        where the rest passed. :meth:`ConfigurationVerdict.reasons` says why in words."""
        with torch.no_grad():
            body = self.robot(q)  # (B, U, d)
            inside = self.map.contains(body).all(-1)
            occ = self.map.verdict_occupancy(body).amax(-1)
            excess = limit_excess(q, self.robot.joint_limits)  # (B, D)
            depth = configuration_depth(self.robot, q).to(occ)  # (B,) metres of self-penetration
        off_limits = excess.amax(-1) > LIMIT_SLACK
        sampled_ok = ~off_limits & inside & (occ <= self.p_safe) & (depth <= 0)
        certified, bound, where = standing_footprint(self.map, self.robot, q, self.p_safe, sampled_ok)
        joint = (excess > LIMIT_SLACK).to(torch.int8).argmax(-1)
        return ConfigurationVerdict(self, q, sampled_ok & certified, off_limits, joint, inside, occ, depth,
                                    certified, bound, where)

    def dense(self, waypoints: torch.Tensor, step: float | None = None) -> DenseCheck:
        """:func:`~torchsgfp.safety.dense.dense_check` of ``waypoints (B, K, D)`` (``step`` metres,
        default 1 cm or a map cell)."""
        return dense_check(self.map, self.robot, waypoints, step=step)

    def sweep(self, waypoints: torch.Tensor) -> Sweep:
        """The sweep's checks of ``waypoints (R, K, D)``: the dense check at
        :data:`~torchsgfp.safety.dense.WAYPOINT_STEP_M`, the self-collision sweep, and the footprint
        certificate of the paths that pass both (where the map and robot offer a bound)."""
        check = self.dense(waypoints, step=WAYPOINT_STEP_M)
        collision = self_collision_depth(self.robot, waypoints)
        passed = (check.max_occupancy <= self.p_safe) & ~(collision > 0)
        tried = torch.nonzero(passed).flatten()
        certificate = None
        if len(tried) and self.certifiable:  # the sampled body points passed: does the whole footprint?
            certificate = certify_path(self.map, self.robot, waypoints[tried], self.p_safe)
        return Sweep(check, collision, tried, certificate)

    def path_verdict(self, waypoints: torch.Tensor, start: torch.Tensor | None = None,
                     goal: torch.Tensor | None = None, *, planned: torch.Tensor | None = None,
                     check: DenseCheck | None = None, certified: torch.Tensor | None = None,
                     collision: torch.Tensor | None = None) -> PathVerdict:
        """Judge ``waypoints (B, K, D)`` (body points at most
        :data:`~torchsgfp.safety.dense.WAYPOINT_STEP_M` apart) by every rule of a path (module doc).

        ``start``, ``goal (B, D)``: the ends they must join (up to the path dtype's rounding); None:
        not checked. ``planned (B,)`` bool (default all): the paths a planner produced; the others
        (placeholders of invalid or cut-off queries) are not certified and get no problems listed.
        Checks already made of these waypoints may be passed: ``check`` (their dense check),
        ``certified (B,)`` (footprints already certified), ``collision (B,)`` (their self-collision
        sweep depth); none is trusted for a path the limit clamp moved. The verdicts are made for the
        whole batch at once; only the problems' strings are assembled per path, on the host.
        """
        waypoints = waypoints.detach()
        B = waypoints.shape[0]
        waypoints, clamped = clamp_to_limits(waypoints, self.robot.joint_limits)
        if bool(clamped.any()):  # the verdicts made before the clamp were for another path
            check = collision = None
            certified = None if certified is None else certified & ~clamped.to(certified.device)
        finite = torch.isfinite(waypoints).all(-1).all(-1)
        stand_in = (start if start is not None else torch.zeros_like(waypoints[:, 0])).unsqueeze(1)
        safe_wp = torch.where(finite.view(-1, 1, 1), waypoints, stand_in.expand_as(waypoints))
        if check is None or not bool(finite.all()):
            check, collision = self.dense(safe_wp, step=WAYPOINT_STEP_M), None
        complete = torch.as_tensor(check.complete, device=waypoints.device).expand(B)
        occ = torch.where(finite, check.max_occupancy, torch.full_like(check.max_occupancy, float("nan")))
        ends_ok = torch.ones_like(finite)
        if start is not None and goal is not None:
            # the ends are solved for in the path's dtype: allow its rounding (32 ulp), at least 1e-6 relative
            tol = max(1e-6, 32 * torch.finfo(waypoints.dtype).eps)
            scale = tol * (1 + torch.maximum(start.abs(), goal.abs()).amax(-1))
            ends_ok = ((waypoints[:, 0] - start).abs().amax(-1) <= scale) & (
                (waypoints[:, -1] - goal).abs().amax(-1) <= scale)
        excess = limit_excess(safe_wp, self.robot.joint_limits).amax(dim=(1, 2))
        if collision is None:
            collision = self_collision_depth(self.robot, safe_wp)  # (B,) metres, 0 when free
        planned = torch.ones_like(finite) if planned is None else planned.to(finite.device)
        success = planned & finite & complete & ends_ok & (occ <= self.p_safe) & (excess <= 0) & (collision <= 0)
        known = torch.zeros_like(success) if certified is None else certified.to(success.device) & finite
        verdict, uncertified = footprint_verdict(self.map, self.robot, safe_wp, self.p_safe, success & ~known)
        success = success & (verdict | known)
        status = torch.zeros(B, dtype=torch.long)
        for failed, code in reversed([(~(finite & complete & ends_ok), PlanStatus.DIVERGED),
                                      (~(occ <= self.p_safe), PlanStatus.UNSAFE),
                                      (excess > 0, PlanStatus.OUTSIDE_LIMITS),
                                      (collision > 0, PlanStatus.SELF_COLLISION),
                                      (~(verdict | known), PlanStatus.UNCERTIFIED)]):
            status = torch.where(failed.cpu(), int(code), status)  # the first failed check wins
        flags = torch.stack([planned, finite, complete, ends_ok, occ <= self.p_safe, excess <= 0, collision <= 0], -1)
        flags, occ_l, excess_l, depth_l = flags.tolist(), occ.tolist(), excess.tolist(), collision.tolist()
        where_l = check.worst_point.tolist()
        problems = []
        for b in range(B):
            is_planned, is_finite, is_complete, joins, safe, inside, free = flags[b]
            mine = []
            if not is_planned:  # a placeholder path: its checks say nothing
                pass
            elif not is_finite:
                mine.append("path contains NaN or inf")
            elif not is_complete:
                mine.append("the path moves too far to check densely (it has diverged)")
            elif not joins:
                mine.append("path does not join the start and goal")
            else:
                if not safe:
                    where = [round(v, 3) for v in where_l[b]]
                    mine.append(f"dense check: max occupancy {occ_l[b]:.3f} > p_safe {self.p_safe} at {where}")
                if not inside:
                    mine.append(f"the path leaves the joint limits by up to {excess_l[b]:.4g}")
                if not free:
                    mine.append(f"the robot collides with itself, or its sweep cannot be certified free of it "
                                f"(penetration up to {depth_l[b]:.3g} m)")
            if uncertified[b]:
                mine.append(uncertified[b])
            problems.append(mine)
        return PathVerdict(waypoints, success, status, problems, occ, check)

    def stretch_passes(self, stretch: torch.Tensor) -> bool:
        """Whether the dense configurations ``stretch (K, D)`` (consecutive ones at most the map's
        check step apart) may be driven: inside the joint limits, certified free of self-collision,
        and the whole swept footprint certified at or under ``p_safe`` (refused where the map or
        robot offers no bound)."""
        path = stretch.unsqueeze(0)
        if float(limit_excess(path, self.robot.joint_limits).max()) > 0:
            return False
        if float(self_collision_depth(self.robot, path)[0]) > 0 or not self.certifiable:
            return False
        return bool(certify_path(self.map, self.robot, path, self.p_safe).certified[0])

    def safe_prefix(self, waypoints: torch.Tensor, distance: float, tries: int = 6) -> torch.Tensor:
        """How far the robot may drive along ``waypoints (K, D)``: at most ``distance`` (configuration
        units), stopping before the first dense configuration with a body point above ``p_safe``, and
        passing :meth:`stretch_passes`, shortening the stretch by a fifth up to ``tries`` times until
        it does. Returns ``(K', D)`` configurations from ``waypoints[0]``, no body point moving more
        than the map's check step between two; just ``waypoints[:1]`` when no stretch is safe."""
        dense = densify(waypoints.unsqueeze(0), self.robot, check_step(self.map))[0]
        s = torch.cat([dense.new_zeros(1), (dense[1:] - dense[:-1]).norm(dim=-1).cumsum(0)])
        dense = dense[s <= distance]
        bad = torch.nonzero(self.body_occupancy(dense) > self.p_safe).flatten()
        end = int(bad[0]) if len(bad) else len(dense)
        for _ in range(tries):
            if end < 2:
                break
            if self.stretch_passes(dense[:end]):
                return dense[:end]
            end = int(0.8 * end)
        return dense[:1]


__all__ = ["ValidityChecker", "ConfigurationVerdict", "PathVerdict", "Sweep"]
