"""A quick picture of a 2D plan drawn with Pillow alone: the command line's ``plan.png``.

Matplotlib takes about half a second to import before it draws anything; this picture costs the
map's raster and a few milliseconds of drawing. It shows what :func:`torchsgfp.viz.plot_plan`
shows (map, path, footprints, accepted and rejected samples, start, goal, verdict) with a scale
bar and the corners' coordinates in place of axes; use :mod:`torchsgfp.viz` for a figure to edit.
"""
from __future__ import annotations

import math

import torch

from .maps.base import OccupancyMap
from .result import PlanResult
from .robots.base import Robot

BLUE, ORANGE, GREEN, RED, PURPLE = (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189)
SUPERSAMPLE = 3  # lines are drawn this many times finer, then the picture shrunk: smooth edges


def occupancy_raster(occupancy_map: OccupancyMap, region: torch.Tensor, cells: int) -> torch.Tensor:
    """``P(occupied)`` at the centres of square cells over ``region (2, 2)`` metres, ``cells`` along its
    longer side -> ``(H, W)`` float64 on the CPU, row 0 at the region's lower y."""
    b = region.detach().double().cpu()
    cell = float((b[1] - b[0]).max()) / cells
    xs, ys = (torch.arange(float(b[0, i]) + cell / 2, float(b[1, i]), cell, dtype=torch.float64) for i in range(2))
    grid = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), -1)  # (H, W, 2)
    like = occupancy_map.bounds()
    with torch.no_grad():
        occ = occupancy_map(grid.to(device=like.device, dtype=like.dtype if like.is_floating_point() else torch.float64))
    return occ.detach().double().cpu()


def plan_title(result: PlanResult, b: int = 0, unit: str = "m") -> str:
    """``safe: max occupancy 0.110 (p_safe 0.45), length 19.49 m, 60 samples`` for path ``b``."""
    state = "safe" if bool(result.success[b]) else "NOT SAFE"
    return (f"{state}: max occupancy {float(result.max_occupancy[b]):.3f} (p_safe {result.p_safe}), "
            f"length {float(result.length[b]):.2f} {unit}, {int(result.samples[b])} samples")


def sketch_plan(result: PlanResult, occupancy_map: OccupancyMap, robot: Robot, b: int = 0, margin: float = 2.0,
                footprints: int = 12, width: int = 800, cells: int = 400):
    """Path ``b`` of a 2D plan over the map around it (``margin`` metres), as a :class:`PIL.Image.Image`
    about ``width`` pixels wide: the map's ``P(occupied)`` (white free, black occupied, grey unknown;
    read on ``cells`` square cells along the longer side), the path, the robot's body points at
    ``footprints`` places, the accepted and rejected samples, start (dot) and goal (diamond), the
    verdict above and a scale bar and the corners' coordinates below. Save it with ``.save(path)``."""
    from PIL import Image, ImageDraw, ImageFont

    wp = result.waypoints[b].detach().cpu().double()
    xy = wp[:, :2]
    bounds = occupancy_map.bounds().detach().cpu().double()
    lo, hi = torch.maximum(xy.amin(0) - margin, bounds[0]), torch.minimum(xy.amax(0) + margin, bounds[1])
    occ = occupancy_raster(occupancy_map, torch.stack([lo, hi]), cells).flip(0)  # row 0 at the top
    grey = ((1 - occ.clamp(0, 1)) * 255).round().to(torch.uint8).numpy()
    scale = width / float(hi[0] - lo[0])  # pixels per metre
    size = (width, max(1, round(float(hi[1] - lo[1]) * scale)))
    s = SUPERSAMPLE
    canvas = Image.fromarray(grey).convert("RGB").resize((size[0] * s, size[1] * s), Image.BILINEAR)
    draw = ImageDraw.Draw(canvas)

    def px(points: torch.Tensor) -> list[tuple[float, float]]:
        """Canvas pixels of world points ``(n, 2)``."""
        p = points.detach().cpu().double()
        return list(zip(((p[:, 0] - lo[0]) * scale * s).tolist(), ((hi[1] - p[:, 1]) * scale * s).tolist()))

    if result.accepted:
        for pts, colour in ((result.accepted[b], GREEN), (result.rejected[b], RED)):
            for x, y in px(pts[:, :2]):
                draw.ellipse((x - 1.5 * s, y - 1.5 * s, x + 1.5 * s, y + 1.5 * s), fill=colour)
    draw.line(px(xy), fill=BLUE, width=3 * s, joint="curve")
    pick = torch.linspace(0, len(wp) - 1, footprints).round().long()
    with torch.no_grad():
        body = robot(result.waypoints[b][pick].to(robot.dtype))  # (F, U, 2)
    for pts in body:
        if len(pts) > 2:
            rim = px(pts[1:])
            draw.line(rim + rim[:1], fill=ORANGE, width=s)
    (x0, y0), (x1, y1) = px(xy[[0, -1]])
    r = 6 * s
    draw.ellipse((x0 - r, y0 - r, x0 + r, y0 + r), fill=BLUE)
    draw.polygon([(x1, y1 - 1.5 * r), (x1 + r, y1), (x1, y1 + 1.5 * r), (x1 - r, y1)], fill=PURPLE)
    picture = canvas.resize(size, Image.LANCZOS)

    font = ImageFont.load_default(size=14)
    line = 20
    bar = 10 ** math.floor(math.log10(float(hi[0] - lo[0]) / 4))  # metres: a round length under a quarter
    bar *= 5 if bar * 5 * scale < width / 4 else 2 if bar * 2 * scale < width / 4 else 1
    legend = "path (blue), footprints (orange), accepted (green) and rejected (red) samples, start (dot), goal (diamond)"
    corners = (f"x {float(lo[0]):.1f} to {float(hi[0]):.1f} m, y {float(lo[1]):.1f} to {float(hi[1]):.1f} m; "
               f"P(occupied) white 0 to black 1")
    out = Image.new("RGB", (size[0], size[1] + 3 * line + 8), "white")
    out.paste(picture, (0, line))
    text = ImageDraw.Draw(out)
    text.text((4, 2), plan_title(result, b), fill="black", font=font)
    below = size[1] + line + 4
    text.line((4, below + 7, 4 + bar * scale, below + 7), fill="black", width=3)
    text.text((10 + bar * scale, below), f"{bar:g} m   {corners}", fill="black", font=font)
    text.text((4, below + line), legend, fill="black", font=font)
    return out
