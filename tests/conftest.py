import os

import pytest
import torch

import torchsgfp

# the real data sets the tests read: the repository's data/ (one PROVENANCE.md per folder)
DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "data")


@pytest.fixture(scope="session")
def intel_map():
    """The bundled Intel Research Lab map: a Hilbert map and the log's observed space
    (:class:`~torchsgfp.maps.ObservedMap`; trained once, then read from the cache)."""
    return torchsgfp.load_map()


@pytest.fixture
def generator():
    return torch.Generator().manual_seed(1234)


def data_file(*parts: str) -> str:
    """Path of a file under the repository's ``data/``, e.g. ``data_file("octomap", "geb079.bt")``."""
    path = os.path.normpath(os.path.join(DATA, *parts))
    if not os.path.isfile(path):
        pytest.fail(f"data file missing: {path}")
    return path


@pytest.fixture(scope="session")
def intel_poses(intel_map):
    """Robot positions along the Intel log's trajectory where a 0.2 m disc reads at most 0.3: ``(P, 2)``.

    Every pair of them is joined by free space (the robot drove from one to the other).
    """
    scans = torchsgfp.read_carmen(torchsgfp.maps.datasets.intel_log())
    poses = scans.origin[torch.unique_consecutive(scans.scan, return_counts=True)[1].cumsum(0) - 1].float()
    robot = torchsgfp.DiscRobot(0.2)
    with torch.no_grad():
        return poses[intel_map.occupancy(robot(poses)).amax(-1) <= 0.3]
