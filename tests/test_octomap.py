"""OctoMap ``.bt`` reader: hand-built trees, the real geb079 map, corrupt files, training points."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from torchsgfp.errors import InvalidInputError, MapFormatError
from torchsgfp.maps.octomap import OctoMapData, octomap_training_points, read_octomap

from conftest import data_file

FREE, OCC, INNER = 1, 2, 3


def record(codes: dict[int, int]) -> bytes:
    """The 2 bytes of an inner node whose child ``i`` has code ``codes[i]`` (absent: unknown)."""
    value = sum(code << (2 * i) for i, code in codes.items())
    return bytes([value & 0xFF, value >> 8])


def bt_file(path, data: bytes, size: int, res: float = 0.1, comments: str = "# a comment\n") -> str:
    header = f"# Octomap OcTree binary file\n{comments}id OcTree\nsize {size}\nres {res}\ndata\n"
    path.write_bytes(header.encode() + data)
    return str(path)


def encode(leaves: list[tuple[int, tuple[int, int, int], bool]]) -> tuple[bytes, int]:
    """An independent writer: leaves ``(depth, lowest voxel key (3,), occupied)`` -> (stream, nodes)."""
    out, nodes = bytearray(), [1]

    def node(depth: int, lower: np.ndarray) -> None:
        half = 1 << (16 - depth - 1)
        codes, inner = {}, []
        for i in range(8):
            lo = lower + half * np.array([i & 1, i >> 1 & 1, i >> 2 & 1])
            for d, key, occ in leaves:
                if d == depth + 1 and tuple(key) == tuple(lo):
                    codes[i] = OCC if occ else FREE
                elif d > depth + 1 and all(lo <= key) and all(np.array(key) < lo + half):
                    codes[i] = INNER
            if codes.get(i) == INNER:
                inner.append(lo)
        nodes[0] += len(codes)
        out.extend(record(codes))
        for lo in inner:
            node(depth + 1, lo)

    node(0, np.zeros(3, dtype=np.int64))
    return bytes(out), nodes[0]


def voxel_ids(points: torch.Tensor, res: float) -> torch.Tensor:
    """One int64 per voxel of side ``res`` containing each point ``(N, 3)``."""
    key = torch.floor(points / res).long() + (1 << 15)
    return key[:, 0] + (key[:, 1] << 17) + (key[:, 2] << 34)


# ------------------------------------------------------------------------------ hand-built trees
def test_hand_built_tree_decodes_to_known_voxels(tmp_path):
    # Root: child 0 an inner node, child 7 (the +x+y+z octant) a free leaf of depth 1. Under
    # child 0 a chain of child-7 inner nodes down to depth 15, whose child 7 (voxel key 32767 on
    # every axis: the voxel just below the origin) is occupied and child 0 (key 32766) free.
    stream = record({0: INNER, 7: FREE}) + record({7: INNER}) * 14 + record({0: FREE, 7: OCC})
    data = read_octomap(bt_file(tmp_path / "chain.bt", stream, size=19, res=0.1))
    assert (data.num_nodes, data.resolution, data.tree_id, len(data)) == (19, 0.1, "OcTree", 3)
    leaves = {(tuple(round(v, 9) for v in c), round(s, 9), o)
              for c, s, o in zip(data.centres.tolist(), data.sizes.tolist(), data.occupied.tolist())}
    assert leaves == {((-0.05,) * 3, 0.1, True), ((-0.15,) * 3, 0.1, False), ((1638.4,) * 3, 3276.8, False)}
    torch.testing.assert_close(data.bounds(), torch.tensor([[-0.2] * 3, [3276.8] * 3], dtype=torch.float64))


def test_key_32768_starts_at_the_origin(tmp_path):
    # Root child 7, then child 0 down to depth 16: the voxel of key 32768, centred at +res/2.
    stream = record({7: INNER}) + record({0: INNER}) * 14 + record({0: OCC})
    data = read_octomap(bt_file(tmp_path / "origin.bt", stream, size=17, res=0.25))
    torch.testing.assert_close(data.centres, torch.tensor([[0.125, 0.125, 0.125]], dtype=torch.float64))
    assert data.occupied.tolist() == [True]


def test_round_trip_with_an_independent_writer(tmp_path):
    # Fine voxels on both sides of the origin, a pruned free 2x2x2 block and an occupied 4x4x4 one.
    leaves = [(16, (32768 + dx, 32767, 32760 + dz), bool(dx % 2)) for dx in range(-3, 3) for dz in (0, 5)]
    leaves += [(15, (32770, 32770, 32770), False), (14, (32772, 32764, 32768), True)]
    stream, nodes = encode(leaves)
    data = read_octomap(bt_file(tmp_path / "mixed.bt", stream, size=nodes, res=0.05))
    got = sorted((round(s / 0.05), tuple(np.round(np.array(c) / 0.05, 6)), bool(o))
                 for c, s, o in zip(data.centres.tolist(), data.sizes.tolist(), data.occupied.tolist()))
    want = sorted((1 << (16 - d), tuple(k + (1 << (16 - d)) / 2 - 32768 for k in key), occ)
                  for d, key, occ in leaves)
    assert got == want
    assert int(data.voxel_counts().sum()) == 12 + 8 + 64


def test_empty_tree(tmp_path):
    data = read_octomap(bt_file(tmp_path / "empty.bt", b"", size=0))
    assert len(data) == 0 and data.centres.shape == (0, 3)
    with pytest.raises(InvalidInputError):
        octomap_training_points(data)


# ------------------------------------------------------------------------------ the real map
@pytest.fixture(scope="module")
def geb079_path() -> str:
    return data_file("octomap", "geb079.bt")


@pytest.fixture(scope="module")
def geb079(geb079_path) -> OctoMapData:
    return read_octomap(geb079_path)


def test_geb079_node_count_matches_header(geb079):
    assert geb079.num_nodes == 532_566  # the header's size; the reader checks its own count
    assert geb079.resolution == 0.08 and geb079.tree_id == "OcTree"
    # Leaf and occupied counts as the OctoMap library (1.10) itself reads this file.
    assert len(geb079) == 428_144 and int(geb079.occupied.sum()) == 143_729


def test_geb079_extent_is_octomaps(geb079):
    # OcTree::getMetricMin / getMetricMax of this file, as the OctoMap library reports them.
    expected = torch.tensor([[-8.0, -7.52, -0.32], [30.96, 7.44, 2.80]], dtype=torch.float64)
    torch.testing.assert_close(geb079.bounds(), expected, atol=1e-9, rtol=0)
    occ = geb079.centres[geb079.occupied]
    assert ((occ > expected[0]) & (occ < expected[1])).all()
    # A building floor: occupied voxels span floor to ceiling, about 3 m.
    assert 2.5 < float(occ[:, 2].max() - occ[:, 2].min()) < 3.5


def test_geb079_leaves_tile_the_known_space(geb079):
    res = geb079.resolution
    side = geb079.sizes / res
    assert set(torch.unique(side).tolist()) <= {2.0 ** k for k in range(17)}
    # Each leaf lies on the grid of its own depth ...
    lower = (geb079.centres - geb079.sizes[:, None] / 2) / geb079.sizes[:, None]
    assert (lower - lower.round()).abs().max() < 1e-6
    # ... and no two leaves overlap: their voxels are all distinct.
    points, _ = octomap_training_points(geb079)
    assert len(points) == int(geb079.voxel_counts().sum())
    assert len(torch.unique(voxel_ids(points, res))) == len(points)


def test_geb079_training_points(geb079):
    points, labels = octomap_training_points(geb079)
    n_occ = int(geb079.voxel_counts()[geb079.occupied].sum())
    assert labels.dtype == points.dtype == torch.float64
    assert int(labels.sum()) == n_occ and bool((labels[:n_occ] == 1).all())
    b = geb079.bounds()
    assert ((points > b[0]) & (points < b[1])).all()

    gen = lambda: torch.Generator().manual_seed(3)  # noqa: E731
    a = octomap_training_points(geb079, 5000, generator=gen())
    again = octomap_training_points(geb079, 5000, generator=gen())
    assert torch.equal(a[0], again[0]) and torch.equal(a[1], again[1])
    assert abs(float(a[1].mean()) - n_occ / len(points)) < 0.03  # uniform over voxels
    bal_points, bal_labels = octomap_training_points(geb079, 1000, occupied_fraction=0.25, generator=gen())
    assert int(bal_labels.sum()) == 250
    # Each drawn point is the centre of a voxel, with that voxel's label.
    full_ids, order = torch.sort(voxel_ids(points, geb079.resolution))
    at = torch.searchsorted(full_ids, voxel_ids(bal_points, geb079.resolution))
    assert torch.equal(full_ids[at], voxel_ids(bal_points, geb079.resolution))
    assert torch.equal(labels[order[at]], bal_labels)
    torch.testing.assert_close(bal_points, points[order[at]])
    with pytest.raises(InvalidInputError):
        octomap_training_points(geb079, 0)
    with pytest.raises(InvalidInputError):
        octomap_training_points(geb079, 10, occupied_fraction=1.0)


def test_geb079_trains_a_3d_hilbert_map(geb079):
    from torchsgfp.maps.hilbert import HilbertMap

    room = geb079.crop((0.0, -2.0, -0.4), (4.0, 2.0, 2.8))
    points, labels = octomap_training_points(room, 4000, 0.5, generator=torch.Generator().manual_seed(0))
    test_points, test_labels = octomap_training_points(room, 2000, 0.5, generator=torch.Generator().manual_seed(1))
    hmap = HilbertMap(resolution=0.3, epochs=10, batch_size=500, dtype=torch.float32)
    hmap.fit(points, labels, generator=torch.Generator().manual_seed(0))
    p = hmap(test_points.float())
    accuracy = float(((p > 0.5) == (test_labels > 0.5)).double().mean())
    auc = float((p[test_labels == 1][:, None] > p[test_labels == 0][None]).double().mean())
    assert accuracy > 0.85 and auc > 0.93, (accuracy, auc)


# ------------------------------------------------------------------------------ corrupt files
GOOD_STREAM, GOOD_NODES = encode([(16, (32768 + i, 32768, 32768), i % 2 == 0) for i in range(6)])


def test_missing_file_names_it(tmp_path):
    with pytest.raises(MapFormatError, match="nope.bt"):
        read_octomap(tmp_path / "nope.bt")


@pytest.mark.parametrize("header", [
    b"",
    b"# Octomap OcTree text file\nid OcTree\nsize 8\nres 0.1\ndata\n",
    b"# Octomap OcTree binary file\nid OcTree\nsize 8\nres 0.1\n",  # no data line
    b"# Octomap OcTree binary file\nid OcTree\nsize 8\ndata\n",  # no res
    b"# Octomap OcTree binary file\nid OcTree\nsize eight\nres 0.1\ndata\n",
    b"# Octomap OcTree binary file\nid OcTree\nsize 8\nres -0.1\ndata\n",
])
def test_bad_header(tmp_path, header):
    path = tmp_path / "bad.bt"
    path.write_bytes(header + GOOD_STREAM)
    with pytest.raises(MapFormatError, match="bad.bt"):
        read_octomap(path)


def test_good_stream_reads(tmp_path):
    assert len(read_octomap(bt_file(tmp_path / "ok.bt", GOOD_STREAM, GOOD_NODES))) == 6


@pytest.mark.parametrize("data, size, message", [
    (GOOD_STREAM[:-2], GOOD_NODES, "truncated"),
    (GOOD_STREAM[:-1], GOOD_NODES, "truncated"),
    (GOOD_STREAM + b"\x00\x00", GOOD_NODES, "after the end"),
    (GOOD_STREAM + b"\x00", GOOD_NODES, "after the end"),
    (GOOD_STREAM, GOOD_NODES + 1, "size mismatch"),
    (GOOD_STREAM[:4] + b"\xff" * 8 + GOOD_STREAM[12:], GOOD_NODES, "truncated"),  # garbled
    (record({0: INNER}) * 16 + record({0: OCC}), 18, "below depth 15"),  # a node record at voxel depth
], ids=["truncated", "odd-byte", "trailing", "trailing-byte", "size-mismatch", "garbled", "too-deep"])
def test_corrupt_tree_data(tmp_path, data, size, message):
    with pytest.raises(MapFormatError, match=f"bad.bt.*{message}"):
        read_octomap(bt_file(tmp_path / "bad.bt", data, size))


def test_truncated_real_file(tmp_path, geb079_path):
    with open(geb079_path, "rb") as fh:
        blob = fh.read()
    path = tmp_path / "geb079_cut.bt"
    path.write_bytes(blob[: len(blob) - 1000])
    with pytest.raises(MapFormatError, match="truncated"):
        read_octomap(path)
