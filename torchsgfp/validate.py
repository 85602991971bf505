"""Checks of arguments: one place that decides what "a real number", "an integer" and "points" are.

Every numeric type a caller may hold is accepted: Python ``int``/``float``, NumPy scalars and 0-d
arrays, and 0-d torch tensors (any device but ``meta``, any real dtype). Booleans, strings, complex
numbers and anything with more than one element are refused, with the argument's name in the
message, by a :class:`~torchsgfp.errors.TorchSGFPError` subclass (``InvalidInputError`` unless the
caller names another).
"""
from __future__ import annotations

import math
import numbers

import numpy as np
import torch

from .errors import InvalidInputError, TorchSGFPError

#: The seeds ``torch.Generator.manual_seed`` takes, as non-negative integers.
SEED_RANGE = (0, 2**64 - 1)


def _plain(value) -> int | float | None:
    """``value`` as a Python ``int`` or ``float`` when it is one real number, else ``None``."""
    if isinstance(value, (bool, np.bool_)):
        return None
    if isinstance(value, torch.Tensor):
        if value.ndim != 0 or value.dtype == torch.bool or value.is_complex() or value.is_meta:
            return None
        return value.item()
    if isinstance(value, np.ndarray):
        return value.item() if value.ndim == 0 and value.dtype.kind in "iuf" else None
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    return None


def _shown(value) -> str:
    plain = _plain(value)
    return repr(value) if plain is None else repr(plain)


def _bounds(gt, ge, lt, le) -> str:
    lower = f"> {gt}" if gt is not None else f">= {ge}" if ge is not None else ""
    upper = f"< {lt}" if lt is not None else f"<= {le}" if le is not None else ""
    if lower and upper:
        opening = "(" if gt is not None else "["
        closing = ")" if lt is not None else "]"
        low, high = gt if gt is not None else ge, lt if lt is not None else le
        return f" in {opening}{low}, {high}{closing}"
    return f" {lower or upper}" if lower or upper else ""


def _in_bounds(x, gt, ge, lt, le) -> bool:
    return ((gt is None or x > gt) and (ge is None or x >= ge)
            and (lt is None or x < lt) and (le is None or x <= le))


def real(value, name: str, *, gt: float | None = None, ge: float | None = None, lt: float | None = None,
         le: float | None = None, finite: bool = True,
         error: type[TorchSGFPError] = InvalidInputError) -> float:
    """``value`` as a Python ``float`` if it is a real number within the bounds given.

    Args:
        value: the argument (any numeric type the module docstring lists).
        name: how the message names it, e.g. ``"p_safe"`` or ``"--radius"``.
        gt, ge, lt, le: strict / inclusive lower and upper bounds; ``None`` for none.
        finite: refuse ``inf`` (NaN is always refused).
        error: the exception class raised.

    Raises:
        ``error``: naming ``name``, the bounds and the value.
    """
    x = _plain(value)
    ok = x is not None and not math.isnan(x) and (math.isfinite(x) or not finite) and _in_bounds(x, gt, ge, lt, le)
    if not ok:
        kind = "a finite real number" if finite else "a real number"
        raise error(f"{name} must be {kind}{_bounds(gt, ge, lt, le)}, got {_shown(value)}")
    return float(x)


def integer(value, name: str, *, ge: int | None = None, le: int | None = None,
            error: type[TorchSGFPError] = InvalidInputError) -> int:
    """``value`` as a Python ``int`` if it is an integer (an integral float too) within ``[ge, le]``.

    Raises:
        ``error``: naming ``name``, the bounds and the value.
    """
    x = _plain(value)
    if isinstance(x, float) and math.isfinite(x) and x == int(x):
        x = int(x)
    if not isinstance(x, int) or not _in_bounds(x, None, ge, None, le):
        raise error(f"{name} must be an integer{_bounds(None, ge, None, le)}, got {_shown(value)}")
    return x


def seed(value, name: str = "seed", error: type[TorchSGFPError] = InvalidInputError) -> int:
    """``value`` as a seed ``torch.Generator.manual_seed`` accepts: an integer in :data:`SEED_RANGE`."""
    return integer(value, name, ge=SEED_RANGE[0], le=SEED_RANGE[1], error=error)



def check_points(points: torch.Tensor, dim: int, name: str, values: bool = True) -> None:
    """Raise :class:`InvalidInputError` unless ``points`` is a float tensor ``(..., dim)``, and finite
    when ``values`` (a check that reads the values: one host synchronisation)."""
    if not isinstance(points, torch.Tensor):
        raise InvalidInputError(f"{name} must be a torch.Tensor, got {type(points).__name__}")
    if not points.is_floating_point():
        raise InvalidInputError(f"{name} must be a floating-point tensor, got {points.dtype}")
    if points.ndim == 0 or points.shape[-1] != dim:
        raise InvalidInputError(f"{name} must have shape (..., {dim}), got {tuple(points.shape)}")
    if values and not torch.isfinite(points).all():
        raise InvalidInputError(f"{name} contains NaN or inf")


__all__ = ["real", "integer", "seed", "check_points", "SEED_RANGE"]
