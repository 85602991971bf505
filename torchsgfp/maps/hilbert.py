"""Hilbert maps (Ramos & Ott 2015): logistic regression on kernel features of the workspace."""
from __future__ import annotations

import math
import os
from collections.abc import Iterator

import torch
from torch import nn
from tqdm.auto import tqdm

from .. import validate
from ..cache import mark_saved
from ..errors import InvalidInputError, MapFormatError
from ..features import FeatureMap, FourierFeatures, NystroemFeatures, SparseRBFFeatures
from ..invariant import aligned
from ..validate import check_points
from .base import OccupancyMap, _strip_rows, ball_radius
from .online import balanced_weights, newton_steps
from .training import LazyAdam, TouchedGradient, one_cycle, space_order

FEATURES = ("sparse", "fourier", "nystroem")


class HilbertMap(OccupancyMap):
    """``P(occupied | x) = sigmoid(envelope(x) * w . phi(x))``, with no bias term.

    Without a bias, space the data never touched keeps the prior 0.5: with ``"sparse"`` and
    ``"nystroem"`` features every feature vanishes away from the data, and for all families the
    logit is faded out (``envelope``, a Gaussian of the distance to the data's extent with the
    kernel's lengthscale) outside the data's extent. A learned bias would instead return the
    training set's free/occupied ratio there and make unknown space look free.

    Args:
        features: ``"sparse"`` (default; compact RBFs on a grid, fast and accurate),
            ``"fourier"`` (random Fourier features) or ``"nystroem"``.
        resolution: grid spacing of sparse features, metres.
        lengthscale: kernel lengthscale (metres); sparse features use it as the kernel radius.
            Default ``2 * resolution``.
        num_features: ``M`` for Fourier and Nystroem features.
        block: sparse features come in blocks of ``block^d`` centres, and only blocks near the
            training points get weights (storage and memory grow with the observed area, not the
            bounding box); ``None``: every centre of the box.
        regularisation: L2 penalty on the weights (per training point).
        epochs, batch_size, lr: training schedule of :meth:`fit` (Adam on the weights each
            minibatch touches, :mod:`torchsgfp.maps.training`; ``lr`` is the one-cycle peak). The
            defaults (2 epochs of 32 768 points, peak 0.3) train the bundled logs and the campus to a
            held-out AUC at least that of 3 epochs of 65 536 at peak 0.5 (Intel within 0.0001), in
            two thirds of the passes (``experiments/bench_maps.py``).
        dtype, device: of the weights and features.
    """

    def __init__(self, features: str = "sparse", resolution: float = 0.1, lengthscale: float | None = None,
                 num_features: int = 2000, regularisation: float = 1e-6, epochs: int = 2,
                 batch_size: int = 32768, lr: float = 0.3, block: int | None = 8,
                 dtype: torch.dtype | None = None, device: torch.device | str | None = None):
        super().__init__()
        if features not in FEATURES:
            raise InvalidInputError(f"features must be one of {FEATURES}, got {features!r}")
        resolution = validate.real(resolution, "resolution", gt=0)
        self.config = dict(features=features, resolution=resolution,
                           lengthscale=2.0 * resolution if lengthscale is None
                           else validate.real(lengthscale, "lengthscale", gt=0),
                           num_features=validate.integer(num_features, "num_features", ge=1),
                           regularisation=validate.real(regularisation, "regularisation", ge=0),
                           epochs=validate.integer(epochs, "epochs", ge=1),
                           batch_size=validate.integer(batch_size, "batch_size", ge=1),
                           lr=validate.real(lr, "lr", gt=0),
                           block=None if block is None else validate.integer(block, "block", ge=1))
        self.resolution = resolution
        factory = dict(dtype=dtype or torch.get_default_dtype(), device=device)
        self.features: FeatureMap | None = None
        self.register_buffer("extent", torch.zeros(2, 0, **factory))
        self.weight = nn.Parameter(torch.zeros(0, **factory))

    @property
    def _factory(self) -> dict:
        """The map's dtype and device as they are now (after ``.to()``), for tensors it builds."""
        return dict(dtype=self.extent.dtype, device=self.extent.device)

    @property
    def dim(self) -> int:
        return int(self.extent.shape[1])

    @property
    def fitted(self) -> bool:
        return self.features is not None

    # ----------------------------------------------------------------------------------- building
    def _build(self, extent: torch.Tensor, points: torch.Tensor | None, generator: torch.Generator | None):
        cfg, d = self.config, extent.shape[1]
        pad = cfg["lengthscale"]
        lower, upper = extent[0] - pad, extent[1] + pad
        if cfg["features"] == "sparse":
            feats = SparseRBFFeatures(lower, upper, cfg["resolution"], cfg["lengthscale"], cfg.get("block"))
            if cfg.get("block") is not None and points is not None:
                feats.activate(points.to(lower.dtype))
        elif cfg["features"] == "fourier":
            feats = FourierFeatures(d, cfg["num_features"], cfg["lengthscale"], generator, extent.dtype)
        else:
            if points is None:  # shapes only (loading a state dict): centres are overwritten
                centres = torch.zeros(cfg["num_features"], d, dtype=extent.dtype)
            else:
                pick = torch.randperm(len(points), generator=generator)[: cfg["num_features"]]
                centres = points[pick].to(extent.dtype)
            feats = NystroemFeatures(centres, cfg["lengthscale"])
        self.features = feats.to(**self._factory)
        self.extent = extent.to(**self._factory)
        self.weight = nn.Parameter(torch.zeros(feats.num_features, **self._factory))

    def labelled(self, points: torch.Tensor, labels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Checked ``points (N, d)`` and ``labels (N,)`` in {0, 1}, in the map's dtype and device."""
        if not isinstance(points, torch.Tensor) or points.ndim != 2 or points.shape[0] == 0:
            raise InvalidInputError(f"points must be a non-empty (N, d) tensor, got "
                                    f"{getattr(points, 'shape', type(points).__name__)}")
        check_points(points, self.dim if self.fitted else points.shape[1], "points")
        if not isinstance(labels, torch.Tensor) or labels.shape != points.shape[:1]:
            raise InvalidInputError(f"labels must be a tensor of shape ({points.shape[0]},), got "
                                    f"{getattr(labels, 'shape', type(labels).__name__)}")
        if not ((labels == 0) | (labels == 1)).all():
            raise InvalidInputError("labels must be 0 (free) or 1 (occupied)")
        dev, dt = self._factory["device"], self._factory["dtype"]
        return points.to(device=dev, dtype=dt), labels.to(device=dev, dtype=dt)

    def fit(self, points: torch.Tensor, labels: torch.Tensor, generator: torch.Generator | None = None,
            progress: bool = False, extent: torch.Tensor | None = None) -> "HilbertMap":
        """Train on labelled points: ``points (N, d)`` metres, ``labels (N,)`` 1 occupied / 0 free.

        The map's extent (:meth:`bounds`) is ``extent (2, d)`` metres (lower, upper corner; a scene
        file's bounds), grown where a point lies outside it; without it, the points' least and
        greatest coordinates. Classes are weighted equally. Returns self.
        """
        points, labels = self.labelled(points, labels)
        if labels.min() == labels.max():
            raise InvalidInputError("labels must contain both occupied (1) and free (0) points")
        lower, upper = points.amin(0), points.amax(0)
        if extent is not None:
            extent = torch.as_tensor(extent).to(points)
            if extent.shape != (2, points.shape[1]) or not bool(torch.isfinite(extent).all()):
                raise InvalidInputError(f"extent must be a finite (2, {points.shape[1]}) tensor, got {extent.tolist()}")
            lower, upper = torch.minimum(lower, extent[0]), torch.maximum(upper, extent[1])
        self._build(torch.stack([lower, upper]).detach(), points, generator)
        cfg = self.config
        sample_weight = balanced_weights(labels)
        order = space_order(self.features, points)
        if order is not None:
            points, labels, sample_weight = points[order], labels[order], sample_weight[order]
        opt = LazyAdam(self.weight.detach(), weight_decay=cfg["regularisation"])  # only touched weights change
        gradient = TouchedGradient(self.features, opt)
        n, bs = len(points), cfg["batch_size"]
        steps = cfg["epochs"] * math.ceil(n / bs)
        bar = tqdm(total=steps, desc="training Hilbert map", disable=not progress, leave=False)
        batches = (idx for _ in range(cfg["epochs"]) for idx in torch.randperm(n, generator=generator).split(bs))
        for step, idx in enumerate(batches):
            idx = idx.sort().values.to(points.device)  # in space order
            touched, grad, rows = gradient(*(t.index_select(0, idx) for t in (points, labels, sample_weight)))
            opt.step(touched, grad, one_cycle(step, steps, cfg["lr"]), rows)
            bar.update()
        bar.close()
        self.weight = nn.Parameter(opt.weight.clone())  # a parameter as any module's: requires grad
        return self

    @classmethod
    def from_carmen(cls, path: str, max_range: float | None = None, seed: int = 0, **kwargs) -> "HilbertMap":
        """Read a CARMEN log (:func:`~torchsgfp.maps.carmen.read_carmen` with ``max_range``) and fit a
        map to its beams (:meth:`from_scans` with ``seed`` and ``kwargs``); a bad seed is named first."""
        from .carmen import read_carmen

        seed = validate.seed(seed)
        return cls.from_scans(read_carmen(path, max_range), seed=seed, **kwargs)

    @classmethod
    def from_scans(cls, scans, free_spacing: float = 0.4, seed: int = 0, progress: bool = False,
                   no_return_range: float | None = None, **kwargs) -> "HilbertMap":
        """Label the beams of ``scans`` (:func:`~torchsgfp.maps.carmen.training_points` at
        ``free_spacing``, no-returns free up to ``no_return_range``, default the usable range) and fit
        a map (``kwargs``) to them; the draw and the fit are seeded by ``seed``."""
        from .carmen import training_points

        gen = torch.Generator().manual_seed(validate.seed(seed))
        points, labels = training_points(scans, free_spacing, max_free_range=no_return_range, generator=gen)
        return cls(**kwargs).fit(points, labels, generator=gen, progress=progress)

    def extend(self, points: torch.Tensor) -> int:
        """Give features, at zero weight (the prior), to the cells near ``points (N, d)`` metres,
        growing the grid and the data extent as needed; existing weights keep their meaning. An
        unfitted map is built around the points (all weights zero).

        For online updates (:meth:`update` calls it). Needs blocked sparse features (the default).
        Returns the number of features added.

        Raises:
            InvalidInputError: other features, or malformed points.
        """
        cfg = self.config
        if cfg["features"] != "sparse" or cfg.get("block") is None:
            raise InvalidInputError("extend() needs blocked sparse features (features='sparse', block set)")
        check_points(points, self.dim if self.fitted else points.shape[-1], "points")
        points = points.to(**self._factory).reshape(-1, points.shape[-1])
        if not self.fitted:
            self._build(torch.stack([points.amin(0), points.amax(0)]).detach(), points, None)
            self.weight.requires_grad_(False)
            return self.features.num_features
        added = self.features.extend(points)
        self.extent = torch.stack([torch.minimum(self.extent[0], points.amin(0)),
                                   torch.maximum(self.extent[1], points.amax(0))])
        grown = torch.cat([self.weight.detach(), self.weight.new_zeros(added)])
        self.weight = nn.Parameter(grown, requires_grad=self.weight.requires_grad)
        return added

    def update(self, points: torch.Tensor, labels: torch.Tensor, sample_weight: torch.Tensor | None = None,
               precision: torch.Tensor | float = 1.0, steps: int = 3) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Learn from new labelled points online: ``points (N, d)`` metres, ``labels (N,)`` in {0, 1}.

        :meth:`extend` the map to cover them, then take ``steps`` majorise-minimise Newton steps
        (:func:`~torchsgfp.maps.online.newton_steps`) on them alone, pulled towards the current
        weights by a Gaussian of ``precision`` (a float; for one per feature, ``(M,)`` as a
        Bayesian map's posterior, call :meth:`extend` and then :meth:`learn`). Cost and memory are
        linear in ``N``, whatever the map's size; nothing of the points is kept.
        ``sample_weight (N,)`` defaults to equal total weight for both classes.

        Returns ``(touched (T,), curvature (T,), density (T,))`` of
        :func:`~torchsgfp.maps.online.newton_steps`, for the features the points touch.

        Raises:
            InvalidInputError: malformed points, labels, weights or precision; features other
                than blocked sparse ones.
        """
        points, labels = self.labelled(points, labels)
        self.extend(points)
        return self.learn(points, labels, sample_weight, precision, steps)

    @torch.no_grad()
    def learn(self, points: torch.Tensor, labels: torch.Tensor, sample_weight: torch.Tensor | None,
              precision: torch.Tensor | float, steps: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`update` on points the map already covers (checked by :meth:`labelled`, after
        :meth:`extend`): the Newton steps alone."""
        if sample_weight is None:
            c = balanced_weights(labels)
        elif (isinstance(sample_weight, torch.Tensor) and sample_weight.shape == labels.shape
              and bool(torch.isfinite(sample_weight).all()) and not bool((sample_weight < 0).any())):
            c = sample_weight.to(labels)
        else:
            raise InvalidInputError(f"sample_weight must be finite, >= 0 and of shape ({len(labels)},)")
        weight = self.weight.detach()
        lam = precision.to(weight) if isinstance(precision, torch.Tensor) else torch.full_like(weight, float(precision))
        if lam.shape != weight.shape or not bool((lam > 0).all()):
            raise InvalidInputError(f"precision must be a float > 0 or have one entry > 0 per feature "
                                    f"({len(weight)}), got shape {tuple(lam.shape)}")
        touched, w, curvature, density = newton_steps(self.features, weight, lam, points, labels, c, steps)
        self.weight[touched] = w
        return touched, curvature, density

    # ----------------------------------------------------------------------------------- queries
    def logit(self, points: torch.Tensor) -> torch.Tensor:
        """``points (..., d)`` -> log-odds of occupancy ``(...)``."""
        if not self.fitted:
            raise InvalidInputError("HilbertMap is not fitted: call fit() or load a saved map")
        x = points.to(self.weight.dtype).reshape(-1, points.shape[-1])
        lo, hi = self.extent[0], self.extent[1]
        outside = ((lo - x).clamp(min=0) + (x - hi).clamp(min=0)).square().sum(-1)
        envelope = aligned(torch.exp, -0.5 * outside / self.config["lengthscale"] ** 2)
        # chunks: dense features hold an (n, M) matrix; sparse ones an (n, K) one, fastest in cache-sized pieces
        rows = 1 << 16 if isinstance(self.features, SparseRBFFeatures) else max(1, (1 << 24) // self.features.num_features)
        if torch.compiler.is_compiling():  # a compiled graph holds no Python loop over chunks (their count would be guarded)
            wsum = self.features.weighted_sum(x, self.weight)
        else:
            wsum = torch.cat([self.features.weighted_sum(c, self.weight) for c in x.split(rows)]) if len(x) else x[:, 0]
        return (wsum * envelope).reshape(points.shape[:-1]).to(points.dtype)

    def occupancy(self, points: torch.Tensor) -> torch.Tensor:
        return aligned(torch.sigmoid, self.logit(points))  # batch-invariant: see torchsgfp.invariant

    @property
    def has_bound(self) -> bool:
        """Whether the features bound their weighted sum over a ball (:attr:`FeatureMap.has_bound`)."""
        return self.features.has_bound

    def occupancy_jet(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`OccupancyMap.occupancy_jet` in closed form for sparse features
        (:meth:`SparseRBFFeatures.weighted_sum_jet`, the envelope and the sigmoid differentiated by
        hand: a few times the cost of :meth:`occupancy`, not ``d`` second backward passes); other
        features differentiate by autograd."""
        if not isinstance(self.features, SparseRBFFeatures):
            return super().occupancy_jet(points)
        if not self.fitted:
            raise InvalidInputError("HilbertMap is not fitted: call fit() or load a saved map")
        d = points.shape[-1]
        x = points.detach().to(self.weight.dtype).reshape(-1, d)
        weight, lo, hi, scale = self.weight.detach(), self.extent[0], self.extent[1], self.config["lengthscale"] ** 2
        excess = (lo - x).clamp(min=0) + (x - hi).clamp(min=0)  # as logit() computes it: the same envelope
        envelope = aligned(torch.exp, -0.5 * excess.square().sum(-1) / scale)
        signed = (x - hi).clamp(min=0) - (lo - x).clamp(min=0)
        env_grad = -envelope[:, None] * signed / scale
        env_hess = envelope[:, None, None] * (signed[:, :, None] * signed[:, None, :] / scale
                                              - torch.diag_embed((signed != 0).to(x))) / scale
        parts = [self.features.weighted_sum_jet(c, weight) for c in x.split(1 << 15)] if len(x) else []
        f, fg, fh = (torch.cat(z) for z in zip(*parts)) if parts else (x[:, 0], x, x[:, :, None] * x[:, None])
        z = f * envelope
        zg = envelope[:, None] * fg + f[:, None] * env_grad
        cross = env_grad[:, :, None] * fg[:, None, :]
        zh = envelope[:, None, None] * fh + (cross + cross.transpose(1, 2)) + f[:, None, None] * env_hess
        p = aligned(torch.sigmoid, z)
        slope = (p * (1 - p))[:, None]
        grad = slope * zg
        hess = slope[..., None] * (zh + (1 - 2 * p)[:, None, None] * zg[:, :, None] * zg[:, None, :])
        hess = 0.5 * (hess + hess.transpose(1, 2))  # symmetric to the bit (the sums above round either way)
        shape = points.shape[:-1]
        return (p.reshape(shape).to(points.dtype), grad.reshape(*shape, d).to(points.dtype),
                hess.reshape(*shape, d, d).to(points.dtype))

    def occupancy_bound(self, centres: torch.Tensor, radius: torch.Tensor | float) -> torch.Tensor:
        """Upper bound of the occupancy over balls (:meth:`OccupancyMap.occupancy_bound`).

        The features' bound of ``w . phi`` over each ball (:meth:`FeatureMap.weighted_sum_bound`)
        is combined with the envelope's largest value over the ball's box when it is positive, its
        least when negative.
        """
        if not self.fitted:
            raise InvalidInputError("HilbertMap is not fitted: call fit() or load a saved map")
        shape = centres.shape[:-1]
        x = centres.to(self.weight.dtype).reshape(-1, centres.shape[-1])
        r = ball_radius(centres, radius).reshape(-1).to(x)
        lo, hi = self.extent[0], self.extent[1]
        rr = r[:, None]
        nearest = torch.maximum(lo - (x + rr), (x - rr) - hi).clamp(min=0).square().sum(-1)
        farthest = torch.maximum(lo - (x - rr), (x + rr) - hi).clamp(min=0).square().sum(-1)
        scale = -0.5 / self.config["lengthscale"] ** 2
        if isinstance(self.features, SparseRBFFeatures):
            taps = 2 * math.ceil((self.features.support + (float(r.max()) if len(r) else 0.0)) / self.features.spacing)
            rows = max(1, (1 << 22) // taps ** x.shape[1])
        else:
            rows = max(1, (1 << 24) // self.features.num_features)
        wsum = torch.cat([self.features.weighted_sum_bound(c, rc, self.weight)
                          for c, rc in zip(x.split(rows), r.split(rows))]) if len(x) else r
        logit = torch.where(wsum >= 0, torch.exp(scale * nearest) * wsum, torch.exp(scale * farthest) * wsum)
        return torch.sigmoid(logit).reshape(shape).to(centres.dtype)

    def raster(self, lower: torch.Tensor, step: float, counts: list[int], chunk: int = 1 << 18) -> torch.Tensor:
        """:meth:`OccupancyMap.raster`; for sparse features :meth:`raster_strips` put together."""
        if self.fitted and not isinstance(self.features, SparseRBFFeatures):
            return super().raster(lower, step, counts, chunk)  # point queries (the default strips cut this raster)
        return torch.cat([part for _, part in self.raster_strips(lower, step, counts, chunk)])

    def raster_strips(self, lower: torch.Tensor, step: float, counts: list[int], chunk: int = 1 << 18
                      ) -> Iterator[tuple[int, torch.Tensor]]:
        """:meth:`OccupancyMap.raster_strips`; for sparse features by separable lattice sums
        (:meth:`SparseRBFFeatures.lattice_strips`) times the (separable) envelope, not point
        queries, each strip finished (envelope, sigmoid) while it is in cache."""
        if not self.fitted:
            raise InvalidInputError("HilbertMap is not fitted: call fit() or load a saved map")
        if not isinstance(self.features, SparseRBFFeatures):
            yield from super().raster_strips(lower, step, counts, chunk)
            return
        d = len(counts)
        envelope = []  # per axis, in image order: None where the lattice keeps within the data's extent
        for i in range(d - 1, -1, -1):
            x = lower[i].to(self.weight) + (torch.arange(counts[i], **self._factory) + 0.5) * step
            outside = (self.extent[0, i] - x).clamp(min=0) + (x - self.extent[1, i]).clamp(min=0)
            envelope.append(torch.exp(-0.5 * outside.square() / self.config["lengthscale"] ** 2)
                            if bool((outside > 0).any()) else None)
        weight = self.weight.detach()  # no grad mode set here: it would hold in the caller between strips
        for first, part in self.features.lattice_strips(weight, lower, step, counts, _strip_rows(counts, chunk)):
            for k, factor in enumerate(envelope):
                if factor is not None:
                    shape = [1] * d
                    shape[k] = -1
                    part.mul_((factor[first:first + len(part)] if k == 0 else factor).view(shape))
            yield first, part.sigmoid_()

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        if not self.fitted:
            raise InvalidInputError("HilbertMap is not fitted: call fit() or load a saved map")
        return super().forward(points)

    def bounds(self) -> torch.Tensor:
        return self.extent

    # ----------------------------------------------------------------------------------- saving
    def get_extra_state(self) -> dict:
        return dict(self.config)

    def set_extra_state(self, state: dict) -> None:
        self.config = {"block": None, **state}  # maps saved before blocks were dense grids
        self.resolution = self.config["resolution"]

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # Rebuild features of the saved shape before the tensors are copied in.
        cfg = state_dict.get(prefix + "_extra_state")
        extent = state_dict.get(prefix + "extent")
        if cfg is not None and extent is not None:
            self.set_extra_state(cfg)
            self._build(extent, None, None)
            if prefix + "weight" in state_dict:  # blocked features: as many as were saved
                self.weight = nn.Parameter(torch.zeros(state_dict[prefix + "weight"].shape, **self._factory),
                                           requires_grad=self.weight.requires_grad)  # this map's dtype, not the state's
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def save(self, path: str) -> None:
        """Write the fitted map (config and tensors) to ``path``. Until its tensors change, what is
        derived from the map (the planner's coarse grid) may be disk-cached (:mod:`torchsgfp.cache`)."""
        torch.save(self.state_dict(), path)
        mark_saved(self)

    @classmethod
    def load(cls, path: str, map_location: str | torch.device | None = None) -> "HilbertMap":
        """Read a map written by :meth:`save` (or the Hilbert map of one written by
        :meth:`~torchsgfp.maps.observed.ObservedMap.save`).

        Raises:
            MapFormatError: naming ``path``, when it is missing, not a torch file (random or
                truncated bytes), not :meth:`save`'s state dict, or holds NaN or inf.
        """
        return cls.from_state(read_state(path, map_location), path)

    @classmethod
    def from_state(cls, state: dict, path: str) -> "HilbertMap":
        """The map of a state dict checked by :func:`read_state` (read from ``path``, named in errors);
        entries other than the map's own (an observed-space grid's ``observed_*``) are left out."""
        own = {k: v for k, v in state.items() if not k.startswith("observed_")}
        try:
            m = cls(**own["_extra_state"], dtype=own["weight"].dtype)
            m.load_state_dict(own)
        except (RuntimeError, KeyError, TypeError, ValueError, IndexError) as exc:
            raise MapFormatError(f"{path}: not a saved HilbertMap ({_first_sentence(exc)})") from None
        mark_saved(m)
        return m


def read_state(path: str, map_location: str | torch.device | None = None) -> dict:
    """The state dict saved at ``path`` by :meth:`HilbertMap.save` (or ``ObservedMap.save``), checked:
    a float ``weight``, the config and no NaN or inf. Raises :class:`MapFormatError` naming ``path``."""
    if not os.path.isfile(path):
        raise MapFormatError(f"map file not found: {path}")
    try:
        state = torch.load(path, map_location=map_location or "cpu", weights_only=True)
    except Exception as exc:  # the weights-only unpickler raises many types on arbitrary bytes
        raise MapFormatError(f"{path}: not a readable torch file ({_first_sentence(exc)})") from None
    weight = state.get("weight") if isinstance(state, dict) else None
    if not (isinstance(weight, torch.Tensor) and weight.is_floating_point()
            and isinstance(state.get("_extra_state"), dict)):
        raise MapFormatError(f"{path}: not a saved HilbertMap (holds a {type(state).__name__}, "
                             f"not the state dict HilbertMap.save writes)")
    if any(t.is_floating_point() and not torch.isfinite(t).all()
           for t in state.values() if isinstance(t, torch.Tensor)):
        raise MapFormatError(f"{path}: the saved map holds NaN or inf values")
    return state


def _first_sentence(exc: Exception) -> str:
    """The first sentence of an exception's message, on one line (torch's run to several)."""
    text = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
    return text.split(". ")[0].rstrip(".") or type(exc).__name__
