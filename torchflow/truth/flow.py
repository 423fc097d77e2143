"""Ground-truth optical flow and occlusion masks between consecutive frames of a scene.

For every pixel centre of frame t the rasteriser gives the visible face and the exact depth z of the
visible point X = z · (rx, ry, 1). That point belongs to one rigid object; its position at frame t + 1
in the camera of frame t + 1 is

    X' = camera_{t+1}_T_object(t+1) · object_T_camera_t(t) · X,

one rigid transform per object, composed in float64 and only then cast to the render dtype. This is the
paper's "trace each pixel to its 3D point, move it to t + 1, project it", and it is the same as
interpolating the object-frame vertices with the barycentrics and applying the object's pose at t + 1;
the camera-relative form is used because it keeps float32 accurate far from the origin. The forward
flow is project(X') − (u, v).

A point of a deforming object (`SceneObject.deformation`) moves with its face's vertices instead: X lies
on face f at the perspective-correct barycentrics (b0, b1, b2) of the Fragments, and at the destination
it is the same barycentrics on the same face's vertices there (the destination view's camera-space
vertices, already deformed), written as a displacement,

    X' = X + Σ_i b_i · (V'_i − V_i),

V_i, V'_i the face's camera-space vertices at the source and the destination (camera-relative, the
difference taken in float64), so a vertex that does not move gives exactly zero flow, and a deformation
that is a rigid motion of the mesh gives the rigid flow up to rounding. Only the pixels of deforming
objects are gathered; every other pixel moves by its rigid transform, as above.

Mask codes (`MASK_*`), in this order of precedence:
    0 valid: the point is visible at t + 1 inside the image.
    1 sky: no surface at the pixel centre at t.
    4 behind the camera: X' has z < near at t + 1 (it cannot be seen, and its projection is undefined).
    2 leaves the image: X' projects outside [0, W) × [0, H).
    3 occluded: at t + 1 another surface is nearer along the ray through project(X').
Flow is NaN wherever the mask is not 0, so no invalid pixel carries a plausible-looking number.

The occlusion test is `torchflow.truth.occlusion`.
"""

from __future__ import annotations

import torch

from torchflow.errors import UserError
from torchflow.raster import Fragments
from torchflow.render.surface_motion import vertex_displacement
from torchflow.scene import transforms
from torchflow.truth.occlusion import occluded

__all__ = [
    "MASK_BEHIND",
    "MASK_LEAVES",
    "MASK_OCCLUDED",
    "MASK_SKY",
    "MASK_VALID",
    "object_motions",
    "point_flow",
]

MASK_VALID, MASK_SKY, MASK_LEAVES, MASK_OCCLUDED, MASK_BEHIND = 0, 1, 2, 3, 4


def object_motions(camera_T_objects_src, camera_T_objects_dst, moving: bool) -> torch.Tensor:
    """(O, 4, 4) float64 camera_dst_T_camera_src per object (one shared transform when nothing moves)."""
    if camera_T_objects_src.shape[0] == 0:
        return torch.eye(4, dtype=torch.float64)[None]
    if not moving:
        first = camera_T_objects_dst[0] @ transforms.inverse(camera_T_objects_src[0])
        return first[None]
    return torch.stack(
        [
            dst @ transforms.inverse(src)
            for src, dst in zip(camera_T_objects_src, camera_T_objects_dst, strict=True)
        ]
    )


def point_flow(
    fragments: Fragments,
    motion: torch.Tensor,
    intrinsics,
    near: float,
    fragments_dst: Fragments | None = None,
    verts_dst: torch.Tensor | None = None,
    faces: torch.Tensor | None = None,
    occlusion_tolerance: float = 1e-3,
    *,
    moved: bool = False,
    face_solid: torch.Tensor | None = None,
    face_slot: torch.Tensor | None = None,
    unmasked: bool = False,
    vertex_motion: tuple | None = None,
    deforming: tuple[int, ...] = (),
):
    """Flow of the visible points of one view under rigid motions (and deformations), with the occlusion
    mask.

    Args:
        fragments: Fragments of the source view (B = 1).
        motion: (O, 4, 4) float64 camera_dst_T_camera_src per object slot, or (1, 4, 4) for all.
        intrinsics: the camera (same for both views).
        near: near plane; moved points with z < near are "behind the camera", and only surfaces in front
            of it occlude.
        fragments_dst, verts_dst, faces: the destination view's Fragments and camera-space vertices, for
            the occlusion test; without them no mask is computed.
        occlusion_tolerance: relative depth margin.
        moved: also return the moved points X' (for scene flow and disparity at the destination).
        face_solid: (F,) int64 closed-surface ids of the destination view's faces (`FrameView.face_solid`),
            or None; the occlusion test then skips the back faces it proves hide nothing (same mask).
        face_slot: (F,) int64 object slot of each face of the source view (`FrameView.face_slot`): which
            entry of `motion` moves it; needed when `motion` has more than one entry.
        unmasked: also return the flow NaN only on sky and behind the camera: the true motion of the
            points that leave the image or are hidden at the destination too (`render_pair`'s
            "flow_all"), the same numbers as the flow where the mask is 0.
        vertex_motion: (verts_src (V, 3), verts_dst (V, 3), faces (F, 3) int64): the camera-space
            vertices of the source and destination views and the faces, for the points of `deforming`
            objects; needed when `deforming` is not empty.
        deforming: the object slots whose points move with their face's vertices (module docstring)
            rather than by `motion`; they need `face_slot`.

    Returns:
        (flow (2, H, W), mask (H, W) uint8 or None), with `moved` then (x', y', z'), the moved points'
        destination-camera coordinates, each (H, W) (meaningless where no surface), and with `unmasked`
        last the unmasked flow (2, H, W).
    """
    if (motion.shape[0] > 1 or deforming) and face_slot is None:
        raise UserError(f"face_slot is needed to move points by one of {motion.shape[0]} object motions")
    if deforming and vertex_motion is None:
        raise UserError(f"vertex_motion is needed to move the points of the deforming slots {deforming}")
    surface = fragments.face_id[0] >= 0
    point = _visible_points(fragments.depth[0], surface, intrinsics)
    slot = _pixel_slots(fragments, face_slot) if motion.shape[0] > 1 or deforming else None
    x1, y1, z1 = _moved_points(point, motion, slot, deforming)
    if deforming:
        _move_with_vertices(fragments, point, (x1, y1, z1), slot, deforming, vertex_motion)
    behind = surface & (z1 < near)
    u1, v1, flow = _projected_flow(point, (x1, y1, z1), surface, behind, intrinsics)
    height, width = surface.shape
    inside = (u1 >= 0) & (u1 < width) & (v1 >= 0) & (v1 < height)
    extra = ((x1, y1, z1),) if moved else ()
    if unmasked:  # a copy, before the flow is masked in place below
        extra += (flow.masked_fill(~surface | behind, float("nan")),)
    if fragments_dst is None:
        return flow.masked_fill_(~surface | behind | ~inside, float("nan")), None, *extra

    candidates = surface & ~behind & inside
    hidden = occluded(
        fragments_dst,
        verts_dst,
        faces,
        intrinsics,
        fragments.face_id[0],
        u1,
        v1,
        z1,
        candidates,
        occlusion_tolerance,
        near=near,
        face_solid=face_solid,
    )
    mask = _mask_codes(surface, behind, inside, hidden)
    return flow.masked_fill_(mask != MASK_VALID, float("nan")), mask, *extra


def _visible_points(depth: torch.Tensor, surface: torch.Tensor, intrinsics):
    """(x, y, z), each (H, W): the visible point z · (rx, ry, 1) of every pixel centre (z = 1 on sky)."""
    rx, ry = intrinsics.pixel_rays(depth.dtype, depth.device)
    z = torch.where(surface, depth, 1.0)
    return (rx[None, :] * z, ry[:, None] * z, z)


def _pixel_slots(fragments: Fragments, face_slot: torch.Tensor) -> torch.Tensor:
    """(H, W) int64 object slot of the face seen at each pixel centre, -1 where no surface."""
    face_id = fragments.face_id[0]
    table = torch.cat((face_slot.new_full((1,), -1), face_slot.to(face_id.device)))
    return table.index_select(0, (face_id + 1).view(-1)).view(face_id.shape)


def _moved_points(point, motion: torch.Tensor, slot: torch.Tensor | None, skip: tuple[int, ...] = ()):
    """The points (x, y, z) moved by motion[0], or by motion[slot] per pixel where `slot` is given; the
    pixels of the slots in `skip` (other than 0) are left as motion[0] moves them."""
    dtype, device = point[2].dtype, point[2].device
    x1, y1, z1 = _apply_rigid(motion[0].to(dtype=dtype, device=device), point)
    if slot is not None:
        flat_slot = slot.reshape(-1)
        flat_point = [p.reshape(-1) for p in point]
        for k in (k for k in range(1, motion.shape[0]) if k not in skip):
            pixels = (flat_slot == k).nonzero().view(-1)
            if pixels.numel():
                part = _apply_rigid(
                    motion[k].to(dtype=dtype, device=device), [p.index_select(0, pixels) for p in flat_point]
                )
                for whole, values in zip((x1, y1, z1), part, strict=True):
                    whole.view(-1).index_copy_(0, pixels, values)
    return x1, y1, z1


def _move_with_vertices(fragments: Fragments, point, moved, slot: torch.Tensor, slots: tuple, vertex_motion):
    """Write into `moved` the points of the `slots` moved with their face's vertices: X + Σ b_i (V'_i − V_i)
    (module docstring, `torchflow.render.surface_motion`), gathering only those slots' pixels, all at once."""
    wanted = torch.zeros(max(int(slot.max()), *slots) + 2, dtype=torch.bool, device=slot.device)
    wanted[torch.tensor(slots) + 1] = True  # a table by slot + 1 (-1: no surface); torch.isin is slower
    pixels = wanted.index_select(0, slot.reshape(-1) + 1).nonzero().view(-1)
    if pixels.numel() == 0:
        return
    shift = vertex_displacement(fragments, pixels, *vertex_motion)
    for axis, (whole, start) in enumerate(zip(moved, point, strict=True)):
        values = start.reshape(-1).index_select(0, pixels) + shift[:, axis].to(start.dtype)
        whole.view(-1).index_copy_(0, pixels, values)


def _projected_flow(point, moved, surface, behind, intrinsics):
    """(u', v', flow (2, H, W)): the projection of the moved points and its difference to the projection
    of the unmoved ones."""
    x1, y1, z1 = moved
    safe_z1 = torch.where(behind | ~surface, 1.0, z1)
    # fx · x / z + cx, evaluated in this order, in place (each pass over H×W is memory-bound).
    u1 = torch.mul(x1, intrinsics.fx).div_(safe_z1).add_(intrinsics.cx)
    v1 = torch.mul(y1, intrinsics.fy).div_(safe_z1).add_(intrinsics.cy)
    # Subtract the projection of the unmoved point rather than the pixel centre: the two differ only by
    # the rounding of X, which then cancels, and an identity motion gives exactly zero flow.
    u0 = torch.mul(point[0], intrinsics.fx).div_(point[2]).add_(intrinsics.cx)
    v0 = torch.mul(point[1], intrinsics.fy).div_(point[2]).add_(intrinsics.cy)
    flow = torch.empty((2, *surface.shape), dtype=u1.dtype, device=u1.device)
    torch.sub(u1, u0, out=flow[0])
    torch.sub(v1, v0, out=flow[1])
    return u1, v1, flow


def _mask_codes(surface, behind, inside, hidden) -> torch.Tensor:
    """(H, W) uint8 mask codes (the module docstring) from the four disjoint cases."""
    # The four cases are disjoint (occluded points are candidates), so the codes add up; uint8
    # arithmetic on the bool masks is much cheaper than masked writes.
    sky = ~surface
    leaves = ~inside & surface & ~behind
    mask = torch.mul(sky.view(torch.uint8), MASK_SKY)
    mask.add_(leaves.view(torch.uint8), alpha=MASK_LEAVES)
    mask.add_(hidden.view(torch.uint8), alpha=MASK_OCCLUDED)
    mask.add_(behind.view(torch.uint8), alpha=MASK_BEHIND)
    return mask


def _apply_rigid(pose: torch.Tensor, points) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """pose (4, 4) applied to points given as their three coordinate tensors (x, y, z) of equal shape."""
    r, t = pose[:3, :3], pose[:3, 3]
    out = []
    for i in range(3):  # (r_i0 x + r_i1 y) + r_i2 z + t_i, in this order, written in place
        row = torch.mul(points[0], r[i, 0])
        row.add_(torch.mul(points[1], r[i, 1])).add_(torch.mul(points[2], r[i, 2])).add_(t[i])
        out.append(row)
    return tuple(out)
