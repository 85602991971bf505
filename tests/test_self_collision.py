"""Self-collision of URDF robots: penetration depth, link pairs, ignore lists, the certified sweep
between waypoints; checked on the Panda against pybullet's mesh contacts."""

from pathlib import Path

import pybullet as pb
import pybullet_data
import pytest
import torch

from torchsgfp.safety.dense import densify
from torchsgfp.safety import self_collision_depth
from torchsgfp.robots import DiscRobot, load_robot
from torchsgfp.robots.self_collision import (REFERENCE_SLACK, adjacent_links, candidate_pairs, default_ignore,
                                             enabled_pairs, pair_depths, pair_groups, random_configurations,
                                             reference_configuration)

ROBOTS = Path(__file__).resolve().parents[1] / "robots"
# the hand folded back onto link 2 (found by random search; pybullet's meshes overlap by 4 cm)
FOLDED = [2.771, -1.131, 2.638, -3.117, 0.147, 0.507, -0.321]


@pytest.fixture(scope="module")
def panda():
    return load_robot(ROBOTS / "panda.yaml").double()


def mesh_gap(q, link_a, link_b):
    """Signed distance (metres, negative: penetration) between two Panda links' collision meshes at
    arm joints ``q`` (fingers open 4 cm), by pybullet."""
    client = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"),
                           useFixedBase=True, physicsClientId=client)
        index = {pb.getJointInfo(body, i, physicsClientId=client)[12].decode(): i
                 for i in range(pb.getNumJoints(body, physicsClientId=client))}
        for i, v in enumerate(q):
            pb.resetJointState(body, i, v, physicsClientId=client)
        for name in ("panda_leftfinger", "panda_rightfinger"):
            pb.resetJointState(body, index[name], 0.04, physicsClientId=client)
        pts = pb.getClosestPoints(body, body, 1.0, linkIndexA=index[link_a], linkIndexB=index[link_b],
                                  physicsClientId=client)
        return min(p[8] for p in pts)
    finally:
        pb.disconnect(client)


def test_the_middle_of_the_limits_is_free_and_the_folded_hand_collides(panda):
    home = reference_configuration(panda)
    assert panda.self_collision(home).item() == 0.0
    assert panda.self_collision_pairs(home) == []
    folded = torch.tensor(FOLDED, dtype=torch.float64)
    assert mesh_gap(FOLDED, "panda_hand", "panda_link2") < -0.01  # the real meshes do overlap there
    assert mesh_gap([0.0] * 7, "panda_hand", "panda_link2") > 0.3
    depth = panda.self_collision(folded).item()
    assert depth > 0.02
    pairs = panda.self_collision_pairs(folded)
    assert pairs[0][2] == pytest.approx(depth)
    assert ("panda_link2", "panda_hand") in {(a, b) for a, b, _ in pairs} | {(b, a) for a, b, _ in pairs}
    assert all(d1 >= d2 > 0 for (_, _, d1), (_, _, d2) in zip(pairs, pairs[1:]))


def test_link5_and_the_hand_touch_at_zero_and_their_contacts_elsewhere_are_seen(panda):
    # at q = 0 joint 6 is at its stop, the hand folded onto link 5: their collision meshes overlap
    # by 4.3 cm there, so zero is no free home, and the pair is checked (it was ignored as a whole
    # when zero was the reference; issue 21)
    zero = [0.0] * 7
    assert mesh_gap(zero, "panda_link5", "panda_hand") < -0.04
    pairs = {frozenset(p[:2]) for p in panda.self_collision_pairs(torch.zeros(7, dtype=torch.float64))}
    assert frozenset(("panda_link5", "panda_hand")) in pairs
    g = torch.Generator().manual_seed(5)
    q = random_configurations(panda, 400, g)
    seen = [x for x in q if frozenset(("panda_link5", "panda_hand")) in
            {frozenset(p[:2]) for p in panda.self_collision_pairs(x)}]
    assert seen and all(mesh_gap(x.tolist(), "panda_link5", "panda_hand") < 0.02 for x in seen[:5])


def test_depth_is_the_deepest_sphere_overlap_over_enabled_pairs(panda):
    g = torch.Generator().manual_seed(0)
    lo, hi = panda.joint_limits
    q = lo + (hi - lo) * torch.rand(64, panda.dof, generator=g, dtype=torch.float64)
    centres, radii = panda.sphere_centres(q), panda.radii
    home = panda.sphere_centres((lo + hi) / 2)  # the reference: the middle of the joint limits
    links = [s.link for s in panda.spheres]
    skip = adjacent_links(panda) | {frozenset(p) for p in panda.self_collision_ignore}
    best = torch.zeros(64, dtype=torch.float64)
    for i in range(len(links)):
        for j in range(i + 1, len(links)):
            if links[i] != links[j] and frozenset((links[i], links[j])) not in skip:
                at_home = float(radii[i] + radii[j] - (home[i] - home[j]).norm())
                allowance = at_home + REFERENCE_SLACK if at_home > 0 else 0.0  # the overlap there is allowed
                overlap = radii[i] + radii[j] - allowance - (centres[:, i] - centres[:, j]).norm(dim=-1)
                best = torch.maximum(best, overlap)
    torch.testing.assert_close(panda.self_collision(q), best)
    assert (best > 0).any() and (best == 0).any()


# a default-option tabletop plan reported safe went through this pose, where pybullet's meshes of
# panda_link1 and panda_link5 overlap by 2.4 cm; the hand-placed spheres read 0 there (issue 21)
LINK1_LINK5 = [-2.2434, 1.4473, -1.8631, -3.0946, -0.5076, 2.2671, 1.7184]


def test_the_link1_link5_contact_is_a_collision(panda):
    assert mesh_gap(LINK1_LINK5, "panda_link1", "panda_link5") < -0.02
    q = torch.tensor(LINK1_LINK5, dtype=torch.float64)
    assert panda.self_collision(q).item() > 0.02
    assert ("panda_link1", "panda_link5") in {(a, b) for a, b, _ in panda.self_collision_pairs(q)}


def test_coarse_to_fine_gives_every_pairs_value(panda):
    """The bounding-sphere pruning of penetration changes nothing: the same depth as all the enabled
    pairs at once, and the same gradient."""
    q = random_configurations(panda, 300, torch.Generator().manual_seed(3)).requires_grad_()
    every = pair_depths(panda, q, enabled_pairs(panda), pair_groups(panda).reach).amax(-1).clamp(min=0)
    pruned = panda.self_collision(q)
    assert torch.equal(pruned, every) and (every > 0).sum() > 20 and (every == 0).sum() > 20
    g1, = torch.autograd.grad(every.sum(), q)
    g2, = torch.autograd.grad(panda.self_collision(q).sum(), q)
    torch.testing.assert_close(g1, g2, rtol=0, atol=1e-12)


def test_batched_and_differentiable(panda):
    folded = torch.tensor(FOLDED, dtype=torch.float64)
    q = folded.expand(2, 3, -1).clone().requires_grad_()
    depth = panda.self_collision(q)
    assert depth.shape == (2, 3)
    depth.sum().backward()
    assert q.grad.abs().sum() > 0
    step = folded - 1e-3 * q.grad[0, 0] / q.grad[0, 0].norm()  # descending the depth separates the links
    assert panda.self_collision(step) < panda.self_collision(folded)
    single = load_robot(ROBOTS / "panda.yaml").float()
    assert single.self_collision(folded.float()).dtype == torch.float32


def test_adjacent_and_same_body_links_are_never_paired(panda):
    adjacent = adjacent_links(panda)
    assert frozenset(("panda_link1", "panda_link2")) in adjacent
    assert frozenset(("panda_link7", "panda_hand")) in adjacent  # one rigid body through fixed joints
    assert frozenset(("panda_link1", "panda_link3")) not in adjacent
    links = [s.link for s in panda.spheres]
    for i, j in candidate_pairs(panda).tolist():
        assert frozenset((links[i], links[j])) not in adjacent


# mobile_ur5's list is set by hand (its 4 cm spheres overlap across the arm's joint gaps)
@pytest.mark.parametrize("name", ["ur5", "panda", "kuka_iiwa"])
@pytest.mark.slow  # 20,000 configurations of 342-512 spheres
def test_shipped_ignore_lists_are_the_default_ones(name):
    robot = load_robot(ROBOTS / f"{name}.yaml").double()
    shipped = sorted(tuple(sorted(p)) for p in robot.self_collision_ignore)
    assert shipped == default_ignore(robot)


def test_robot_without_a_list_computes_it_on_first_use():
    robot = load_robot(ROBOTS / "mobile_ur5.yaml").double()
    spheres = {"spheres": [{"link": s.link, "centre": list(s.centre), "radius": s.radius} for s in robot.spheres]}
    bare = type(robot).from_urdf(ROBOTS / "mobile_ur5.urdf", spheres).double()
    assert bare.self_collision_ignore is None
    q = random_configurations(robot, 200, torch.Generator().manual_seed(0))
    depth = bare.self_collision(q)
    assert (depth > 0).any()
    default = default_ignore(robot)
    assert sorted(bare.self_collision_ignore) == default
    listed = type(robot).from_urdf(ROBOTS / "mobile_ur5.urdf", {**spheres, "self_collision_ignore": default}).double()
    torch.testing.assert_close(listed.self_collision(q), depth)


def test_rigid_robots_have_no_self_collision():
    assert DiscRobot(0.2).self_collision(torch.zeros(4, 2)) is None


@pytest.mark.parametrize("name", ["panda", "kuka_iiwa"])
def test_fitted_descriptions_are_free_at_the_middle_of_the_limits_and_see_the_fold(name):
    robot = load_robot(ROBOTS / f"{name}.yaml").double()
    assert robot.num_spheres > 100 and robot.self_collision_ignore
    assert robot.self_collision(reference_configuration(robot)).item() == 0.0
    if name == "panda":
        assert robot.self_collision(torch.tensor(FOLDED, dtype=torch.float64)).item() > 0.02


@pytest.mark.parametrize("name", ["panda", "mobile_ur5"])
def test_sphere_travel_bounds_how_far_every_centre_moves(name):
    robot = load_robot(ROBOTS / f"{name}.yaml").double()
    g = torch.Generator().manual_seed(1)
    lo, hi = robot.joint_limits
    lo, hi = lo.clamp(min=-2.0), hi.clamp(max=2.0)  # a mobile base's x, y, yaw have no limits
    a, b = (lo + (hi - lo) * torch.rand(2, 20, robot.dof, generator=g, dtype=torch.float64)).unbind()
    t = torch.linspace(0, 1, 2001, dtype=torch.float64).view(-1, 1, 1)
    centres = robot.sphere_centres(a + t * (b - a))  # (T, 20, S, 3)
    travelled = (centres[1:] - centres[:-1]).norm(dim=-1).sum(0)  # (20, S), the arc lengths
    bound = robot.sphere_travel(a, b)
    assert (travelled <= bound + 1e-9).all()
    moving = travelled > 1e-6
    assert (bound[moving] / travelled[moving]).median() < 5  # a bound, not a blanket refusal
    on_base = torch.tensor([robot.link_bodies[s.link] < 0 for s in robot.spheres])
    assert (bound[:, on_base] == 0).all()  # spheres fixed to the base never move


def test_a_segment_colliding_only_between_its_ends_is_refused(panda):
    g = torch.Generator().manual_seed(0)
    lo, hi = panda.joint_limits
    mid = lo + (hi - lo) * torch.rand(20000, panda.dof, generator=g, dtype=torch.float64)
    mid = mid[panda.self_collision(mid) > 0.01]  # colliding configurations ...
    v = torch.randn(mid.shape[0], panda.dof, generator=g, dtype=torch.float64)
    a, b = mid - 0.6 * v / v.norm(dim=-1, keepdim=True), mid + 0.6 * v / v.norm(dim=-1, keepdim=True)
    free_ends = (panda.self_collision(a) == 0) & (panda.self_collision(b) == 0) & (
        (a >= lo) & (a <= hi) & (b >= lo) & (b <= hi)).all(-1)  # ... midway between two free ones
    assert free_ends.sum() >= 2
    path = torch.stack([a[free_ends], b[free_ends]], 1)  # (n, 2, D): the two free ends only
    depth = self_collision_depth(panda, path)
    assert (depth >= panda.self_collision(mid[free_ends]) - 1e-9).all()  # the midpoint's overlap is found


@pytest.mark.slow  # 342 spheres densified to 2 mm along 40 paths
def test_the_sweep_certifies_free_paths_and_misses_no_collision(panda):
    g = torch.Generator().manual_seed(2)
    lo, hi = panda.joint_limits
    q = lo + (hi - lo) * torch.rand(40, 2, panda.dof, generator=g, dtype=torch.float64)
    waypoints = densify(q, panda, 0.05)  # body points 5 cm apart, as planners return them
    sweep = self_collision_depth(panda, waypoints)
    fine = torch.cat([panda.self_collision(densify(pair[None], panda, 0.002)).amax(-1) for pair in q])  # 2 mm apart
    assert sweep.shape == (40,)
    assert not ((fine > 0) & (sweep <= 0)).any()  # every collision found
    free = fine <= 0
    assert free.sum() >= 10 and (sweep[free] == 0).float().mean() > 0.9  # and free paths certified
    assert self_collision_depth(DiscRobot(0.2), torch.zeros(3, 4, 2)).tolist() == [0.0, 0.0, 0.0]


def test_pair_travel_bounds_how_far_the_vector_between_two_spheres_moves():
    robot = load_robot(ROBOTS / "mobile_ur5.yaml").double()
    pairs = enabled_pairs(robot)
    g = torch.Generator().manual_seed(4)
    lo, hi = robot.joint_limits
    lo, hi = lo.clamp(min=-2.0), hi.clamp(max=2.0)
    a, b = (lo + (hi - lo) * torch.rand(2, 30, robot.dof, generator=g, dtype=torch.float64)).unbind()
    b = a + 0.1 * (b - a)  # short segments, as between waypoints
    t = torch.linspace(0, 1, 2001, dtype=torch.float64).view(-1, 1, 1)
    centres = robot.sphere_centres(a + t * (b - a))  # (T, 30, S, 3)
    between = centres[:, :, pairs[:, 0]] - centres[:, :, pairs[:, 1]]  # (T, 30, P, 3)
    moved = (between[1:] - between[:-1]).norm(dim=-1).sum(0)  # (30, P)
    apart = between.norm(dim=-1).amax(0)
    bound = robot.pair_travel(a, b, pairs, apart)
    assert (moved <= bound + 1e-9).all()
    each = robot.sphere_travel(a, b)
    assert (bound < each[:, pairs[:, 0]] + each[:, pairs[:, 1]]).float().mean() > 0.5  # tighter than both alone
