"""Motion blur: the image of a frame as the time average of the scene over an open shutter.

Model (`torchflow.scene.factors.MotionBlur`). The shutter is open for a fraction s of the frame period
T = 1 / fps, centred on the frame instant, and the sensor integrates the sharp image I(t) with equal
weight while it is open (a box filter in time):

    I_k = 1 / (s T) · ∫ I(t) dt over t in [(k − s / 2) T, (k + s / 2) T].

The integral is taken by the midpoint rule: N sub-frame renders (`render_image` of the scene at the
real-valued frames k + s · ((i + 0.5) / N − 0.5), i = 0 .. N − 1), averaged with equal weights. Every
sub-frame is an exact render of the scene at its own instant, so silhouettes, occlusion and parallax blur
as they would in a camera, not as a filter along the flow would smear them.

N is chosen from the frame's own motion (`MotionBlur.sample_count`): each point visible at the frame
instant (the 1× Fragments the ground truth reads) is moved with its object to both ends of the shutter,
as the flow moves it (a point of a deforming object with its face's vertices in the views at the ends,
`torchflow.render.surface_motion`), and D is the largest image-space path |p(−) − p| + |p(+) − p| over
the frame; N = ceil(D / max_step_px), at least 1 and at most max_samples, so consecutive samples lie
about max_step_px apart along the fastest path. A point that reaches the near plane within the shutter
counts as too fast for any N (max_samples). A static frame gets N = 1, the sharp image itself.

The ground truth stays at the frame instants: only images change. This is Blender's accumulation motion
blur (sub-frames over the shutter, averaged) and the split of Sintel's final pass, whose images carry
motion blur while its flow is that of the unblurred frames (Butler et al., "A naturalistic open source
movie for optical flow evaluation", ECCV 2012).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

from torchflow.errors import UserError
from torchflow.render.image import render_image
from torchflow.render.surface_motion import vertex_displacement
from torchflow.scene import transforms
from torchflow.scene.factors import MotionBlur
from torchflow.view import FrameView

__all__ = ["DEFAULT_SHUTTER", "blur_samples", "motion_blurred_image", "shutter_displacement"]

DEFAULT_SHUTTER = 0.5
"""The shutter of an on-by-default blur: half the frame period, film's 180° shutter."""


def motion_blurred_image(
    view: FrameView,
    textures: dict | None = None,
    *,
    blur: MotionBlur | None = None,
    render: Callable = render_image,
    **image_options,
) -> torch.Tensor:
    """(3, H, W) image of a frame view, averaged over the open shutter of `blur` (module docstring).

    Args:
        view: the frame at its instant (`FrameView.of(scene, frame, ...)`); its 1× Fragments choose the
            sample count and serve the sample at the frame instant when N is odd.
        textures: as `render_image`.
        blur: the shutter; default the scene's own `view.scene.factors.motion_blur`. Off (shutter 0):
            exactly `render(view, textures, **image_options)`.
        render: the function that renders each sub-frame view (`render_image` or one with the same
            arguments).
        image_options: keyword arguments of `render` (supersample, lighting, filter_sigma, ...), the same
            for every sub-frame.

    Returns:
        (3, H, W) in the view's dtype, in [0, 1]: the mean of the N sub-frame images. A view made with an
        explicit `camera_pose` is blurred along the scene's camera motion relative to it, and stays
        differentiable in that pose.

    Example:
        >>> scene = scene.with_factors(motion_blur=MotionBlur(shutter=0.5))
        >>> image = motion_blurred_image(FrameView.of(scene, 3))
    """
    blur = view.scene.factors.motion_blur if blur is None else blur
    if not isinstance(blur, MotionBlur):
        raise UserError(f"blur must be a torchflow.scene.factors.MotionBlur or None, got {blur!r}")
    if not blur.on:
        return render(view, textures, **image_options)
    offsets = blur.sample_offsets(blur_samples(view, blur))
    total = None
    for offset in offsets:
        # the sample at the instant (odd N) is the view itself, its rasters already made
        image = render(view if offset == 0 else _sub_frame_view(view, offset), textures, **image_options)
        total = image if total is None else total.add_(image)
    return total if len(offsets) == 1 else total.div_(len(offsets))


def blur_samples(view: FrameView, blur: MotionBlur | None = None) -> int:
    """The sub-frame count N of a view's blurred image: `blur.sample_count` of `shutter_displacement`
    (1 when the blur is off or nothing in the view moves)."""
    blur = view.scene.factors.motion_blur if blur is None else blur
    if not blur.on:
        return 1
    return blur.sample_count(shutter_displacement(view, blur.shutter))


def shutter_displacement(view: FrameView, shutter: float) -> float:
    """The largest image-space path, in pixels, of a point visible at the view's frame instant over a
    shutter open for `shutter` of the frame period, centred on the instant.

    Each point of the view's 1× Fragments is moved with its object to both ends of the shutter (a point
    of a deforming object with its face's vertices) and projected; the path is |p(−) − p| + |p(+) − p|.
    Sky gives 0; a point that reaches the near plane at either end gives +inf.
    """
    if isinstance(shutter, bool) or not isinstance(shutter, (int, float)) or not 0 <= shutter <= 1:
        raise UserError(
            f"shutter must be a number in [0, 1], a fraction of the frame period, got {shutter!r}"
        )
    fragments = view.fragments()
    surface = fragments.covered[0]
    if shutter == 0 or not bool(surface.any()):
        return 0.0
    depth = fragments.depth[0].detach()  # a count, not a differentiable value
    cam = view.intrinsics
    rx, ry = cam.pixel_rays(depth.dtype, depth.device)
    pixels = surface.view(-1).nonzero().view(-1)
    z = depth.reshape(-1).index_select(0, pixels)
    points = (rx.repeat(cam.height).index_select(0, pixels) * z,
              ry.repeat_interleave(cam.width).index_select(0, pixels) * z, z)  # fmt: skip
    # one motion for every point when no object moves of its own
    groups = range(len(view.scene.objects)) if view.scene.moving_objects else (None,)
    slots = view.object_slots().reshape(-1).index_select(0, pixels) if view.scene.moving_objects else None
    u0, v0 = _project(points, cam)
    path = torch.zeros_like(z)
    objects = view.scene.objects
    for end in (-shutter / 2, shutter / 2):
        camera_T_objects = _sub_frame_poses(view, end)[1]
        end_verts = _sub_frame_view(view, end).verts.detach() if view.scene.deforming else None
        for k in groups:
            chosen = None if k is None else (slots == k).nonzero().view(-1)
            part = points if k is None else [p.index_select(0, chosen) for p in points]
            if k is not None and objects[k].deformation is not None:
                shift = vertex_displacement(fragments, pixels.index_select(0, chosen), view.verts.detach(),
                                            end_verts, view.faces)  # fmt: skip
                moved = tuple(p + shift[:, axis].to(z.dtype) for axis, p in enumerate(part))
            else:
                motion = camera_T_objects[k or 0] @ transforms.inverse(view.camera_T_objects[k or 0])
                moved = _apply(motion.detach().to(dtype=z.dtype, device=z.device), part)
            if bool((moved[2] < view.near).any()):
                return math.inf
            u, v = _project(moved, cam)
            if k is None:
                path += torch.hypot(u - u0, v - v0)
            else:
                du, dv = u - u0.index_select(0, chosen), v - v0.index_select(0, chosen)
                path.index_add_(0, chosen, torch.hypot(du, dv))
    return float(path.max())


def _apply(pose: torch.Tensor, points) -> tuple[torch.Tensor, ...]:
    """A (4, 4) pose applied to points given as their coordinate tensors (x, y, z)."""
    x, y, z = points
    return tuple(pose[i, 0] * x + pose[i, 1] * y + pose[i, 2] * z + pose[i, 3] for i in range(3))


def _project(points, cam) -> tuple[torch.Tensor, torch.Tensor]:
    x, y, z = points
    return cam.fx * x / z + cam.cx, cam.fy * y / z + cam.cy


def _own_pose(view: FrameView) -> bool:
    """Whether the view was made with a camera pose of its own (not the scene's at its instant)."""
    at_instant = view.scene.camera_pose(view.frame, view.camera)
    return view.world_T_camera.requires_grad or not torch.equal(view.world_T_camera, at_instant)


def _sub_frame_poses(view: FrameView, offset: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(world_T_camera (4, 4), camera_T_objects (O, 4, 4)) float64 of the view's camera `offset` frames
    from its instant. A view made with its own camera pose moves with the scene's camera relative to it."""
    scene, frame = view.scene, view.frame + offset
    world_T_camera = scene.camera_pose(frame, view.camera)
    if _own_pose(view):
        at_instant = scene.camera_pose(view.frame, view.camera)
        world_T_camera = view.world_T_camera @ (transforms.inverse(at_instant) @ world_T_camera)
    return world_T_camera, transforms.inverse(world_T_camera) @ scene.object_poses(frame)


def _sub_frame_view(view: FrameView, offset: float) -> FrameView:
    """The view of the same camera `offset` frames from the view's instant."""
    scene = view.scene
    pose = None
    if _own_pose(view):  # FrameView.of takes the left camera's pose
        world_T_camera = _sub_frame_poses(view, offset)[0]
        pose = world_T_camera @ transforms.inverse(scene.camera.left_T_camera(view.camera))
    return FrameView.of(scene, view.frame + offset, dtype=view.dtype, device=view.device, near=view.near,
                        camera_pose=pose, camera=view.camera)  # fmt: skip
