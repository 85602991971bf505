"""Path smoothness figures (torchsgfp.smoothness) on paths whose answer is known."""
import math

import torch

from torchsgfp.smoothness import sign_changes_per_10m, total_turning, turning_ratio


def _arc(radius, angle, n=400):
    a = torch.linspace(0, angle, n, dtype=torch.float64)
    return torch.stack([radius * a.sin(), radius * (1 - a.cos())], -1)


def test_a_quarter_circle_turns_a_quarter_turn_and_never_changes_sign():
    xy = _arc(5.0, math.pi / 2)
    assert abs(total_turning(xy) - math.pi / 2) < 5e-3  # headings of 2 cm chords
    assert abs(turning_ratio(xy) - 1.0) < 0.05  # averaging over 3 m of a 7.9 m arc keeps its turn
    assert sign_changes_per_10m(xy) == 0.0


def test_a_wiggle_about_a_straight_line_scores_high():
    x = torch.linspace(0, 20, 2000, dtype=torch.float64)
    wiggle = torch.stack([x, 0.1 * torch.sin(2 * math.pi * x / 2.0) + 0.05 * x], -1)  # 2 m period
    assert turning_ratio(wiggle) > 3
    # the curvature changes sign twice per period: about 10 times per 10 m
    assert 8 <= sign_changes_per_10m(wiggle) <= 12


def _integrate(curvature, step=0.001):
    """Positions of a unit-speed path with the given curvature per ``step`` metres of arc length."""
    heading = torch.cat([torch.zeros(1, dtype=torch.float64), (curvature * step).cumsum(0)])
    return torch.cat([torch.zeros(1, 2, dtype=torch.float64),
                      (step * torch.stack([heading.cos(), heading.sin()], -1)).cumsum(0)])


def test_an_s_bend_changes_sign_once():
    k = torch.full((6000,), 1 / 3.0, dtype=torch.float64)
    s_bend = _integrate(torch.cat([k, -k]))  # 6 m turning left, then 6 m turning right
    assert abs(sign_changes_per_10m(s_bend) - 10.0 / 12.0) < 0.02
    assert turning_ratio(s_bend) < 1.5
