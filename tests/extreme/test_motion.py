"""Extreme motion: displacement beyond the image width, 10°+ yaw between frames, zero motion, an object
moving exactly with the camera, and rotation about the optical axis."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch

from tests.extreme.helpers import (
    MEDIUM,
    SMALL,
    assert_no_nan_where_valid,
    camera_motion,
    camera_pose,
    ground,
    homography_flow,
    pixel_centres,
    reprojection,
    rotation_homography,
    scene_of,
    two_poses,
)
from torchflow.scene import primitives
from torchflow.scene.presets import S1_SPEED, paper_sequence
from torchflow.scene.scene import CameraRig, SceneObject
from torchflow.scene.trajectory import ConstantVelocity, OnboardCamera
from torchflow.truth import MASK_BEHIND, MASK_LEAVES, MASK_OCCLUDED, MASK_SKY, MASK_VALID, render_pair

OUTPUTS = ("flow", "mask", "valid", "depth", "object_id")


def street(name="S4T1", camera=None, intrinsics=MEDIUM):
    scene = paper_sequence(name, size=intrinsics.size)
    return scene if camera is None else replace(scene, camera=CameraRig(scene.intrinsics, camera))


def assert_reprojection(out, motion, intrinsics, tol):
    """Valid pixels carry the depth-and-pose reprojection; the masks agree with where it lands."""
    expected, z1 = reprojection(out["depth"], motion, intrinsics)
    valid = out["valid"]
    err = (out["flow"].double() - expected).abs()[:, valid]
    assert float(err.max()) < tol, f"flow differs from the reprojection by {float(err.max()):.3g} px"
    uu, vv = pixel_centres(intrinsics)
    u1, v1 = uu + expected[0], vv + expected[1]
    margin = 1e-6
    inside = (
        (u1 > margin) & (u1 < intrinsics.width - margin) & (v1 > margin) & (v1 < intrinsics.height - margin)
    )
    outside = (
        (u1 < -margin) | (u1 > intrinsics.width + margin) | (v1 < -margin) | (v1 > intrinsics.height + margin)
    )
    surface = torch.isfinite(out["depth"])
    mask = out["mask"]
    assert torch.equal(mask == MASK_SKY, ~surface)
    in_front = surface & (z1 > 0.05 * (1 + 1e-9))
    behind = surface & (z1 < 0.05 * (1 - 1e-9))
    assert bool((mask[behind] == MASK_BEHIND).all())
    assert bool((mask[in_front & outside] == MASK_LEAVES).all())
    assert bool(((mask[in_front & inside] == MASK_VALID) | (mask[in_front & inside] == MASK_OCCLUDED)).all())
    return expected


class TestDisplacementBeyondTheImageWidth:
    SPEED = 100 * 4 * S1_SPEED  # 100 × S4: 720 m/s, 30 m a frame

    @pytest.mark.parametrize(
        "dtype,tol", [(torch.float64, 1e-9), (torch.float32, 2e-4)]
    )  # seen 7e-15, 1.1e-5
    def test_forward_at_100x_s4(self, dtype, tol):
        scene = street(camera=OnboardCamera(start=(0.0, -1.75, 1.5), speed=self.SPEED))
        out = render_pair(scene, 0, outputs=OUTPUTS, dtype=dtype)
        assert_no_nan_where_valid(out)
        expected = assert_reprojection(out, camera_motion(scene), scene.intrinsics, tol)
        surface = torch.isfinite(out["depth"])
        far_moves = surface & (expected.norm(dim=0) > scene.intrinsics.width)
        assert far_moves.sum() > 100, "some points must move by more than the image width"
        assert bool((out["mask"][far_moves] != MASK_VALID).all())
        assert out["valid"].sum() > 50

    def test_sideways_by_30m(self):
        start = camera_pose((0.0, -1.75, 1.5))
        scene = street(camera=two_poses(start, camera_pose((0.0, 28.25, 1.5)), fps=24.0))
        out = render_pair(scene, 0, outputs=OUTPUTS, dtype=torch.float64)
        assert_no_nan_where_valid(out)
        expected = assert_reprojection(out, camera_motion(scene), scene.intrinsics, 1e-9)
        assert float(expected.norm(dim=0)[torch.isfinite(out["depth"])].max()) > scene.intrinsics.width


class TestLargeRotation:
    @pytest.mark.parametrize("yaw", [10.0, 12.5, -25.0])
    @pytest.mark.parametrize(
        "dtype,tol", [(torch.float64, 1e-9), (torch.float32, 2e-4)]
    )  # seen 9e-14, 2.2e-5
    def test_yaw_between_frames_is_the_rotation_homography(self, yaw, dtype, tol):
        position = (0.0, -1.75, 1.5)
        scene = street("S1T1", two_poses(camera_pose(position, pitch=-2.0), camera_pose(position, yaw, -1.0)))
        out = render_pair(scene, 0, outputs=OUTPUTS, dtype=dtype)
        assert_no_nan_where_valid(out)
        expected = homography_flow(rotation_homography(scene), scene.intrinsics)
        valid = out["valid"]
        assert valid.float().mean() > 0.3
        assert float((out["flow"].double() - expected).abs()[:, valid].max()) < tol
        # a rotation about the camera centre cannot occlude: every surface point is valid or leaves
        assert not bool((out["mask"] == MASK_OCCLUDED).any()) and not bool((out["mask"] == MASK_BEHIND).any())
        assert_reprojection(out, camera_motion(scene), scene.intrinsics, tol)

    @pytest.mark.parametrize("roll", [7.0, -30.0, 90.0])
    @pytest.mark.parametrize(
        "dtype,tol", [(torch.float64, 1e-9), (torch.float32, 1e-4)]
    )  # seen 2e-14, 6.6e-6
    def test_rotation_about_the_optical_axis_is_the_closed_form(self, roll, dtype, tol):
        cam = SMALL  # fx == fy, so the image rotates rigidly about the principal point
        scene = scene_of(
            two_poses(camera_pose(pitch=-10.0), camera_pose(pitch=-10.0, roll=roll)),
            [
                SceneObject("ground", ground(), 0),
                SceneObject("box", primitives.box((8.0, 1.0, 1.0), (2, 2, 2)), 1),
            ],
            cam,
        )
        out = render_pair(scene, 0, outputs=OUTPUTS, dtype=dtype)
        assert_no_nan_where_valid(out)
        uu, vv = pixel_centres(cam)
        c, s = math.cos(math.radians(roll)), math.sin(math.radians(roll))
        x, y = uu - cam.cx, vv - cam.cy
        expected = torch.stack((c * x + s * y - x, -s * x + c * y - y))
        valid = out["valid"]
        assert valid.float().mean() > 0.2
        err = (out["flow"].double() - expected).abs()[:, valid]
        assert float(err.max()) < tol
        # pixels whose rotated position is well inside the image are valid (or sky)
        u1, v1 = uu + expected[0], vv + expected[1]
        inside = (u1 > 0.01) & (u1 < cam.width - 0.01) & (v1 > 0.01) & (v1 < cam.height - 0.01)
        surface = out["mask"] != MASK_SKY
        assert torch.equal(valid[surface & inside], torch.ones_like(valid[surface & inside]))


def still(scene):
    """The scene with every object and the camera held at their frame-0 poses."""
    objects = tuple(
        replace(o, trajectory=ConstantVelocity(o.trajectory.start, (0.0, 0.0, 0.0), o.trajectory.yaw_deg))
        if isinstance(o.trajectory, ConstantVelocity)
        else o
        for o in scene.objects
    )
    camera = OnboardCamera(start=(0.0, -1.75, 1.5), speed=0.0)
    return replace(scene, objects=objects, camera=CameraRig(scene.intrinsics, camera))


class TestNoRelativeMotion:
    @pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
    @pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (1e5, 0.0, 0.0), (1e6, -1e6, 0.0)])
    def test_zero_motion_gives_exact_zero(self, dtype, offset):
        scene = still(street("complex-S1T1", intrinsics=SMALL)).translated(offset)
        out = render_pair(scene, 0, outputs=OUTPUTS + ("flow_backward", "mask_backward"), dtype=dtype)
        surface = torch.isfinite(out["depth"])
        assert torch.equal(out["valid"], surface)
        assert torch.equal(out["mask_backward"] == MASK_VALID, surface)
        zero = torch.zeros_like(out["flow"][:, surface])
        assert torch.equal(out["flow"][:, surface], zero) and torch.equal(
            out["flow_backward"][:, surface], zero
        )

    @pytest.mark.parametrize("dtype,tol", [(torch.float32, 0.0), (torch.float64, 1e-12)])
    def test_object_moving_with_the_camera_has_zero_flow(self, dtype, tol):
        speed = 10.0
        car = primitives.box((0.0, 0.0, 0.75), (4.0, 1.8, 1.5))
        objects = [
            SceneObject("ground", ground(), 0),
            SceneObject("car", car, 1, ConstantVelocity((8.0, -1.75, 0.0), (speed, 0.0, 0.0))),
        ]
        scene = scene_of(OnboardCamera(start=(0.0, -1.75, 1.5), speed=speed), objects, SMALL, fps=24.0)
        out = render_pair(scene, 0, outputs=OUTPUTS, dtype=dtype)
        assert_no_nan_where_valid(out)
        on_car = out["object_id"] == 1
        assert on_car.sum() > 100
        assert bool((out["mask"][on_car] == MASK_VALID).all())
        assert float(out["flow"][:, on_car].abs().max()) <= tol
        # the ground around it does move
        on_ground = (out["object_id"] == 0) & out["valid"]
        assert float(out["flow"][:, on_ground].norm(dim=0).max()) > 1.0
