import math

import numpy as np
import pytest
import torch
from hypothesis import given, strategies as st

from torchsgfp import validate
from torchsgfp.errors import InvalidInputError, ScheduleError


@pytest.mark.parametrize("value", [0.45, np.float64(0.45), np.float32(0.45), torch.tensor(0.45),
                                   torch.tensor(0.45, dtype=torch.float64), np.array(0.45)])
def test_real_accepts_every_numeric_scalar_type(value):
    got = validate.real(value, "p_safe", gt=0, lt=1)
    assert type(got) is float and got == pytest.approx(0.45, abs=1e-7)


@pytest.mark.parametrize("value", ["0.1", True, np.bool_(True), None, [0.1], torch.tensor([0.1, 0.2]),
                                   torch.tensor(True), complex(1, 0), np.array([0.1]), torch.empty((), device="meta")])
def test_real_refuses_what_is_not_one_real_number(value):
    with pytest.raises(InvalidInputError, match=r"^resolution must be a finite real number > 0, got "):
        validate.real(value, "resolution", gt=0)


@pytest.mark.parametrize("value,message", [
    (float("nan"), r"x must be a finite real number in \(0, 1\), got nan"),
    (0.0, r"in \(0, 1\), got 0.0"),
    (1, r"in \(0, 1\), got 1"),
    (float("inf"), r"got inf"),
])
def test_real_bounds_and_nan(value, message):
    with pytest.raises(InvalidInputError, match=message):
        validate.real(value, "x", gt=0, lt=1)


def test_real_may_allow_infinity_and_raise_another_error_class():
    assert validate.real(float("inf"), "max_range", gt=0, finite=False) == math.inf
    with pytest.raises(ScheduleError, match=r"eta0 must be a finite real number > 0"):
        validate.real(-1, "eta0", gt=0, error=ScheduleError)
    with pytest.raises(InvalidInputError, match=r"must be a real number >= 0, got nan"):
        validate.real(float("nan"), "y", ge=0, finite=False)


@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(-10, 10), st.floats(-10, 10))
def test_real_is_the_bounds_check_for_any_float(x, a, b):
    lo, hi = min(a, b), max(a, b)
    inside = math.isfinite(x) and lo <= x <= hi
    try:
        got = validate.real(np.float64(x), "x", ge=lo, le=hi)
    except InvalidInputError:
        assert not inside
    else:
        assert inside and got == x


@pytest.mark.parametrize("value", [7, np.int64(7), np.uint8(7), torch.tensor(7), 7.0, np.float32(7.0)])
def test_integer_accepts_integral_values_of_any_type(value):
    got = validate.integer(value, "max_iterations", ge=1)
    assert type(got) is int and got == 7


@pytest.mark.parametrize("value", [7.5, "7", True, float("inf"), float("nan"), 0, torch.tensor([7])])
def test_integer_refuses_fractions_strings_bools_and_out_of_range(value):
    with pytest.raises(InvalidInputError, match=r"^max_iterations must be an integer >= 1, got "):
        validate.integer(value, "max_iterations", ge=1)


@pytest.mark.parametrize("value", [-1, 2**64, 99999999999999999999999, 2**70])
def test_seed_refuses_what_a_torch_generator_cannot_take(value):
    with pytest.raises(InvalidInputError, match=r"--seed must be an integer in \[0, 18446744073709551615\]"):
        validate.seed(value, "--seed")


@pytest.mark.parametrize("value", [0, 2**64 - 1, np.uint64(2**64 - 1), 12345])
def test_every_accepted_seed_seeds_a_generator(value):
    s = validate.seed(value)
    torch.Generator().manual_seed(s)  # raises for a seed out of its range
    assert s == int(value)
