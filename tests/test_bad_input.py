"""Bad input to the library's map constructors and loaders: a specific torchsgfp error naming it."""
import numpy as np
import pytest
import torch

from torchsgfp import HilbertMap, InvalidInputError, MapFormatError, load_map


def small_map() -> HilbertMap:
    gen = torch.Generator().manual_seed(0)
    points = torch.rand(400, 2, generator=gen, dtype=torch.float64) * 4
    labels = (points[:, 0] > 2).double()
    return HilbertMap(resolution=0.5, epochs=2, dtype=torch.float64).fit(points, labels, generator=gen)


@pytest.mark.parametrize("kwargs,message", [
    (dict(epochs=0), r"^epochs must be an integer >= 1, got 0$"),
    (dict(resolution="0.1"), r"^resolution must be a finite real number > 0, got '0.1'$"),
    (dict(lr=float("nan")), r"^lr must be a finite real number > 0, got nan$"),
    (dict(batch_size=2.5), r"^batch_size must be an integer >= 1, got 2.5$"),
    (dict(lengthscale=-1.0), r"^lengthscale must be"),
    (dict(regularisation=-1e-3), r"^regularisation must be a finite real number >= 0"),
])
def test_hilbert_map_refuses_bad_options(kwargs, message):
    with pytest.raises(InvalidInputError, match=message):
        HilbertMap(**kwargs)


def test_hilbert_map_takes_numpy_and_torch_scalars():
    m = HilbertMap(resolution=np.float32(0.25), epochs=np.int64(2), lr=torch.tensor(0.1))
    assert m.config["resolution"] == 0.25 and m.config["epochs"] == 2 and m.config["lr"] == pytest.approx(0.1)
    assert m.config["lengthscale"] == 0.5


def test_seed_out_of_a_generators_range_is_named(tmp_path):
    with pytest.raises(InvalidInputError, match=r"^seed must be an integer in \[0, "):
        HilbertMap.from_carmen(str(tmp_path / "never-read.log"), seed=2**70)


@pytest.mark.parametrize("seed", [2**70, -1, 1.5, "0"])
def test_load_map_refuses_a_seed_before_training(seed):
    with pytest.raises(InvalidInputError, match=r"^seed must be an integer in \[0, "):
        load_map(seed=seed)  # the bundled log: would train (or read the cache) with a good seed


def write_pt(tmp_path, name, obj=None, raw=None):
    path = tmp_path / name
    if raw is not None:
        path.write_bytes(raw)
    else:
        torch.save(obj, path)
    return str(path)


def test_saved_map_loads_and_bad_pt_files_are_named(tmp_path):
    m = small_map()
    good = tmp_path / "good.pt"
    m.save(str(good))
    q = torch.tensor([[1.0, 1.0], [3.0, 3.0]], dtype=torch.float64)
    assert torch.equal(load_map(str(good))(q), m(q))
    data = good.read_bytes()
    cases = {
        write_pt(tmp_path, "bare.pt", torch.zeros(3)): r"bare\.pt: not a saved HilbertMap \(holds a Tensor",
        write_pt(tmp_path, "list.pt", [1, 2]): r"list\.pt: not a saved HilbertMap \(holds a list",
        write_pt(tmp_path, "trunc.pt", raw=data[: len(data) // 2]): r"trunc\.pt: not a readable torch file \(",
        write_pt(tmp_path, "random.pt", raw=np.random.default_rng(0).bytes(3000)): r"random\.pt: not a readable",
        write_pt(tmp_path, "empty.pt", raw=b""): r"empty\.pt: not a readable torch file",
    }
    for path, message in cases.items():
        with pytest.raises(MapFormatError, match=message) as err:
            load_map(path)
        assert "\n" not in str(err.value) and "weights_only" not in str(err.value)


def test_saved_map_with_nan_or_bad_config_is_refused_at_load(tmp_path):
    state = small_map().state_dict()
    nan = dict(state, weight=torch.full_like(state["weight"], float("nan")))
    with pytest.raises(MapFormatError, match=r"nan\.pt: the saved map holds NaN or inf"):
        load_map(write_pt(tmp_path, "nan.pt", nan))
    bad = dict(state, _extra_state=dict(state["_extra_state"], epochs=0))
    with pytest.raises(MapFormatError, match=r"cfg\.pt: not a saved HilbertMap \(epochs must be"):
        load_map(write_pt(tmp_path, "cfg.pt", bad))


def test_robot_description_of_binary_bytes_is_named(tmp_path):
    from torchsgfp import RobotDescriptionError, load_robot

    path = tmp_path / "robot.yaml"
    path.write_bytes(b"type: disc\nradius: 0.2\n\xff\xfe\x00")
    with pytest.raises(RobotDescriptionError, match=r"robot\.yaml: not a text file \(byte 23 is not UTF-8\)"):
        load_robot(path)
