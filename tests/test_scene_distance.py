"""A scene's signed distance, batched per kind of primitive: values, minimum over primitives, gradients."""
import math

import torch

from torchsgfp.worlds import Box, Cylinder, Scene, Sphere


def test_distance_is_the_least_over_primitives_of_several_kinds():
    scene = Scene([Box([0, 0, 0], [2, 2, 2]), Box([5, 0, 0], [1, 1, 1]), Sphere([0, 4, 0], 1.0),
                   Cylinder([0, 0, 5], 0.5, 2.0)], [[-10, -10, -10], [10, 10, 10]])
    points = torch.tensor([[0.0, 0.0, 0.0],    # box centre: 1 deep
                           [3.0, 0.0, 0.0],    # 2 from the first box, 1.5 from the second
                           [0.0, 4.0, 0.5],    # inside the sphere, 0.5 deep
                           [0.0, 1.5, 5.0],    # 1 from the cylinder's side
                           [3.0, 3.0, 1.0]], dtype=torch.float64)  # nearest: the sphere, sqrt(11) - 1
    # hand values: each primitive's distance, then the least
    expected = torch.tensor([-1.0, 1.5, -0.5, 1.0, math.sqrt(11) - 1.0],
                            dtype=torch.float64)
    torch.testing.assert_close(scene.signed_distance(points), expected)
    torch.testing.assert_close(scene.distance(points.reshape(5, 1, 3)), expected.reshape(5, 1))


def test_gradient_is_finite_at_a_sphere_centre_and_inside_a_box():
    scene = Scene([Box([0, 0, 0], [2, 2, 2]), Sphere([0, 4, 0], 1.0)], [[-5, -5, -5], [5, 5, 5]])
    points = torch.tensor([[0.0, 4.0, 0.0], [0.2, 0.0, 0.0], [2.0, 0.0, 0.0]], requires_grad=True)
    (grad,) = torch.autograd.grad(scene.distance(points).sum(), points)
    assert torch.isfinite(grad).all()
    torch.testing.assert_close(grad[1], torch.tensor([1.0, 0.0, 0.0]))  # nearest face +x, 0.8 away
    torch.testing.assert_close(grad[2], torch.tensor([1.0, 0.0, 0.0]))  # 1 m out of the +x face
