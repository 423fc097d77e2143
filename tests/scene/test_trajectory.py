"""Tests of `torchflow.scene.trajectory`: Keyframes and the rigid-pose check its poses go through."""

from __future__ import annotations

import math

import pytest
import torch

from torchflow.scene import transforms
from torchflow.scene.trajectory import RIGID_TOLERANCE, Keyframes, rigid_pose


def pose(
    yaw_deg: float = 0.0, pitch_deg: float = 0.0, roll_deg: float = 0.0, at=(0.0, 0.0, 0.0)
) -> torch.Tensor:
    return transforms.rigid(transforms.rotation_zyx(yaw_deg, pitch_deg, roll_deg), at)


def scaled(factor: float) -> torch.Tensor:
    bad = pose(30.0, 10.0)
    bad[:3, :3] *= factor
    return bad


def sheared() -> torch.Tensor:
    bad = torch.eye(4, dtype=torch.float64)
    bad[0, 1] = 0.5
    return bad


def projective() -> torch.Tensor:
    bad = pose(at=(1.0, 2.0, 3.0))
    bad[3] = torch.tensor([0.0, 0.0, 0.1, 1.0], dtype=torch.float64)
    return bad


def mirrored() -> torch.Tensor:
    return torch.diag(torch.tensor([1.0, -1.0, 1.0, 1.0], dtype=torch.float64))


def non_finite(value: float) -> torch.Tensor:
    bad = pose()
    bad[1, 3] = value
    return bad


ORTHONORMAL = "rigid, with an orthonormal rotation"
LAST_ROW = r"rigid, with last row \(0, 0, 0, 1\), got "
BAD_POSES = {
    "scale 2": (scaled(2.0), ORTHONORMAL + r" .* up to 3 "),
    "scale 1.00001": (scaled(1.00001), ORTHONORMAL),
    "shear": (sheared(), ORTHONORMAL),
    "projective last row": (projective(), LAST_ROW + r"\[0\.0, 0\.0, 0\.1, 1\.0\]"),
    "last row scaled": (pose() * 2.0, LAST_ROW + r"\[0\.0, 0\.0, 0\.0, 2\.0\]"),
    "all zeros": (torch.zeros(4, 4), LAST_ROW + r"\[0\.0, 0\.0, 0\.0, 0\.0\]"),
    "rotation all zeros": (transforms.rigid(torch.zeros(3, 3), (1.0, 2.0, 3.0)), ORTHONORMAL),
    "mirror": (mirrored(), r"rigid, with a rotation of determinant \+1 \(no mirror\), got -1"),
    "NaN": (non_finite(math.nan), "finite, got"),
    "infinity": (non_finite(math.inf), "finite, got"),
    "3x4": (pose()[:3], r"a \(4, 4\) transform, got shape \(3, 4\)"),
}


class TestRigidPose:
    def test_smoke(self):
        out = rigid_pose(pose(10.0, 20.0, 30.0, (1.0, 2.0, 3.0)), "p")
        assert out.dtype == torch.float64 and out.shape == (4, 4) and out.device.type == "cpu"
        assert torch.equal(out, pose(10.0, 20.0, 30.0, (1.0, 2.0, 3.0)))

    def test_nested_lists_and_float32(self):
        float32 = pose(33.0, -12.0, 5.0, (1.0, 2.0, 3.0)).float()
        assert torch.equal(rigid_pose(float32.tolist(), "p"), float32.double())

    def test_within_tolerance(self):
        noisy = pose(45.0)
        noisy[0, 0] += RIGID_TOLERANCE / 10
        assert torch.equal(rigid_pose(noisy, "p"), noisy)

    @pytest.mark.parametrize("bad", BAD_POSES.values(), ids=BAD_POSES.keys())
    def test_exception(self, bad):
        value, message = bad
        with pytest.raises(ValueError, match=r"^my pose must be " + message):
            rigid_pose(value, "my pose")


class TestKeyframes:
    @pytest.mark.parametrize("bad", BAD_POSES.values(), ids=BAD_POSES.keys())
    def test_non_rigid_pose_names_its_index(self, bad):
        value, message = bad
        with pytest.raises(ValueError, match=r"^Keyframes poses\[2\] must be " + message):
            Keyframes([0.0, 1.0, 2.0], [pose(), pose(at=(1.0, 0.0, 0.0)), value])

    def test_interpolates_valid_poses(self):
        keys = Keyframes([0.0, 2.0], [pose(0.0, at=(0.0, 0.0, 0.0)), pose(90.0, at=(4.0, 2.0, 0.0))])
        torch.testing.assert_close(keys.pose(1.0), pose(45.0, at=(2.0, 1.0, 0.0)))
        assert torch.equal(keys.pose(-1.0), pose()) and torch.equal(
            keys.pose(3.0), pose(90.0, at=(4.0, 2.0, 0.0))
        )
        assert keys.moving

    def test_times_and_poses_counts(self):
        with pytest.raises(ValueError, match="as many times as poses"):
            Keyframes([0.0, 1.0], [pose()])
