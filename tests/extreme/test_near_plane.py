"""The near plane: faces crossing it, a camera inside a building or under the road, objects passing
through it and behind the camera between two frames."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from tests.extreme.helpers import (
    SMALL,
    assert_no_nan_where_valid,
    camera_pose,
    fixed_camera,
    ground,
    homography_flow,
    pixel_centres,
    reprojection,
    scene_of,
    two_poses,
)
from tests.raster.helpers import assert_matches_reference, coverage_per_face
from torchflow import interpolate, rasterize
from torchflow.scene import primitives, transforms
from torchflow.scene.scene import SceneObject
from torchflow.scene.trajectory import ConstantVelocity
from torchflow.truth import MASK_BEHIND, MASK_SKY, MASK_VALID, render_pair
from torchflow.view import FrameView

NEAR = 0.05


def rotation(yaw_deg: float, tilt_deg: float) -> torch.Tensor:
    """Rotation about the camera z axis by yaw, then a tilt about the camera x axis (into depth)."""
    a, b = math.radians(yaw_deg), math.radians(tilt_deg)
    rz = torch.tensor([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    rx = torch.tensor([[1, 0, 0], [0, math.cos(b), -math.sin(b)], [0, math.sin(b), math.cos(b)]])
    return (rx @ rz).to(torch.float64)


def crossing_quad(yaw_deg, tilt_deg, near=NEAR, size=1.2):
    """Two triangles sharing an edge, in a plane through (0.02, -0.01, near + 0.01) tilted into depth."""
    local = torch.tensor([[-1.0, -0.7, 0.0], [1.1, -0.8, 0.0], [0.9, 1.0, 0.0], [-1.2, 0.8, 0.0]]) * size
    verts = local.to(torch.float64) @ rotation(yaw_deg, tilt_deg).T
    verts = verts + torch.tensor([0.02, -0.01, near + 0.01], dtype=torch.float64)
    return verts, torch.tensor([[0, 1, 2], [0, 2, 3]])


ANGLES = [(yaw, tilt) for yaw in range(0, 360, 45) for tilt in (5, 30, 60, 85, 95, 150)]


class TestCrossingTheNearPlane:
    @pytest.mark.parametrize("yaw,tilt", ANGLES)
    def test_matches_reference_at_every_angle(self, yaw, tilt):
        verts, faces = crossing_quad(yaw, tilt)
        z = verts[:, 2]
        assert bool((z < NEAR).any() and (z > NEAR).any()), "the quad must cross the near plane"
        for dtype in (torch.float64, torch.float32):
            v = verts.to(dtype)
            frags = rasterize(v, faces, SMALL, near=NEAR)
            assert_matches_reference(frags, 0, v, faces, SMALL, near=NEAR)

    @pytest.mark.parametrize("yaw,tilt", ANGLES[::5])
    def test_clipped_shared_edge_stays_watertight(self, yaw, tilt):
        verts, faces = crossing_quad(yaw, tilt)
        count = coverage_per_face(verts, faces, SMALL, near=NEAR).sum(0)
        assert int(count.max()) <= 1
        combined = rasterize(verts, faces, SMALL, near=NEAR).face_id[0]
        assert torch.equal(combined >= 0, count == 1)

    def test_vertex_exactly_on_the_near_plane_and_at_the_camera_centre(self):
        verts = torch.tensor(
            [[0.0, 0.0, NEAR], [0.4, 0.0, 2.0], [0.0, 0.4, 2.0], [0.0, 0.0, 0.0], [-0.5, 0.3, 1.0]],
            dtype=torch.float64,
        )
        faces = torch.tensor([[0, 1, 2], [3, 2, 4], [3, 4, 1]])
        frags = rasterize(verts, faces, SMALL, near=NEAR)
        assert_matches_reference(frags, 0, verts, faces, SMALL, near=NEAR)


def expected_box_depth(center, half, intrinsics):
    """Camera z where each pixel ray leaves an axis-aligned box (camera frame) containing the camera."""
    uu, vv = pixel_centres(intrinsics)
    rays = ((uu - intrinsics.cx) / intrinsics.fx, (vv - intrinsics.cy) / intrinsics.fy, torch.ones_like(uu))
    exits = []
    for r, c, h in zip(rays, center, half, strict=True):
        with torch.no_grad():
            hi, lo = (c + h) / r, (c - h) / r
        exits.append(torch.where(r > 0, hi, torch.where(r < 0, lo, math.inf)))
    return torch.stack(exits).amin(0)


class TestCameraInsideABuilding:
    CENTER, SIZE = (0.3, -0.2, 0.5), (4.0, 3.0, 5.0)

    @pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-12), (torch.float32, 1e-6)])
    def test_every_pixel_sees_the_inside_faces_at_the_closed_form_depth(self, dtype, tol):
        box = primitives.box(self.CENTER, self.SIZE)
        frags = rasterize(box.verts.to(dtype), box.faces, SMALL, near=NEAR)
        assert bool(frags.covered.all())
        half = [s / 2 for s in self.SIZE]
        expected = expected_box_depth(self.CENTER, half, SMALL)
        rel = ((frags.depth[0].double() - expected) / expected).abs()
        assert float(rel.max()) < tol
        assert not bool(torch.isnan(frags.bary).any())
        assert float((frags.bary[0].sum(-1) - 1).abs().max()) < 10 * tol

    def test_inside_faces_are_back_faces(self):
        box = primitives.box(self.CENTER, self.SIZE)
        frags = rasterize(box.verts, box.faces, SMALL, near=NEAR, cull_backfaces=True)
        assert not bool(frags.covered.any())

    def test_render_pair_inside_a_building_moving_forward(self):
        # world frame: a closed 10 × 6 × 5 m box around a camera 1.5 m up, which moves 0.5 m forward
        building = primitives.box((2.0, 0.0, 2.0), (10.0, 6.0, 5.0))
        start, end = camera_pose((0.0, 0.3, 1.5)), camera_pose((0.5, 0.3, 1.5))
        scene = scene_of(two_poses(start, end), [SceneObject("building", building, 0)])
        out = render_pair(scene, 0, outputs=("flow", "mask", "valid", "depth"), dtype=torch.float64)
        assert bool(torch.isfinite(out["depth"]).all())
        assert bool((out["mask"] != MASK_SKY).all())
        assert_no_nan_where_valid(out)
        expected, _ = reprojection(out["depth"], transforms.inverse(end) @ start, SMALL)
        valid = out["valid"]
        assert valid.float().mean() > 0.8
        assert float((out["flow"] - expected).abs()[:, valid].max()) < 1e-9


class TestCameraUnderTheRoad:
    """The road plane z = 0 is 1.5 m above the camera: its upper half sees the road from below."""

    def scene(self, second=None):
        start = camera_pose((0.0, 0.0, -1.5))
        return scene_of(
            two_poses(start, start if second is None else second), [SceneObject("road", ground(), 0)]
        )

    @pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-12), (torch.float32, 1e-5)])
    def test_road_is_visible_from_below_at_the_closed_form_depth(self, dtype, tol):
        scene = self.scene()
        verts = FrameView.of(scene, 0, dtype=dtype).verts
        frags = rasterize(verts, scene.geometry.faces, SMALL, near=NEAR)
        _, vv = pixel_centres(SMALL)
        ry = (vv - SMALL.cy) / SMALL.fy
        expected = torch.where(ry < 0, 1.5 / -ry, math.inf)
        near_enough = expected < 50.0  # well inside the 400 m road
        assert bool(frags.covered[0][ry < 0].all()) and not bool(frags.covered[0][ry > 0].any())
        rel = ((frags.depth[0].double() - expected) / expected)[near_enough].abs()
        assert float(rel.max()) < tol

    def test_road_front_face_up_is_culled_from_below(self):
        scene = self.scene()
        frags = rasterize(
            FrameView.of(scene, 0).verts, scene.geometry.faces, SMALL, near=NEAR, cull_backfaces=True
        )
        assert not bool(frags.covered.any())

    def test_flow_under_the_road_is_the_plane_homography(self):
        start, end = camera_pose((0.0, 0.0, -1.5)), camera_pose((0.8, 0.1, -1.45))
        scene = self.scene(end)
        out = render_pair(scene, 0, dtype=torch.float64)
        motion = transforms.inverse(end) @ start
        c0 = transforms.inverse(start)
        n = c0[:3, :3] @ torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
        d = float(n @ c0[:3, 3])
        k = SMALL.K
        h = k @ (motion[:3, :3] + torch.outer(motion[:3, 3], n) / d) @ torch.linalg.inv(k)
        valid = out["valid"]
        assert valid.float().mean() > 0.3
        assert float((out["flow"] - homography_flow(h, SMALL)).abs()[:, valid].max()) < 1e-6


class TestPassingThroughTheNearPlane:
    """A static camera at the origin; a box to its right drives towards it and through the near plane."""

    def scene(self, speed, length=4.0):
        # box: x (forward) 2 .. 2 + length, y -2.5 .. -0.5 (right), z -1 .. 1, its left side seen at a slant
        box = primitives.box((length / 2, 0.0, 0.0), (length, 2.0, 2.0))
        car = SceneObject(
            "car", box, 1, ConstantVelocity(start=(2.0, -1.5, 0.0), velocity=(-speed, 0.0, 0.0))
        )
        wall = primitives.grid((60.0, 40.0, -30.0), (0, -80.0, 0), (0, 0, 60.0), 2, 2)
        camera = fixed_camera((0.0, 0.0, 0.0))
        return scene_of(camera, [SceneObject("wall", wall, 0), car], fps=1.0)

    @pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
    def test_valid_where_in_front_behind_where_not(self, dtype):
        step = 2.6  # the box's front moves from 2 m to -0.6 m
        scene = self.scene(step)
        out = render_pair(scene, 0, outputs=("flow", "mask", "valid", "depth", "object_id"), dtype=dtype)
        assert_no_nan_where_valid(out)
        car = out["object_id"] == 1
        assert car.sum() > 100
        # hand-made motion of the car's points in the (static) camera frame: z decreases by `step`
        motion = torch.eye(4, dtype=torch.float64)
        motion[2, 3] = -step
        flow, z1 = reprojection(out["depth"], motion, SMALL)
        clear = car & ((z1 - NEAR).abs() > 1e-4)
        behind = clear & (z1 < NEAR)
        assert behind.sum() > 10 and (clear & (z1 > NEAR)).sum() > 10
        assert bool((out["mask"][behind] == MASK_BEHIND).all())
        assert not bool((out["mask"][clear & (z1 > NEAR)] == MASK_BEHIND).any())
        valid_car = car & out["valid"]
        assert valid_car.sum() > 10
        err = (out["flow"].double() - flow).abs()[:, valid_car]
        scale = 1.0 + flow.abs()[:, valid_car]
        assert float((err / scale).max()) < (1e-9 if dtype == torch.float64 else 1e-4)

    def test_passing_wholly_behind_the_camera(self):
        scene = self.scene(10.0)  # the whole box ends at x <= -4
        out = render_pair(scene, 0, outputs=("flow", "mask", "valid", "object_id"))
        assert_no_nan_where_valid(out)
        car = out["object_id"] == 1
        assert car.sum() > 100
        assert bool((out["mask"][car] == MASK_BEHIND).all())
        # the wall behind it becomes visible: it is valid, not occluded, where the car was
        assert bool((out["mask"][out["object_id"] == 0] == MASK_VALID).all())

    def test_backward_flow_of_points_coming_from_behind(self):
        scene = self.scene(2.6)
        out = render_pair(scene, 0, outputs=("flow_backward", "mask_backward", "valid_backward"))
        flow, mask = out["flow_backward"], out["mask_backward"]
        assert bool(torch.isfinite(flow[:, mask == 0]).all())
        assert bool(torch.isnan(flow[:, mask != 0]).all())
        assert bool((mask == MASK_VALID).any())


def test_reference_sees_the_same_near_plane_clip_as_render_pair():
    """The camera-space triangles of a scene with a box crossing the near plane match the reference."""
    box = primitives.box((0.0, 0.0, 0.0), (3.0, 1.0, 1.0))
    scene = scene_of(
        fixed_camera((0.0, 0.0, 0.0)),
        [SceneObject("b", box, 0, ConstantVelocity((0.5, -0.3, 0.1), (0, 0, 0)))],
    )
    verts = FrameView.of(scene, 0, dtype=torch.float64).verts
    assert bool((verts[:, 2] < NEAR).any() and (verts[:, 2] > NEAR).any())
    frags = rasterize(verts, scene.geometry.faces, SMALL, near=NEAR)
    ref = assert_matches_reference(frags, 0, verts, scene.geometry.faces, SMALL, near=NEAR)
    assert np.mean(ref.face_id >= 0) > 0.5


@pytest.mark.parametrize("near", [1e-10, 1e-12, 1e-16, 0.0, -1.0])
def test_near_plane_below_the_supported_minimum_is_refused(near):
    """Clipped vertices project to ~x / near pixels; below 1e-9 the screen set-up would lose coverage."""
    verts = torch.tensor([[-1.0, -1.0, -1e-3], [1.0, -1.0, -1e-3], [0.0, 1.0, 3.0]], dtype=torch.float64)
    with pytest.raises(ValueError, match="near"):
        rasterize(verts, torch.tensor([[0, 1, 2]]), SMALL, near=near)


@pytest.mark.parametrize("near", [0.05, 1e-3, 1e-6, 1e-9])
def test_tiny_near_plane_matches_reference(near):
    """A face with an edge just behind the camera plane, clipped by a near plane very close to it."""
    verts = torch.tensor([[-1.0, -1.0, -1e-3], [1.0, -1.0, -1e-3], [0.0, 1.0, 3.0]], dtype=torch.float64)
    faces = torch.tensor([[0, 1, 2]])
    frags = rasterize(verts, faces, SMALL, near=near)
    assert frags.covered.sum() > 1000
    assert_matches_reference(frags, 0, verts, faces, SMALL, near=near)


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-12), (torch.float32, 1e-5)])
@pytest.mark.parametrize("yaw,tilt", ANGLES[::4])
def test_interpolated_positions_of_clipped_faces_are_the_hit_points(yaw, tilt, dtype, tol):
    """Interpolating the camera-space vertices with the barycentrics of a clipped face gives depth · ray."""
    verts, faces = crossing_quad(yaw, tilt)
    v = verts.to(dtype)
    frags = rasterize(v, faces, SMALL, near=NEAR)
    covered = frags.covered[0]
    assert covered.sum() > 10
    points = interpolate(v, frags, faces)[0].double()
    uu, vv = pixel_centres(SMALL)
    depth = frags.depth[0].double()
    expected = torch.stack(
        ((uu - SMALL.cx) / SMALL.fx * depth, (vv - SMALL.cy) / SMALL.fy * depth, depth), -1
    )
    assert bool((depth[covered] >= NEAR * (1 - 1e-6)).all())
    err = (points - expected).abs().amax(-1)[covered] / depth[covered]
    assert float(err.max()) < tol
