"""Symmetric positive definite solves that every part of the library shares."""
from __future__ import annotations

import torch


def spd_solve(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``a^-1 b`` for symmetric positive definite ``a (..., n, n)`` and ``b (..., n, k)``, by Cholesky,
    in float64 where the device has it; returned in ``b``'s dtype.

    Cholesky, not LU: on torch 2.13's CPU (MKL) build, once ``torch.set_num_threads`` lowers and raises
    the thread count (as the RRT* baseline does around OMPL), a batched LU of a few 442 x 442
    systems fails ("Pivots given to lu_solve must all be greater or equal to 1"); Cholesky does not.
    A batch member that is not positive definite after all (``a`` singular or indefinite) is
    solved by LU instead (one host read of the factorisations' status).
    """
    wide = torch.float64 if a.device.type != "mps" else a.dtype
    a, rhs = a.to(wide), b.to(wide)
    factor, info = torch.linalg.cholesky_ex(a)
    x = torch.cholesky_solve(rhs.expand(*a.shape[:-2], *rhs.shape[-2:]), factor)
    bad = info != 0
    if bool(bad.any()):
        x[bad] = torch.linalg.solve(a[bad], rhs.expand_as(x)[bad])
    return x.to(b.dtype)


__all__ = ["spd_solve"]
