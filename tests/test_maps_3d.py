"""3D occupancy: Hilbert maps of OctoMaps and scene files through load_map, grids of OctoMaps."""
from __future__ import annotations

import json
import math
import os
import time

import pytest
import torch

from torchsgfp import load_map
from torchsgfp.errors import InvalidInputError, MapFormatError
from torchsgfp.maps import CostMap, OccupancyGrid, VerdictMap, datasets
from torchsgfp.maps.hilbert import HilbertMap
from torchsgfp.maps.octomap import OctoMapData, octomap_training_points, read_octomap
from torchsgfp.problem import query_problems
from torchsgfp.robots import SphereRobot
from torchsgfp.worlds import (
    Box,
    Circle,
    Scene,
    SceneFile,
    Sphere,
    example_scene_files,
    load_scene,
    save_scene,
    write_example_scenes,
)

from conftest import data_file

SCENES = os.path.join(os.path.dirname(__file__), "..", "scenes")
CROP = ((0.0, -2.0, -0.4), (4.0, 2.0, 2.8))  # a room of geb079


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    """Every test trains into (and reads) its own cache."""
    monkeypatch.setenv("TORCHSGFP_CACHE", str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def geb079_path() -> str:
    return data_file("octomap", "geb079.bt")


@pytest.fixture(scope="module")
def geb079(geb079_path) -> OctoMapData:
    return read_octomap(geb079_path)


def voxel_ids(points: torch.Tensor, res: float) -> torch.Tensor:
    key = torch.floor(points / res).long() + (1 << 15)
    return key[:, 0] + (key[:, 1] << 17) + (key[:, 2] << 34)


def auc(scores: torch.Tensor, labels: torch.Tensor) -> float:
    """ROC AUC by ranks (ties broken arbitrarily; fine for continuous scores)."""
    ranks = torch.empty(len(scores), dtype=torch.float64)
    ranks[torch.argsort(scores)] = torch.arange(len(scores), dtype=torch.float64)
    pos = labels > 0.5
    n_pos, n_neg = int(pos.sum()), int((~pos).sum())
    return (float(ranks[pos].sum()) - n_pos * (n_pos - 1) / 2) / (n_pos * n_neg)


def held_out_voxels(data: OctoMapData, seed: int, max_points: int, fraction: float | None, n: int):
    """``n`` voxel centres (and labels) of ``data`` that the seeded training draw did not pick."""
    train, _ = octomap_training_points(data, max_points, fraction, generator=torch.Generator().manual_seed(seed))
    points, labels = octomap_training_points(data)
    held = ~torch.isin(voxel_ids(points, data.resolution), voxel_ids(train, data.resolution))
    pick = torch.randperm(int(held.sum()), generator=torch.Generator().manual_seed(99))[:n]
    return points[held][pick], labels[held][pick]


def fail(*args, **kwargs):
    raise AssertionError("trained again instead of reading the cache")


# ------------------------------------------------------------------------------ OctoMap -> Hilbert map
def test_load_map_octomap_is_3d_and_cached(geb079_path, geb079, monkeypatch):
    options = dict(crop=CROP, max_points=30_000, batch_size=8192)
    whole = load_map(geb079_path, seed=3, **options)  # the trained map reads, the OctoMap's grid judges
    assert isinstance(whole, VerdictMap) and isinstance(whole.verdict, OccupancyGrid) and whole.dim == 3
    m = whole.reading
    assert isinstance(m, HilbertMap) and m.dim == 3
    room = geb079.crop(*CROP)
    points, labels = held_out_voxels(room, 3, 30_000, datasets.OCTOMAP_DEFAULTS["occupied_fraction"], 20_000)
    with torch.no_grad():
        p = m(points.float())
    occupied, free = p[labels == 1], p[labels == 0]
    assert auc(p, labels) > 0.93 and float(occupied.mean() - free.mean()) > 0.5, (auc(p, labels), occupied.mean(),
                                                                                 free.mean())
    # Unknown space (outside the building's known voxels, far from data) keeps the prior.
    with torch.no_grad():
        far = m(torch.tensor([[4.0, 0.0, 30.0]]))
    assert abs(float(far) - 0.5) < 1e-6

    monkeypatch.setattr(datasets, "train_octomap", fail)
    again = load_map(geb079_path, seed=3, **options).reading  # the cache, not training
    assert torch.equal(again.weight, m.weight) and again.dim == 3
    with pytest.raises(AssertionError, match="trained again"):
        load_map(geb079_path, seed=4, **options)  # another seed is another map
    with pytest.raises(AssertionError, match="trained again"):
        load_map(geb079_path, seed=3, cache=False, **options)


def test_train_octomap_dtype_and_defaults(geb079):
    room = geb079.crop(*CROP)
    m = datasets.train_octomap(room, seed=0, max_points=5000, epochs=1, dtype=torch.float64)
    assert m.weight.dtype == torch.float64 and m.dim == 3
    assert m.resolution == datasets.OCTOMAP_DEFAULTS["resolution"]
    b = room.bounds()
    assert (m.bounds()[0] >= b[0].double() - 1e-9).all() and (m.bounds()[1] <= b[1].double() + 1e-9).all()
    with pytest.raises(InvalidInputError):
        datasets.train_octomap(room, crop=(1.0, 2.0, 3.0))


@pytest.mark.slow
def test_load_map_geb079_with_defaults(geb079_path, geb079):
    t0 = time.perf_counter()
    m = load_map(geb079_path).reading
    train_s = time.perf_counter() - t0
    d = datasets.OCTOMAP_DEFAULTS
    points, labels = held_out_voxels(geb079, 0, d["max_points"], d["occupied_fraction"], 50_000)
    with torch.no_grad():
        p = m(points.float())
    score = auc(p, labels)
    print(f"geb079 with defaults: trained in {train_s:.1f} s, held-out voxel AUC {score:.3f}, "
          f"mean occupancy occupied {p[labels == 1].mean():.3f} / free {p[labels == 0].mean():.3f}")
    assert m.dim == 3 and score > 0.95
    t0 = time.perf_counter()
    load_map(geb079_path)
    assert time.perf_counter() - t0 < train_s


# ------------------------------------------------------------------------------ OctoMap -> grid
def test_grid_from_octomap_matches_the_voxels(geb079):
    grid = OccupancyGrid.from_octomap(geb079)
    assert grid.dim == 3 and grid.grid.dtype == torch.float32 and grid.resolution == geb079.resolution
    assert tuple(grid.grid.shape) == (39, 187, 487)  # (z, y, x) cells of 0.08 m over 3.12 x 14.96 x 38.96 m
    torch.testing.assert_close(grid.bounds(), geb079.bounds().float())
    points, labels = octomap_training_points(geb079)  # every voxel centre
    torch.testing.assert_close(grid(points), labels, atol=1e-6, rtol=0)  # up to the float32 origin
    # Axis conventions: grid[k, i, j] is the cell whose centre is origin + ((j, i, k) + 0.5) * res.
    pick = torch.randperm(len(points), generator=torch.Generator().manual_seed(0))[:1000]
    index = torch.floor((points[pick] - grid.origin.double()) / grid.resolution).long()
    assert torch.equal(grid.grid[index[:, 2], index[:, 1], index[:, 0]], labels[pick].float())
    known = torch.zeros(grid.grid.shape, dtype=torch.bool)
    full = torch.floor((points - grid.origin.double()) / grid.resolution).long()
    known[full[:, 2], full[:, 1], full[:, 0]] = True
    assert bool((grid.grid[~known] == 0.5).all()) and 0.5 < float((~known).float().mean()) < 0.8
    outside = grid(torch.tensor([[0.0, 0.0, 10.0], [-20.0, 0.0, 1.0]]))
    torch.testing.assert_close(outside, torch.full((2,), 0.5))


def brute_force_grid(data: OctoMapData, res: float) -> torch.Tensor:
    """Max over the voxel centres in each cell, 0.5 where none: the reference for from_octomap."""
    points, labels = octomap_training_points(data)
    lower, upper = data.bounds()
    shape = torch.ceil((upper - lower) / res - 1e-6).long().clamp(min=2)
    index = torch.floor((points - lower) / res + 1e-9).long()  # a centre on a boundary: the upper cell
    out = torch.full((int(shape[2]), int(shape[1]), int(shape[0])), -1.0, dtype=torch.float64)
    flat = (index[:, 2] * shape[1] + index[:, 1]) * shape[0] + index[:, 0]
    out.view(-1).scatter_reduce_(0, flat, labels, "amax")
    return torch.where(out < 0, 0.5, out)


@pytest.mark.parametrize("res", [0.1, 0.16, 0.25])
def test_grid_from_octomap_coarser_cells_take_the_max(geb079, res):
    room = geb079.crop(*CROP)  # has pruned leaves of 2, 4 and 8 voxels a side
    assert len(torch.unique(room.sizes)) >= 3
    grid = OccupancyGrid.from_octomap(room, res, dtype=torch.float64, chunk=5000)  # many chunks
    assert torch.equal(grid.grid, brute_force_grid(room, res))
    torch.testing.assert_close(grid.origin, room.bounds()[0])


def test_grid_from_octomap_small_and_bad():
    data = OctoMapData(0.1, 2, "OcTree", torch.tensor([[0.05, 0.05, 0.05]], dtype=torch.float64),
                       torch.tensor([0.1], dtype=torch.float64), torch.tensor([True]))
    grid = OccupancyGrid.from_octomap(data)  # one voxel: padded to 2 cells a side, the rest unknown
    assert tuple(grid.grid.shape) == (2, 2, 2) and float(grid.grid[0, 0, 0]) == 1.0
    assert float(grid.grid.sum()) == 1.0 + 7 * 0.5
    assert float(grid(torch.tensor([0.05, 0.05, 0.05]))) == pytest.approx(1.0)
    with pytest.raises(InvalidInputError, match="resolution"):
        OccupancyGrid.from_octomap(data, 0.05)
    with pytest.raises(InvalidInputError, match="no leaves"):
        OccupancyGrid.from_octomap(OctoMapData(0.1, 0, "OcTree", torch.zeros(0, 3), torch.zeros(0),
                                               torch.zeros(0, dtype=torch.bool)))


# ------------------------------------------------------------------------------ scene files
def small_3d() -> SceneFile:
    scene = Scene([Box((1.0, 0.0, 0.5), (0.4, 0.8, 1.0)), Sphere((-1.0, 0.5, 0.5), 0.3)],
                  bounds=[[-2.0, -2.0, 0.0], [2.0, 2.0, 1.5]])
    return SceneFile(scene, [[0.0, 0.0, 0.75], [0.0, -1.5, 1.2]],
                     {"num_beams": 1500, "max_range": 4.0, "look_at": (0.0, 0.0, 0.5), "fov": 2.5,
                      "free_spacing": 0.08},
                     {"resolution": 0.1, "epochs": 3})


def test_scene_file_round_trip(tmp_path):
    sf = small_3d()
    path = tmp_path / "small.json"
    save_scene(sf.scene, path, sf.viewpoints, sf.sensor, sf.map_options)
    again = load_scene(path)
    assert again.to_dict() == sf.to_dict() and again == sf
    assert json.loads(path.read_text())["format"] == "torchsgfp-scene"
    q = torch.rand(100, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64) * 4 - 2
    torch.testing.assert_close(again.scene.signed_distance(q), sf.scene.signed_distance(q))
    # Same seed, same points; the settings and defaults are as written.
    a = again.training_points(torch.Generator().manual_seed(1))
    b = sf.training_points(torch.Generator().manual_seed(1))
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
    assert again.sensor_settings()["hit_margin"] == 0.0 and again.hilbert_options()["resolution"] == 0.1
    # A bare Scene.to_dict() dump is a scene file too: fully observed, default settings.
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps(sf.scene.to_dict()))
    plain = load_scene(bare)
    assert plain.viewpoints is None and plain.sensor == {} and plain.map_options == {}
    assert plain.hilbert_options() == {"resolution": 4.0 / 40}
    # An unlimited range is left out of the file (JSON has no inf) and comes back as the default.
    save_scene(sf.scene, tmp_path / "inf.json", sf.viewpoints, {"max_range": math.inf})
    assert load_scene(tmp_path / "inf.json").sensor_settings()["max_range"] == math.inf


def test_shipped_scene_files_are_current(tmp_path):
    written = write_example_scenes(tmp_path / "scenes")
    assert sorted(os.path.basename(p) for p in written) == ["fig1.json", "tabletop.json"]
    for path in written:
        with open(path) as fh, open(os.path.join(SCENES, os.path.basename(path))) as shipped:
            assert fh.read() == shipped.read(), f"scenes/{os.path.basename(path)} is stale: rerun write_example_scenes"
    for name, sf in example_scene_files().items():
        assert load_scene(os.path.join(SCENES, f"{name}.json")) == sf


# load_map of a scene gives its exact geometry (tests below); scene_hilbert_map trains on its scans
def test_scene_hilbert_map_fig1(monkeypatch):
    path = os.path.join(SCENES, "fig1.json")
    m = datasets.scene_hilbert_map(path, seed=1)
    assert isinstance(m, HilbertMap) and m.dim == 2
    sf = load_scene(path)
    points, labels = sf.training_points(torch.Generator().manual_seed(5))  # fresh beams, same sensors
    with torch.no_grad():
        p = m(points.float())
    assert auc(p, labels) > 0.95
    with torch.no_grad():  # the far side of the disc at (6.5, 4.6) is in its shadow from every viewpoint
        assert abs(float(m(torch.tensor([7.0, 4.5]))) - 0.5) < 0.15
    monkeypatch.setattr(datasets, "train_scene", fail)
    assert torch.equal(datasets.scene_hilbert_map(path, seed=1).weight, m.weight)


def test_a_scene_maps_bounds_are_the_files(tmp_path):
    small = small_3d()
    sf = SceneFile(small.scene, small.viewpoints, {**small.sensor, "max_range": 1.0}, small.map_options)
    path = tmp_path / "short.json"
    sf.save(path)
    points, _ = sf.training_points(torch.Generator().manual_seed(0))
    bounds = sf.scene.bounds()
    assert bool((points.amax(0)[:2] < bounds[1, :2] - 0.1).all())  # the beams fall short of the bounds in x, y
    m = load_map(path, seed=0, cache=False)
    torch.testing.assert_close(m.bounds(), sf.scene.bounds(m.bounds().dtype), rtol=0, atol=0)


def test_scene_hilbert_map_3d_and_cache(tmp_path, monkeypatch):
    sf = small_3d()
    path = tmp_path / "small.json"
    sf.save(path)
    m = datasets.scene_hilbert_map(str(path), seed=0)
    assert m.dim == 3 and m.weight.dtype == torch.float32
    points, labels = sf.training_points(torch.Generator().manual_seed(7))  # fresh beams, same sensors
    with torch.no_grad():
        p = m(points.float())
    assert auc(p, labels) > 0.95 and float(p[labels == 1].mean() - p[labels == 0].mean()) > 0.5
    monkeypatch.setattr(datasets, "train_scene", fail)
    assert torch.equal(datasets.scene_hilbert_map(str(path), seed=0).weight, m.weight)
    save_scene(sf.scene, path, sf.viewpoints, {**sf.sensor, "num_beams": 1000}, sf.map_options)
    with pytest.raises(AssertionError, match="trained again"):  # new content, new key
        datasets.scene_hilbert_map(str(path), seed=0)


def test_scene_maps_dtype(tmp_path):
    path = tmp_path / "disc.json"
    save_scene(Scene([Circle((1.0, 1.0), 0.5)], bounds=[[0.0, 0.0], [3.0, 2.0]]), path, [[2.5, 1.0]])
    m = datasets.scene_hilbert_map(str(path), cache=False, dtype=torch.float64)
    assert m.weight.dtype == torch.float64 and m(torch.zeros(2, dtype=torch.float64)).dtype == torch.float64
    exact = load_map(path, dtype=torch.float64)
    assert exact.bounds().dtype == torch.float64 and exact(torch.zeros(2, dtype=torch.float64)).dtype == torch.float64
    with pytest.raises(InvalidInputError, match=r"\['epochs'\] do not apply to a scene's exact map"):
        load_map(path, epochs=2)


def test_cached_map_keeps_its_dtype(tmp_path):
    path = tmp_path / "disc.json"
    save_scene(Scene([Circle((1.0, 1.0), 0.5)], bounds=[[0.0, 0.0], [3.0, 2.0]]), path, [[2.5, 1.0]])
    m = datasets.scene_hilbert_map(str(path), dtype=torch.float64)
    assert datasets.scene_hilbert_map(str(path), dtype=torch.float64).weight.dtype == m.weight.dtype == torch.float64


def test_fully_observed_scene_map(tmp_path):
    scene = Scene([Circle((1.0, 1.0), 0.5)], bounds=[[0.0, 0.0], [3.0, 2.0]])
    path = tmp_path / "disc.json"
    save_scene(scene, path, map_options={"resolution": 0.1})
    m = datasets.scene_hilbert_map(str(path))
    q = torch.rand(2000, 2, generator=torch.Generator().manual_seed(0)) * torch.tensor([3.0, 2.0])
    sd = scene.signed_distance(q)
    with torch.no_grad():
        p = m(q)
    assert float((p[sd < -0.1] > 0.5).float().mean()) > 0.97 and float((p[sd > 0.1] < 0.5).float().mean()) > 0.97


@pytest.mark.slow
def test_scene_hilbert_map_tabletop():
    path = os.path.join(SCENES, "tabletop.json")
    t0 = time.perf_counter()
    m = datasets.scene_hilbert_map(path)
    print(f"tabletop scene trained in {time.perf_counter() - t0:.1f} s")
    scene = load_scene(path).scene
    lo, hi = m.bounds()
    q = torch.rand(50_000, 3, generator=torch.Generator().manual_seed(0)) * (hi - lo) + lo
    sd = scene.signed_distance(q)
    with torch.no_grad():
        p = m(q)
    assert m.dim == 3 and float((p[sd > 0.1] > 0.5).float().mean()) < 0.1
    assert float((p[(sd > 0) & (sd < 0.02)] > 0.5).float().mean()) > 0.9  # observed surfaces read occupied


# ------------------------------------------------------------------------------ scene -> exact map
def test_load_map_of_a_scene_is_its_exact_geometry_over_the_files_bounds():
    """Issues 21/22: the map the arm benchmark plans on (primitives and floor, exact), the file's bounds."""
    path = os.path.join(SCENES, "tabletop.json")
    m = load_map(path)
    assert isinstance(m, CostMap) and m.dim == 3
    torch.testing.assert_close(m.bounds(), torch.tensor([[-0.4, -0.8, 0.0], [1.1, 1.0, 1.2]]))
    cache = os.environ["TORCHSGFP_CACHE"]
    assert not (os.path.isdir(cache) and os.listdir(cache))  # nothing trained, nothing cached
    scene = load_scene(path).scene
    q = torch.rand(20_000, 3, generator=torch.Generator().manual_seed(0)) * (m.bounds()[1] - m.bounds()[0]) + m.bounds()[0]
    sd = torch.minimum(scene.signed_distance(q.double()), q[:, 2].double())  # the primitives and the floor z = 0
    p = m.verdict_occupancy(q)
    assert bool((p[sd < -1e-4] > 0.5).all()) and bool((p[sd > 0.1] == 0).all()) and bool((p[sd > 1e-4] < 0.5).all())


@pytest.mark.parametrize("where, gap, safe", [
    ("box top", 0.0, False), ("box top", 0.02, True),  # the box on the table: its top is z = 0.4
    ("floor", 0.0, False), ("floor", 0.02, True),  # the plane z = 0 (the file's lower z bound)
])
def test_a_sphere_touching_a_scene_primitive_or_the_floor_is_not_safe(where, gap, safe):
    m = load_map(os.path.join(SCENES, "tabletop.json"), dtype=torch.float64)
    radius = 0.05
    surface = {"box top": (0.5, -0.2, 0.4), "floor": (0.0, 0.5, 0.0)}[where]
    centre = torch.tensor(surface, dtype=torch.float64) + torch.tensor([0.0, 0.0, radius + gap], dtype=torch.float64)
    robot = SphereRobot(radius).to(dtype=torch.float64)
    problems = query_problems(m, robot, centre[None], "start", 0.45)
    assert (problems == [""]) is safe, problems
    assert (float(m.occupancy_bound(centre[None], radius)) <= 0.45) is safe


# ------------------------------------------------------------------------------ bad files
GOOD = {"bounds": [[0, 0], [4, 4]], "primitives": [{"type": "circle", "centre": [2, 2], "radius": 0.5}]}


@pytest.mark.parametrize("text, message", [
    ("{not json", "not a JSON scene file"),
    ("", "not a JSON scene file"),
    ("[1, 2]", "JSON object"),
    (json.dumps({**GOOD, "primitives": [{"type": "torus", "centre": [2, 2]}]}), "torus"),
    (json.dumps({**GOOD, "format": "something-else"}), "format"),
    (json.dumps({**GOOD, "version": 99}), "version"),
    (json.dumps({**GOOD, "viewpoint": [[1, 1]]}), "unknown keys"),
    (json.dumps({**GOOD, "viewpoints": [[2, 2]]}), "free space"),
    (json.dumps({**GOOD, "viewpoints": [[1, 1, 1]]}), "viewpoints"),
    (json.dumps({**GOOD, "viewpoints": [[1, 1]], "sensor": {"beams": 3}}), "unknown sensor"),
    (json.dumps({**GOOD, "viewpoints": [[1, 1]], "sensor": {"fov": 7}}), "fov"),
    (json.dumps({**GOOD, "sensor": {"look_at": [1, 1]}}), "need viewpoints"),
    (json.dumps({**GOOD, "map": {"resolution": -1}}), "resolution"),
    (json.dumps({**GOOD, "map": {"features": "wavelets"}}), "features"),
    (json.dumps({**GOOD, "map": {"dtype": "float64"}}), "unknown map options"),
    (json.dumps({**GOOD, "primitives": 3}), "primitives"),
    (json.dumps({"bounds": [[0, 0], [1, 1]]}), "primitives"),
])
def test_bad_scene_files_name_the_file(tmp_path, text, message):
    path = tmp_path / "broken_scene.json"
    path.write_text(text)
    for load in (load_scene, load_map):
        with pytest.raises(MapFormatError, match="broken_scene.json") as info:
            load(str(path))
        assert message in str(info.value)


def test_bad_map_files_name_the_file(tmp_path):
    bad_bt = tmp_path / "not_octomap.bt"
    bad_bt.write_bytes(b"# Octomap OcTree file\nid OcTree\nsize 1\nres 0.1\ndata\n\x00\x00")
    with pytest.raises(MapFormatError, match="not_octomap.bt"):
        load_map(str(bad_bt))
    scene_as_bt = tmp_path / "scene.bt"
    scene_as_bt.write_text(json.dumps(GOOD))
    with pytest.raises(MapFormatError, match="scene.bt"):
        load_map(str(scene_as_bt))
    with pytest.raises(MapFormatError, match="missing.json"):
        load_map(str(tmp_path / "missing.json"))
    with pytest.raises(MapFormatError, match="unknown map format"):
        (tmp_path / "map.ot").write_bytes(b"# Octomap OcTree file\n")
        load_map(str(tmp_path / "map.ot"))
    with pytest.raises(InvalidInputError, match="training options"):
        load_map(data_file("ros_maps", "willow-2010-02-18-0.10.yaml"), resolution=0.2)
