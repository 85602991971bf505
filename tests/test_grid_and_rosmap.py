import numpy as np
import pytest
import torch

from conftest import data_file
from torchsgfp import InvalidInputError, MapFormatError, OccupancyGrid, read_ros_map


def test_grid_interpolates_bilinearly_between_cell_centres():
    g = torch.zeros(4, 5, dtype=torch.float64)
    g[1, 2] = 1.0
    m = OccupancyGrid(g, 0.5, origin=[1.0, 2.0])
    centre = torch.tensor([1.0 + 2.5 * 0.5, 2.0 + 1.5 * 0.5], dtype=torch.float64)  # cell (row 1, col 2)
    pts = torch.stack([centre, centre + torch.tensor([0.125, 0.0], dtype=torch.float64),
                       centre + torch.tensor([0.125, 0.25], dtype=torch.float64)])
    assert torch.allclose(m(pts), torch.tensor([1.0, 0.75, 0.375], dtype=torch.float64))


def test_grid_unknown_cells_and_outside_are_the_prior():
    g = torch.full((3, 3), float("nan"))
    m = OccupancyGrid(g, 1.0)
    assert torch.allclose(m(torch.tensor([[1.5, 1.5], [-10.0, 4.0]])), torch.tensor([0.5, 0.5]))


def test_grid_has_spatial_gradient():
    g = torch.tensor([[0.0, 1.0], [0.0, 1.0]], dtype=torch.float64)
    m = OccupancyGrid(g, 1.0)
    x = torch.tensor([[1.0, 1.0]], dtype=torch.float64, requires_grad=True)
    m(x).sum().backward()
    assert torch.allclose(x.grad, torch.tensor([[1.0, 0.0]], dtype=torch.float64))


def test_3d_grid_trilinear():
    g = torch.zeros(2, 2, 2, dtype=torch.float64)
    g[1, 1, 1] = 1.0  # z, y, x
    m = OccupancyGrid(g, 1.0)
    assert m(torch.tensor([[1.5, 1.5, 1.5], [1.0, 1.0, 1.0]], dtype=torch.float64)).tolist() == pytest.approx([1.0, 0.125])


def test_grid_rejects_bad_arrays():
    with pytest.raises(InvalidInputError, match="probabilities"):
        OccupancyGrid(torch.zeros(5), 0.1)
    with pytest.raises(InvalidInputError, match=r"\[0, 1\]"):
        OccupancyGrid(torch.full((3, 3), 2.0), 0.1)
    with pytest.raises(InvalidInputError, match="resolution"):
        OccupancyGrid(torch.zeros(3, 3), -1.0)


def write_map(tmp_path, pixels: np.ndarray, negate=0, origin="[-1.0, 2.0, 0.0]", mode=None, ascii_pgm=False):
    h, w = pixels.shape
    if ascii_pgm:
        body = "P2\n# comment\n%d %d\n255\n" % (w, h) + " ".join(str(int(v)) for v in pixels.flat) + "\n"
        (tmp_path / "m.pgm").write_text(body)
    else:
        (tmp_path / "m.pgm").write_bytes(b"P5\n# made by a test\n%d %d\n255\n" % (w, h) + pixels.astype(np.uint8).tobytes())
    extra = f"mode: {mode}\n" if mode else ""
    (tmp_path / "m.yaml").write_text(
        f"image: m.pgm\nresolution: 0.5\norigin: {origin}\nnegate: {negate}\n"
        f"occupied_thresh: 0.65\nfree_thresh: 0.196\n{extra}")
    return str(tmp_path / "m.yaml")


@pytest.mark.parametrize("ascii_pgm", [False, True])
def test_ros_map_honours_origin_resolution_and_row_order(tmp_path, ascii_pgm):
    px = np.full((4, 6), 254, dtype=np.int64)  # free
    px[0, 5] = 0  # black: occupied, top-right pixel of the image
    px[3, 0] = 205  # grey: unknown, bottom-left pixel
    m = read_ros_map(write_map(tmp_path, px, ascii_pgm=ascii_pgm))
    # top-right pixel centre: x = -1 + 5.5 * 0.5, y = 2 + 3.5 * 0.5
    got = m(torch.tensor([[-1 + 5.5 * 0.5, 2 + 3.5 * 0.5], [-1 + 0.25, 2 + 0.25], [-1 + 2.25, 2 + 1.25]],
                         dtype=torch.float64))
    assert got.tolist() == pytest.approx([1.0, 0.5, 0.0])
    assert m.bounds().flatten().tolist() == pytest.approx([-1.0, 2.0, 2.0, 4.0])


def test_ros_map_negate_and_scale_mode(tmp_path):
    px = np.array([[0, 255], [128, 40]], dtype=np.int64)
    neg = read_ros_map(write_map(tmp_path, px, negate=1, origin="[0, 0, 0]"))
    assert neg.grid.flip(0).tolist() == [[0.0, 1.0], [0.5, 0.0]]  # negate: white is occupied
    scale = read_ros_map(write_map(tmp_path, px, origin="[0, 0, 0]", mode="scale"))
    p = 1 - 128 / 255  # map_server publishes int(1 + 98 * ratio) between the thresholds
    assert scale.grid.flip(0)[1, 0].item() == pytest.approx(int(1 + 98 * (p - 0.196) / (0.65 - 0.196)) / 100)
    assert scale.grid.flip(0)[1, 0].item() == pytest.approx(0.66)


def test_real_willow_garage_map():
    m = read_ros_map(data_file("ros_maps", "willow-2010-02-18-0.10.yaml"))
    assert tuple(m.grid.shape) == (608, 566)
    assert m.resolution == pytest.approx(0.1)
    assert set(torch.unique(m.grid).tolist()) <= {0.0, 0.5, 1.0}
    assert (m.grid == 1).sum() > 100 and (m.grid == 0).sum() > 10000


def test_ros_map_bad_files(tmp_path):
    px = np.full((4, 6), 254, dtype=np.int64)
    path = write_map(tmp_path, px)
    data = (tmp_path / "m.pgm").read_bytes()
    (tmp_path / "m.pgm").write_bytes(data[:-5])
    with pytest.raises(MapFormatError, match="truncated"):
        read_ros_map(path)
    (tmp_path / "m.pgm").write_bytes(b"P9\n" + data[3:])
    with pytest.raises(MapFormatError, match="not a PGM"):
        read_ros_map(path)
    (tmp_path / "m.pgm").unlink()
    with pytest.raises(MapFormatError, match="image not found"):
        read_ros_map(path)
    (tmp_path / "bad.yaml").write_text("image: m.pgm\nresolution: 0.1\n")
    with pytest.raises(MapFormatError, match="origin"):
        read_ros_map(str(tmp_path / "bad.yaml"))
    (tmp_path / "bad.yaml").write_text("image: [unclosed\n")
    with pytest.raises(MapFormatError, match="YAML"):
        read_ros_map(str(tmp_path / "bad.yaml"))
    with pytest.raises(MapFormatError, match="not found"):
        read_ros_map(str(tmp_path / "nope.yaml"))


def write_image_map(tmp_path, array, mode=None, image_mode=None, extra="", palette=None, name="m.png"):
    """A ROS map whose image is ``array`` saved by Pillow (PNG unless ``name`` says otherwise)."""
    from PIL import Image

    img = Image.fromarray(np.asarray(array, dtype=np.uint8), mode=image_mode)
    if palette is not None:
        img.putpalette(palette)
    img.save(tmp_path / name)
    line = f"mode: {mode}\n" if mode else ""
    (tmp_path / "m.yaml").write_text(f"image: {name}\nresolution: 0.5\norigin: [0, 0, 0]\n{line}{extra}")
    return str(tmp_path / "m.yaml")


def cells(m):
    return m.grid.flip(0).tolist()  # back to image row order


def test_png_reads_as_the_same_pgm(tmp_path):
    px = np.array([[0, 254, 205], [100, 30, 255]], dtype=np.uint8)
    from_pgm = read_ros_map(write_map(tmp_path, px.astype(np.int64)))
    from_png = read_ros_map(write_image_map(tmp_path, px))
    assert cells(from_png) == cells(from_pgm) == [[1.0, 0.0, 0.5], [0.5, 1.0, 0.0]]


def test_real_willow_garage_map_as_png_and_rotated(tmp_path):
    from PIL import Image

    yaml_path = data_file("ros_maps", "willow-2010-02-18-0.10.yaml")
    original = read_ros_map(yaml_path)
    Image.open(yaml_path.replace(".yaml", ".pgm")).save(tmp_path / "willow.png")
    import yaml as pyyaml

    meta = pyyaml.safe_load(open(yaml_path))
    yaw = 0.7
    meta.update(image="willow.png", origin=[meta["origin"][0], meta["origin"][1], yaw])
    (tmp_path / "willow.yaml").write_text(pyyaml.safe_dump(meta))
    rotated = read_ros_map(str(tmp_path / "willow.yaml"))
    assert torch.equal(rotated.grid, original.grid)
    # a point p of the unrotated map lies at origin + R(yaw) (p - origin) in the rotated one
    gen = torch.Generator().manual_seed(0)
    lo, hi = original.bounds()
    walls = torch.nonzero(original.grid == 1)[:500].flip(-1).double()  # (row, col) -> (x, y) cells
    near_walls = lo + (walls + 0.5) * original.resolution + 0.02 * torch.randn(500, 2, generator=gen, dtype=torch.float64)
    p = torch.cat([near_walls, lo + torch.rand(2000, 2, generator=gen, dtype=torch.float64) * (hi - lo)])
    o = original.origin
    c, s = np.cos(yaw), np.sin(yaw)
    rel = p - o
    q = o + torch.stack([c * rel[:, 0] - s * rel[:, 1], s * rel[:, 0] + c * rel[:, 1]], -1)
    assert torch.allclose(rotated(q), original(p), atol=1e-9)
    assert (original(p) > 0.9).any() and (original(p) < 0.1).any()


def test_origin_yaw_rotates_the_grid_about_its_lower_left_corner(tmp_path):
    px = np.full((4, 6), 254, dtype=np.int64)
    px[0, 5] = 0  # occupied: top-right pixel, centre (2.75, 1.75) in the grid frame (0.5 m cells)
    m = read_ros_map(write_map(tmp_path, px, origin="[1.0, 2.0, 1.5707963267948966]"))
    # rotated a quarter turn about (1, 2): (2.75, 1.75) -> (1 - 1.75, 2 + 2.75)
    got = m(torch.tensor([[-0.75, 4.75], [1 + 2.75, 2 + 1.75], [0.5, 2.5]], dtype=torch.float64))
    assert got.tolist() == pytest.approx([1.0, 0.5, 0.0], abs=1e-9)
    assert m.bounds().flatten().tolist() == pytest.approx([-1.0, 2.0, 1.0, 5.0])


def test_alpha_channel_counts_as_map_server_counts_it(tmp_path):
    # RGBA (254, 254, 254, 0): trinary averages alpha in (mean 190.5: unknown); scale ignores it (free).
    # (128, 128, 128, 0): trinary mean 96, occ 0.62: unknown; (0, 0, 0, 255): mean 63.75, occ 0.75: occupied
    px = np.array([[[254, 254, 254, 0], [128, 128, 128, 0]], [[128, 128, 128, 255], [0, 0, 0, 255]]])
    trinary = read_ros_map(write_image_map(tmp_path, px, image_mode="RGBA"))
    assert cells(trinary) == [[0.5, 0.5], [0.5, 1.0]]
    scale = read_ros_map(write_image_map(tmp_path, px, mode="scale", image_mode="RGBA"))
    # between the thresholds, a transparent pixel is unknown and an opaque one is scaled
    assert cells(scale) == [[0.0, 0.5], [0.66, 1.0]]
    grey_alpha = read_ros_map(write_image_map(tmp_path, px[..., [0, 3]], image_mode="LA"))
    assert cells(grey_alpha) == cells(trinary)


def test_colour_and_paletted_images(tmp_path):
    # RGB: mean of the three channels; map_server takes the last channel as alpha in scale mode
    rgb = np.array([[[100, 100, 100], [150, 150, 0]], [[255, 255, 255], [0, 0, 60]]])
    m = read_ros_map(write_image_map(tmp_path, rgb, mode="scale", image_mode="RGB"))
    occ = (255 - 100) / 255
    assert cells(m) == [[int(1 + 98 * (occ - 0.196) / (0.65 - 0.196)) / 100, 0.5], [0.0, 1.0]]
    # a palette of black and near-white: read by colour, not by palette index (0 and 1)
    palette = [0, 0, 0, 254, 254, 254] + [0] * 762
    m = read_ros_map(write_image_map(tmp_path, [[0, 1], [1, 1]], image_mode="P", palette=palette))
    assert cells(m) == [[1.0, 0.0], [0.0, 0.0]]


def test_raw_mode_and_negate(tmp_path):
    px = np.array([[30, 100], [101, 225]], dtype=np.int64)
    raw = read_ros_map(write_map(tmp_path, px, mode="raw", origin="[0, 0, 0]"))
    assert cells(raw) == [[0.30, 1.0], [0.5, 0.5]]  # values above 100 are not probabilities
    raw_negated = read_ros_map(write_map(tmp_path, px, mode="raw", negate=1, origin="[0, 0, 0]"))
    assert cells(raw_negated) == [[0.5, 0.5], [0.5, 0.30]]  # negate applies before raw, as in map_server


def test_thresholds_from_the_yaml(tmp_path):
    px = np.array([[51, 204], [20, 240]], dtype=np.uint8)  # occ 0.8, 0.2, 0.92, 0.06
    m = read_ros_map(write_image_map(tmp_path, px, extra="occupied_thresh: 0.9\nfree_thresh: 0.1\n"))
    assert cells(m) == [[0.5, 0.5], [1.0, 0.0]]
    default = read_ros_map(write_image_map(tmp_path, px))
    assert cells(default) == [[1.0, 0.5], [1.0, 0.0]]


def test_bad_images_are_named(tmp_path):
    path = write_image_map(tmp_path, np.zeros((3, 3)))
    data = (tmp_path / "m.png").read_bytes()
    (tmp_path / "m.png").write_bytes(data[:40])
    with pytest.raises(MapFormatError, match=r"cannot read image .*m\.png"):
        read_ros_map(path)
    (tmp_path / "m.png").write_bytes(b"not an image at all")
    with pytest.raises(MapFormatError, match=r"cannot read image .*m\.png"):
        read_ros_map(path)
    write_image_map(tmp_path, np.zeros((1, 5)))
    with pytest.raises(MapFormatError, match=r"at least 2 x 2 pixels"):
        read_ros_map(path)


@pytest.mark.parametrize("kwargs,message", [
    (dict(resolution="0.1"), r"^resolution must be a finite real number > 0, got '0.1'$"),
    (dict(resolution=0.1, yaw=float("nan")), r"^yaw must be a finite real number, got nan$"),
    (dict(resolution=0.1, origin="ab"), r"^origin must be an array of numbers"),
    (dict(resolution=0.1, origin=[0.0, float("inf")]), r"^origin must be 2 finite numbers"),
])
def test_grid_refuses_bad_scalars(kwargs, message):
    with pytest.raises(InvalidInputError, match=message):
        OccupancyGrid(torch.zeros(3, 3), **kwargs)
    with pytest.raises(InvalidInputError, match=r"^probabilities must be an array of numbers"):
        OccupancyGrid([["a", "b"], ["c", "d"]], 0.1)


def test_grid_takes_numpy_and_torch_scalars():
    m = OccupancyGrid(torch.zeros(3, 3), np.float32(0.5), origin=[np.float64(1.0), torch.tensor(2.0)],
                      yaw=torch.tensor(0.25))
    assert m.resolution == 0.5 and m.yaw == 0.25 and m.origin.tolist() == [1.0, 2.0]
