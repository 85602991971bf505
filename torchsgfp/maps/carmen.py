"""CARMEN laser logs (``FLASER``, ``ROBOTLASER1``; plain or gzipped) and labelled training points."""
from __future__ import annotations

import gzip
import math
import os
import zlib
from dataclasses import dataclass

import torch

from ..errors import InvalidInputError, MapFormatError


@dataclass
class LaserScans:
    """Laser beams of a log, flattened: ``R`` beams from ``S`` scans.

    ``origin (R, 2)`` sensor position (m), ``angle (R,)`` world beam direction (rad),
    ``range (R,)`` reading (m), ``hit (R,)`` false for no-returns (reading at max range),
    ``scan (R,)`` index of the scan each beam belongs to. float64 tensors.
    """

    origin: torch.Tensor
    angle: torch.Tensor
    range: torch.Tensor
    hit: torch.Tensor
    scan: torch.Tensor
    max_range: float

    @property
    def num_scans(self) -> int:
        return int(self.scan.max()) + 1 if self.scan.numel() else 0

    @property
    def usable_range(self) -> float:
        """The farthest reading that returned (m): how far this sensor saw in this log (0 if none did)."""
        hits = self.range[self.hit]
        return float(hits.max()) if hits.numel() else 0.0

    def endpoints(self) -> torch.Tensor:
        """End points of the beams that hit something, ``(H, 2)`` metres."""
        r, a, o = self.range[self.hit], self.angle[self.hit], self.origin[self.hit]
        return o + r[:, None] * torch.stack([a.cos(), a.sin()], -1)

    def select(self, scans: torch.Tensor) -> "LaserScans":
        """The beams of the scans whose indices are in ``scans`` (1-D long tensor)."""
        keep = torch.isin(self.scan, scans)
        return LaserScans(self.origin[keep], self.angle[keep], self.range[keep], self.hit[keep],
                          self.scan[keep], self.max_range)


def _open_text(path: str):
    if not os.path.isfile(path):
        raise MapFormatError(f"log file not found: {path}")
    with open(path, "rb") as fh:
        gz = fh.read(2) == b"\x1f\x8b"
    return gzip.open(path, "rt", errors="replace") if gz else open(path, "r", errors="replace")


def _parse_line(fields: list[str], fov: float):
    """One laser line -> (ranges, start angle, resolution, pose (x, y, theta), declared max range)."""
    kind = fields[0]
    if kind == "FLASER":
        n = int(fields[1])
        ranges = [float(v) for v in fields[2:2 + n]]
        x, y, th = (float(v) for v in fields[2 + n:5 + n])
        if len(ranges) != n:
            raise ValueError("fewer readings than announced")
        return ranges, -fov / 2, fov / n, (x, y, th), None
    # ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode n r... m rem... lx ly lth ...
    start, res, max_range = float(fields[2]), float(fields[4]), float(fields[5])
    n = int(fields[8])
    ranges = [float(v) for v in fields[9:9 + n]]
    m = int(fields[9 + n])
    at = 10 + n + m
    x, y, th = (float(v) for v in fields[at:at + 3])
    if len(ranges) != n:
        raise ValueError("fewer readings than announced")
    return ranges, start, res, (x, y, th), max_range


def read_carmen(path: str, max_range: float | None = None, fov: float = math.pi) -> LaserScans:
    """Read the laser scans of a CARMEN log (``FLASER`` and ``ROBOTLASER1`` lines).

    Args:
        path: log file, plain text or gzipped.
        max_range: readings at or beyond this (m) are no-returns: free space along the beam, no end
            point. ``None``: ``ROBOTLASER1``'s declared maximum; for ``FLASER`` the largest reading of
            the log when it recurs (a sensor's no-return code), else no beam is a no-return.
        fov: field of view of ``FLASER`` scans (rad), centred on the heading; beams are ``fov / n`` apart.

    Raises:
        MapFormatError: missing, empty, truncated or malformed file, or no laser lines.
    """
    origins, angles, ranges, scans, declared = [], [], [], [], []
    try:
        with _open_text(path) as fh:
            for lineno, line in enumerate(fh, 1):
                fields = line.split()
                if not fields or fields[0] not in ("FLASER", "ROBOTLASER1"):
                    continue
                try:
                    r, start, res, (x, y, th), mr = _parse_line(fields, fov)
                except (ValueError, IndexError) as exc:
                    raise MapFormatError(f"{path}: line {lineno}: malformed {fields[0]} line ({exc})") from None
                values = [x, y, th, start, res] + r
                if not all(math.isfinite(v) for v in values):
                    raise MapFormatError(f"{path}: line {lineno}: non-finite value in {fields[0]} line")
                k = len(scans)
                scans.append(torch.full((len(r),), k, dtype=torch.long))
                ranges.append(torch.tensor(r, dtype=torch.float64))
                angles.append(th + start + res * torch.arange(len(r), dtype=torch.float64))
                origins.append(torch.tensor([[x, y]], dtype=torch.float64).expand(len(r), 2))
                declared.append(mr)
    except (OSError, EOFError, UnicodeDecodeError, zlib.error) as exc:  # zlib: damaged gzip data
        raise MapFormatError(f"{path}: cannot read log ({exc})") from None
    if not scans:
        raise MapFormatError(f"{path}: no FLASER or ROBOTLASER1 lines in log")
    rng = torch.cat(ranges)
    if max_range is None:
        if all(d is not None for d in declared):
            max_range = min(declared)
        else:
            top = float(rng.max())
            recurring = int((rng >= top - 0.05).sum()) >= max(10, rng.numel() // 1000)
            max_range = top - 0.05 if recurring else math.inf
    hit = (rng < max_range) & (rng > 0)
    return LaserScans(torch.cat(origins), torch.cat(angles), rng, hit, torch.cat(scans), float(max_range))


def training_points(
    scans: LaserScans,
    free_spacing: float = 0.4,
    hit_margin: float = 0.1,
    max_free_range: float | None = None,
    generator: torch.Generator | None = None,
    near_range: float = 5.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Label a log's beams for a Hilbert map: end points occupied (1), points along beams free (0).

    Free points cover the whole beam: up to ``hit_margin`` before the end point, and for
    no-returns up to the usable range ``max_free_range`` (default: read from the log,
    :attr:`LaserScans.usable_range`, the farthest reading that returned; a no-return says nothing
    was hit within the range the sensor is seen to reach). Longer beams are cut there too. They are stratified (one drawn
    uniformly in each interval): intervals of ``free_spacing`` metres up to ``near_range``, then
    growing in proportion to the range (``r_{k+1} = r_k (1 + free_spacing / near_range)``), so a
    beam of range ``R`` gets about ``near_range / free_spacing * (1 + ln(R / near_range))`` points
    (48 for 80 m at the defaults): training stays linear in the number of beams.

    Returns:
        points ``(N, 2)`` metres, labels ``(N,)`` in {0, 1}; float64.
    """
    if free_spacing <= 0 or hit_margin < 0 or near_range <= 0 or (max_free_range is not None and max_free_range <= 0):
        raise InvalidInputError("free_spacing, near_range and max_free_range must be > 0, hit_margin >= 0")
    usable = scans.usable_range if max_free_range is None else float(max_free_range)
    occupied = scans.endpoints()
    reach = torch.where(scans.hit, scans.range - hit_margin, scans.range).clamp(min=0, max=usable)
    slots = _slot_of_range(reach, free_spacing, near_range)
    count = torch.floor(slots).long()
    beam = torch.repeat_interleave(torch.arange(len(count)), count)
    first = torch.cumsum(count, 0) - count
    slot = torch.arange(len(beam)) - first[beam]
    jitter = torch.rand(len(beam), generator=generator, dtype=torch.float64)
    dist = _range_of_slot(slot + jitter, free_spacing, near_range)
    a = scans.angle[beam]
    free = scans.origin[beam] + dist[:, None] * torch.stack([a.cos(), a.sin()], -1)
    points = torch.cat([occupied, free])
    labels = torch.cat([torch.ones(len(occupied), dtype=torch.float64), torch.zeros(len(free), dtype=torch.float64)])
    return points, labels


def _range_of_slot(u: torch.Tensor, spacing: float, near: float) -> torch.Tensor:
    """Range (m) at stratification coordinate ``u``: ``u * spacing`` up to ``near``, then geometric."""
    n0 = near / spacing
    return torch.where(u <= n0, u * spacing, near * torch.exp((u - n0) * math.log1p(spacing / near)))


def _slot_of_range(r: torch.Tensor, spacing: float, near: float) -> torch.Tensor:
    """Inverse of :func:`_range_of_slot`."""
    n0 = near / spacing
    return torch.where(r <= near, r / spacing, n0 + torch.log(r.clamp(min=near) / near) / math.log1p(spacing / near))
