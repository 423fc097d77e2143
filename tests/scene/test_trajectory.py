"""Tests of `torchflow.scene.trajectory`: Keyframes and the rigid-pose check its poses go through."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from torchflow import Intrinsics
from torchflow.errors import UserError
from torchflow.scene import primitives, transforms
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.scene.trajectory import (
    RIGID_TOLERANCE,
    CameraAxes,
    ConstantVelocity,
    Keyframes,
    OnboardCamera,
    Static,
    Trajectory,
    rigid_pose,
)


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


class FixedPose(Trajectory):
    """A user's trajectory that always gives one pose (the library does not check what it returns)."""

    def __init__(self, value):
        self.value = value

    def pose(self, t: float) -> torch.Tensor:
        return self.value.clone()


CAM = Intrinsics(fx=100.0, fy=100.0, cx=32.0, cy=24.0, width=64, height=48)


class TestPosesEnteringAScene:
    """A trajectory is checked once, where it enters a scene (CameraRig, SceneObject): rigid poses only."""

    @pytest.mark.parametrize("bad", BAD_POSES.values(), ids=BAD_POSES.keys())
    def test_camera_pose_must_be_rigid(self, bad):
        value, message = bad
        with pytest.raises(ValueError, match=r"^CameraRig.trajectory.pose\(0\) must be " + message):
            CameraRig(CAM, FixedPose(value))

    @pytest.mark.parametrize("bad", BAD_POSES.values(), ids=BAD_POSES.keys())
    def test_object_pose_must_be_rigid(self, bad):
        value, message = bad
        with pytest.raises(
            ValueError, match=r"^SceneObject 'crate': trajectory.pose\(0\) must be " + message
        ):
            SceneObject("crate", primitives.box((0.0, 0.0, 0.5), (1.0, 1.0, 1.0)), 1, FixedPose(value))

    def test_zero_and_scaled_camera_rotations(self):
        zero = transforms.rigid(torch.zeros(3, 3), (0.0, 0.0, 1.5))
        scaled_camera = transforms.rigid(transforms.WORLD_R_CAMERA * 2.0, (0.0, 0.0, 1.5))
        for value in (zero, scaled_camera):
            with pytest.raises(UserError, match="orthonormal rotation"):
                CameraRig(CAM, FixedPose(value))
            with pytest.raises(UserError, match="orthonormal rotation"):
                CameraRig(CAM, CameraAxes(FixedPose(value)))

    def test_rigid_user_trajectories_enter(self):
        rig = CameraRig(CAM, FixedPose(pose(10.0, at=(0.0, 0.0, 1.5))))
        box = SceneObject("box", primitives.box((0.0, 0.0, 0.5), (1.0, 1.0, 1.0)), 0, FixedPose(pose(5.0)))
        scene = Scene((box,), rig, num_frames=2)
        assert torch.equal(scene.camera_pose(1), pose(10.0, at=(0.0, 0.0, 1.5)))
        assert torch.equal(
            scene.translated((1.0, 0.0, 0.0)).object_poses(0)[0], pose(5.0, at=(1.0, 0.0, 0.0))
        )

    def test_not_a_trajectory(self):
        with pytest.raises(UserError, match=r"CameraRig.trajectory must be a Trajectory \(with a pose\(t\)"):
            CameraRig(CAM, torch.eye(4))


class TestContinuousTime:
    """A real-valued time between two frames lies on the trajectory; the scene reads its frames there."""

    def test_constant_velocity_between_frames_is_the_straight_line(self):
        path = ConstantVelocity(start=(1.0, 2.0, 0.5), velocity=(3.0, -1.0, 0.25), yaw_deg=20.0)
        before, after, between = path.pose(0.2), path.pose(0.3), path.pose(0.25)
        torch.testing.assert_close(between[:3, 3], (before[:3, 3] + after[:3, 3]) / 2)
        assert torch.equal(between[:3, :3], before[:3, :3])
        torch.testing.assert_close(between[:3, 3], torch.tensor([1.75, 1.75, 0.5625], dtype=torch.float64))

    def test_onboard_camera_between_frames_follows_its_formula(self):
        path = OnboardCamera(start=(0.0, 0.0, 1.5), speed=4.0, yaw_amplitude_deg=0.25,
                             pitch_amplitude_deg=0.25, period_s=0.5)  # fmt: skip
        t = 0.1375
        phase = 2 * math.pi * t / 0.5
        yaw, pitch = 0.25 * math.sin(phase), 0.25 * math.sin(phase + math.pi / 2)
        expected = transforms.rigid(transforms.rotation_zyx(yaw, pitch) @ transforms.WORLD_R_CAMERA,
                                    (4.0 * t, 0.0, 1.5))  # fmt: skip
        torch.testing.assert_close(path.pose(t), expected, atol=1e-12, rtol=0)

    def test_keyframes_between_keys_interpolate(self):
        keys = Keyframes([0.0, 0.1], [pose(0.0), pose(10.0, at=(1.0, 0.0, 0.0))])
        torch.testing.assert_close(keys.pose(0.025), pose(2.5, at=(0.25, 0.0, 0.0)))

    def test_scene_reads_real_valued_frames_on_the_trajectories(self):
        camera = OnboardCamera(start=(0.0, 0.0, 1.5), speed=5.0, yaw_amplitude_deg=1.0, period_s=0.4)
        car = ConstantVelocity(start=(10.0, 1.0, 0.0), velocity=(-6.0, 0.0, 0.0))
        objects = (
            SceneObject("box", primitives.box((0.0, 0.0, 0.5), (4.0, 1.8, 1.0)), 0),
            SceneObject("car", primitives.box((0.0, 0.0, 0.5), (4.0, 1.8, 1.0)), 1, car),
        )
        intrinsics = Intrinsics(fx=100.0, fy=100.0, cx=32.0, cy=24.0, width=64, height=48)
        scene = Scene(objects, CameraRig(intrinsics, camera, baseline=0.5), num_frames=5, fps=20.0)
        assert scene.time(2.5) == 2.5 / 20.0
        assert torch.equal(scene.camera_pose(2.5), camera.pose(2.5 / 20.0))
        right = scene.camera_pose(2.5, "right")
        torch.testing.assert_close(right[:3, 3] - scene.camera_pose(2.5)[:3, 3], right[:3, 0] * 0.5)
        torch.testing.assert_close(scene.object_poses(2.5)[1], car.pose(0.125))
        verts, faces, face_object = scene.world_triangles(2.5)
        before, after = scene.world_triangles(2)[0], scene.world_triangles(3)[0]
        torch.testing.assert_close(verts, (before + after) / 2)  # every object moves linearly here
        assert torch.equal(faces, scene.world_triangles(2)[1])
        # an int frame and the same real-valued frame are one instant
        assert torch.equal(scene.camera_pose(3.0), scene.camera_pose(3))
        assert torch.equal(scene.camera_T_objects(np.float32(1.5)), scene.camera_T_objects(1.5))

    @pytest.mark.parametrize("bad", [-0.51, 4.6, math.nan, math.inf, "2", True, None])
    def test_frames_outside_the_shutter_span_are_refused(self, bad):
        scene = Scene((), CameraRig(Intrinsics(10.0, 10.0, 4.0, 4.0, 8, 8), OnboardCamera()), num_frames=5)
        with pytest.raises(UserError, match=r"frame must be a frame in \[0, 4\] or a real-valued time"):
            scene.camera_pose(bad)
        assert scene.time(-0.5) == -0.5 / 24.0 and scene.time(4.5) == 4.5 / 24.0

    @pytest.mark.parametrize(
        "path",
        [
            Static(),
            ConstantVelocity((0, 0, 0), (1, 0, 0)),
            OnboardCamera(speed=1.0),
            Keyframes([0.0, 1.0], [pose(), pose(at=(1.0, 0.0, 0.0))]),
            CameraAxes(Static()),
        ],  # fmt: skip
    )
    @pytest.mark.parametrize("bad", [math.nan, -math.inf, "0.5", True])
    def test_non_finite_times_are_refused(self, path, bad):
        with pytest.raises(UserError, match="t must be a finite real number of seconds"):
            path.pose(bad)
