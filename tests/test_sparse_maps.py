"""Maps that cost what was observed: blocked sparse features, growth, whole-beam free space, caching."""
import math
import os
import subprocess
import sys

import pytest
import torch

from torchsgfp.features import SparseRBFFeatures
from torchsgfp.maps import HilbertMap, read_carmen, training_points
from torchsgfp.maps.carmen import LaserScans
from torchsgfp.maps.datasets import intel_log, write_campus_log

F64 = torch.float64


@pytest.fixture(scope="module")
def intel_points():
    """Every 8th labelled point of the Intel log (about 140 000): quick to fit."""
    points, labels = training_points(read_carmen(intel_log()), generator=torch.Generator().manual_seed(0))
    return points[::8], labels[::8]


def test_storage_grows_with_the_observed_area_not_the_box(intel_points):
    points, labels = intel_points[0][::2], intel_points[1][::2]
    far = points + torch.tensor([400.0, 400.0], dtype=F64)  # the same lab again, 565 m away
    one = HilbertMap(batch_size=8192).fit(points, labels, generator=torch.Generator().manual_seed(0))
    two = HilbertMap(batch_size=8192).fit(torch.cat([points, far]), torch.cat([labels, labels]),
                                   generator=torch.Generator().manual_seed(0))
    box = int(((two.extent[1] - two.extent[0]) / two.resolution + 1).prod())
    assert two.features.num_features <= 2.05 * one.features.num_features < box / 50
    with torch.no_grad():  # the empty space between the two labs is unknown: the prior
        assert torch.allclose(two(torch.tensor([[200.0, 200.0], [150.0, 250.0]])), torch.tensor(0.5))
        # both copies read like the single lab, where it is confident
        probe = points[:: 50].float()
        p1, p2a, p2b = one(probe), two(probe), two(probe + 400.0)
    confident = (p1 - 0.5).abs() > 0.3
    assert float(((p2a > 0.5) == (p1 > 0.5))[confident].float().mean()) > 0.95
    assert float(((p2b > 0.5) == (p1 > 0.5))[confident].float().mean()) > 0.95


def test_blocked_features_match_the_dense_grid_on_active_centres():
    gen = torch.Generator().manual_seed(1)
    lower, upper = torch.tensor([-3.0, -2.0], dtype=F64), torch.tensor([5.0, 4.0], dtype=F64)
    dense = SparseRBFFeatures(lower, upper, 0.1, 0.2)
    blocked = SparseRBFFeatures(lower, upper, 0.1, 0.2, block=8)
    data = torch.rand(300, 2, generator=gen, dtype=F64) * 3 - 1  # data in [-1, 2]^2 only
    blocked.activate(data)
    assert 0 < blocked.num_features < dense.num_features
    w_dense = torch.randn(dense.num_features, generator=gen, dtype=F64)
    # the blocked feature of each active centre: its weight is that centre's dense weight
    feature = torch.arange(blocked.num_features)
    slot, local = feature // 64, feature % 64
    block_of_slot = torch.empty(len(blocked.block_slot.unique()) - 1, dtype=torch.long)
    active = (blocked.block_slot >= 0).nonzero().flatten()
    block_of_slot[blocked.block_slot[active].long()] = active
    blocks_x = int(blocked.shape[1]) // 8
    bi, bj = block_of_slot[slot] // blocks_x, block_of_slot[slot] % blocks_x
    li, lj = local // 8, local % 8
    i, j = bi * 8 + li, bj * 8 + lj
    inside = (i < dense.shape[0]) & (j < dense.shape[1])
    w_blocked = torch.where(inside, w_dense[(i * dense.shape[1] + j).clamp(max=dense.num_features - 1)], 0.0)
    near = data[:100] + 0.05 * torch.randn(100, 2, generator=gen, dtype=F64)
    torch.testing.assert_close(blocked.weighted_sum(near, w_blocked), dense.weighted_sum(near, w_dense))
    far = torch.tensor([[4.5, 3.5], [-2.5, -1.5]], dtype=F64)  # no data near: no features, sum 0
    assert torch.equal(blocked.weighted_sum(far, w_blocked), torch.zeros(2, dtype=F64))


def test_extend_grows_the_map_and_keeps_what_it_knew(intel_points, tmp_path):
    points, labels = intel_points
    m = HilbertMap(batch_size=8192).fit(points, labels, generator=torch.Generator().manual_seed(0))
    probe = points[::97].float()
    with torch.no_grad():
        before = m(probe)
    n_before = m.features.num_features
    new = torch.tensor([[60.0, -45.0], [61.0, -44.0]])  # outside the old grid and extent
    added = m.extend(new)
    assert added > 0 and m.features.num_features == n_before + added == len(m.weight)
    with torch.no_grad():
        torch.testing.assert_close(m(probe), before, atol=1e-4, rtol=0)  # float32: the origin moved
        torch.testing.assert_close(m(new), torch.full((2,), 0.5))  # zero weight: the prior
    assert bool((m.bounds()[1] >= new.max(0).values).all())
    assert m.extend(new) == 0  # already there
    m.save(tmp_path / "m.pt")
    again = HilbertMap.load(str(tmp_path / "m.pt"))
    with torch.no_grad():
        torch.testing.assert_close(again(probe), m(probe), atol=0, rtol=0)


def test_dense_grid_maps_still_load(intel_points, tmp_path):
    points, labels = intel_points
    dense = HilbertMap(batch_size=8192, block=None).fit(points, labels, generator=torch.Generator().manual_seed(0))
    dense.save(tmp_path / "dense.pt")
    again = HilbertMap.load(str(tmp_path / "dense.pt"))
    x = points[::101].float()
    with torch.no_grad():
        torch.testing.assert_close(again(x), dense(x))
    assert again.features.block is None


def beam(range_m: float, hit: bool, max_range: float) -> LaserScans:
    """One beam along +x from the origin."""
    return LaserScans(torch.zeros(1, 2, dtype=F64), torch.zeros(1, dtype=F64), torch.tensor([range_m], dtype=F64),
                      torch.tensor([hit]), torch.zeros(1, dtype=torch.long), max_range)


def test_free_space_runs_the_whole_beam_and_stays_linear_in_beams():
    gen = torch.Generator().manual_seed(0)
    points, labels = training_points(beam(30.0, True, 80.0), generator=gen)
    free = torch.sort(points[labels == 0, 0]).values
    assert 25.0 < float(free[-1]) <= 29.9 and len(free) < 40  # the old rule stopped at 10 m
    assert float(torch.diff(free).max()) < 30.0 * math.log1p(0.4 / 5.0) * 2  # no gap wider than two intervals
    far, _ = training_points(beam(81.0, False, 80.0), max_free_range=80.0, generator=gen)
    along = torch.sort(far[:, 0]).values
    assert 40 <= len(along) <= 50 and 70.0 < float(along[-1]) <= 80.0  # 12 within 5 m, then geometric
    gaps = torch.diff(along)
    assert float(gaps[:10].max()) < 0.81 and float(gaps[-5:].min()) > 2.0  # density falls with range


def test_no_returns_reach_the_usable_range_read_from_the_log():
    scans = read_carmen(intel_log())
    assert scans.usable_range == float(scans.range[scans.hit].max()) < scans.max_range  # 25.4 m of 81.8
    two = LaserScans(torch.zeros(2, 2, dtype=F64), torch.tensor([0.0, math.pi], dtype=F64),
                     torch.tensor([20.0, 81.0], dtype=F64), torch.tensor([True, False]),
                     torch.zeros(2, dtype=torch.long), 80.0)
    p, labels = training_points(two, generator=torch.Generator().manual_seed(0))
    behind = p[(labels == 0) & (p[:, 0] < 0), 0]  # the no-return's free points, along -x
    assert two.usable_range == 20.0 and 16.0 < float(-behind.min()) <= 20.0


@pytest.mark.slow
def test_the_map_cache_ignores_the_planner_seed(tmp_path):
    log = write_campus_log(str(tmp_path / "small.log"), size=60.0, spacing=10.0, beams=90)
    env = {**os.environ, "TORCHSGFP_CACHE": str(tmp_path / "cache"), "OMP_NUM_THREADS": "1"}
    for seed in (0, 7):
        subprocess.run([sys.executable, "-m", "torchsgfp.cli", "plan", "--map", log, "--start", "10", "6",
                        "--goal", "40", "6", "--seed", str(seed), "--quiet", "--out-dir", str(tmp_path / f"o{seed}")],
                       env=env, check=False, capture_output=True, timeout=600)
    entries = [f for f in os.listdir(tmp_path / "cache") if f.startswith("hilbert-")]
    assert len(entries) == 1, entries


@pytest.mark.slow
def test_the_coarse_grid_is_cached_beside_a_cached_map(tmp_path, monkeypatch):
    from torchsgfp import offset
    from torchsgfp.maps import load_map

    monkeypatch.setenv("TORCHSGFP_CACHE", str(tmp_path))
    log = write_campus_log(str(tmp_path / "small.log"), size=60.0, spacing=10.0, beams=90)
    first = load_map(log)
    grid = offset.coarse_grid(first, 0.2, 0.45)
    saved = [f for f in os.listdir(tmp_path) if f.startswith("coarse-")]
    assert len(saved) == 1 and os.path.dirname(first.cache_file) == str(tmp_path)
    offset.coarse_grid(HilbertMap.from_carmen(log), 0.2, 0.45)  # not from the cache: nothing written
    assert len([f for f in os.listdir(tmp_path) if f.startswith("coarse-")]) == 1
    again = load_map(log)  # a new map object, as in a second CLI call: read from disk, not rasterised
    monkeypatch.setattr(offset, "_rasterise", lambda *a, **k: pytest.fail("rasterised again"))
    read = offset.coarse_grid(again, 0.2, 0.45)
    assert torch.equal(read.blocked, grid.blocked) and torch.equal(read.penalty, grid.penalty)
