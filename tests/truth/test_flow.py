"""Ground-truth flow and masks: closed forms, analytic occlusion, consistency, the paper's sequences."""

from __future__ import annotations

import math

import pytest
import torch

import torchflow.truth.flow as flow_module
import torchflow.truth.pair as pair_module
import torchflow.view as view_module
from tests.truth.test_occlusion import check_against_reference
from torchflow import Intrinsics, rasterize
from torchflow.scene import primitives, transforms
from torchflow.scene.presets import PAPER_SEQUENCES, paper_sequence
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.scene.trajectory import ConstantVelocity, Keyframes, OnboardCamera
from torchflow.truth import MASK_LEAVES, MASK_OCCLUDED, MASK_SKY, MASK_VALID, render_pair

CAM = Intrinsics(fx=150.0, fy=150.0, cx=80.0, cy=60.0, width=160, height=120)
HEIGHT = 1.5


def ground(extent=400.0, cells=8):
    """A large road plane z = 0 around the origin (world frame x forward, y left, z up)."""
    return primitives.grid((-extent / 4, extent / 2, 0.0), (extent, 0, 0), (0, -extent, 0), cells, cells)


def camera_scene(camera_trajectory, objects=None, num_frames=2, intrinsics=CAM, fps=10.0):
    objects = objects if objects is not None else [SceneObject("ground", ground(), 0)]
    return Scene(tuple(objects), CameraRig(intrinsics, camera_trajectory), num_frames=num_frames, fps=fps)


def pixel_grid(intrinsics, dtype=torch.float64):
    u = torch.arange(intrinsics.width, dtype=dtype) + 0.5
    v = torch.arange(intrinsics.height, dtype=dtype) + 0.5
    vv, uu = torch.meshgrid(v, u, indexing="ij")
    return torch.stack((uu, vv, torch.ones_like(uu)))  # 3×H×W homogeneous pixel centres


def homography_flow(homography, intrinsics):
    """Flow p' - p of x' ~ H x at every pixel centre."""
    p = pixel_grid(intrinsics)
    q = torch.einsum("ij,jhw->ihw", homography, p)
    return q[:2] / q[2:3] - p[:2]


def plane_homography(scene, frame):
    """K (R + t n^T / d) K^-1 for the ground plane, with X1 = R X0 + t and n·X0 = d in camera 0."""
    c0 = transforms.inverse(scene.camera_pose(frame))
    c1 = transforms.inverse(scene.camera_pose(frame + 1))
    motion = c1 @ transforms.inverse(c0)  # camera1_T_camera0
    r, t = motion[:3, :3], motion[:3, 3]
    normal_world = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    n = c0[:3, :3] @ normal_world  # plane normal in camera 0
    point = transforms.apply(c0, torch.zeros(1, 3, dtype=torch.float64))[0]  # world origin lies on the plane
    d = float(n @ point)
    k = intrinsics_matrix(scene.intrinsics)
    return k @ (r + torch.outer(t, n) / d) @ torch.linalg.inv(k)


def intrinsics_matrix(intrinsics):
    return intrinsics.K


class TestRenderPairClosedForms:
    @pytest.mark.parametrize("velocity", [(2.0, 0.0, 0.0), (1.0, 0.7, 0.0), (1.5, -0.5, 0.3)])
    def test_ego_translation_over_plane_is_the_plane_homography(self, velocity):
        start = (0.0, 0.0, HEIGHT)
        cam = Keyframes(
            [0.0, 1.0],
            [
                transforms.rigid(transforms.rotation_zyx(0, -8) @ transforms.WORLD_R_CAMERA, start),
                transforms.rigid(
                    transforms.rotation_zyx(0, -8) @ transforms.WORLD_R_CAMERA,
                    [s + v for s, v in zip(start, velocity, strict=True)],
                ),
            ],
        )
        scene = camera_scene(cam, fps=10.0)
        out = render_pair(scene, 0)
        expected = homography_flow(plane_homography(scene, 0), CAM).float()
        valid = out["valid"]
        assert valid.sum() > 0.3 * valid.numel()
        err = (out["flow"] - expected).abs().amax(0)[valid]
        assert float(err.max()) < 1e-3

    def test_pure_rotation_is_the_rotation_homography(self):
        base = transforms.rotation_zyx(0, -10) @ transforms.WORLD_R_CAMERA
        turned = transforms.rotation_zyx(3.0, -9.0, 1.0) @ transforms.WORLD_R_CAMERA
        cam = Keyframes(
            [0.0, 0.1], [transforms.rigid(base, (0, 0, HEIGHT)), transforms.rigid(turned, (0, 0, HEIGHT))]
        )
        scene = camera_scene(cam)
        out = render_pair(scene, 0, dtype=torch.float64)
        r = (transforms.inverse(scene.camera_pose(1)) @ scene.camera_pose(0))[:3, :3]
        expected = homography_flow(CAM.K @ r @ torch.linalg.inv(CAM.K), CAM)
        valid = out["valid"]
        assert valid.sum() > 0.2 * valid.numel()
        assert float((out["flow"] - expected).abs().amax(0)[valid].max()) < 1e-6

    def test_no_motion_gives_exact_zero_and_every_surface_valid(self):
        scene = camera_scene(OnboardCamera(start=(0, 0, HEIGHT), speed=0.0))
        out = render_pair(scene, 0, outputs=("flow", "mask", "valid", "depth"))
        surface = torch.isfinite(out["depth"])
        assert torch.equal(out["valid"], surface)
        assert torch.equal(out["flow"][:, surface], torch.zeros_like(out["flow"][:, surface]))
        assert bool((out["mask"][~surface] == MASK_SKY).all())
        assert bool(torch.isnan(out["flow"][:, ~surface]).all())


def box_in_front_of_wall(step=0.4):
    """A static wall 10 m ahead and a thin box 5 m ahead moving sideways by `step` m per frame."""
    wall = primitives.grid((10.0, 20.0, -10.0), (0, -40.0, 0), (0, 0, 20.0), 2, 2)
    box = primitives.box((0.0, 0.0, 0.0), (0.1, 1.2, 1.0))
    camera = Keyframes([0.0], [transforms.rigid(transforms.WORLD_R_CAMERA, (0.0, 0.0, 0.0))])
    objects = [
        SceneObject("wall", wall, 0),
        SceneObject("box", box, 1, ConstantVelocity(start=(5.0, 0.3, 0.2), velocity=(0.0, -step * 10, 0.0))),
    ]
    return camera_scene(camera, objects)


class TestRenderPairOcclusion:
    def test_box_moving_in_front_of_wall_occludes_the_analytic_region(self):
        step = 0.4
        scene = box_in_front_of_wall(step)
        out = render_pair(scene, 0, outputs=("flow", "mask", "object_id"))
        p = pixel_grid(CAM)
        u, v = p[0], p[1]

        def box_square(y_centre):
            # front face of the box: x = 4.95 (world), y in y_c ± 0.6, z in 0.2 ± 0.5
            depth = 4.95
            u_lo = CAM.fx * (-(y_centre + 0.6)) / depth + CAM.cx
            u_hi = CAM.fx * (-(y_centre - 0.6)) / depth + CAM.cx
            v_lo = CAM.fy * (-(0.2 + 0.5)) / depth + CAM.cy
            v_hi = CAM.fy * (-(0.2 - 0.5)) / depth + CAM.cy
            return (u >= u_lo) & (u < u_hi) & (v >= v_lo) & (v < v_hi)

        at_t, at_t1 = box_square(0.3), box_square(0.3 - step)
        expected = at_t1 & ~at_t  # wall points hidden at t + 1 by the box's new position
        occluded = out["mask"] == MASK_OCCLUDED
        iou = float((occluded & expected).sum()) / float((occluded | expected).sum())
        assert iou >= 0.99
        # none missed that lies more than a pixel inside the expected region
        inner = box_square(0.3 - step) & ~box_square_dilated(u, v, 0.3, step, CAM)
        assert not bool((inner & ~occluded).any())
        # the box itself stays visible and its flow is the hand-computed shift
        box_pixels = out["object_id"] == 1
        assert torch.equal(box_pixels, at_t)
        row, col = int(CAM.cy) - 3, int(CAM.cx)
        x_cam = (col + 0.5 - CAM.cx) / CAM.fx * 4.95
        expected_u = CAM.fx * (x_cam + step) / 4.95 + CAM.cx
        assert out["mask"][row, col] == MASK_VALID
        assert abs(float(out["flow"][0, row, col]) - (expected_u - (col + 0.5))) < 1e-4
        assert abs(float(out["flow"][1, row, col])) < 1e-4


def box_square_dilated(u, v, y0, step, cam, margin_px=1.0):
    """Pixels within `margin_px` of the box's square at t or outside the t+1 square (the boundary band)."""
    depth = 4.95

    def square(y_centre, grow):
        u_lo = cam.fx * (-(y_centre + 0.6)) / depth + cam.cx - grow
        u_hi = cam.fx * (-(y_centre - 0.6)) / depth + cam.cx + grow
        v_lo = cam.fy * (-0.7) / depth + cam.cy - grow
        v_hi = cam.fy * 0.3 / depth + cam.cy + grow
        return (u >= u_lo) & (u < u_hi) & (v >= v_lo) & (v < v_hi)

    t1 = square(y0 - step, 0.0)
    shrunk = square(y0 - step, -margin_px)
    return square(y0, margin_px) | (t1 & ~shrunk)


class TestRenderPairConsistency:
    def test_backward_flow_at_the_target_cancels_forward_flow(self):
        scene = paper_sequence("complex-S2T1", size=(120, 160))
        out = render_pair(scene, 0, outputs=("flow", "valid", "flow_backward", "valid_backward"))
        fwd, bwd = out["flow"], out["flow_backward"]
        valid = out["valid"]
        p = pixel_grid(scene.intrinsics).float()
        target = p[:2] + torch.nan_to_num(fwd)
        # sample backward flow at the target with bilinear interpolation (pixel centres at +0.5)
        grid = torch.stack(
            (target[0] / scene.intrinsics.width * 2 - 1, target[1] / scene.intrinsics.height * 2 - 1), -1
        )[None]
        bwd_valid = out["valid_backward"].float()[None, None]
        sampled = torch.nn.functional.grid_sample(torch.nan_to_num(bwd)[None], grid, align_corners=False)[0]
        support = torch.nn.functional.grid_sample(bwd_valid, grid, align_corners=False)[0, 0]
        check = valid & (support > 0.999)
        assert check.sum() > 0.5 * valid.sum()
        residual = (fwd + sampled).norm(dim=0)[check]
        assert float(residual.median()) < 0.02
        assert float(torch.quantile(residual, 0.99)) < 0.2

    def test_flow_does_not_depend_on_texture(self):
        a = render_pair(paper_sequence("S1T1", size=(120, 160)), 3)
        b = render_pair(paper_sequence("S1T4", size=(120, 160)), 3)
        assert torch.equal(a["mask"], b["mask"])
        assert torch.equal(torch.nan_to_num(a["flow"]), torch.nan_to_num(b["flow"]))

    def test_far_from_the_origin_float32_matches(self):
        scene = paper_sequence("complex-S3T1", size=(120, 160))
        near_origin = render_pair(scene, 2)
        far = render_pair(scene.translated((1e5, -1e5, 0.0)), 2)
        assert (near_origin["mask"] != far["mask"]).float().mean() < 1e-3
        both = near_origin["valid"] & far["valid"]
        assert float((near_origin["flow"] - far["flow"]).abs()[:, both].max()) < 1e-3


class TestPaperSequences:
    def test_names_and_frame_counts(self):
        assert len(PAPER_SEQUENCES) == 32
        counts = {
            name: paper_sequence(name).num_frames for name in ("S1T1", "S2T3", "S3T4", "S4T2", "complex-S1T1")
        }
        assert counts == {"S1T1": 40, "S2T3": 20, "S3T4": 13, "S4T2": 10, "complex-S1T1": 10}

    def test_speeds_scale_the_displacement(self):
        first = render_pair(paper_sequence("S1T1"), 0)
        fourth = render_pair(paper_sequence("S4T1"), 0)
        common = first["valid"] & fourth["valid"]
        ratio = (fourth["flow"].norm(dim=0) / first["flow"].norm(dim=0))[
            common & (first["flow"].norm(dim=0) > 0.5)
        ]
        # exact perspective makes near points' ratio slightly above 4 (Z / (Z - 4d) vs Z / (Z - d))
        assert abs(float(ratio.median()) - 4.0) < 0.2
        max_s1 = float(first["flow"].norm(dim=0)[first["valid"]].max())
        assert 7.5 < max_s1 < 9.5  # the paper's 8.31 px

    def test_moving_vehicles_have_their_own_flow(self):
        scene = paper_sequence("complex-S1T1")
        out = render_pair(scene, 0, outputs=("flow", "valid", "object_id"))
        ids = set(out["object_id"].unique().tolist())
        assert {0, 1, 2} <= ids
        assert not bool(torch.isnan(out["flow"][:, out["valid"]]).any())


class TestRenderPairRequests:
    def test_flow_only_uses_one_raster(self, monkeypatch):
        calls = []
        real = view_module.rasterize
        monkeypatch.setattr(view_module, "rasterize", lambda *a, **k: calls.append(1) or real(*a, **k))
        scene = paper_sequence("S1T1", size=(60, 80))
        out = render_pair(scene, 0, outputs=("flow",))
        assert len(calls) == 1 and set(out) == {"flow", "intrinsics", "world_T_camera"}
        render_pair(scene, 0, outputs=("flow", "mask"))
        assert len(calls) == 3

    def test_static_scene_uses_one_motion(self, monkeypatch):
        seen = []
        real = pair_module.object_motions
        monkeypatch.setattr(
            pair_module, "object_motions", lambda *a: seen.append(real(*a).shape[0]) or real(*a)
        )
        render_pair(paper_sequence("S2T2", size=(60, 80)), 0)
        render_pair(paper_sequence("complex-S2T2", size=(60, 80)), 0)
        assert seen == [1, 3]

    def test_requested_outputs_shapes_and_dtypes(self):
        scene = paper_sequence("complex-S1T2", size=(60, 80))
        names = ("flow", "mask", "valid", "flow_backward", "mask_backward", "depth", "object_id", "face_id")
        out = render_pair(scene, 1, outputs=names, dtype=torch.float64)
        assert out["flow"].shape == (2, 60, 80) and out["flow"].dtype == torch.float64
        assert out["mask"].dtype == torch.uint8 and out["valid"].dtype == torch.bool
        assert out["depth"].shape == (60, 80) and out["object_id"].dtype == torch.int64
        assert out["world_T_camera"].shape == (2, 4, 4) and out["intrinsics"].shape == (3, 3)
        assert set(out["mask"].unique().tolist()) <= {0, 1, 2, 3, 4}
        assert bool((out["mask"] == MASK_LEAVES).any())


class TestRenderPairErrors:
    def test_unknown_sequence(self):
        with pytest.raises(ValueError, match="unknown paper sequence"):
            paper_sequence("S5T1")

    def test_frame_out_of_range(self):
        scene = paper_sequence("S4T1", size=(60, 80))
        with pytest.raises(ValueError, match="frame"):
            render_pair(scene, scene.num_frames - 1)
        with pytest.raises(ValueError, match="frame"):
            render_pair(scene, -1)

    def test_unknown_output(self):
        with pytest.raises(ValueError, match="outputs"):
            render_pair(paper_sequence("S4T1", size=(60, 80)), 0, outputs=("flow", "image9"))

    def test_negative_speed(self):
        with pytest.raises(ValueError, match="speed"):
            OnboardCamera(speed=-1.0)

    def test_bad_keyframes(self):
        with pytest.raises(ValueError, match="increasing"):
            Keyframes([0.0, 0.0], [torch.eye(4), torch.eye(4)])
        assert math.isfinite(float(Keyframes([0.0], [torch.eye(4)]).pose(3.0)[0, 0]))


class TestPointFlowReference:
    @pytest.mark.parametrize(("name", "frame"), [("complex-S4T4", 8), ("S4T1", 8)])
    def test_occlusion_matches_every_face_reference(self, monkeypatch, name, frame):
        """The mask's occluded pixels are those whose moved point a ray test against every face (float64,
        tests/truth/test_occlusion.py) finds hidden: also behind faces no pixel centre sees."""
        scene = paper_sequence(name, size=(48, 64))
        seen = []
        real = flow_module.occluded

        def capture(*args, **kwargs):
            seen.append((args, real(*args, **kwargs)))
            return seen[-1][1]

        monkeypatch.setattr(flow_module, "occluded", capture)
        out = render_pair(scene, frame, outputs=("mask", "mask_backward"))
        assert len(seen) == 2
        for (args, occluded), key in zip(seen, ("mask", "mask_backward"), strict=True):
            check_against_reference(args, occluded)
            assert torch.equal(out[key] == MASK_OCCLUDED, occluded)
        assert any(bool(occluded.any()) for _, occluded in seen)

    def test_each_object_moves_with_its_own_motion(self):
        scene = paper_sequence("complex-S2T3", size=(120, 160))
        geometry = scene.geometry
        cams = (scene.camera_T_objects(1), scene.camera_T_objects(2))
        verts = geometry.to_camera(cams[0]).float()
        fragments = rasterize(verts, geometry.faces, scene.intrinsics, face_object=geometry.face_slot)
        motion = flow_module.object_motions(cams[0], cams[1], True)
        flow, mask = flow_module.point_flow(
            fragments, motion, scene.intrinsics, 0.05, face_slot=geometry.face_slot
        )
        slot = fragments.object_id[0]
        assert mask is None and {0, 1, 2} <= set(slot.unique().tolist())
        rx, ry = scene.intrinsics.pixel_rays()
        z = torch.where(slot >= 0, fragments.depth[0], 1.0)
        point = torch.stack((rx[None, :] * z, ry[:, None] * z, z)).reshape(3, -1)
        for k in range(motion.shape[0]):
            pose = motion[k].float()
            moved = (pose[:3, :3] @ point + pose[:3, 3:]).reshape(3, *slot.shape)
            u = scene.intrinsics.fx * moved[0] / moved[2] + scene.intrinsics.cx
            v = scene.intrinsics.fy * moved[1] / moved[2] + scene.intrinsics.cy
            expected = torch.stack(
                (
                    u - (rx[None, :] * scene.intrinsics.fx + scene.intrinsics.cx),
                    v - (ry[:, None] * scene.intrinsics.fy + scene.intrinsics.cy),
                )
            )
            here = (slot == k) & ~torch.isnan(flow[0])
            assert int(here.sum()) > 20
            torch.testing.assert_close(flow[:, here], expected[:, here], rtol=0, atol=1e-3)
