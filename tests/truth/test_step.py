"""Pairs of any frame step, views at real-valued times, and ground truth unchanged by motion blur."""

from __future__ import annotations

import pytest
import torch

import torchflow.view as view_module
from torchflow import Intrinsics
from torchflow.errors import UserError
from torchflow.render import render_image
from torchflow.scene import primitives, transforms
from torchflow.scene.factors import MotionBlur
from torchflow.scene.presets import paper_sequence
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.scene.textures import Texture
from torchflow.scene.trajectory import ConstantVelocity, OnboardCamera
from torchflow.truth import OUTPUTS, STEREO_OUTPUTS, render_pair, render_sequence
from torchflow.truth.flow import object_motions, point_flow
from torchflow.view import FrameView

from .test_sequence import same

ALL = tuple(sorted(OUTPUTS))
IMAGES = {name for name in OUTPUTS if name.startswith("image")}  # displayed and linear, both cameras
CAM = Intrinsics(fx=150.0, fy=150.0, cx=80.0, cy=60.0, width=160, height=120)


def reprojected_flow(scene: Scene, frame: int, step: int, depth: torch.Tensor, object_id: torch.Tensor):
    """Flow from `frame` to `frame + step` of each pixel's point, moved in float64 with its object's poses
    read from the scene at both frames (world_T_object(t + k) · object_T_world(t)), and the moved depth."""
    height, width = depth.shape
    v, u = torch.meshgrid(torch.arange(height, dtype=torch.float64) + 0.5,
                          torch.arange(width, dtype=torch.float64) + 0.5, indexing="ij")  # fmt: skip
    cam = scene.intrinsics
    z = torch.where(torch.isfinite(depth), depth.to(torch.float64), 1.0)
    points = torch.stack(((u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z), -1).reshape(-1, 3)
    world = transforms.apply(scene.camera_pose(frame), points)
    slots = {o.object_id: k for k, o in enumerate(scene.objects)}
    poses_t, poses_k = scene.object_poses(frame), scene.object_poses(frame + step)
    moved = torch.empty_like(world)
    ids = object_id.reshape(-1)
    for object_id_value, slot in slots.items():
        rows = ids == object_id_value
        motion = poses_k[slot] @ transforms.inverse(poses_t[slot])
        moved[rows] = transforms.apply(motion, world[rows])
    camera = transforms.apply(transforms.inverse(scene.camera_pose(frame + step)), moved)
    pu = cam.fx * camera[:, 0] / camera[:, 2] + cam.cx
    pv = cam.fy * camera[:, 1] / camera[:, 2] + cam.cy
    flow = torch.stack((pu.view(height, width) - u, pv.view(height, width) - v))
    return flow, camera[:, 2].view(height, width)


def plane_scene(speed: float = 20.0, num_frames: int = 6) -> Scene:
    """A fronto-parallel plane 7.5 m ahead of a still camera, moving at `speed` m/s to the image's left."""
    plane = primitives.grid((7.5, 30.0, -5.0), (0.0, -60.0, 0.0), (0.0, 0.0, 10.0), 6, 2)
    path = ConstantVelocity((0.0, 0.0, 0.0), (0.0, speed, 0.0))
    rig = CameraRig(CAM, OnboardCamera(start=(0.0, 0.0, 0.0)))
    texture = Texture(torch.rand(3, 64, 64, generator=torch.Generator().manual_seed(3)), (2.0, 2.0))
    return Scene((SceneObject("plane", plane, 0, path),), rig, num_frames=num_frames, fps=10.0,
                 textures={0: texture})  # fmt: skip


class TestStep:
    @pytest.mark.parametrize(("name", "frame", "step"), [("complex-S4T4", 1, 3), ("S2T1", 4, 7)])
    def test_flow_is_the_reprojection_of_frame_plus_step(self, name, frame, step):
        scene = paper_sequence(name, size=(72, 96))
        outputs = ("flow", "valid", "depth", "object_id", "depth_next")
        pair = render_pair(scene, frame, step=step, outputs=outputs, dtype=torch.float64)
        expected, moved_depth = reprojected_flow(scene, frame, step, pair["depth"], pair["object_id"])
        valid = pair["valid"]
        assert valid.float().mean() > 0.4
        assert float((pair["flow"] - expected).abs().amax(0)[valid].max()) < 1e-6
        # the moved point is what frame + step shows where it lands: its depth lies within those of the
        # four pixel centres around it (a surface's depth between its samples; 1 % margin)
        rows, cols = torch.meshgrid(torch.arange(72), torch.arange(96), indexing="ij")
        x = (cols + torch.nan_to_num(pair["flow"][0])).floor().long()  # the centre at or left of it
        y = (rows + torch.nan_to_num(pair["flow"][1])).floor().long()
        corners = torch.stack([pair["depth_next"][(y + dy).clamp(0, 71), (x + dx).clamp(0, 95)]
                               for dy in (0, 1) for dx in (0, 1)])  # fmt: skip
        inside = (moved_depth >= 0.99 * corners.amin(0)) & (moved_depth <= 1.01 * corners.amax(0))
        assert inside[valid].float().mean() > 0.99

    @pytest.mark.parametrize(("slow", "step"), [("S1T1", 4), ("S2T3", 2)])
    def test_a_slow_sequence_stepped_is_the_fast_one(self, slow, step):
        # the paper's speeds: S4 moves 4x (S2 2x) as far as S1 a frame, along the same road, and flow does
        # not depend on the texture, so S1's pair (4 j, 4 j + 4) is S4's pair (j, j + 1)
        fast = paper_sequence("S4T2", size=(72, 96))
        for j in (0, 2):
            got = render_pair(
                paper_sequence(slow, size=(72, 96)), step * j, step=step, outputs=("flow", "mask")
            )
            expected = render_pair(fast, j, outputs=("flow", "mask"))
            assert same(got["flow"], expected["flow"]) and torch.equal(got["mask"], expected["mask"])

    def test_float32_agrees_with_float64(self):
        scene = paper_sequence("complex-S4T4", size=(72, 96))
        low = render_pair(scene, 0, step=4, outputs=("flow", "valid"))
        high = render_pair(scene, 0, step=4, outputs=("flow", "valid"), dtype=torch.float64)
        both = low["valid"] & high["valid"]
        assert float((low["flow"].double() - high["flow"]).abs().amax(0)[both].max()) < 2e-3

    def test_translating_plane_moves_step_times_as_far(self):
        scene = plane_scene()
        one = render_pair(scene, 1, outputs=("flow", "valid"), dtype=torch.float64)
        three = render_pair(scene, 1, step=3, outputs=("flow", "valid"), dtype=torch.float64)
        # 20 m/s at 7.5 m and 10 fps: 40 px a frame to the left, 0 down
        assert float((one["flow"][0][one["valid"]] + 40.0).abs().max()) < 1e-9
        assert float((three["flow"][0][three["valid"]] + 120.0).abs().max()) < 1e-9
        assert float(three["flow"][1][three["valid"]].abs().max()) < 1e-9
        assert torch.equal(three["valid"].any(0), torch.arange(160) >= 120)  # the rest leaves the image

    def test_backward_and_3d_outputs_go_between_the_same_frames(self):
        scene = paper_sequence("complex-S4T4", size=(48, 64), baseline=0.54)
        step = 2
        pair = render_pair(scene, 3, step=step, outputs=ALL, supersample=1)
        assert torch.equal(pair["world_T_camera"][1], scene.camera_pose(3 + step))
        assert torch.equal(pair["objects"]["world_T_object"][:, 1], scene.object_poses(3 + step))
        assert torch.equal(pair["objects"]["world_T_object"][:, 0], scene.object_poses(3))
        later = FrameView.of(scene, 3 + step)
        assert torch.equal(pair["depth_next"], later.fragments().depth[0])
        backward = render_pair(
            scene, 3, step=step, outputs=("flow_backward", "valid_backward"), supersample=1
        )
        # backward flow of frame + step equals the flow of a pair from frame + step back (frame's poses)
        motion = object_motions(later.camera_T_objects, FrameView.of(scene, 3).camera_T_objects, True)
        flow, _ = point_flow(
            later.fragments(), motion, later.intrinsics, later.near, face_slot=later.face_slot
        )
        agree = backward["valid_backward"]
        assert torch.equal(backward["flow_backward"][:, agree], flow[:, agree])
        assert torch.equal(pair["image2"], render_image(later, supersample=1))
        right = FrameView.of(scene, 3 + step, camera="right")
        assert torch.equal(pair["image_right2"], render_image(right, supersample=1))
        moved_z = pair["depth"] + pair["scene_flow"][2]
        fx, baseline = scene.intrinsics.fx, scene.baseline
        torch.testing.assert_close(
            pair["disparity_next"][pair["valid"]], (fx * baseline / moved_z)[pair["valid"]]
        )

    def test_step_one_is_the_default(self):
        scene = paper_sequence("complex-S4T2", size=(36, 48))
        outputs = ("flow", "mask", "flow_backward", "objects", "image2")
        default, one = render_pair(scene, 2, outputs=outputs), render_pair(scene, 2, step=1, outputs=outputs)
        assert all(same(default[key], one[key]) for key in default)

    @pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
    def test_bad_step(self, bad):
        scene = paper_sequence("S4T1", size=(24, 32))
        with pytest.raises(UserError, match="step must be an int >= 1"):
            render_pair(scene, 0, step=bad)

    def test_step_past_the_last_frame(self):
        scene = paper_sequence("S4T1", size=(24, 32))  # 10 frames
        message = r"step 10 passes the last frame \(10 frames of scene 'S4T1'.*choose step <= 9"
        with pytest.raises(UserError, match=message):
            render_pair(scene, 0, step=10)
        with pytest.raises(UserError, match=r"frame must be an int in \[0, 6\] .* step 3\), got 7"):
            render_pair(scene, 7, step=3)
        render_pair(scene, 6, step=3, outputs=("flow",))
        with pytest.raises(UserError, match="step"):
            next(render_sequence(scene, step=0))


class TestSequenceWithStep:
    def test_pairs_equal_render_pair_bit_for_bit(self):
        scene = paper_sequence("complex-S4T2", size=(36, 48), baseline=0.54)
        got = dict(render_sequence(scene, step=3, outputs=ALL, supersample=1))
        assert list(got) == list(range(scene.num_frames - 3))
        for frame in (0, 3, 6):
            expected = render_pair(scene, frame, step=3, outputs=ALL, supersample=1)
            assert all(same(got[frame][key], expected[key]) for key in expected), frame

    @pytest.mark.parametrize("step", [2, 4])
    def test_each_frame_is_rasterised_once(self, monkeypatch, step):
        calls = []
        real = view_module.rasterize
        monkeypatch.setattr(view_module, "rasterize", lambda *a, **k: calls.append(1) or real(*a, **k))
        scene = paper_sequence("S4T1", size=(24, 32))
        outputs = ("flow", "valid", "flow_backward", "image1", "image2")
        pairs = list(render_sequence(scene, step=step, outputs=outputs, supersample=1))
        assert len(pairs) == scene.num_frames - step and len(calls) == scene.num_frames


class TestRealValuedTime:
    def test_a_view_between_frames_is_on_the_trajectory(self):
        scene = plane_scene()
        view = FrameView.of(scene, 2.5)
        assert view.frame == 2.5
        torch.testing.assert_close(view.camera_T_objects, scene.camera_T_objects(2.5))
        # the plane (20 m/s, 40 px a frame) has moved 100 px from frame 0 at frame 2.5
        motion = object_motions(FrameView.of(scene, 0).camera_T_objects, view.camera_T_objects, True)
        start = FrameView.of(scene, 0)
        flow, _ = point_flow(
            start.fragments(), motion, start.intrinsics, start.near, face_slot=start.face_slot
        )
        finite = torch.isfinite(flow[0])
        torch.testing.assert_close(
            flow[0][finite], torch.full_like(flow[0][finite], -100.0), atol=1e-3, rtol=0
        )

    def test_an_image_between_frames_is_the_scene_at_that_instant(self):
        scene = plane_scene(speed=3.0)
        between = render_image(FrameView.of(scene, 2.5), supersample=1)
        # the same plane started where it is at 2.5 frames (0.25 s): 0.75 m further along y
        shifted = scene.objects[0].trajectory.pose(0.25)[:3, 3].tolist()
        moved = SceneObject("plane", scene.objects[0].mesh, 0, ConstantVelocity(shifted, (0.0, 3.0, 0.0)))
        again = Scene((moved,), scene.camera, num_frames=2, fps=scene.fps, textures=scene.textures)
        torch.testing.assert_close(
            between, render_image(FrameView.of(again, 0), supersample=1), atol=1e-4, rtol=0
        )
        assert not torch.equal(between, render_image(FrameView.of(scene, 2), supersample=1))


class TestTruthUnderMotionBlur:
    @pytest.mark.parametrize("step", [1, 2])
    def test_ground_truth_is_bit_identical_with_blur_on_and_off(self, step):
        sharp = paper_sequence("complex-S4T4", size=(36, 48), baseline=0.54)
        blurred = sharp.with_factors(motion_blur=MotionBlur(shutter=0.8, max_step_px=0.5))
        on = render_pair(blurred, 2, step=step, outputs=ALL, supersample=1)
        off = render_pair(sharp, 2, step=step, outputs=ALL, supersample=1)
        assert set(on) == set(off)
        for key in set(on) - IMAGES:
            assert same(on[key], off[key]), key
        for key in IMAGES:
            assert on[key].dtype == torch.float32 and not torch.equal(on[key], off[key]), key
        assert STEREO_OUTPUTS & set(on)

    def test_sequence_with_blur_equals_its_pairs(self):
        scene = paper_sequence("S4T1", size=(24, 32)).with_factors(motion_blur=MotionBlur(0.5))
        outputs = ("flow", "valid", "image1", "image2")
        got = dict(render_sequence(scene, [0, 1, 2], outputs=outputs, supersample=1))
        for frame, pair in got.items():
            expected = render_pair(scene, frame, outputs=outputs, supersample=1)
            assert all(same(pair[key], expected[key]) for key in outputs)
