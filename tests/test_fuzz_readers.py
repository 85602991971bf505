"""Fuzzing every file reader with ``hypothesis``: random bytes and mutations of real files.

A reader either returns what it reads (a mutation may leave a file valid) or raises its own
torchsgfp exception naming the file; never a raw Python, NumPy, torch or parser error, and never
a hang (each example has a deadline).
"""
import gzip
import os
import re
import tempfile
from datetime import timedelta

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings, strategies as st

from conftest import data_file
from torchsgfp import HilbertMap, MapFormatError, OccupancyGrid, RobotDescriptionError, Robot, load_robot, read_carmen
from torchsgfp.maps import read_octomap, read_ros_map
from torchsgfp.maps.movingai import read_movingai_map, read_scenarios
from torchsgfp.worlds import load_scene

REPO = os.path.join(os.path.dirname(__file__), "..")
FUZZ = settings(max_examples=40, deadline=timedelta(seconds=20), derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
# tokens a mutation may write over a field: numbers out of range, non-numbers, nothing
TOKENS = [b"nan", b"inf", b"-inf", b"-1", b"0", b"1e400", b"99999999999999999999999", b"abc", b"", b"[", b"{}",
          b"\xff\xfe", b"0.5", b"2"]


@st.composite
def mutated(draw, original: bytes):
    """``original`` after 1 to 4 edits: a byte changed, a run deleted, inserted or repeated, the
    tail cut, or a token (a run of non-space bytes) replaced by one of :data:`TOKENS`."""
    data = bytearray(original)
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["byte", "delete", "insert", "repeat", "truncate", "token", "token"]))
        pos = draw(st.integers(0, max(len(data) - 1, 0)))
        if kind == "byte" and data:
            data[pos] = draw(st.integers(0, 255))
        elif kind == "delete":
            del data[pos:pos + draw(st.integers(1, 64))]
        elif kind == "insert":
            data[pos:pos] = draw(st.binary(min_size=1, max_size=16))
        elif kind == "repeat":
            data[pos:pos] = data[pos:pos + draw(st.integers(1, 256))]
        elif kind == "truncate":
            del data[pos:]
        elif kind == "token":
            spans = [m.span() for m in re.finditer(rb"[^\s,:\[\]{}]+", bytes(data[:pos + 4096]))]
            if spans:
                a, b = spans[draw(st.integers(0, len(spans) - 1))]
                data[a:b] = draw(st.sampled_from(TOKENS))
    return bytes(data)


def contents(original: bytes):
    """Random bytes, or a mutation of ``original``."""
    return st.one_of(st.binary(max_size=2048), mutated(original))


def reads_or_names(tmp: str, name: str, data: bytes, reader, error: type, check, named=()) -> None:
    """Write ``data`` to ``tmp/name`` and read it: ``check(result)`` holds, or ``error`` names the file
    (or one of the files ``named``, e.g. the image of a ROS map)."""
    path = os.path.join(tmp, name)
    with open(path, "wb") as fh:
        fh.write(data)
    try:
        result = reader(path)
    except error as exc:
        assert any(n in str(exc) for n in (name, *named)), str(exc)
        assert "\n" not in str(exc).strip(), str(exc)
        return
    check(result)


def finite_grid(m) -> None:
    assert isinstance(m, OccupancyGrid) and torch.isfinite(m.grid).all()
    assert ((m.grid >= 0) & (m.grid <= 1)).all()


# --------------------------------------------------------------------------------- CARMEN logs
def intel_head(lines: int = 12) -> bytes:
    from torchsgfp.maps import intel_log

    with gzip.open(intel_log(), "rt") as fh:
        head = [ln for ln in fh if ln.startswith(("FLASER", "ODOM"))][:lines]
    return "".join(head).encode()


CARMEN = intel_head()


def check_scans(scans) -> None:
    assert scans.range.numel() == scans.angle.numel() == len(scans.origin)
    assert torch.isfinite(scans.range).all() and torch.isfinite(scans.origin).all()


@FUZZ
@given(data=contents(CARMEN), packed=st.booleans())
def test_carmen_reader(data, packed):
    with tempfile.TemporaryDirectory() as tmp:
        reads_or_names(tmp, "log.gz" if packed else "log.log", gzip.compress(data) if packed else data,
                       read_carmen, MapFormatError, check_scans)


@FUZZ
@given(data=mutated(gzip.compress(CARMEN)))
def test_carmen_reader_on_damaged_gzip(data):
    with tempfile.TemporaryDirectory() as tmp:
        reads_or_names(tmp, "log.gz", data, read_carmen, MapFormatError, check_scans)


# --------------------------------------------------------------------------------- ROS maps
ROS_YAML = b"image: m.pgm\nresolution: 0.05\norigin: [-1.0, 2.0, 0.3]\nnegate: 0\noccupied_thresh: 0.65\n" \
           b"free_thresh: 0.196\nmode: scale\n"
ROS_PGM = b"P5\n# fuzz\n6 4\n255\n" + bytes(np.random.default_rng(0).integers(0, 256, 24, dtype=np.uint8))


def ros_png() -> bytes:
    from io import BytesIO

    from PIL import Image

    buf = BytesIO()
    Image.fromarray(np.random.default_rng(1).integers(0, 256, (4, 6, 4), dtype=np.uint8), "RGBA").save(buf, "PNG")
    return buf.getvalue()


ROS_PNG = ros_png()


@FUZZ
@given(yaml_bytes=contents(ROS_YAML))
def test_ros_map_yaml(yaml_bytes):
    with tempfile.TemporaryDirectory() as tmp:
        with open(os.path.join(tmp, "m.pgm"), "wb") as fh:
            fh.write(ROS_PGM)
        reads_or_names(tmp, "m.yaml", yaml_bytes, read_ros_map, MapFormatError, finite_grid)


@FUZZ
@given(image=st.one_of(contents(ROS_PGM).map(lambda b: ("m.pgm", b)), contents(ROS_PNG).map(lambda b: ("m.png", b))))
def test_ros_map_image(image):
    name, data = image
    with tempfile.TemporaryDirectory() as tmp:
        with open(os.path.join(tmp, name), "wb") as fh:
            fh.write(data)
        with open(os.path.join(tmp, "m.yaml"), "wb") as fh:
            fh.write(ROS_YAML.replace(b"m.pgm", name.encode()))
        reads_or_names(tmp, "m.yaml", open(os.path.join(tmp, "m.yaml"), "rb").read(), read_ros_map,
                       MapFormatError, finite_grid, named=(name,))


# --------------------------------------------------------------------------------- OctoMap
def check_octomap(data) -> None:
    assert torch.isfinite(data.centres).all() and len(data.sizes) == len(data.occupied) == len(data.centres)


@settings(FUZZ, max_examples=25)
@given(data=st.one_of(st.binary(max_size=2048), mutated(open(data_file("octomap", "geb079.bt"), "rb").read())))
def test_octomap_reader(data):
    with tempfile.TemporaryDirectory() as tmp:
        reads_or_names(tmp, "map.bt", data, read_octomap, MapFormatError, check_octomap)


# --------------------------------------------------------------------------------- saved maps
def saved_map() -> bytes:
    gen = torch.Generator().manual_seed(0)
    points = torch.rand(200, 2, generator=gen) * 2
    m = HilbertMap(resolution=0.5, epochs=1).fit(points, (points[:, 0] > 1).float(), generator=gen)
    with tempfile.TemporaryDirectory() as tmp:
        m.save(os.path.join(tmp, "m.pt"))
        return open(os.path.join(tmp, "m.pt"), "rb").read()


def check_hilbert(m) -> None:
    assert isinstance(m, HilbertMap) and torch.isfinite(m.weight).all()


@FUZZ
@given(data=contents(saved_map()))
def test_saved_map_reader(data):
    with tempfile.TemporaryDirectory() as tmp:
        reads_or_names(tmp, "map.pt", data, HilbertMap.load, MapFormatError, check_hilbert)


# --------------------------------------------------------------------------------- scene files
SCENE = open(os.path.join(REPO, "scenes", "fig1.json"), "rb").read()


@FUZZ
@given(data=contents(SCENE))
def test_scene_reader(data):
    with tempfile.TemporaryDirectory() as tmp:
        reads_or_names(tmp, "scene.json", data, load_scene, MapFormatError, lambda s: None)


# --------------------------------------------------------------------------------- robot YAML
ROBOTS = {name: open(os.path.join(REPO, "robots", name), "rb").read()
          for name in ("disc_base.yaml", "diff_drive_base.yaml")}


@FUZZ
@given(data=st.one_of(st.binary(max_size=2048), *[mutated(v) for v in ROBOTS.values()]))
def test_robot_description_reader(data):
    with tempfile.TemporaryDirectory() as tmp:
        reads_or_names(tmp, "robot.yaml", data, load_robot, RobotDescriptionError,
                       lambda r: isinstance(r, Robot))


# --------------------------------------------------------------------------------- MovingAI
MOVINGAI_MAP = open(data_file("movingai", "arena.map"), "rb").read()
MOVINGAI_SCEN = b"".join(open(data_file("movingai", "arena.map.scen"), "rb").readlines()[:30])


@FUZZ
@given(data=contents(MOVINGAI_MAP))
def test_movingai_map_reader(data):
    with tempfile.TemporaryDirectory() as tmp:
        reads_or_names(tmp, "grid.map", data, read_movingai_map, MapFormatError, finite_grid)


def check_scenarios(s) -> None:
    assert len(s) == len(s.start) == len(s.goal) and torch.isfinite(s.optimal).all() and (s.optimal >= 0).all()


@FUZZ
@given(data=contents(MOVINGAI_SCEN))
def test_movingai_scenario_reader(data):
    with tempfile.TemporaryDirectory() as tmp:
        reads_or_names(tmp, "grid.map.scen", data, read_scenarios, MapFormatError, check_scenarios)


@pytest.mark.parametrize("name", ["log.log", "m.yaml", "map.bt", "map.pt", "scene.json", "grid.map", "grid.map.scen"])
def test_empty_files_are_named(tmp_path, name):
    """The smallest bad input of all, and the one most often met: an empty file."""
    from torchsgfp import load_map

    readers = {"grid.map.scen": read_scenarios}
    path = tmp_path / name
    path.write_bytes(b"")
    with pytest.raises(MapFormatError, match=re.escape(name)):
        readers.get(name, load_map)(str(path))
