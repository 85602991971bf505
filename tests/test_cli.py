import json
import re

import numpy as np
import pytest
import torch

from conftest import data_file
from torchsgfp import HilbertMap
from torchsgfp.cli import main
from torchsgfp.maps import intel_log


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_default_plan_writes_json_and_png(tmp_path, capsys, intel_map):
    code, out, err = run(capsys, "plan", "--out-dir", str(tmp_path), "--quiet")
    assert code == 0, err
    record = json.loads((tmp_path / "plan.json").read_text())
    for key in ("success", "path", "radius", "max_occupancy", "length", "samples", "iterations", "time_s"):
        assert key in record
    assert record["success"] is True and record["status"] == "SUCCESS" and record["max_occupancy"] <= 0.45
    assert set(record["timings"]) == {"validation", "route", "optimisation", "checks"}
    assert len(record["path"]) >= 200 and record["radius"] == 0.2
    assert record["path"][0] == pytest.approx([-2.0, -0.5], abs=1e-4)
    assert record["path"][-1] == pytest.approx([12.0, -8.0], abs=1e-4)
    assert (tmp_path / "plan.png").read_bytes()[:4] == b"\x89PNG"
    assert out == ""


def test_no_picture_writes_the_record_only(tmp_path, capsys, intel_map):
    code, out, err = run(capsys, "plan", "--out-dir", str(tmp_path), "--no-picture")
    assert code == 0, err
    assert json.loads((tmp_path / "plan.json").read_text())["success"] is True
    assert not (tmp_path / "plan.png").exists()
    assert out.splitlines()[-1].strip() == f"wrote {tmp_path / 'plan.json'}"


def test_summary_is_printed_unless_quiet(tmp_path, capsys, intel_map):
    code, out, _ = run(capsys, "plan", "--out-dir", str(tmp_path), "--start", "5", "0.5", "--goal", "12", "-8")
    assert code == 0 and "safe path found" in out and "max occupancy" in out


def test_no_safe_path_exits_1(tmp_path, capsys, intel_map):
    code, out, _ = run(capsys, "plan", "--out-dir", str(tmp_path), "--offset", "line", "--max-iterations", "3")
    assert code == 1 and "NO SAFE PATH (ITERATION_LIMIT)" in out
    record = json.loads((tmp_path / "plan.json").read_text())
    assert record["success"] is False and record["status"] == "ITERATION_LIMIT"
    assert record["reason"].startswith("stopped at the iteration limit (3)")


@pytest.mark.parametrize("argv,match", [
    (["plan", "--start", "100", "100"], "start .* outside the map"),
    (["plan", "--goal", "3", "-3"], "goal .* not safe"),
    (["plan", "--start", "1"], "--start needs 2 numbers"),
    (["plan", "--start", "nan", "0"], "start contains NaN"),
    (["plan", "--map", "/does/not/exist.log"], "not found"),
    (["plan", "--radius", "-1"], "radius"),
    (["plan", "--device", "cuda:7"], "--device"),
    (["plan", "--robot", "/does/not/exist.yaml"], "exist.yaml"),
    (["plan", "--start", "x", "y"], "invalid float"),
    (["frobnicate"], "invalid choice"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, intel_map, argv, match):
    code, out, err = run(capsys, *argv, "--out-dir", str(tmp_path)) if argv[0] == "plan" else run(capsys, *argv)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert re.search(match, err), err


def test_malformed_map_files_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.log"
    bad.write_text("FLASER 180 1 2 3\n")
    code, _, err = run(capsys, "plan", "--map", str(bad), "--out-dir", str(tmp_path))
    assert code == 2 and "malformed" in err
    yaml = tmp_path / "m.yaml"
    yaml.write_text("image: missing.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n")
    code, _, err = run(capsys, "plan", "--map", str(yaml), "--out-dir", str(tmp_path))
    assert code == 2 and "missing.pgm" in err


def test_map_command_trains_saves_and_renders(tmp_path, capsys):
    import gzip

    lines = [ln for ln in gzip.open(intel_log(), "rt") if ln.startswith("FLASER")][:60]
    log = tmp_path / "small.log"
    log.write_text("".join(lines))
    code, out, err = run(capsys, "map", str(log), "--out", str(tmp_path / "m.pt"), "--quiet")
    assert code == 0, err
    m = HilbertMap.load(str(tmp_path / "m.pt"))
    assert m(torch.tensor([[500.0, 500.0]])).item() == pytest.approx(0.5)
    assert (tmp_path / "m.png").read_bytes()[:4] == b"\x89PNG"
    # in these scans the robot drove from (0.6, 0) east to (13, -7.6): plan along its own track
    code, _, err = run(capsys, "plan", "--map", str(tmp_path / "m.pt"), "--start", "2.0", "-0.3", "--goal", "12.98",
                       "-7.6", "--out-dir", str(tmp_path), "--quiet")
    assert code == 0, err


@pytest.mark.parametrize("argv,match", [
    (["plan", "--seed", "99999999999999999999999"], r"--seed must be an integer in \[0, 18446744073709551615\]"),
    (["plan", "--seed", "-1"], r"--seed must be an integer"),
    (["plan", "--device", "meta"], r"--device meta: not available"),
    (["plan", "--device", "nonsense"], r"--device nonsense: not available"),
    (["plan", "--p-safe", "1.5"], r"--p-safe must be a finite real number in \(0, 1\), got 1.5"),
    (["plan", "--p-safe", "nan"], r"--p-safe must be .* got nan"),
    (["plan", "--max-iterations", "0"], r"--max-iterations must be an integer >= 1, got 0"),
    (["plan", "--lr", "-1e-3"], r"--lr must be a finite real number > 0, got -0.001"),
    (["plan", "--lengthscale", "inf"], r"--lengthscale must be a finite real number > 0, got inf"),
    (["plan", "--radius", "-inf"], r"--radius must be a finite real number >= 0, got -inf"),
])
def test_bad_numbers_and_devices_exit_2_naming_the_flag(tmp_path, capsys, argv, match):
    code, _, err = run(capsys, *argv, "--out-dir", str(tmp_path))
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert re.search(match, err), err
    assert not (tmp_path / "plan.json").exists()


def test_negative_numbers_in_exponent_form_are_values_not_options(tmp_path, capsys, intel_map):
    code, _, err = run(capsys, "plan", "--start", "-2e0", "-5e-1", "--goal", "1.2E1", "-8", "--out-dir", str(tmp_path),
                       "--quiet")
    assert code == 0, err
    record = json.loads((tmp_path / "plan.json").read_text())
    assert record["start"] == [-2.0, -0.5] and record["goal"] == [12.0, -8.0]


def pt_files(tmp_path, intel_map):
    """Bad ``.pt`` maps: a bare tensor, random bytes, a truncated saved map, a saved map of NaN."""
    good = tmp_path / "good.pt"
    intel_map.save(str(good))
    data = good.read_bytes()
    (tmp_path / "random.pt").write_bytes(np.random.default_rng(1).bytes(4096))
    (tmp_path / "truncated.pt").write_bytes(data[: len(data) // 3])
    torch.save(torch.zeros(4), tmp_path / "tensor.pt")
    state = intel_map.hilbert.state_dict()
    torch.save(dict(state, weight=torch.full_like(state["weight"], float("nan"))), tmp_path / "nan.pt")
    return {"tensor.pt": "not a saved HilbertMap", "random.pt": "not a readable torch file",
            "truncated.pt": "not a readable torch file", "nan.pt": "the saved map holds NaN or inf"}


def test_bad_saved_maps_exit_2_with_one_line_naming_the_file(tmp_path, capsys, intel_map):
    for name, match in pt_files(tmp_path, intel_map).items():
        code, _, err = run(capsys, "plan", "--map", str(tmp_path / name), "--out-dir", str(tmp_path), "--quiet")
        assert code == 2, (name, err)
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err and "weights_only" not in err
        assert f"{name}: {match}" in err, err


def test_bad_robot_files_exit_2_with_one_line_naming_the_file(tmp_path, capsys, intel_map):
    rng = np.random.default_rng(2)
    (tmp_path / "random.yaml").write_bytes(rng.bytes(600))
    (tmp_path / "random.urdf").write_bytes(rng.bytes(600))
    (tmp_path / "nolinks.urdf").write_text('<?xml version="1.0"?>\n<robot name="empty"></robot>\n')
    for urdf in ("random.urdf", "nolinks.urdf"):
        (tmp_path / f"uses-{urdf}.yaml").write_text(f"type: urdf\nurdf: {urdf}\n")
    cases = {"random.yaml": "random.yaml: ", "uses-random.urdf.yaml": "random.urdf: malformed URDF",
             "uses-nolinks.urdf.yaml": "nolinks.urdf: malformed URDF", "random.urdf": "a URDF is not a robot description"}
    for name, match in cases.items():
        code, _, err = run(capsys, "plan", "--robot", str(tmp_path / name), "--start", *["0"] * 7, "--goal",
                           *["0"] * 7, "--out-dir", str(tmp_path), "--quiet")
        assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, (name, err)
        assert match in err and "Error:" not in err.split("error:", 1)[1], (name, err)


def test_map_command_refuses_a_folder_as_out_before_training(tmp_path, capsys):
    code, _, err = run(capsys, "map", intel_log(), "--out", str(tmp_path), "--quiet")
    assert code == 2 and f"--out {tmp_path} is a folder" in err
    code, _, err = run(capsys, "map", intel_log(), "--out", str(tmp_path / "m.pt"), "--seed", str(2**64))
    assert code == 2 and "--seed must be an integer" in err
    assert list(tmp_path.iterdir()) == []


def test_movingai_map_plans_on_the_command_line(tmp_path, capsys):
    arena = data_file("movingai", "arena.map")
    # cells (1, 11) and (20, 30) at the reader's 0.1 m a cell
    code, _, err = run(capsys, "plan", "--map", arena, "--start", "0.15", "1.15", "--goal", "2.05", "3.05",
                       "--radius", "0.03", "--out-dir", str(tmp_path), "--quiet")
    assert code == 0, err
    record = json.loads((tmp_path / "plan.json").read_text())
    assert record["success"] and record["path"][-1] == pytest.approx([2.05, 3.05], abs=1e-4)
    # the straight line is 2.687 m long, and no path can be shorter
    assert 2.687 <= record["length"] < 4.0


def test_map_resolution_scales_a_movingai_grid(tmp_path, capsys):
    arena = data_file("movingai", "arena.map")
    # cells (1, 11) and (20, 30) at 1 m a cell (MovingAI's own units)
    code, _, err = run(capsys, "plan", "--map", arena, "--map-resolution", "1", "--start", "1.5", "11.5",
                       "--goal", "20.5", "30.5", "--radius", "0.3", "--out-dir", str(tmp_path), "--quiet")
    assert code == 0, err
    record = json.loads((tmp_path / "plan.json").read_text())
    assert record["success"] and record["path"][-1] == pytest.approx([20.5, 30.5], abs=1e-3)
    assert 26.87 <= record["length"] < 40.0  # the straight line is 26.87 m long


@pytest.mark.parametrize("value, match", [
    ("0", r"--map-resolution must be a finite real number > 0, got 0"),
    ("-0.1", r"--map-resolution must be a finite real number > 0, got -0.1"),
    ("nan", r"--map-resolution must be .* got nan"),
    ("inf", r"--map-resolution must be a finite real number > 0, got inf"),
])
def test_bad_map_resolution_exits_2_naming_the_flag(tmp_path, capsys, value, match):
    arena = data_file("movingai", "arena.map")
    code, _, err = run(capsys, "plan", "--map", arena, "--map-resolution", value, "--out-dir", str(tmp_path))
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert re.search(match, err), err


def test_map_resolution_is_refused_for_maps_that_are_not_movingai_grids(tmp_path, capsys):
    code, _, err = run(capsys, "plan", "--map-resolution", "0.05", "--out-dir", str(tmp_path))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "--map-resolution applies to MovingAI .map grids only, not to --map (the bundled Intel log)" in err
    code, _, err = run(capsys, "plan", "--map", intel_log(), "--map-resolution", "0.05", "--out-dir", str(tmp_path))
    assert code == 2 and f"not to --map {intel_log()}" in err
    assert not (tmp_path / "plan.json").exists()
