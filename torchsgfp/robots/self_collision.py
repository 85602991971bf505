"""Self-collision of a sphere robot: which sphere pairs are checked, and how deep they overlap.

A pair of body spheres is *enabled* when their links are in different rigid bodies that no joint
connects directly (not *adjacent*), and the link pair is not in the robot's ignore list
(``self_collision_ignore``). The default ignore list (:func:`default_ignore`) holds the link pairs
that never overlap over many random configurations inside the joint limits (MoveIt's "never in
collision"). It is computed once per robot and shipped in its description file
(``robots/*.yaml``); a robot without one computes it on its first self-collision query.

Parts that touch by design are allowed per sphere pair, not per link pair: an enabled sphere pair
that already overlaps at the reference configuration (:func:`reference_configuration`, the middle
of the joint limits) by ``h`` metres (the spheres stick out of their meshes across a narrow gap) is
allowed that overlap, and no more: its depth is ``r_i + r_j - h - |c_i - c_j|``
(:func:`allowances`). So the arm is free at the reference, and a contact of the same two links
anywhere else, or deeper than there, is a collision. (The middle of the limits, not zero: a
Panda's zero has joint 6 at its stop, the hand folded onto link 5, whose collision meshes overlap
there by 4.3 cm.)

The robot is any object with ``sphere_centres(q) (..., S, 3)``, ``radii (S,)``, ``spheres``
(each with a ``link``), ``link_bodies`` (link -> rigid body index), ``model.joints``,
``joint_limits (2, D)``, ``dof``, ``_revolute (M,)`` and ``_dof_body (D,)`` (the body of each
degree of freedom), and ``self_collision_ignore`` (a list of link pairs or None):
:class:`~torchsgfp.robots.urdf.URDFRobot`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations

import torch

DEFAULT_SAMPLES = 20000  # random configurations of :func:`default_ignore`
REFERENCE_SLACK = 1e-5  # metres added to a sphere pair's allowed overlap: rounding never makes the reference collide
PAIR_BUDGET = 4_000_000  # sphere pairs x configurations evaluated at once (default_ignore, sweep_penetration)
SWEEP_ROUNDS = 12  # halvings of a segment sweep_penetration may make to certify it (5 cm -> about 0.01 mm)
BOUND_SLACK = 1e-4  # metres added to a link's bounding radius: float32 rounding never hides an overlap
SWEEP_SEGMENTS = 1 << 16  # ... and the most segments it splits in one round (past that, what is left is refused)


def adjacent_links(robot) -> set[frozenset[str]]:
    """Link pairs never checked: links of one rigid body, or of two bodies one moving joint joins."""
    body = robot.link_bodies
    groups: dict[int, list[str]] = {}
    for link, b in body.items():
        groups.setdefault(b, []).append(link)
    neighbours = {frozenset((body[j.parent], body[j.child])) for j in robot.model.joints
                  if j.parent in body and j.child in body}
    out = set()
    for a, b in combinations(body, 2):
        if body[a] == body[b] or frozenset((body[a], body[b])) in neighbours:
            out.add(frozenset((a, b)))
    return out


def candidate_pairs(robot, ignore=()) -> torch.Tensor:
    """Sphere index pairs ``(P, 2)`` (long) on non-adjacent links, less the link pairs in ``ignore``."""
    skip = adjacent_links(robot) | {frozenset(p) for p in ignore}
    links = [s.link for s in robot.spheres]
    pairs = [(i, j) for i, j in combinations(range(len(links)), 2)
             if links[i] != links[j] and frozenset((links[i], links[j])) not in skip]
    return torch.tensor(pairs, dtype=torch.long).reshape(-1, 2)


def pair_depths(robot, q: torch.Tensor, pairs: torch.Tensor, reach: torch.Tensor | None = None) -> torch.Tensor:
    """Overlap ``reach - |c_i - c_j|`` ``(..., P)`` metres of each sphere pair ``pairs (P, 2)`` at
    ``q (..., D)``; ``reach (P,)`` defaults to ``r_i + r_j`` (the bare overlap)."""
    centres = robot.sphere_centres(q)  # (..., S, 3)
    pairs = pairs.to(centres.device)
    if reach is None:
        radii = robot.radii.to(centres)
        reach = radii[pairs[:, 0]] + radii[pairs[:, 1]]
    return _centre_depths(centres, reach.to(centres), pairs)


def _centre_depths(centres: torch.Tensor, reach: torch.Tensor, pairs: torch.Tensor) -> torch.Tensor:
    """:func:`pair_depths` from sphere ``centres (..., S, 3)`` and ``reach (P,)``: ``(..., P)``."""
    i, j = pairs[:, 0], pairs[:, 1]
    # index_select and a sum of squares: about twice as fast as advanced indexing and norm; the clamp
    # keeps the gradient finite where two centres meet
    gap = (centres.index_select(-2, i) - centres.index_select(-2, j)).square().sum(-1)
    return reach - gap.clamp(min=torch.finfo(gap.dtype).tiny).sqrt()


def allowances(robot, pairs: torch.Tensor) -> torch.Tensor:
    """The overlap ``(P,)`` float64 metres each sphere pair ``pairs (P, 2)`` is allowed: its overlap
    at :func:`reference_configuration` plus :data:`REFERENCE_SLACK` where it overlaps there, else 0."""
    with torch.no_grad():  # in float64 (a float32 robot's constants, widened)
        at = pair_depths(robot, reference_configuration(robot).to(robot.radii.device), pairs).cpu()
    return torch.where(at > 0, at + REFERENCE_SLACK, torch.zeros_like(at))


def pair_reach(robot, pairs: torch.Tensor) -> torch.Tensor:
    """``r_i + r_j`` less the pair's allowance (:func:`allowances`): ``(P,)`` float64 metres, the
    centre distance under which an enabled sphere pair collides."""
    radii = robot.radii.detach().double().cpu()
    pairs = pairs.cpu()
    return radii[pairs[:, 0]] + radii[pairs[:, 1]] - allowances(robot, pairs)


@dataclass(frozen=True)
class PairGroups:
    """The enabled sphere pairs grouped by link pair, with one bounding sphere per link.

    ``pairs (P, 2)``: sphere indices, contiguous per link pair; ``reach (P,)`` float64: the centre
    distance under which each collides (:func:`pair_reach`); ``groups``: per enabled link pair,
    ``(start, stop)`` of its rows in ``pairs``; ``links (G, 2)``: the two bounding spheres of each
    group (indices into ``weights``); ``weights (L, S)`` float64: a link's bounding centre is the mean
    of its sphere centres, ``weights @ centres`` (a point fixed in the link, as they are);
    ``radii (L,)`` float64: the bounding radius, so that every sphere of the link lies inside. Two
    spheres overlap by at most as much as their links' bounding spheres do.
    """

    pairs: torch.Tensor
    reach: torch.Tensor
    groups: list[tuple[int, int]]
    links: torch.Tensor
    weights: torch.Tensor
    radii: torch.Tensor


def pair_groups(robot) -> PairGroups:
    """The robot's enabled pairs (:class:`PairGroups`), built once (and its default ignore list with them)."""
    if robot._self_pairs is None:
        if robot.self_collision_ignore is None:
            robot.self_collision_ignore = default_ignore(robot)
        robot._self_pairs = _group(robot, candidate_pairs(robot, robot.self_collision_ignore))
    return robot._self_pairs


def _group(robot, pairs: torch.Tensor) -> PairGroups:
    """:class:`PairGroups` of the sphere pairs ``pairs (P, 2)``: sorted by link pair; the bounding
    spheres measured at the home configuration (they are rigid in their links)."""
    links = [s.link for s in robot.spheres]
    names = sorted(set(links))
    index = {name: k for k, name in enumerate(names)}
    weights = torch.zeros(len(names), len(links), dtype=torch.float64)
    for s, link in enumerate(links):
        weights[index[link], s] = 1.0
    weights = weights / weights.sum(-1, keepdim=True)
    home = robot.sphere_centres(home_configuration(robot).to(robot.radii)).detach().double().cpu()  # (S, 3)
    centre = weights @ home
    member = weights > 0
    reach = (home[None] - centre[:, None]).norm(dim=-1) + robot.radii.detach().double().cpu()[None]  # (L, S)
    radii = torch.where(member, reach, torch.zeros_like(reach)).amax(-1) + BOUND_SLACK
    key = [(index[links[i]], index[links[j]]) for i, j in pairs.tolist()]
    order = sorted(range(len(key)), key=lambda k: key[k])
    pairs = pairs[torch.tensor(order, dtype=torch.long)] if order else pairs
    key = [key[k] for k in order]
    reach = pair_reach(robot, pairs)
    groups, heads = [], []
    for k, link_pair in enumerate(key):
        if not heads or heads[-1] != link_pair:
            heads.append(link_pair)
            groups.append([k, k])
        groups[-1][1] = k + 1
    return PairGroups(pairs, reach, [tuple(g) for g in groups],
                      torch.tensor(heads, dtype=torch.long).reshape(-1, 2), weights, radii)


def enabled_pairs(robot) -> torch.Tensor:
    """The robot's enabled sphere pairs ``(P, 2)``, built once (and its default ignore list with them)."""
    return pair_groups(robot).pairs


def _bound_depths(robot, groups: PairGroups, centres: torch.Tensor) -> torch.Tensor:
    """Overlap ``(N, G)`` metres of each group's two bounding spheres, from sphere ``centres (N, S, 3)``."""
    bound = groups.weights.to(centres) @ centres  # (N, L, 3)
    radii = groups.radii.to(centres)
    a, b = groups.links[:, 0].to(centres.device), groups.links[:, 1].to(centres.device)
    return radii[a] + radii[b] - (bound.index_select(-2, a) - bound.index_select(-2, b)).norm(dim=-1)


def penetration(robot, q: torch.Tensor) -> torch.Tensor:
    """Largest overlap ``(...,)`` metres over the enabled pairs at ``q (..., D)``; 0 when free.

    Coarse to fine: a link pair's sphere pairs are evaluated only at the configurations where the
    two links' bounding spheres overlap (elsewhere none of them can); the same value as every pair.
    """
    groups = pair_groups(robot)
    centres = robot.sphere_centres(q)  # (..., S, 3)
    flat = centres.reshape(-1, *centres.shape[-2:])
    out = flat.new_zeros(flat.shape[0])
    if not groups.groups:
        return out.reshape(centres.shape[:-2])
    active = _bound_depths(robot, groups, flat.detach()) > 0  # (N, G)
    pairs, reach = groups.pairs.to(flat.device), groups.reach.to(flat)
    for g in active.any(0).nonzero().flatten().tolist():
        start, stop = groups.groups[g]
        for rows in active[:, g].nonzero().flatten().split(max(1, PAIR_BUDGET // (stop - start))):  # bounded memory
            depth = _centre_depths(flat.index_select(0, rows), reach[start:stop], pairs[start:stop]).amax(-1)
            out = out.index_put((rows,), torch.maximum(out.index_select(0, rows), depth))
    return out.reshape(centres.shape[:-2])


def sweep_penetration(robot, waypoints: torch.Tensor, rounds: int = SWEEP_ROUNDS,
                      budget: int = PAIR_BUDGET) -> torch.Tensor:
    """Self-penetration over the whole sweep of polylines ``waypoints (B, K, D)``, linear between
    waypoints: ``(B,)`` metres, 0 only where every motion between consecutive waypoints is certified
    free of self-collision.

    Along a segment ``a -> b`` the vector between two sphere centres moves at most ``R_ij``: the
    least of ``A_i + A_j`` (``A``: how far each centre travels, ``robot.sphere_travel(a, b)``) and
    ``robot.pair_travel`` (joints that carry both spheres move them together). So at every point of
    the segment the centres are at least ``(gap_a + gap_b - R_ij) / 2`` apart (``gap``: their
    distance at the ends): the pair's overlap is at most ``(depth_a + depth_b + R_ij) / 2``. A segment where that bound is
    positive for some enabled pair, and whose ends are free, is split at its midpoint and both halves
    are bounded again, batched over all such segments, for at most ``rounds`` rounds (and while at
    most :data:`SWEEP_SEGMENTS` segments are open). A path's value
    is its deepest overlap at a checked configuration, or, where none overlaps, the largest bound
    left after the last round (an overlap that could not be ruled out); 0 when certified.
    ``budget`` bounds the pair distances evaluated at once (configurations x pairs).
    """
    B, K, D = waypoints.shape
    out = waypoints.new_zeros(B)
    with torch.no_grad():
        flat = waypoints.reshape(-1, D)
        pairs, reach = _sweep_pairs(robot, flat, B, K)
        if pairs.shape[0] == 0:
            return out
        step = max(1, budget // pairs.shape[0])
        depth = torch.cat([pair_depths(robot, part, pairs, reach) for part in flat.split(step)])  # (B * K, P)
        out = depth.amax(-1).view(B, K).amax(-1).clamp(min=0)
        if K == 1:
            return out
        owner = torch.arange(B, device=waypoints.device).repeat_interleave(K - 1)
        index = torch.arange(B * K, device=waypoints.device).view(B, K)
        a, b = flat[index[:, :-1].reshape(-1)], flat[index[:, 1:].reshape(-1)]
        depth_a, depth_b = depth[index[:, :-1].reshape(-1)], depth[index[:, 1:].reshape(-1)]
        for round_ in range(rounds + 1):
            bound = torch.cat([_segment_bound(robot, pairs, reach, *part) for part in zip(
                a.split(step), b.split(step), depth_a.split(step), depth_b.split(step))])  # (n,)
            # segments still open: not certified, on a path not already known to collide
            open_ = (bound > 0) & (out[owner] <= 0)
            if round_ == rounds or not bool(open_.any()) or int(open_.sum()) > SWEEP_SEGMENTS:
                break
            a, b, depth_a, depth_b, owner = a[open_], b[open_], depth_a[open_], depth_b[open_], owner[open_]
            mid = 0.5 * (a + b)
            depth_m = torch.cat([pair_depths(robot, part, pairs, reach) for part in mid.split(step)])
            out = out.scatter_reduce(0, owner, depth_m.amax(-1).clamp(min=0), "amax")
            a, b = torch.cat([a, mid]), torch.cat([mid, b])
            depth_a, depth_b = torch.cat([depth_a, depth_m]), torch.cat([depth_m, depth_b])
            owner = torch.cat([owner, owner])
        left = torch.zeros_like(out).scatter_reduce(0, owner, bound.clamp(min=0) * open_, "amax")
        return torch.where(out > 0, out, left)


def _sweep_pairs(robot, flat: torch.Tensor, B: int, K: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The enabled pairs ``(P', 2)`` and their reach ``(P',)`` (:class:`PairGroups`) of the link pairs whose bounding spheres (:class:`PairGroups`) may
    overlap somewhere on the sweeps of the waypoints ``flat (B * K, D)``: at a waypoint, or on a
    segment by :func:`sweep_penetration`'s bound (a bounding centre, the mean of its link's sphere
    centres, travels at most as far as the farthest of them). Pairs of the other link pairs are
    certified free along every segment and are not evaluated."""
    groups = pair_groups(robot)
    if not groups.groups or not K:
        return groups.pairs[:0], groups.reach[:0]
    parts = []
    for part in flat.split(max(1, PAIR_BUDGET // max(1, robot.num_spheres))):
        parts.append(_bound_depths(robot, groups, robot.sphere_centres(part)))
    depth = torch.cat(parts).view(B, K, -1)  # (B, K, G)
    keep = (depth > 0).flatten(0, 1).any(0)
    if K > 1:
        ends = flat.view(B, K, -1)
        a, b = ends[:, :-1].flatten(0, 1), ends[:, 1:].flatten(0, 1)
        member = groups.weights.to(flat) > 0  # (L, S)
        travel = torch.cat([(robot.sphere_travel(x, y)[:, None, :] * member).amax(-1)
                            for x, y in zip(a.split(4096), b.split(4096))])  # (n, L)
        i, j = groups.links[:, 0].to(flat.device), groups.links[:, 1].to(flat.device)
        bound = 0.5 * (depth[:, :-1] + depth[:, 1:]).flatten(0, 1) + 0.5 * (travel[:, i] + travel[:, j])
        keep |= (bound > 0).any(0)
    rows = [torch.arange(*groups.groups[g]) for g in keep.nonzero().flatten().tolist()]
    rows = torch.cat(rows) if rows else torch.zeros(0, dtype=torch.long)
    return groups.pairs[rows], groups.reach[rows]


def _segment_bound(robot, pairs: torch.Tensor, reach: torch.Tensor, a, b, depth_a, depth_b) -> torch.Tensor:
    """The largest overlap bound of :func:`sweep_penetration` over the pairs ``pairs (P, 2)`` (of
    ``reach (P,)``) of segments ``a -> b`` ``(n, D)`` with end depths ``(n, P)``: ``(n,)`` metres."""
    travel = robot.sphere_travel(a, b)  # (n, S)
    pairs = pairs.to(travel.device)
    both = travel[:, pairs[:, 0]] + travel[:, pairs[:, 1]]  # (n, P): the vector between them moves at most this
    apart = reach.to(travel) - depth_a + both  # (n, P): their distance along the way, at most
    relative = torch.minimum(both, robot.pair_travel(a, b, pairs, apart))
    return (0.5 * (depth_a + depth_b + relative)).amax(-1)


def colliding_links(robot, q: torch.Tensor) -> list[tuple[str, str, float]]:
    """Link pairs overlapping at one configuration ``q (D,)``: ``(link_a, link_b, depth)``, deepest first."""
    groups = pair_groups(robot)
    pairs = groups.pairs
    depth = pair_depths(robot, q.reshape(robot.dof), pairs, groups.reach).detach()
    worst: dict[tuple[str, str], float] = {}
    for (i, j), d in zip(pairs.tolist(), depth.tolist()):
        if d > 0:
            key = (robot.spheres[i].link, robot.spheres[j].link)
            worst[key] = max(worst.get(key, 0.0), d)
    return sorted(((a, b, d) for (a, b), d in worst.items()), key=lambda t: -t[2])


def home_configuration(robot) -> torch.Tensor:
    """``(D,)`` float64: zero clamped into the joint limits."""
    lo, hi = robot.joint_limits.double()
    return torch.zeros(robot.dof, dtype=torch.float64).clamp(lo, hi)


def reference_configuration(robot) -> torch.Tensor:
    """``(D,)`` float64: the middle of the joint limits, 0 for an unbounded joint."""
    lo, hi = robot.joint_limits.double().cpu()
    bounded = lo.isfinite() & hi.isfinite()
    zero = torch.zeros_like(lo)
    return 0.5 * (torch.where(bounded, lo, zero) + torch.where(bounded, hi, zero))


def random_configurations(robot, count: int, generator: torch.Generator) -> torch.Tensor:
    """``(count, D)`` float64 uniform in the joint limits; an unbounded revolute joint in
    [-pi, pi], an unbounded prismatic one (a free base's translation) at 0."""
    lo, hi = robot.joint_limits.double()
    unbounded = ~(lo.isfinite() & hi.isfinite())
    revolute = robot._revolute[robot._dof_body].cpu()
    lo = torch.where(unbounded, torch.where(revolute, -math.pi, 0.0), lo)
    hi = torch.where(unbounded, torch.where(revolute, math.pi, 0.0), hi)
    return lo + (hi - lo) * torch.rand(count, robot.dof, generator=generator, dtype=torch.float64)


def default_ignore(robot, samples: int = DEFAULT_SAMPLES, seed: int = 0) -> list[tuple[str, str]]:
    """MoveIt-style ignore list: the link pairs none of whose sphere pairs overlaps beyond its
    allowance (:func:`allowances`) in ``samples`` random configurations (``torch.Generator`` seeded
    with ``seed``); sorted. Coarse to fine, as :func:`penetration`: a link pair's sphere pairs are
    evaluated only where its bounding spheres overlap, until one overlaps."""
    groups = _group(robot, candidate_pairs(robot))
    links = [s.link for s in robot.spheres]
    met = torch.zeros(len(groups.groups), dtype=torch.bool)
    chunk = max(16, PAIR_BUDGET // max(robot.num_spheres, 1))  # configurations per batch: bounded memory
    pairs, reach = groups.pairs.to(robot.radii.device), groups.reach.to(robot.radii)
    with torch.no_grad():
        g = torch.Generator().manual_seed(seed)
        for start in range(0, samples, chunk):
            q = random_configurations(robot, min(chunk, samples - start), g).to(robot.radii)
            centres = robot.sphere_centres(q)  # (n, S, 3)
            active = (_bound_depths(robot, groups, centres) > 0).cpu() & ~met  # (n, G)
            for k in active.any(0).nonzero().flatten().tolist():
                lo, hi = groups.groups[k]
                for rows in active[:, k].nonzero().flatten().split(max(1, PAIR_BUDGET // (hi - lo))):
                    depth = _centre_depths(centres[rows.to(centres.device)], reach[lo:hi], pairs[lo:hi])
                    if bool((depth > 0).any()):
                        met[k] = True
                        break
    never = [tuple(sorted((links[groups.pairs[lo, 0]], links[groups.pairs[lo, 1]])))
             for (lo, _), m in zip(groups.groups, met.tolist()) if not m]
    return sorted(never)


__all__ = [
    "adjacent_links", "candidate_pairs", "pair_depths", "allowances", "pair_reach", "PairGroups", "pair_groups", "enabled_pairs", "penetration", "sweep_penetration",
    "colliding_links",
    "default_ignore", "home_configuration", "reference_configuration", "random_configurations",
]
