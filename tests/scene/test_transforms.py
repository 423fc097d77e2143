"""Rigid transforms: rotation_zyx conventions, its tensor (differentiable) form, inverse."""

from __future__ import annotations

import math

import torch

from torchflow.scene import transforms


def test_yaw_turns_left_and_pitch_raises_the_nose():
    forward = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    torch.testing.assert_close(
        transforms.rotation_zyx(90.0) @ forward, torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
    )
    up = transforms.rotation_zyx(0.0, 30.0) @ forward
    torch.testing.assert_close(up, torch.tensor([math.cos(math.pi / 6), 0.0, 0.5], dtype=torch.float64))


def test_tensor_angles_give_the_same_matrix_and_its_gradient():
    angles = torch.tensor([12.0, -3.0, 1.5], dtype=torch.float64, requires_grad=True)
    assert torch.equal(transforms.rotation_zyx(*angles.detach()), transforms.rotation_zyx(12.0, -3.0, 1.5))
    assert torch.autograd.gradcheck(lambda a: transforms.rotation_zyx(a[0], a[1], a[2]), (angles,))
    # d R / d yaw at yaw = 0 is (pi / 180) [e_z]x
    yaw = torch.tensor(0.0, dtype=torch.float64, requires_grad=True)
    jacobian = torch.autograd.functional.jacobian(lambda y: transforms.rotation_zyx(y), yaw)
    skew = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]], dtype=torch.float64)
    torch.testing.assert_close(jacobian, skew * math.pi / 180)
    mixed = transforms.rotation_zyx(torch.tensor(10.0, dtype=torch.float32), 5.0)
    assert mixed.dtype == torch.float32


def test_inverse_composes_to_identity():
    pose = transforms.rigid(transforms.rotation_zyx(20.0, 5.0, -3.0), (1.0, -2.0, 0.5))
    torch.testing.assert_close(transforms.inverse(pose) @ pose, torch.eye(4, dtype=torch.float64))
