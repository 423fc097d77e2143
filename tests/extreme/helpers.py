"""Shared pieces of the extreme-case tests: small cameras, scene builders and hand-computed flow.

Everything here is computed independently of `torchflow.truth.flow`: flow by unprojecting a depth map with the
intrinsics, moving the points with camera_{t+1}_T_camera_t (or a hand-written motion) and projecting.
"""

from __future__ import annotations

import torch

from torchflow import Intrinsics
from torchflow.scene import primitives, transforms
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.scene.trajectory import Keyframes

SMALL = Intrinsics(fx=60.0, fy=60.0, cx=32.0, cy=24.0, width=64, height=48)
MEDIUM = Intrinsics(fx=150.0, fy=150.0, cx=80.0, cy=60.0, width=160, height=120)
HEIGHT = 1.5


def camera_pose(position=(0.0, 0.0, HEIGHT), yaw=0.0, pitch=0.0, roll=0.0) -> torch.Tensor:
    """world_T_camera at `position`, looking along the vehicle heading turned by yaw/pitch/roll (degrees)."""
    return transforms.rigid(transforms.rotation_zyx(yaw, pitch, roll) @ transforms.WORLD_R_CAMERA, position)


def fixed_camera(position=(0.0, 0.0, HEIGHT), yaw=0.0, pitch=0.0, roll=0.0) -> Keyframes:
    return Keyframes([0.0], [camera_pose(position, yaw, pitch, roll)])


def two_poses(first: torch.Tensor, second: torch.Tensor, fps: float = 10.0) -> Keyframes:
    """A camera at `first` at frame 0 and `second` at frame 1 (frames 1 / fps apart)."""
    return Keyframes([0.0, 1.0 / fps], [first, second])


def ground(extent=400.0, cells=8, up=True):
    """A square road plane z = 0 centred ahead of the origin; its front face looks up when `up`."""
    if up:
        return primitives.grid((-extent / 4, -extent / 2, 0.0), (extent, 0, 0), (0, extent, 0), cells, cells)
    return primitives.grid((-extent / 4, extent / 2, 0.0), (extent, 0, 0), (0, -extent, 0), cells, cells)


def scene_of(camera_trajectory, objects, intrinsics=SMALL, num_frames=2, fps=10.0) -> Scene:
    return Scene(tuple(objects), CameraRig(intrinsics, camera_trajectory), num_frames=num_frames, fps=fps)


def ground_scene(camera_trajectory, intrinsics=SMALL, extra=()):
    return scene_of(camera_trajectory, [SceneObject("ground", ground(), 0), *extra], intrinsics)


def pixel_centres(intrinsics: Intrinsics, dtype=torch.float64):
    """(u, v), each (H, W), the continuous coordinates of every pixel centre."""
    u = torch.arange(intrinsics.width, dtype=dtype) + 0.5
    v = torch.arange(intrinsics.height, dtype=dtype) + 0.5
    vv, uu = torch.meshgrid(v, u, indexing="ij")
    return uu, vv


def camera_motion(scene: Scene, frame: int = 0) -> torch.Tensor:
    """camera_{t+1}_T_camera_t (4, 4) float64."""
    return transforms.inverse(scene.camera_pose(frame + 1)) @ scene.camera_pose(frame)


def reprojection(depth: torch.Tensor, motion: torch.Tensor, intrinsics: Intrinsics):
    """Flow (2, H, W) float64 and moved depth z' (H, W) of every pixel's point under one rigid motion.

    The point of pixel (u, v) with depth z is unprojected with the intrinsics, moved by `motion` (4, 4)
    and projected again; pixels with non-finite depth give NaN.
    """
    uu, vv = pixel_centres(intrinsics)
    z = depth.to(torch.float64)
    points = intrinsics.unproject(torch.stack((uu, vv), -1), z)  # H×W×3
    moved = points @ motion[:3, :3].T + motion[:3, 3]
    uv1 = intrinsics.project(moved)
    return torch.stack((uv1[..., 0] - uu, uv1[..., 1] - vv)), moved[..., 2]


def homography_flow(homography: torch.Tensor, intrinsics: Intrinsics) -> torch.Tensor:
    """Flow p' - p of x' ~ H x at every pixel centre, float64 (2, H, W)."""
    uu, vv = pixel_centres(intrinsics)
    p = torch.stack((uu, vv, torch.ones_like(uu)))
    q = torch.einsum("ij,jhw->ihw", homography, p)
    return q[:2] / q[2:3] - p[:2]


def rotation_homography(scene: Scene, frame: int = 0) -> torch.Tensor:
    k = scene.intrinsics.K
    return k @ camera_motion(scene, frame)[:3, :3] @ torch.linalg.inv(k)


def assert_no_nan_where_valid(out: dict) -> None:
    """Flow is finite exactly where the mask is 0 and NaN elsewhere."""
    valid = out["mask"] == 0
    flow = out["flow"]
    assert bool(torch.isfinite(flow[:, valid]).all()), "NaN or Inf flow in a pixel the mask calls valid"
    assert bool(torch.isnan(flow[:, ~valid]).all()), "a finite flow in a pixel the mask calls invalid"
    assert torch.equal(out["valid"], valid)
