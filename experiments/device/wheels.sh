#!/usr/bin/env bash
# Run HERE (a machine with PyPI), in the repository root, before a GPU session's device checks:
# downloads into .whl/ (git-ignored) the wheels of torchsgfp's requirements that the device image
# lacks (it has torch, numpy, scipy, matplotlib, pillow, tqdm, pyyaml, pytest, hypothesis; it
# reaches no network). Then:  run(command="bash experiments/device/checks.sh", carry=[".whl"]).
set -euo pipefail
cd "$(dirname "$0")/../.."
rm -rf .whl && mkdir .whl
platforms=()
for p in manylinux_2_28_x86_64 manylinux_2_27_x86_64 manylinux_2_17_x86_64 manylinux2014_x86_64 manylinux1_x86_64; do
    platforms+=(--platform "$p")
done
# pytorch-kinematics and what it needs beyond the image; trimesh, rtree, pycollada for meshes
for pkg in pytorch-kinematics arm-pytorch-utilities pytorch-seed trimesh rtree pycollada; do
    python3 -m pip download --quiet --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
        "${platforms[@]}" -d .whl "$pkg"
done
ls -1 .whl
