"""Ground truth on deforming geometry against an independent float64 ray-traced reference.

The reference (`reference_pair`) shares no code with torchflow's flow: it places the scene's triangles
(`Scene.world_triangles`, the public geometry) in each camera with a pinhole written here, rasterises
frame t with tests/raster/reference.py (float64 numpy), takes each pixel's face and barycentrics, puts
the same barycentrics on the same face's triangle at t + k, projects it, and tests its visibility by the
float64 every-face ray test of tests/truth/test_occlusion.py. Pixels within a documented near-tie (a
pixel centre within 1e-3 px of a face's edge, a moved point within 1e-4 of an occluder's outline, the
image border or the depth limit) are left out, as the other reference tests leave them out.
"""

from __future__ import annotations

import contextlib
import io
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.raster.reference import rasterize_reference
from tests.test_readme import expected_output, python_blocks
from tests.truth.test_occlusion import every_face_reference
from torchflow import render_tracks
from torchflow.camera import Intrinsics
from torchflow.render.motion_blur import shutter_displacement
from torchflow.scene import primitives, transforms
from torchflow.scene.deformation import VertexAnimation
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.scene.trajectory import CameraAxes, ConstantVelocity, Keyframes, Static
from torchflow.truth import MASK_BEHIND, MASK_LEAVES, MASK_OCCLUDED, MASK_SKY, MASK_VALID, render_pair
from torchflow.truth.flow import object_motions, point_flow
from torchflow.view import FrameView

CAM = Intrinsics(fx=60.0, fy=60.0, cx=32.0, cy=24.0, width=64, height=48)
NEAR = 0.05
TOLERANCE = 1e-3
BASELINE = 0.3
FPS = 10.0
EDGE_PX = 1e-3  # a pixel centre this close to a face's edge is a raster near-tie
MARGIN = 1e-4  # a moved point this close (barycentrics, relative depth) to a decision is a near-tie


def waving_sheet(num_frames: int) -> tuple:
    """A vertical 4 m × 2.4 m sheet 8 m ahead, bending along x in a travelling wave, one key a frame."""
    mesh = primitives.grid((8.0, 2.0, 0.2), (0.0, -4.0, 0.0), (0.0, 0.0, 2.4), 8, 4)
    rest = mesh.verts
    times = torch.arange(num_frames + 1, dtype=torch.float64) / FPS - 0.05
    height = (rest[:, 2] - 0.2) / 2.4
    keys = rest.repeat(len(times), 1, 1)
    for k, t in enumerate(times.tolist()):
        keys[k, :, 0] += 0.6 * height * torch.sin(1.7 * rest[:, 1] + 9.0 * t)
    return mesh, VertexAnimation(times, keys)


def stretching_box(num_frames: int) -> tuple:
    """A unit box whose extent along its x, y and z changes differently over time (and shears a little)."""
    mesh = primitives.box((0.0, 0.0, 0.5), (1.0, 1.0, 1.0))
    rest = mesh.verts
    times = torch.linspace(0.0, (num_frames - 1) / FPS, 4, dtype=torch.float64)
    keys = []
    for k in range(len(times)):
        scale = torch.tensor([1.0 + 0.4 * k, 1.0 - 0.15 * k, 1.0 + 0.3 * (k % 2)], dtype=torch.float64)
        key = rest * scale
        key[:, 0] += 0.2 * k * rest[:, 2]  # lean forward as it grows
        keys.append(key)
    return mesh, VertexAnimation(times, torch.stack(keys))


def deforming_scene(num_frames: int = 6) -> Scene:
    """Ground, a waving sheet, a box stretching while it crosses before the sheet, a rigid car, and a
    stereo camera driving forward and turning a little."""
    ground = primitives.grid((-5.0, -20.0, 0.0), (40.0, 0.0, 0.0), (0.0, 40.0, 0.0), 4, 4)
    sheet, waves = waving_sheet(num_frames)
    box, stretch = stretching_box(num_frames)
    car = primitives.box((0.0, 0.0, 0.6), (1.8, 0.9, 1.2))
    objects = (
        SceneObject("ground", ground, 0, Static()),
        SceneObject("sheet", sheet, 1, Static(), deformation=waves),
        SceneObject("box", box, 2, ConstantVelocity((5.5, 2.2, 0.0), (0.0, -6.0, 0.0), 20.0),
                    deformation=stretch),
        SceneObject("car", car, 3, ConstantVelocity((11.0, -3.0, 0.0), (0.0, 8.0, 0.0))),
    )  # fmt: skip
    camera = CameraAxes(ConstantVelocity((0.0, 0.0, 1.2), (3.0, 0.5, 0.0), 2.0))
    return Scene(objects, CameraRig(CAM, camera, baseline=BASELINE), num_frames=num_frames, fps=FPS)


@pytest.fixture(scope="module")
def scene():
    return deforming_scene()


# --- the reference ------------------------------------------------------------------------------------
def camera_triangles(scene: Scene, frame: float, camera: str = "left"):
    """(V, 3) float64 numpy camera-space vertices and (F, 3) faces of a frame, by a pinhole written here."""
    verts, faces, _ = scene.world_triangles(frame)
    world_T_camera = scene.camera_pose(frame, camera).numpy()
    rotation, position = world_T_camera[:3, :3], world_T_camera[:3, 3]
    return (verts.numpy() - position) @ rotation, faces.numpy()


def project(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    return CAM.fx * x / z + CAM.cx, CAM.fy * y / z + CAM.cy


def visibility(points: np.ndarray, face: np.ndarray, verts: np.ndarray, faces: np.ndarray):
    """(codes, sure) of camera-space points (N, 3) on faces `face` (N,) against the triangles `verts`,
    `faces` of the same camera: codes 0 valid, 2 leaves, 3 occluded, 4 behind; `sure`: no near-tie."""
    u, v = project(points)
    z = points[:, 2]
    behind = z < NEAR
    inside = (u >= 0) & (u < CAM.width) & (v >= 0) & (v < CAM.height)
    border = np.minimum.reduce([u, CAM.width - u, v, CAM.height - v])
    candidates = ~behind & inside
    shape = (1, len(z))
    surely, possibly = every_face_reference(
        torch.from_numpy(verts), torch.from_numpy(faces), CAM, torch.from_numpy(face).view(shape),
        *(torch.from_numpy(np.where(candidates, t, 1.0)).view(shape) for t in (u, v, z)),
        torch.from_numpy(candidates).view(shape), TOLERANCE, NEAR, margin=MARGIN,
    )  # fmt: skip
    surely, possibly = surely.view(-1).numpy(), possibly.view(-1).numpy()
    codes = np.where(behind, MASK_BEHIND, np.where(~inside, MASK_LEAVES, np.where(surely, MASK_OCCLUDED, 0)))
    sure = (surely == possibly) & (np.abs(z - NEAR) > MARGIN) & (behind | (np.abs(border) > MARGIN))
    return codes, sure


def reference_pair(scene: Scene, source: float, target: float) -> dict:
    """The ground truth from frame `source` to `target` (left camera), per pixel of `source`."""
    verts0, faces = camera_triangles(scene, source)
    verts1, _ = camera_triangles(scene, target)
    raster = rasterize_reference(verts0, faces, CAM, near=NEAR)
    surface = raster.face_id >= 0
    rows, cols = np.nonzero(surface)
    face = raster.face_id[rows, cols]
    bary = raster.bary[rows, cols]  # N×3

    def on_face(verts):  # the same barycentrics on the same face's triangle
        return np.einsum("nk,nkc->nc", bary, verts[faces[face]])

    point, moved = on_face(verts0), on_face(verts1)
    codes, sure = visibility(moved, face, verts1, faces)
    mask = np.full(surface.shape, MASK_SKY, dtype=np.int64)
    mask[rows, cols] = codes
    kept = np.ones(surface.shape, dtype=bool)
    kept[rows, cols] = sure
    kept &= (raster.edge_margin > EDGE_PX) & (raster.depth_gap > 1e-6)
    u0, v0 = project(point)
    u1, v1 = project(moved)
    flow = np.full((2, *surface.shape), np.nan)
    flow[0, rows, cols], flow[1, rows, cols] = u1 - u0, v1 - v0
    flow[:, mask == MASK_BEHIND] = np.nan
    scene_flow = np.full((3, *surface.shape), np.nan)
    scene_flow[:, rows, cols] = (moved - point).T
    moved_z = np.full(surface.shape, np.nan)
    moved_z[rows, cols] = moved[:, 2]
    deforming = np.array([o.deformation is not None for o in scene.objects])
    face_slot = scene.geometry.face_slot.numpy()
    nonrigid = np.zeros(surface.shape, dtype=bool)
    nonrigid[rows, cols] = deforming[face_slot[face]]
    right_verts, _ = camera_triangles(scene, source, "right")
    right_codes, right_sure = visibility(point - [BASELINE, 0.0, 0.0], face, right_verts, faces)
    right_mask = np.full(surface.shape, MASK_SKY, dtype=np.int64)
    right_mask[rows, cols] = right_codes
    right_kept = kept.copy()
    right_kept[rows, cols] &= right_sure
    return {"face_id": raster.face_id, "mask": mask, "kept": kept, "flow": flow, "scene_flow": scene_flow,
            "moved_z": moved_z, "nonrigid": nonrigid, "right_mask": right_mask, "right_kept": right_kept,
            "raster": raster, "point": point, "moved": moved, "pixels": (rows, cols)}  # fmt: skip


def assert_flow_matches(flow, mask, reference, atol, seen=(MASK_VALID, MASK_OCCLUDED, MASK_LEAVES)):
    """torchflow's flow and mask against the reference's on the pixels it is sure of."""
    kept = torch.from_numpy(reference["kept"])
    assert float(kept.float().mean()) > 0.6
    codes = torch.from_numpy(reference["mask"]).to(mask.dtype)
    wrong = kept & (mask != codes)
    assert not bool(wrong.any()), f"{int(wrong.sum())} mask codes differ from the reference"
    valid = kept & (codes == MASK_VALID)
    for code in seen:
        assert bool((kept & (codes == code)).any()), f"the scene should show mask code {code}"
    expected = torch.from_numpy(reference["flow"])
    error = (flow.double() - expected).abs().amax(0)[valid]
    assert float(error.max()) < atol, f"flow differs by {float(error.max())} px"
    return valid


# --- the tests ----------------------------------------------------------------------------------------
class TestAgainstReference:
    @pytest.mark.parametrize(("frame", "step"), [(1, 1), (1, 2)])
    def test_forward_flow_mask_scene_flow_disparity(self, scene, frame, step):
        outputs = ("flow", "mask", "flow_all", "scene_flow", "disparity_next", "depth_next", "nonrigid",
                   "disparity_mask", "face_id")  # fmt: skip
        pair = render_pair(scene, frame, step=step, outputs=outputs)
        reference = reference_pair(scene, frame, frame + step)
        valid = assert_flow_matches(pair["flow"], pair["mask"], reference, 2e-3)
        kept = torch.from_numpy(reference["kept"])
        assert torch.equal(pair["face_id"][kept], torch.from_numpy(reference["face_id"])[kept])
        # the deforming objects are seen, and moving: their flow is not their rigid motion's
        nonrigid = torch.from_numpy(reference["nonrigid"])
        assert torch.equal(pair["nonrigid"][kept], nonrigid[kept])
        assert int((valid & nonrigid).sum()) > 100
        codes = torch.from_numpy(reference["mask"])
        moving = kept & ((codes == MASK_VALID) | (codes == MASK_OCCLUDED) | (codes == MASK_LEAVES))
        all_error = (pair["flow_all"].double() - torch.from_numpy(reference["flow"])).abs().amax(0)[moving]
        assert float(all_error.max()) < 2e-3
        scene_error = (pair["scene_flow"].double() - torch.from_numpy(reference["scene_flow"])).abs()
        assert float(scene_error.amax(0)[valid].max()) < 1e-4
        disparity = CAM.fx * BASELINE / torch.from_numpy(reference["moved_z"])
        surface = kept & (codes != MASK_SKY) & (codes != MASK_BEHIND)
        torch.testing.assert_close(pair["disparity_next"][surface].double(), disparity[surface],
                                   atol=1e-4, rtol=1e-5)  # fmt: skip
        right_kept = torch.from_numpy(reference["right_kept"])
        right = torch.from_numpy(reference["right_mask"]).to(torch.uint8)
        assert torch.equal(pair["disparity_mask"][right_kept], right[right_kept])
        assert bool((right_kept & (right == MASK_OCCLUDED)).any())
        later = rasterize_reference(*camera_triangles(scene, frame + step), CAM, near=NEAR)
        sure = torch.from_numpy((later.edge_margin > EDGE_PX) & (later.face_id >= 0))
        torch.testing.assert_close(pair["depth_next"][sure].double(), torch.from_numpy(later.depth)[sure],
                                   atol=1e-4, rtol=1e-5)  # fmt: skip

    def test_backward_flow(self, scene):
        pair = render_pair(scene, 2, outputs=("flow_backward", "mask_backward", "scene_flow_backward"))
        reference = reference_pair(scene, 3, 2)
        valid = assert_flow_matches(
            pair["flow_backward"], pair["mask_backward"], reference, 2e-3, (MASK_VALID, MASK_OCCLUDED)
        )
        expected = torch.from_numpy(reference["scene_flow"])
        assert float((pair["scene_flow_backward"].double() - expected).abs().amax(0)[valid].max()) < 1e-4

    @pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
    def test_real_valued_frames(self, scene, dtype):
        source, target = FrameView.of(scene, 1.0, dtype=dtype), FrameView.of(scene, 2.6, dtype=dtype)
        deforming = (1, 2)
        motion = object_motions(source.camera_T_objects, target.camera_T_objects, True)
        flow, mask = point_flow(source.fragments(), motion, CAM, NEAR, target.fragments(), target.verts,
                                target.faces, TOLERANCE, face_solid=target.face_solid,
                                face_slot=source.face_slot, vertex_motion=(source.verts, target.verts,
                                source.faces), deforming=deforming)  # fmt: skip
        atol = 2e-3 if dtype == torch.float32 else 1e-6
        assert_flow_matches(flow, mask, reference_pair(scene, 1.0, 2.6), atol)

    def test_tracks_follow_the_deforming_faces(self, scene):
        reference = reference_pair(scene, 1, 2)
        rows, cols = reference["pixels"]
        kept = reference["kept"][rows, cols]
        rows, cols = rows[kept], cols[kept]
        queries = torch.tensor(np.stack((np.ones(len(rows)), cols + 0.5, rows + 0.5), 1))
        frames = [1, 2, 2.6, 4]
        out = render_tracks(scene, queries, frames)
        verts1, faces = camera_triangles(scene, 1)
        hit = rasterize_reference(verts1, faces, CAM, near=NEAR)
        face, bary = hit.face_id[rows, cols], hit.bary[rows, cols]
        for t, frame in enumerate(frames):
            verts, _ = camera_triangles(scene, frame)
            point = np.einsum("nk,nkc->nc", bary, verts[faces[face]])
            codes, sure = visibility(point, face, verts, faces)
            u, v = project(point)
            front = point[:, 2] >= NEAR
            expected = torch.from_numpy(np.stack((u, v), 1))[front]
            torch.testing.assert_close(out["tracks"][front, t].double(), expected, atol=2e-3, rtol=1e-6)
            visible = torch.from_numpy(codes == MASK_VALID)
            sure = torch.from_numpy(sure)
            assert torch.equal(out["visible"][sure, t], visible[sure])
        assert bool(out["visible"].any(1).all()) and not bool(out["visible"].all())

    def test_shutter_path_follows_the_vertices(self, scene):
        view = FrameView.of(scene, 2)
        shutter = 0.5
        reference = reference_pair(scene, 2, 2)
        rows, cols = reference["pixels"]
        point = reference["point"]
        raster = reference["raster"]
        face, bary = raster.face_id[rows, cols], raster.bary[rows, cols]
        u0, v0 = project(point)
        path = np.zeros(len(rows))
        for end in (2 - shutter / 2, 2 + shutter / 2):
            verts, faces = camera_triangles(scene, end)
            u, v = project(np.einsum("nk,nkc->nc", bary, verts[faces[face]]))
            path += np.hypot(u - u0, v - v0)
        found = shutter_displacement(view, shutter)
        # the fastest point is a deforming one: a rigid estimate of it would miss
        assert reference["nonrigid"][rows, cols][np.argmax(path)]
        assert math.isclose(found, float(path.max()), rel_tol=1e-3)


class TestInvariants:
    def test_rigid_keys_give_the_flow_of_the_same_trajectory(self):
        box = primitives.box((0.0, 0.0, 0.5), (1.2, 0.8, 1.0))
        times = [0.0, 0.1, 0.2, 0.3]
        poses = [transforms.rigid(transforms.rotation_zyx(25.0 * k, 4.0 * k, 0.0),
                                  (6.0, 0.6 * k - 1.0, 0.1 * k)) for k in range(4)]  # fmt: skip
        keys = torch.stack([transforms.apply(pose, box.verts) for pose in poses])
        camera = CameraAxes(ConstantVelocity((0.0, 0.0, 1.0), (2.0, 0.0, 0.0)))
        rig = CameraRig(CAM, camera)
        ground = SceneObject("ground", primitives.grid((-5.0, -20.0, 0.0), (40.0, 0.0, 0.0),
                                                      (0.0, 40.0, 0.0), 2, 2), 0)  # fmt: skip
        moved = Scene((ground, SceneObject("box", box, 1, Keyframes(times, poses))), rig, 4, fps=FPS)
        animated = Scene((ground, SceneObject("box", box, 1, deformation=VertexAnimation(times, keys))), rig,
                         4, fps=FPS)  # fmt: skip
        outputs = ("flow", "mask", "flow_backward", "mask_backward")
        for frame, step in ((0, 1), (1, 2)):
            a = render_pair(moved, frame, step=step, outputs=outputs, dtype=torch.float64)
            b = render_pair(animated, frame, step=step, outputs=outputs, dtype=torch.float64)
            for flow, mask in (("flow", "mask"), ("flow_backward", "mask_backward")):
                differ = a[mask] != b[mask]
                assert int(differ.sum()) <= 2, f"{int(differ.sum())} mask codes differ"
                both = (a[mask] == 0) & (b[mask] == 0)
                assert int(both.sum()) > 1000
                torch.testing.assert_close(a[flow][:, both], b[flow][:, both], atol=1e-6, rtol=0)

    def test_far_from_the_origin_the_flow_is_the_same(self, scene):
        outputs = ("flow", "mask")
        here = render_pair(scene, 1, outputs=outputs)
        far = render_pair(scene.translated((1e5, -3e4, 50.0)), 1, outputs=outputs)
        assert int((here["mask"] != far["mask"]).sum()) <= 2
        both = (here["mask"] == 0) & (far["mask"] == 0)
        torch.testing.assert_close(here["flow"][:, both], far["flow"][:, both], atol=2e-3, rtol=0)

    def test_equal_keys_give_zero_flow(self):
        sheet, _ = waving_sheet(4)
        keys = sheet.verts.repeat(3, 1, 1)
        still = SceneObject("sheet", sheet, 1, deformation=VertexAnimation([0.0, 0.1, 0.2], keys))
        scene = Scene((still,), CameraRig(CAM, CameraAxes(Static((0.0, 0.0, 1.2)))), 4, fps=FPS)
        pair = render_pair(scene, 0, step=2, outputs=("flow", "valid", "scene_flow", "nonrigid"))
        assert int(pair["valid"].sum()) > 300
        assert bool((pair["flow"][:, pair["valid"]] == 0).all())
        assert bool((pair["scene_flow"][:, pair["valid"]] == 0).all())
        assert torch.equal(pair["nonrigid"], pair["valid"])  # every seen face deforms, if by nothing

    def test_rigid_scene_has_no_nonrigid_pixels(self):
        ground = primitives.grid((-5.0, -20.0, 0.0), (40.0, 0.0, 0.0), (0.0, 40.0, 0.0), 2, 2)
        scene = Scene((SceneObject("ground", ground, 0),), CameraRig(CAM, CameraAxes(Static((0, 0, 1.2)))),
                      2, fps=FPS)  # fmt: skip
        pair = render_pair(scene, 0, outputs=("nonrigid", "object_id"))
        assert pair["nonrigid"].dtype == torch.bool and pair["nonrigid"].shape == (48, 64)
        assert bool((pair["object_id"] >= 0).any()) and not bool(pair["nonrigid"].any())

    def test_object_boxes_are_the_deformed_vertices(self, scene):
        frame = 3
        objects = render_pair(scene, frame, outputs=("objects",))["objects"]
        verts = scene.world_triangles(frame)[0]
        bounds = scene.geometry.vert_bounds.tolist()
        for k in range(len(scene.objects)):
            world = verts[bounds[k] : bounds[k + 1]]
            local = transforms.apply(transforms.inverse(scene.object_poses(frame)[k]), world)
            low, high = local.amin(0), local.amax(0)
            torch.testing.assert_close(objects["box_size"][k], high - low)
            camera_T_object = transforms.inverse(scene.camera_pose(frame)) @ scene.object_poses(frame)[k]
            centre = transforms.apply(camera_T_object, ((low + high) / 2)[None])[0]
            torch.testing.assert_close(objects["camera_T_box"][k, :3, 3], centre)
        assert not torch.allclose(objects["box_size"][2], torch.ones(3, dtype=torch.float64))


def test_the_docs_example_runs_and_prints_what_it_says():
    (block,) = python_blocks(Path(__file__).resolve().parents[2] / "docs" / "deformation.md")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(block, "docs/deformation.md", "exec"), {"__name__": "__main__"})
    assert out.getvalue().splitlines() == expected_output(block)
