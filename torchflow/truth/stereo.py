"""Stereo and 3D-motion ground truth: the points of a view, scene flow, disparity and the right view's mask.

A stereo rig (`CameraRig.baseline` = B) has a rectified right camera at +B along the left camera's x
axis with the same intrinsics, so a left-camera point X = (x, y, z) is X - (B, 0, 0) in the right camera
and projects to the same row, u_right = u - fx · B / z: the disparity is d = fx · B / z, exactly, at every
pixel with a surface.

- Points: X = z · (rx, ry, 1) at each pixel centre, the point whose flow `torchflow.truth.flow` traces.
- Scene flow: X' - X, with X' the same physical point at t + 1 in the camera of t + 1 (what a moving
  camera observes; projecting X' gives the pixel plus the flow). It mixes the object's motion and the
  camera's: the world-frame motion is R_{t+1} X' + c_{t+1} - (R_t X + c_t), with (R, c) the rotation and
  position of `scene.camera_pose(frame)`.
- Disparity at t + 1 of the same point (KITTI 2015's disp_1): fx · B / z', on the grid of frame t.
- The right view's mask: the codes of `torchflow.truth.flow` (0 valid, 1 sky, 2 leaves the right image,
  3 occluded in the right view, 4 behind) for the rigid "motion" right_T_left, decided by the same
  occlusion test as the flow's mask against the right view's own raster. Both views are of one instant,
  so that motion is exact for deforming objects too (the right view's triangles are the same deformed
  vertices, seen from the right camera).
"""

from __future__ import annotations

import torch

from torchflow.raster.fragments import Fragments
from torchflow.truth.flow import MASK_VALID, point_flow

__all__ = ["camera_points", "disparity", "moved_disparity", "right_mask", "right_T_left", "scene_flow"]


def camera_points(fragments: Fragments, intrinsics) -> torch.Tensor:
    """(3, H, W) camera-space point X = z · (rx, ry, 1) at every pixel centre (NaN where no surface).

    The same values, bit for bit, as the points `point_flow` moves.
    """
    depth = fragments.depth[0]
    surface = fragments.object_id[0] >= 0
    rx, ry = intrinsics.pixel_rays(depth.dtype, depth.device)
    z = torch.where(surface, depth, 1.0)
    points = torch.stack((rx[None, :] * z, ry[:, None] * z, z))
    return points.masked_fill_(~surface, float("nan"))


def scene_flow(points: torch.Tensor, moved, mask: torch.Tensor) -> torch.Tensor:
    """(3, H, W) X' - X from the points (3, H, W) and the moved points (x', y', z') of `point_flow`;
    NaN wherever `mask` is not 0."""
    flow = torch.stack([after - before for after, before in zip(moved, points, strict=True)])
    return flow.masked_fill_(mask[None] != MASK_VALID, float("nan"))


def disparity(depth: torch.Tensor, fx: float, baseline: float) -> torch.Tensor:
    """fx · baseline / depth, in pixels; NaN where the depth is +inf (sky). Any shape."""
    return torch.div(fx * baseline, depth).masked_fill_(torch.isinf(depth), float("nan"))


def moved_disparity(moved, surface: torch.Tensor, near: float, fx: float, baseline: float) -> torch.Tensor:
    """(H, W) fx · baseline / z' of the moved points (x', y', z'); NaN where no surface or z' < near."""
    z1 = moved[2]
    return torch.div(fx * baseline, z1).masked_fill_(~surface | (z1 < near), float("nan"))


def right_T_left(baseline: float) -> torch.Tensor:
    """(4, 4) float64 right_T_left of a rectified rig: the shift by -baseline along x."""
    pose = torch.eye(4, dtype=torch.float64)
    pose[0, 3] = -baseline
    return pose


def right_mask(left, right, tolerance: float) -> torch.Tensor:
    """(H, W) uint8 visibility codes in the right view of the points of the left view at the same frame.

    Args:
        left, right: the `torchflow.view.FrameView`s of one frame from the left and right camera.
        tolerance: the relative depth margin of the occlusion test.
    """
    right_fragments = right.fragments()
    motion = right_T_left(left.scene.baseline)[None]
    _, mask = point_flow(
        left.fragments(),
        motion,
        left.intrinsics,
        left.near,
        right_fragments,
        right.verts,
        right.faces,
        tolerance,
        face_solid=right.face_solid,
    )
    return mask
