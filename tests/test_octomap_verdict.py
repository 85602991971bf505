"""load_map of an OctoMap: the planner follows the trained Hilbert map, the verdict reads the OctoMap's
leaves as cubes (occupied blocked, free free, space no leaf covers unknown)."""
from __future__ import annotations

import os

import pytest
import torch

import torchsgfp
from torchsgfp import load_map
from torchsgfp.safety.certificate import certify_path
from torchsgfp.maps import OccupancyGrid, VerdictMap, datasets
from torchsgfp.maps.hilbert import HilbertMap
from torchsgfp.maps.octomap import OctoMapData, read_octomap
from torchsgfp.robots import SphereRobot

ROOT = os.path.join(os.path.dirname(__file__), "..")
FR078 = os.path.join(ROOT, "data", "octomap", "fr_078_tidyup.bt")
P_SAFE = 0.45
F64 = torch.float64


def densified(waypoints: torch.Tensor, step: float = 0.01) -> torch.Tensor:
    """The polyline ``waypoints (K, 3)`` with points at most ``step`` m apart (ends kept), float64."""
    w = waypoints.detach().double()
    parts = [w[:1]]
    for a, b in zip(w[:-1], w[1:]):
        n = max(1, int(torch.ceil((b - a).norm() / step)))
        parts.append(a + torch.arange(1, n + 1, dtype=F64)[:, None] / n * (b - a))
    return torch.cat(parts)


def ball_to_occupied_cubes(points: torch.Tensor, data: OctoMapData, radius: float) -> torch.Tensor:
    """``(P,)`` m: for each ball of ``radius`` at ``points (P, 3)``, the least Euclidean distance from
    its surface to an occupied leaf's cube (negative: the ball overlaps the cube that deep)."""
    centres, half = data.centres[data.occupied].double(), data.sizes[data.occupied].double() / 2
    near = ((centres >= points.amin(0) - radius - half[:, None]) & (centres <= points.amax(0) + radius + half[:, None])).all(-1)
    centres, half = centres[near], half[near]
    gaps = [((p[:, None] - centres).abs() - half[:, None]).clamp(min=0).norm(dim=-1).amin(-1) for p in points.split(256)]
    return torch.cat(gaps) - radius


# ------------------------------------------------------------------------------ the fr_078 finding
@pytest.fixture(scope="module")
def fr078():
    return load_map(FR078), read_octomap(FR078)


def test_fr078_map_is_the_trained_reading_with_the_octomap_as_verdict(fr078):
    m, data = fr078
    assert isinstance(m, VerdictMap) and m.combine == "verdict"
    assert isinstance(m.reading, HilbertMap) and isinstance(m.verdict, OccupancyGrid)
    assert m.verdict.resolution == pytest.approx(data.resolution)
    leaf = torch.tensor([[-4.875, 1.725, 2.225]], dtype=F64)  # occupied; the Hilbert map reads 0.042 there
    assert float(m.verdict_occupancy(leaf.float())) == 1.0
    # the reported-safe point: its 0.2 m ball is 0.126 m from that leaf's centre
    assert float(m.occupancy_bound(torch.tensor([[-4.843, 1.811, 2.36]]), 0.2)) > P_SAFE


def test_fr078_query_no_success_through_an_occupied_leaf(fr078):
    """Issue 21: this query was reported safe while the 0.2 m ball passed 7.4 cm inside an occupied
    5 cm leaf. Judged here by exact ball-to-cube distance to every occupied leaf near the path."""
    m, data = fr078
    start, goal = torch.tensor([-3.75, 2.15, 2.25]), torch.tensor([-6.275, -5.175, 2.375])
    result = torchsgfp.plan(m, start, goal, SphereRobot(0.2))
    assert bool(result.success[0]), result.reason
    gap = ball_to_occupied_cubes(densified(result.waypoints[0]), data, 0.2)
    assert float(gap.min()) > 0, f"the ball overlaps an occupied leaf by {-float(gap.min()):.4f} m"


# ------------------------------------------------------------------------------ one hand-made leaf
RES = 0.1


def one_occupied_leaf() -> OctoMapData:
    """Free 0.1 m leaves filling the box [0, 1]^3 but for one occupied leaf, the cube [0.5, 0.6]^3;
    one free 0.2 m leaf (pruned) at [1.0, 1.2] x [0, 0.2] x [0, 0.2]."""
    keys = torch.cartesian_prod(*[torch.arange(10, dtype=F64)] * 3)
    centres = torch.cat([(keys + 0.5) * RES, torch.tensor([[1.1, 0.1, 0.1]], dtype=F64)])
    sizes = torch.cat([torch.full((len(keys),), RES, dtype=F64), torch.tensor([0.2], dtype=F64)])
    occupied = torch.zeros(len(sizes), dtype=torch.bool)
    occupied[((keys == 5).all(-1)).nonzero()] = True
    return OctoMapData(RES, len(sizes), "OcTree", centres, sizes, occupied)


@pytest.fixture
def leaf_map() -> OccupancyGrid:
    return OccupancyGrid.from_octomap(one_occupied_leaf(), dtype=F64)


def test_octomap_grid_reads_cubes_free_space_and_unknown(leaf_map):
    inside = torch.tensor([[0.501, 0.55, 0.599], [0.55, 0.55, 0.55], [0.6, 0.6, 0.6]], dtype=F64)  # last: a corner
    free = torch.tensor([[0.1, 0.1, 0.1], [0.45, 0.55, 0.55], [1.15, 0.15, 0.05]], dtype=F64)  # last: the 0.2 m leaf
    unknown = torch.tensor([[1.1, 0.5, 0.5], [1.15, 0.25, 0.05]], dtype=F64)  # no leaf covers these
    assert leaf_map.verdict_occupancy(inside).tolist() == [1.0, 1.0, 1.0]
    assert leaf_map.verdict_occupancy(free).tolist() == [0.0, 0.0, 0.0]
    assert leaf_map.verdict_occupancy(unknown).tolist() == [0.5, 0.5]
    assert float(leaf_map.verdict_occupancy(torch.tensor([[5.0, 5.0, 5.0]], dtype=F64))) == 0.5  # off the grid


@pytest.mark.parametrize("radius", [0.05, 0.2])
def test_ball_overlapping_the_cube_by_1cm_is_refused_1mm_clear_is_bounded_free(leaf_map, radius):
    face = 0.5  # the occupied cube's lower x face
    over = torch.tensor([[face - radius + 0.01, 0.55, 0.55]], dtype=F64)
    clear = torch.tensor([[face - radius - 0.001, 0.55, 0.55]], dtype=F64)
    assert float(leaf_map.occupancy_bound(over, radius)) > P_SAFE
    assert float(leaf_map.occupancy_bound(clear, radius)) <= P_SAFE
    robot = SphereRobot(radius).to(dtype=F64)
    along = torch.tensor([[0.0, -0.02, 0.0], [0.0, 0.02, 0.0]], dtype=F64)  # a short move along the face
    assert not bool(certify_path(leaf_map, robot, (over + along)[None], P_SAFE).certified[0])


def test_ball_overlapping_the_cube_corner_by_1cm_is_refused(leaf_map):
    radius = 0.2
    corner = torch.tensor([0.5, 0.5, 0.5], dtype=F64)
    centre = corner - (radius - 0.01) / 3 ** 0.5  # 0.19 m from the corner along the diagonal
    assert float(leaf_map.occupancy_bound(centre[None], radius)) > P_SAFE
    robot = SphereRobot(radius).to(dtype=F64)
    assert not bool(certify_path(leaf_map, robot, centre.expand(1, 2, 3), P_SAFE).certified[0])


def test_ball_touching_unknown_space_is_refused(leaf_map):
    radius = 0.05
    near_edge = torch.tensor([[1.0 - radius + 0.005, 0.5, 0.5]], dtype=F64)  # 5 mm past x = 1, into unknown
    assert float(leaf_map.occupancy_bound(near_edge - torch.tensor([0.01, 0.0, 0.0], dtype=F64), radius)) <= P_SAFE
    assert float(leaf_map.occupancy_bound(near_edge, radius)) > P_SAFE


def test_octomap_grid_is_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCHSGFP_CACHE", str(tmp_path / "cache"))
    built = datasets.octomap_grid(FR078)
    assert [n for n in os.listdir(tmp_path / "cache") if n.startswith("octogrid-")]
    monkeypatch.setattr(OccupancyGrid, "from_octomap", lambda *a, **k: pytest.fail("built again"))
    again = datasets.octomap_grid(FR078)
    assert torch.equal(again.grid, built.grid) and torch.equal(again.origin, built.origin)
    assert again.resolution == built.resolution
