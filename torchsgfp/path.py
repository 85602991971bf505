"""Paths as kernel-feature models: ``xi(t) = xi0(t) + xib(t) + W^T phi(t)``, ``t in [0, 1]``."""
from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from .errors import InvalidInputError
from .features import FeatureMap, FourierFeatures, NystroemFeatures
from .linalg import spd_solve
from .validate import check_points

TIME_FEATURES = ("fourier", "nystroem")


def time_features(kind: str = "nystroem", num_features: int = 64, lengthscale: float = 0.05,
                  generator: torch.Generator | None = None, dtype: torch.dtype | None = None) -> FeatureMap:
    """Features on path time ``t in [0, 1]``: ``"fourier"`` (RFF) or ``"nystroem"`` (centres on a grid).

    ``lengthscale`` is in units of path time; ``M = num_features``.
    """
    dtype = dtype or torch.get_default_dtype()
    if kind == "fourier":
        return FourierFeatures(1, num_features, lengthscale, generator, dtype)
    if kind == "nystroem":
        centres = torch.linspace(-lengthscale, 1 + lengthscale, num_features, dtype=dtype).unsqueeze(-1)
        return NystroemFeatures(centres, lengthscale)
    raise InvalidInputError(f"time features must be one of {TIME_FEATURES}, got {kind!r}")


def _solve(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``a^-1 b`` for the path's small ``(..., M, M)`` Gram systems, in float64 where the device has it.

    They are ill-conditioned (``1e5`` for a ridge of ``1e-4``): in float32 a batched solve and a
    single one differ by ``1e-3``, which would make a path depend on its batch.
    """
    wide = torch.float64 if a.device.type != "mps" else a.dtype
    return torch.linalg.solve(a.to(wide), b.to(wide)).to(b.dtype)


OFFSET_POINTS = 256  # an offset polyline is fitted at this many points, equally spaced along it


def resample_by_arc_length(waypoints: torch.Tensor, num: int) -> torch.Tensor:
    """Polylines ``(B, K, D)`` -> ``(B, num, D)`` equally spaced along their length, same ends: the
    one arc-length resampler (offsets, warm starts, arm routes, datasets; a single polyline is
    ``waypoints[None]``).

    Differentiable in ``waypoints`` (piecewise linear); a polyline of zero length stays where it is.
    """
    seg = (waypoints[:, 1:] - waypoints[:, :-1]).norm(dim=-1)  # (B, K-1)
    s = torch.cat([torch.zeros_like(seg[:, :1]), seg.cumsum(1)], 1)  # (B, K)
    target = torch.linspace(0, 1, num, dtype=s.dtype, device=s.device) * s[:, -1:]
    i = (torch.searchsorted(s.detach().contiguous(), target.detach().contiguous(), right=True) - 1).clamp(0, seg.shape[1] - 1)
    f = ((target - s.gather(1, i)) / seg.gather(1, i).clamp_min(torch.finfo(seg.dtype).tiny)).clamp(0, 1).unsqueeze(-1)
    idx = i.unsqueeze(-1).expand(-1, -1, waypoints.shape[-1])
    out = (1 - f) * waypoints.gather(1, idx) + f * waypoints.gather(1, idx + 1)
    return torch.cat([waypoints[:, :1], out[:, 1:-1], waypoints[:, -1:]], 1)


class KernelPath(nn.Module):
    """A batch of ``B`` paths in a ``D``-dimensional configuration space.

    ``xi(t) = line(t) + phi(t)^T (W0 + W) + phib(t)^T Wb``:

    - ``line`` joins start and goal; ``W0 (B, M, D)`` (buffer) fits the offset path, e.g. a crude
      planner's answer (:meth:`fit_offset`); together they are the paper's ``xi0``.
    - ``W (B, M, D)`` is the only parameter: what an optimiser updates.
    - ``Wb (B, 2, D)`` (buffer) on two boundary features at ``t = 0`` and ``t = 1`` is the paper's
      ``xib``; :meth:`fix_boundary` solves for it so that ``xi(0) = start`` and ``xi(1) = goal``
      exactly.

    Paths of one batch may use different time features (``scales``): a long route needs more
    features per unit of path time than a short one. Path ``b`` uses ``feature_maps[scale[b]]``; its
    weights beyond that map's ``M_b`` features are zero and stay zero (their features are zero), so
    a path's values do not depend on the other paths of its batch. Queries and updates cost O(M),
    whatever the number of samples seen.

    Args:
        start, goal: ``(B, D)`` (or ``(D,)`` for one path).
        features: time features ``phi`` (``dim == 1``), or a sequence of them (the scales);
            default :func:`time_features`.
        scale: ``(B,)`` integer: which of ``features`` each path uses (default 0 for all).
    """

    def __init__(self, start: torch.Tensor, goal: torch.Tensor,
                 features: FeatureMap | Sequence[FeatureMap] | None = None, scale: torch.Tensor | None = None):
        super().__init__()
        start, goal = torch.atleast_2d(start), torch.atleast_2d(goal)
        check_points(start, start.shape[-1], "start")
        check_points(goal, start.shape[-1], "goal")
        if start.ndim != 2 or goal.shape != start.shape:
            raise InvalidInputError(f"start and goal must both be (B, D), got {tuple(start.shape)} "
                                    f"and {tuple(goal.shape)}")
        dtype, device = start.dtype, start.device
        maps = [features] if isinstance(features, FeatureMap) else list(features) if features is not None else [
            time_features(dtype=dtype)]
        if not maps or not all(isinstance(f, FeatureMap) and f.dim == 1 for f in maps):
            raise InvalidInputError("path features must be time feature maps (FeatureMap of dim 1)")
        self.feature_maps = nn.ModuleList(f.to(device=device, dtype=dtype) for f in maps)
        B, D = start.shape
        scale = torch.zeros(B, dtype=torch.long, device=device) if scale is None else torch.as_tensor(
            scale, device=device)
        if scale.shape != (B,) or scale.is_floating_point() or not bool(((scale >= 0) & (scale < len(maps))).all()):
            raise InvalidInputError(f"scale must be ({B},) integers in [0, {len(maps)}), got {tuple(scale.shape)}")
        self.boundary_features = NystroemFeatures(torch.tensor([[0.0], [1.0]], dtype=dtype, device=device),
                                                  lengthscale=0.25)
        M = max(f.num_features for f in maps)
        self.register_buffer("scale", scale.long().clone())
        # (S, M): which of the M weight slots each scale's features fill
        self.register_buffer("slots", torch.arange(M, device=device) < torch.tensor(
            [f.num_features for f in maps], device=device).unsqueeze(-1))
        self.register_buffer("start", start.clone())
        self.register_buffer("goal", goal.clone())
        self.register_buffer("offset_weight", start.new_zeros(B, M, D))
        self.register_buffer("boundary_weight", start.new_zeros(B, 2, D))
        tb = torch.tensor([0.0, 1.0], dtype=dtype, device=device)
        # Wb = boundary_map @ (W0 + W) puts xi(0), xi(1) on start and goal: (S, 2, M), linear in the weights
        self.register_buffer("boundary_map", -_solve(self.boundary_features(tb.unsqueeze(-1)),
                                                     self._per_scale(tb, 0)))
        self.weight = nn.Parameter(start.new_zeros(B, M, D))
        self.fix_boundary()

    @property
    def batch_size(self) -> int:
        return self.start.shape[0]

    @property
    def dof(self) -> int:
        return self.start.shape[1]

    @property
    def num_features(self) -> int:
        """``M``: weight slots per path (the largest scale's feature count)."""
        return self.weight.shape[1]

    @property
    def features(self) -> FeatureMap:
        """The time features, when every path uses the same ones (one scale)."""
        if len(self.feature_maps) != 1:
            raise InvalidInputError(f"this path has {len(self.feature_maps)} feature scales: use feature_maps and scale")
        return self.feature_maps[0]

    def like(self, start: torch.Tensor, goal: torch.Tensor) -> "KernelPath":
        """A new path (zero weights) with these features and scales, from ``start`` to ``goal`` ``(B, D)``."""
        return KernelPath(start, goal, list(self.feature_maps), self.scale)

    def _per_scale(self, t: torch.Tensor, order: int) -> torch.Tensor:
        """Every scale's features at ``t (N,)`` or ``(R, N)``, zero-padded to ``M``: ``(S, ..., M)``."""
        M = self.slots.shape[1]
        return torch.stack([nn.functional.pad(f(t.unsqueeze(-1), order), (0, M - f.num_features))
                            for f in self.feature_maps])

    def roughness(self, num: int = 1024) -> torch.Tensor:
        """Each scale's roughness Gram ``R_s = int phi_s''(t) phi_s''(t)^T dt`` (midpoint rule on ``num``
        times), scaled to a unit mean diagonal over that scale's features: ``(S, M, M)``, zero on
        the padding. ``w^T R_s w`` is how much a move ``w`` of the weights bends the path."""
        t = (torch.arange(num, dtype=torch.float64, device=self.start.device) + 0.5) / num
        second = self._per_scale(t.to(self.start.dtype), 2).double()  # (S, num, M)
        gram = second.transpose(1, 2) @ second / num
        used = self.slots.sum(-1, keepdim=True).unsqueeze(-1)  # (S, 1, 1) features per scale
        return (gram * used / gram.diagonal(dim1=1, dim2=2).sum(-1)[:, None, None]).to(self.start.dtype)

    def _row_scales(self, rows: torch.Tensor | None, scale: int | None = None) -> int | torch.Tensor:
        """The scale of paths ``rows``: an int when they share one (a single scale, or the caller's
        known ``scale``), else their scales ``(R,)``."""
        if scale is not None or len(self.feature_maps) == 1:
            return scale or 0
        return self.scale if rows is None else self.scale[rows]

    def basis(self, t: torch.Tensor, order: int = 0, rows: torch.Tensor | None = None,
              boundary: bool = False, scale: int | None = None) -> torch.Tensor:
        """Path features ``phi`` (``boundary``: with the boundary correction folded in, so that
        ``xi = line + psi (W0 + W)``): ``(N, M)`` for shared times ``t (N,)`` when the paths have one
        scale, else ``(R, N, M)`` (``t (N,)`` or ``(R, N)``; ``rows`` default all, ``R = B``).
        ``scale``: the caller knows that every path of ``rows`` has this scale (only its features
        are evaluated)."""
        which = self._row_scales(rows, scale)
        if isinstance(which, int):
            f = self.feature_maps[which]
            phi = nn.functional.pad(f(t.unsqueeze(-1), order), (0, self.num_features - f.num_features))
        else:
            per = self._per_scale(t, order)  # (S, N, M) or (S, R, N, M)
            phi = per[which] if t.ndim == 1 else per[which, torch.arange(len(which), device=which.device)]
        if boundary:
            phi = phi + self.boundary_features(t.unsqueeze(-1), order) @ self.boundary_map[which]
        return phi

    def _features_times(self, t: torch.Tensor, order: int, rows: torch.Tensor | None, scale: int | None,
                        weight: torch.Tensor) -> torch.Tensor:
        """``phi(t)^T W`` for paths ``rows`` with weights ``weight (R, M, D)``: ``(R, N, D)``, each
        scale's product taken the feature map's cheapest way (:meth:`FeatureMap.combine`)."""
        which = self._row_scales(rows, scale)
        if isinstance(which, int):
            f = self.feature_maps[which]
            return f.combine(t.unsqueeze(-1), weight[:, :f.num_features], order)
        out = weight.new_zeros(len(which), t.shape[-1], weight.shape[-1])
        for s, f in enumerate(self.feature_maps):
            # each path's product as a path of its scale alone takes it (batch-invariant); one host read per
            # scale: these calls come from convergence tests, dense checks and offset fits, not from the
            # iteration loop (whose rows share a scale, passed as ``scale``)
            mine = torch.nonzero(which == s).flatten()
            if len(mine):
                x = t if t.ndim == 1 else t[mine]
                out[mine] = f.combine(x.unsqueeze(-1), weight[mine, :f.num_features], order)
        return out

    def _boundary_map(self, rows: torch.Tensor | None, scale: int | None = None) -> torch.Tensor:
        """``(2, M)`` (one scale, or the paths' known ``scale``) or ``(R, 2, M)``."""
        return self.boundary_map[self._row_scales(rows, scale)]

    def _ridge_eye(self, ridge: float, rows: torch.Tensor | None) -> torch.Tensor:
        """``ridge I`` on the used weight slots, ``I`` on the padding: ``(M, M)`` or ``(R, M, M)``."""
        slots = self.slots[self._row_scales(rows)]
        return torch.diag_embed(torch.where(slots, ridge, 1.0).to(self.start.dtype))

    def forward(self, t: torch.Tensor, order: int = 0, *, rows: torch.Tensor | None = None,
                weight: torch.Tensor | None = None, scale: int | None = None) -> torch.Tensor:
        """``t (N,)`` (shared by all paths) or ``(R, N)`` -> ``d^order xi / dt^order``: ``(R, N, D)``.

        ``order`` is 0, 1 or 2. ``rows`` (long ``(R,)``) evaluates only those paths (default all,
        ``R = B``). ``weight`` ``(R, M, D)`` evaluates the path with these weights in place of ``W``
        (a functional call: a network's output, or a candidate in an optimiser), the boundary term
        solved for them so that ``xi(0) = start`` and ``xi(1) = goal`` still hold exactly; autograd
        flows into ``weight``. Shared times compute the features once for the whole batch.
        ``scale``: every path of ``rows`` has this feature scale (:meth:`basis`).
        """
        start, goal, offset = self.start, self.goal, self.offset_weight
        if rows is not None:
            start, goal, offset = start[rows], goal[rows], offset[rows]
        R = start.shape[0]
        t = torch.as_tensor(t, dtype=start.dtype, device=start.device)
        if not (t.ndim == 1 or (t.ndim == 2 and t.shape[0] == R)):
            raise InvalidInputError(f"t must be (N,) or (R={R}, N), got {tuple(t.shape)}")
        if weight is None:
            total = offset + (self.weight if rows is None else self.weight[rows])
            boundary = self.boundary_weight if rows is None else self.boundary_weight[rows]
        else:
            if weight.shape != offset.shape:
                raise InvalidInputError(f"weight must be {tuple(offset.shape)}, got {tuple(weight.shape)}")
            total = offset + weight
            boundary = self._boundary_map(rows, scale) @ total
        phib = self.boundary_features(t.unsqueeze(-1), order)  # (N, 2) or (R, N, 2)
        out = self._features_times(t, order, rows, scale, total) + phib @ boundary  # (R, N, D)
        delta = (goal - start).unsqueeze(1)
        if order == 0:
            return out + start.unsqueeze(1) + t.unsqueeze(-1) * delta
        if order == 1:
            return out + delta
        return out

    def velocity(self, t: torch.Tensor) -> torch.Tensor:
        """``xi'(t)``: ``(B, N, D)``, configuration units per unit path time."""
        return self(t, order=1)

    def acceleration(self, t: torch.Tensor) -> torch.Tensor:
        """``xi''(t)``: ``(B, N, D)``."""
        return self(t, order=2)

    @torch.no_grad()
    def fix_boundary(self, rows: torch.Tensor | None = None) -> None:
        """Set ``Wb`` (of ``rows``, default all) so that ``xi(0) = start`` and ``xi(1) = goal`` exactly."""
        if rows is None:
            self.boundary_weight.copy_(self._boundary_map(None) @ (self.offset_weight + self.weight))
        else:
            self.boundary_weight[rows] = self._boundary_map(rows) @ (self.offset_weight[rows] + self.weight[rows])

    def boundary_error(self) -> torch.Tensor:
        """Largest distance of ``xi(0)`` from start and ``xi(1)`` from goal, per path ``(B,)``."""
        with torch.no_grad():
            ends = self(torch.tensor([0.0, 1.0]))
        return torch.maximum((ends[:, 0] - self.start).norm(dim=-1), (ends[:, 1] - self.goal).norm(dim=-1))

    @torch.no_grad()
    def pull_inside(self, limits: torch.Tensor, t: torch.Tensor, margin: float = 0.005, ridge: float = 1e-6,
                    rounds: int = 3, rows: torch.Tensor | None = None) -> None:
        """Move ``W`` (least squares over the features) so that ``xi(t)`` lies inside ``limits``.

        ``limits (2, D)``: lower and upper bounds (``inf`` for none); ``t (T,)`` the times enforced,
        aiming ``margin`` inside; ``rows`` the paths moved (default all). Configurations already
        inside are asked to stay where they are, so each path's correction is its own. Restores the
        boundary afterwards; a projection for :class:`StochasticFunctionalGradient`. A fixed number of
        rounds, no early exit: no host synchronisation.
        """
        lo, hi = limits.to(self.start)
        t = t.to(self.start)
        phi = self.basis(t, rows=rows)  # (T, M) or (R, T, M)
        phi_t = phi.transpose(-1, -2)
        solve = spd_solve(phi_t @ phi + self._ridge_eye(ridge, rows), phi_t)  # (M, T) or (R, M, T)
        index = slice(None) if rows is None else rows
        for _ in range(rounds):
            q = self(t, rows=rows)
            target = torch.minimum(torch.maximum(q, lo + margin), hi - margin)
            residual = torch.where((q < lo) | (q > hi), target - q, torch.zeros_like(q))  # (R, T, D)
            self.weight[index] += solve @ residual
            self.fix_boundary(rows)

    @torch.no_grad()
    def fit_offset(self, waypoints: torch.Tensor, ridge: float = 1e-4) -> None:
        """Fit ``W0`` to polylines ``waypoints (B, K, D)`` from start to goal, timed by arc length.

        Ridge regression of the waypoints' departure from the straight line onto the features.
        """
        self.offset_weight.copy_(self.offset_weight_for(waypoints, ridge))
        self.fix_boundary()

    def offset_weight_for(self, waypoints: torch.Tensor, ridge: float = 1e-4,
                          rows: torch.Tensor | None = None) -> torch.Tensor:
        """The ``W0 (B, M, D)`` that :meth:`fit_offset` would set, returned instead of stored
        (``rows`` (long ``(R,)``): for those paths only, ``waypoints (R, K, D)`` -> ``(R, M, D)``).

        Differentiable in ``waypoints (B, K, D)`` and in the path's start and goal: a warm start
        given as waypoints (e.g. a network's output) keeps its autograd graph.
        """
        start, goal, scale = (self.start, self.goal, self.scale) if rows is None else (
            self.start[rows], self.goal[rows], self.scale[rows])
        B = start.shape[0]
        if waypoints.ndim != 3 or waypoints.shape[0] != B or waypoints.shape[2] != self.dof:
            raise InvalidInputError(f"waypoints must be (B={B}, K, D={self.dof}), got {tuple(waypoints.shape)}")
        # equally spaced by arc length first: a route padded with repeated points (to share a batch's
        # tensor) must not weigh its end more than the same route alone
        waypoints = resample_by_arc_length(waypoints.to(self.start), OFFSET_POINTS)
        t = torch.linspace(0, 1, OFFSET_POINTS, dtype=self.start.dtype, device=self.start.device)
        residual = waypoints - (start.unsqueeze(1) + t.view(-1, 1) * (goal - start).unsqueeze(1))
        out = []
        for s, f in enumerate(self.feature_maps):  # the same times for every path: one solve per scale
            phi = f(t.unsqueeze(-1))  # (K, M_s)
            ridge_eye = ridge * torch.eye(f.num_features, dtype=phi.dtype, device=phi.device)
            fit = spd_solve(phi.T @ phi + ridge_eye, phi.T)  # (M_s, K)
            out.append(nn.functional.pad(fit @ residual, (0, 0, 0, self.num_features - f.num_features)))
        if len(out) == 1:
            return out[0]
        return torch.stack(out)[scale, torch.arange(B, device=scale.device)]  # (B, M, D)
