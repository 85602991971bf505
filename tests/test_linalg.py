"""linalg.spd_solve: the one symmetric positive definite solve of the path fits, the layer's backward and IK."""
import torch

from torchsgfp.linalg import spd_solve

F64 = torch.float64


def _spd(batch: int, n: int, seed: int) -> torch.Tensor:
    a = torch.randn(batch, n, n, generator=torch.Generator().manual_seed(seed), dtype=F64)
    return a @ a.mT / n + 1e-3 * torch.eye(n, dtype=F64)


def test_spd_solve_survives_a_thread_count_change():
    # torch 2.13's CPU build: after set_num_threads lowers and raises the thread count, a batched LU
    # of a few 442 x 442 systems can fail; the layer's Hessians are that size for long routes
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        torch.set_num_threads(max(2, threads))
        a = _spd(5, 442, 0)
        b = torch.randn(5, 442, 1, generator=torch.Generator().manual_seed(1), dtype=F64)
        x = spd_solve(a, b)
        assert torch.allclose(a @ x, b, atol=1e-8)
    finally:
        torch.set_num_threads(threads)


def test_spd_solve_falls_back_for_a_member_that_is_not_positive_definite():
    a = _spd(3, 6, 2)
    a[1] = torch.diag(torch.tensor([2.0, -1.0, 3.0, 1.0, -4.0, 5.0], dtype=F64))  # symmetric, indefinite
    b = torch.randn(3, 6, 2, generator=torch.Generator().manual_seed(3), dtype=F64)
    x = spd_solve(a, b)
    assert torch.allclose(a @ x, b, atol=1e-9)


def test_spd_solve_returns_the_right_hand_sides_dtype_solved_wide():
    a = _spd(2, 40, 4).float()
    b = torch.randn(2, 40, 3, generator=torch.Generator().manual_seed(5))
    x = spd_solve(a, b)
    assert x.dtype == torch.float32
    exact = torch.linalg.solve(a.double(), b.double())
    assert (x.double() - exact).abs().max() < 1e-4 * exact.abs().max()
