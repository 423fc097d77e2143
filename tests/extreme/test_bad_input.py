"""Bad input: NaN/Inf vertices, poses and intrinsics raise ValueError; an empty scene and a scene with
nothing in view give a well-defined empty result (all sky, mask 1, flow NaN)."""

from __future__ import annotations

import math

import pytest
import torch

from tests.extreme.helpers import SMALL, camera_pose, fixed_camera, ground, scene_of, two_poses
from torchflow import Intrinsics, Mesh, rasterize
from torchflow.scene import primitives, transforms
from torchflow.scene.scene import SceneObject
from torchflow.scene.trajectory import ConstantVelocity, Keyframes, OnboardCamera, Static, Trajectory
from torchflow.truth import MASK_SKY, render_pair

NAN, INF = float("nan"), float("inf")
ALL_OUTPUTS = ("flow", "mask", "valid", "flow_backward", "mask_backward", "valid_backward", "depth",
               "object_id", "face_id")  # fmt: skip


class TestNonFiniteVertices:
    @pytest.mark.parametrize("bad", [NAN, INF, -INF])
    @pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
    def test_rasterize_raises(self, bad, dtype):
        verts = torch.tensor([[0.0, 0.0, 2.0], [1.0, 0.0, 2.0], [0.0, 1.0, 2.0]], dtype=dtype)
        verts[1, 2] = bad
        with pytest.raises(ValueError, match="verts_cam"):
            rasterize(verts, torch.tensor([[0, 1, 2]]), SMALL)

    @pytest.mark.parametrize("bad", [NAN, INF])
    def test_mesh_raises(self, bad):
        verts = torch.tensor([[0.0, 0.0, 2.0], [1.0, 0.0, 2.0], [0.0, bad, 2.0]])
        with pytest.raises(ValueError, match="Mesh.verts"):
            Mesh(verts, torch.tensor([[0, 1, 2]]))

    def test_finite_vertices_that_overflow_float32_raise(self):
        verts = torch.tensor([[0.0, 0.0, 2.0], [1.0, 0.0, 2.0], [0.0, 1e39, 2.0]], dtype=torch.float64)
        with pytest.raises(ValueError, match="verts_cam"):
            rasterize(verts.float(), torch.tensor([[0, 1, 2]]), SMALL)


class TestNonFinitePoses:
    def test_keyframes_pose_with_nan_raises(self):
        pose = camera_pose()
        pose[0, 3] = NAN
        with pytest.raises(ValueError, match="Keyframes poses"):
            Keyframes([0.0, 1.0], [camera_pose(), pose])

    @pytest.mark.parametrize("bad", [NAN, INF])
    def test_keyframes_time_raises(self, bad):
        with pytest.raises(ValueError, match="Keyframes times"):
            Keyframes([0.0, bad], [camera_pose(), camera_pose()])

    @pytest.mark.parametrize(
        "make",
        [
            lambda: ConstantVelocity((0.0, NAN, 0.0), (1.0, 0.0, 0.0)),
            lambda: ConstantVelocity((0.0, 0.0, 0.0), (INF, 0.0, 0.0)),
            lambda: ConstantVelocity((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), yaw_deg=NAN),
            lambda: OnboardCamera(speed=NAN),
            lambda: OnboardCamera(start=(0.0, INF, 1.5)),
            lambda: OnboardCamera(yaw_amplitude_deg=NAN),
            lambda: OnboardCamera(period_s=INF),
            lambda: Static(position=(NAN, 0.0, 0.0)),
        ],
    )
    def test_trajectory_parameters_raise(self, make):
        with pytest.raises(ValueError):
            make()

    @pytest.mark.parametrize("angle", ["yaw_deg", "pitch_deg", "roll_deg"])
    def test_static_angle_nan_raises(self, angle):
        with pytest.raises(ValueError, match=angle):
            Static(**{angle: NAN})

    def test_translated_by_nan_raises(self):
        scene = scene_of(fixed_camera(), [SceneObject("ground", ground(), 0)])
        with pytest.raises(ValueError, match="offset"):
            scene.translated((0.0, NAN, 0.0))


class NanAfterStart(Trajectory):
    """A user trajectory that goes wrong after t = 0 (e.g. a broken interpolation)."""

    def __init__(self, start: torch.Tensor):
        self.start = start

    def pose(self, t: float) -> torch.Tensor:
        pose = self.start.clone()
        if t > 0:
            pose[1, 3] = NAN
        return pose


class TestTrajectoryGivingNanAtRenderTime:
    def scenes(self):
        objects = [SceneObject("ground", ground(), 0)]
        yield "camera", scene_of(NanAfterStart(camera_pose()), objects)
        moving = SceneObject(
            "box",
            primitives.box((0, 0, 0), (1, 1, 1)),
            1,
            NanAfterStart(transforms.rigid(torch.eye(3), (6.0, 0.0, 0.5))),
        )
        yield "object", scene_of(fixed_camera(), [*objects, moving])

    @pytest.mark.parametrize("which", ["camera", "object"])
    def test_render_pair_with_masks_raises(self, which):
        scene = dict(self.scenes())[which]
        with pytest.raises(ValueError, match="NaN or Inf pose"):
            render_pair(scene, 0, outputs=("flow", "mask"))

    @pytest.mark.parametrize("which", ["camera", "object"])
    def test_render_pair_flow_only_raises(self, which):
        scene = dict(self.scenes())[which]
        with pytest.raises(ValueError, match="NaN or Inf pose"):
            render_pair(scene, 0, outputs=("flow",))


class TestBadIntrinsics:
    @pytest.mark.parametrize(
        "change",
        [
            dict(fx=NAN),
            dict(fy=INF),
            dict(cx=NAN),
            dict(cy=-INF),
            dict(fx=-60.0),
            dict(fy=0.0),
            dict(width=0),
        ],
    )
    def test_raise(self, change):
        values = dict(fx=60.0, fy=60.0, cx=32.0, cy=24.0, width=64, height=48) | change
        with pytest.raises(ValueError, match="Intrinsics"):
            Intrinsics(**values)

    @pytest.mark.parametrize("args", [(NAN, 36.0), (35.0, INF), (-35.0, 36.0), (35.0, 0.0)])
    def test_from_focal_length_raises(self, args):
        with pytest.raises(ValueError):
            Intrinsics.from_focal_length(*args, size=(48, 64))


def assert_empty_result(out, shape=(48, 64)):
    for mask_key in ("mask", "mask_backward"):
        assert out[mask_key].shape == shape and bool((out[mask_key] == MASK_SKY).all())
    for valid_key in ("valid", "valid_backward"):
        assert not bool(out[valid_key].any())
    for flow_key in ("flow", "flow_backward"):
        assert out[flow_key].shape == (2, *shape) and bool(torch.isnan(out[flow_key]).all())
    assert bool(torch.isposinf(out["depth"]).all())
    assert bool((out["face_id"] == -1).all()) and bool((out["object_id"] == -1).all())


class TestEmptyResults:
    def empty_scene(self):
        return scene_of(two_poses(camera_pose(), camera_pose((1.0, 0.0, 1.5))), [])

    def test_empty_scene_without_object_ids(self):
        outputs = tuple(o for o in ALL_OUTPUTS if o != "object_id")
        out = render_pair(self.empty_scene(), 0, outputs=outputs)
        assert_empty_result({**out, "object_id": torch.full((48, 64), -1)})

    def test_empty_scene_all_outputs(self):
        assert_empty_result(render_pair(self.empty_scene(), 0, outputs=ALL_OUTPUTS))

    @pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
    def test_nothing_in_view(self, dtype):
        behind = SceneObject("behind", primitives.box((-10.0, 0.0, 1.5), (2.0, 2.0, 2.0)), 0)
        above = SceneObject("above", primitives.box((5.0, 0.0, 500.0), (2.0, 2.0, 2.0)), 1)
        scene = scene_of(two_poses(camera_pose(), camera_pose((1.0, 0.0, 1.5))), [behind, above])
        out = render_pair(scene, 0, outputs=ALL_OUTPUTS, dtype=dtype)
        assert_empty_result(out)

    def test_nothing_in_view_at_t_but_in_view_at_t_plus_1(self):
        box = SceneObject(
            "box",
            primitives.box((0.0, 0.0, 0.0), (2.0, 2.0, 2.0)),
            0,
            ConstantVelocity((-5.0, 0.0, 1.5), (100.0, 0.0, 0.0)),
        )
        scene = scene_of(fixed_camera(), [box])
        out = render_pair(scene, 0, outputs=ALL_OUTPUTS)
        assert bool((out["mask"] == MASK_SKY).all()) and bool(torch.isnan(out["flow"]).all())
        # backward: the box seen at t + 1 came from behind the camera
        seen = out["mask_backward"] != MASK_SKY
        assert seen.sum() > 100
        assert bool((out["mask_backward"][seen] == 4).all())
        assert bool(torch.isnan(out["flow_backward"]).all())


def test_nan_never_in_a_valid_pixel_of_a_degenerate_camera_path():
    """Camera exactly on a wall's plane (edge-on) and sliding along it: no NaN where the mask is valid."""
    wall = SceneObject("wall", primitives.grid((5.0, 0.0, -5.0), (20.0, 0, 0), (0, 0, 10.0), 2, 2), 0)
    box = SceneObject("box", primitives.box((10.0, 3.0, 0.0), (2.0, 2.0, 2.0)), 2)
    camera = two_poses(camera_pose((0.0, 0.0, 0.0)), camera_pose((0.5, 0.0, 0.0)))
    scene = scene_of(camera, [SceneObject("ground", ground(), 1), wall, box])
    out = render_pair(scene, 0, outputs=ALL_OUTPUTS)
    assert set(out["object_id"].unique().tolist()) == {-1, 2}, "the edge-on ground and wall cover nothing"
    valid = out["mask"] == 0
    assert bool(torch.isfinite(out["flow"][:, valid]).all()) and valid.sum() > 20
    assert bool(torch.isnan(out["flow"][:, ~valid]).all())
    assert math.isfinite(float(out["depth"][torch.isfinite(out["depth"])].max()))
