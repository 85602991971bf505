"""Counter-based random numbers: one independent stream per query, drawn on any device.

A draw is a pure function of ``(seed, counter, index)``: query ``b`` at its own iteration ``n`` gets
the same time samples whatever else is in its batch, at any batch position, with no generator
state to carry and no host synchronisation. The mixing function is a 32-bit integer hash
(xor-shift-multiply rounds) evaluated in int64 arithmetic and masked to 32 bits, so it runs the same
on every device torch supports.
"""
from __future__ import annotations

import torch

from . import validate
from .errors import InvalidInputError

_MASK = 0xFFFFFFFF
_ROUNDS = ((16, 0x21F0AAAD), (15, 0x735A2D97), (15, 0))  # (shift, odd multiplier); 0 = no multiply


def _mix(x: torch.Tensor) -> torch.Tensor:
    """Hash int64 values in ``[0, 2^32)`` to well-mixed values in ``[0, 2^32)``."""
    for shift, mult in _ROUNDS:
        x = x ^ (x >> shift)
        if mult:
            x = (x * mult) & _MASK
    return x


def query_seeds(seed, batch: int, device: torch.device | str | None = None) -> torch.Tensor:
    """``seed`` (an integer for every query, or ``B`` integers) -> ``(B,)`` int64 on ``device``.

    Raises :class:`InvalidInputError` for anything that is not a seed in ``[0, 2^63)`` or a batch of
    them of length ``B``.
    """
    if isinstance(seed, torch.Tensor) and seed.ndim == 1 or isinstance(seed, (list, tuple)):
        values = [validate.integer(s, f"seed[{i}]", ge=0, le=2**63 - 1) for i, s in enumerate(seed.tolist()
                  if isinstance(seed, torch.Tensor) else seed)]
        if len(values) != batch:
            raise InvalidInputError(f"seed must be one integer or {batch} of them (one per query), got {len(values)}")
        return torch.tensor(values, dtype=torch.long, device=device)
    value = validate.integer(seed, "seed", ge=0, le=2**63 - 1)
    return torch.full((batch,), value, dtype=torch.long, device=device)


def uniform(seeds: torch.Tensor, counter: torch.Tensor, n: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """``n`` uniform draws in ``[0, 1)`` per row: ``seeds (R,)``, ``counter (R,)`` int64 -> ``(R, n)``.

    Rows with equal ``(seed, counter)`` get equal draws; changing either gives an independent set.
    float64 draws carry 52 random bits, others 24.
    """
    lo, hi = seeds & _MASK, (seeds >> 32) & _MASK
    key = _mix(_mix(lo ^ _mix(hi ^ 0x6A09E667)) ^ (counter & _MASK))  # (R,); the constant keeps 0 off a fixed point
    index = torch.arange(1, 2 * n + 1, device=seeds.device, dtype=torch.long)
    bits = _mix((key.unsqueeze(-1) + index * 0x9E3779B9) & _MASK)  # (R, 2n), consecutive words per draw
    high, low = bits[:, 0::2], bits[:, 1::2]
    if dtype == torch.float64:
        return ((high >> 6) * 2.0**26 + (low >> 6)).to(torch.float64) * 2.0**-52
    return ((high >> 8).to(torch.float64) * 2.0**-24).to(dtype)


__all__ = ["query_seeds", "uniform"]
