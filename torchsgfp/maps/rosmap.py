"""ROS map_server maps: a YAML file naming a PGM, PNG or other image, read into an :class:`OccupancyGrid`
with the cell values map_server would publish."""
from __future__ import annotations

import math
import os

import numpy as np
import torch
import yaml

from ..errors import MapFormatError
from .grid import OccupancyGrid


def read_pgm(path: str) -> np.ndarray:
    """Read a binary (P5) or ASCII (P2) PGM image -> ``(H, W)`` array of grey levels in ``[0, 1]``."""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise MapFormatError(f"cannot read image {path}: {exc.strerror}") from None
    tokens, pos = [], 0
    while len(tokens) < 4:  # magic, width, height, maxval; '#' starts a comment to end of line
        while pos < len(data) and data[pos:pos + 1].isspace():
            pos += 1
        if pos >= len(data):
            raise MapFormatError(f"{path}: truncated PGM header")
        if data[pos:pos + 1] == b"#":
            pos = data.find(b"\n", pos) + 1 or len(data)
            continue
        end = pos
        while end < len(data) and not data[end:end + 1].isspace():
            end += 1
        tokens.append(data[pos:end])
        pos = end
    magic = tokens[0]
    if magic not in (b"P5", b"P2"):
        raise MapFormatError(f"{path}: not a PGM image (magic {magic[:8]!r})")
    try:
        width, height, maxval = (int(t) for t in tokens[1:])
    except ValueError:
        raise MapFormatError(f"{path}: malformed PGM header") from None
    if width < 1 or height < 1 or not 0 < maxval < 65536:
        raise MapFormatError(f"{path}: bad PGM size {width}x{height} or maxval {maxval}")
    if magic == b"P5":
        dtype = np.dtype(">u2") if maxval > 255 else np.uint8
        body = data[pos + 1:]
        need = width * height * np.dtype(dtype).itemsize
        if len(body) < need:
            raise MapFormatError(f"{path}: truncated PGM data ({len(body)} of {need} bytes)")
        pixels = np.frombuffer(body[:need], dtype=dtype)
    else:
        try:
            pixels = np.array(data[pos:].split(), dtype=np.int64)
        except ValueError:
            raise MapFormatError(f"{path}: malformed ASCII PGM data") from None
        if pixels.size < width * height:
            raise MapFormatError(f"{path}: truncated PGM data ({pixels.size} of {width * height} values)")
        pixels = pixels[: width * height]
    return pixels.reshape(height, width).astype(np.float64) / maxval


def _read_pixels(path: str) -> tuple[np.ndarray, bool]:
    """The image as map_server's image loader (SDL_image) sees it: ``(H, W, C)`` channel values in
    ``[0, 255]`` and whether the last channel is an alpha channel.

    PGM/PNM are read by :func:`read_pgm` (one channel, scaled to 255). Other formats (PNG, BMP, ...)
    go through Pillow: grey images give one channel (16-bit ones scaled to 255), grey + alpha is
    expanded to RGBA, RGB and RGBA are kept. A paletted image gives one channel, the mean of its
    colours (SDL would give the palette indices, which are the grey levels of a grey palette).
    """
    if not os.path.isfile(path):
        raise MapFormatError(f"map image not found: {path}")
    if path.lower().endswith((".pgm", ".pnm")):
        return np.floor(read_pgm(path) * 255.0 + 1e-9)[..., None], False
    from PIL import Image

    try:
        with Image.open(path) as img:
            img.load()
            mode = img.mode
            if mode in ("1", "L"):
                return np.asarray(img, dtype=np.float64)[..., None], False
            if mode.startswith("I"):  # 16- or 32-bit grey
                return np.asarray(img, dtype=np.float64)[..., None] / 257.0, False
            if mode == "LA":
                grey, alpha = np.moveaxis(np.asarray(img, dtype=np.float64), -1, 0)
                return np.stack([grey, grey, grey, alpha], -1), True
            if mode in ("RGB", "RGBA"):
                return np.asarray(img, dtype=np.float64), mode == "RGBA"
            if mode in ("P", "PA"):
                return np.asarray(img.convert("RGB"), dtype=np.float64).mean(-1, keepdims=True), False
            return np.asarray(img.convert("RGB"), dtype=np.float64), False
    except Exception as exc:  # Pillow raises many types for unreadable or truncated images
        raise MapFormatError(f"cannot read image {path}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None


def map_server_values(pixels: np.ndarray, has_alpha: bool, mode: str, negate: bool, occupied_thresh: float,
                      free_thresh: float) -> np.ndarray:
    """ROS map_server's cell values of an image: ``(H, W, C)`` channel values in ``[0, 255]`` ->
    ``(H, W)`` int64 in ``[-1, 255]``, image row order (row 0 the top).

    As map_server (``image_loader.cpp``) computes them: the mean of the colour channels (alpha
    included in ``trinary`` mode, and for images without an alpha channel), ``255 - mean`` when
    ``negate``; ``raw``: that mean, truncated; otherwise ``occ = (255 - mean) / 255`` gives 100
    above ``occupied_thresh``, 0 below ``free_thresh`` and, in between, -1 (``trinary``, or a pixel
    whose last channel is 0 in a multi-channel image) or ``int(1 + 98 * ratio)`` (``scale``, ratio
    the position between the thresholds).
    """
    channels = pixels.shape[-1]
    averaged = channels - 1 if (has_alpha and mode != "trinary") else channels
    mean = pixels[..., :averaged].sum(-1) / averaged
    if negate:
        mean = 255.0 - mean
    if mode == "raw":
        return np.floor(mean).astype(np.int64)
    occ = (255.0 - mean) / 255.0
    alpha = pixels[..., -1] if channels > 1 else np.full(mean.shape, 255.0)
    ratio = (occ - free_thresh) / (occupied_thresh - free_thresh)
    between = np.where((mode == "trinary") | (alpha < 1.0), -1, np.floor(1 + 98 * ratio)).astype(np.int64)
    return np.where(occ > occupied_thresh, 100, np.where(occ < free_thresh, 0, between))


def read_ros_map(yaml_path: str) -> OccupancyGrid:
    """Read a ROS map_server map (``.yaml`` + PGM, PNG or other image) as an :class:`OccupancyGrid`.

    Honours ``resolution``, ``origin`` (x, y, yaw: the pose of the lower-left pixel's corner; the
    grid is rotated by yaw about it), ``negate``, ``occupied_thresh``, ``free_thresh`` and ``mode``
    (``trinary``, the default; ``scale``; ``raw``). Cells get the values map_server would publish
    (:func:`map_server_values`), read as probabilities: a value in ``[0, 100]`` is ``value / 100``
    (trinary: free 0, occupied 1), anything else (-1, or a raw value above 100) unknown, 0.5.

    Raises:
        MapFormatError: naming the file, for a missing or malformed YAML or image, or bad values.
    """
    if not os.path.isfile(yaml_path):
        raise MapFormatError(f"map file not found: {yaml_path}")
    try:
        with open(yaml_path, "rb") as fh:
            meta = yaml.safe_load(fh.read().decode("utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise MapFormatError(f"{yaml_path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(meta, dict):
        raise MapFormatError(f"{yaml_path}: expected a YAML mapping of map_server keys")
    missing = [k for k in ("image", "resolution", "origin") if k not in meta]
    if missing:
        raise MapFormatError(f"{yaml_path}: missing key(s) {', '.join(missing)}")
    try:
        resolution = float(meta["resolution"])
        ox, oy, yaw = (float(v) for v in meta["origin"])
        negate = int(meta.get("negate", 0))
        occ_t = float(meta.get("occupied_thresh", 0.65))
        free_t = float(meta.get("free_thresh", 0.196))
    except (TypeError, ValueError, OverflowError):
        raise MapFormatError(f"{yaml_path}: resolution, origin [x, y, yaw], negate and thresholds "
                             "must be numbers") from None
    mode = str(meta.get("mode", "trinary"))
    if not all(math.isfinite(v) for v in (resolution, ox, oy, yaw)) or not resolution > 0:
        raise MapFormatError(f"{yaml_path}: need a finite resolution > 0 and a finite origin [x, y, yaw]")
    if not 0 <= free_t < occ_t <= 1:
        raise MapFormatError(f"{yaml_path}: need 0 <= free_thresh < occupied_thresh <= 1")
    if mode not in ("trinary", "scale", "raw"):
        raise MapFormatError(f"{yaml_path}: unknown mode {mode!r}")
    if not isinstance(meta["image"], str):
        raise MapFormatError(f"{yaml_path}: image must be a file name, got {meta['image']!r}")
    image = os.path.join(os.path.dirname(os.path.abspath(yaml_path)), meta["image"])
    pixels, has_alpha = _read_pixels(image)
    if min(pixels.shape[:2]) < 2:
        raise MapFormatError(f"{image}: a map needs at least 2 x 2 pixels, got {pixels.shape[1]} x {pixels.shape[0]}")
    value = map_server_values(pixels, has_alpha, mode, bool(negate), occ_t, free_t)
    prob = np.where((value >= 0) & (value <= 100), value / 100.0, 0.5)
    grid = torch.from_numpy(np.ascontiguousarray(prob[::-1]))  # image row 0 is the top (largest y)
    return OccupancyGrid(grid, resolution, origin=[ox, oy], yaw=yaw)
