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

Mask codes (`MASK_*`), in this order of precedence:
    0 valid: the point is visible at t + 1 inside the image.
    1 sky: no surface at the pixel centre at t.
    4 behind the camera: X' has z < near at t + 1 (it cannot be seen, and its projection is undefined).
    2 leaves the image: X' projects outside [0, W) × [0, H).
    3 occluded: at t + 1 another surface is nearer along the ray through project(X').
Flow is NaN wherever the mask is not 0, so no invalid pixel carries a plausible-looking number.

Occlusion test: X' is occluded when the exact ray through project(X') passes through another face
(inside its triangle, not just its plane) nearer than X' by more than `occlusion_tolerance` · z'
(relative; default 1e-3, i.e. 1 mm at 1 m). The faces tried are those visible at t + 1 at the pixel
containing project(X') and, where that face is nearer but does not contain project(X'), at the four
pixel centres around it. A point on its own surface gives a depth equal to z' up to rounding (~1e-6
relative in float32), so the tolerance only has to absorb rounding; checking containment keeps points
beside a convex crease of their own surface visible. The test is exact whenever the face that is in
front at project(X') is visible at one of those pixel centres; it can miss an occluder thinner than a
pixel, or the sliver within half a pixel outside the outline of an occluder seen only there.
"""

from __future__ import annotations

import torch

from torchflow.errors import UserError
from torchflow.raster import rasterize
from torchflow.raster.fragments import Fragments
from torchflow.scene import transforms
from torchflow.scene.scene import Scene

MASK_VALID, MASK_SKY, MASK_LEAVES, MASK_OCCLUDED, MASK_BEHIND = 0, 1, 2, 3, 4

OUTPUTS = frozenset(
    {
        "flow",
        "mask",
        "valid",
        "flow_backward",
        "mask_backward",
        "valid_backward",
        "depth",
        "object_id",
        "face_id",
        "image1",
        "image2",
    }
)
DEFAULT_OUTPUTS = ("flow", "mask", "valid")
_NEEDS_SECOND_RASTER = {"mask", "valid", "flow_backward", "mask_backward", "valid_backward"}


def render_pair(
    scene: Scene,
    frame: int,
    *,
    outputs=DEFAULT_OUTPUTS,
    dtype: torch.dtype = torch.float32,
    device=None,
    near: float = 0.05,
    occlusion_tolerance: float = 1e-3,
    supersample: int = 2,
    blur_sigma: float | None = None,
    textures: dict | None = None,
    lighting=None,
) -> dict:
    """Ground truth between `frame` and `frame + 1` of a scene.

    Args:
        scene: the scene.
        frame: first frame of the pair, in [0, num_frames - 2].
        outputs: names to compute, from `torchflow.truth.flow.OUTPUTS`; only these are computed.
        dtype: float32 or float64 for every floating output.
        device: where to render (default CPU).
        near: near plane of the camera.
        occlusion_tolerance: relative depth margin of the occlusion test (see module docstring).
        supersample: images only: k in (1, 2, 4), rendered at k× resolution and box-filtered
            (`torchflow.render`); the flow stays at the final pixel centres. Default 2: with the
            default blur it keeps the back-warp NRMSE of every paper pair below the paper's.
        blur_sigma: images only: Gaussian anti-aliasing filter in pixels (default
            `torchflow.render.DEFAULT_BLUR_SIGMA`; 0 for none).
        textures: images only: {material id: Texture or MipTexture}; default the procedural textures
            of `torchflow.scene.textures` with the road texture level `scene.meta["texture"]` (T1-T4).
        lighting: images only: a `torchflow.render.Lighting`.

    Without "mask" or "valid" (or their backward twins) no second raster is made and occlusion is not
    tested: "flow" is then NaN on sky, behind the camera and leaving the image, and carries the true
    motion of points that are hidden at the other frame.

    Returns:
        A dict with the requested entries:
            "flow", "flow_backward": (2, H, W) dtype, channel 0 = u (right), 1 = v (down), in pixels;
                forward from `frame` to `frame + 1`, backward from `frame + 1` to `frame`; NaN where the
                mask is not 0.
            "mask", "mask_backward": (H, W) uint8 codes (module docstring).
            "valid", "valid_backward": (H, W) bool, mask == 0.
            "depth": (H, W) camera z of `frame` (+inf on sky); "object_id", "face_id": (H, W) int64 (-1 sky).
            "image1", "image2": (3, H, W) float32 RGB in [0, 1] of `frame` and `frame + 1`.
        and always "intrinsics" (3, 3) float64 K and "world_T_camera" (2, 4, 4) float64, the poses of
        `frame` and `frame + 1`.
    """
    outputs = set(outputs)
    unknown = outputs - OUTPUTS
    if unknown:
        raise UserError(f"outputs has unknown names {sorted(unknown)}; choose from {sorted(OUTPUTS)}")
    if dtype not in (torch.float32, torch.float64):
        raise UserError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
    if not isinstance(frame, int) or isinstance(frame, bool) or not 0 <= frame < scene.num_frames - 1:
        raise UserError(
            f"frame must be an int in [0, {scene.num_frames - 2}] (the pair's first frame) for scene "
            f"{scene.name!r} with {scene.num_frames} frames, got {frame!r}"
        )
    if not (occlusion_tolerance >= 0 and occlusion_tolerance < 1):
        raise UserError(f"occlusion_tolerance must be in [0, 1), got {occlusion_tolerance!r}")
    device = torch.device("cpu") if device is None else torch.device(device)
    geometry = scene.geometry
    faces = geometry.faces.to(device)
    face_slot = geometry.face_slot.to(device)
    cams = (scene.camera_T_objects(frame), scene.camera_T_objects(frame + 1))
    for k, camera_T_objects in enumerate(cams):  # noqa: N806
        if not bool(torch.isfinite(camera_T_objects).all()) or not bool(
            torch.isfinite(scene.camera_pose(frame + k)).all()
        ):
            raise UserError(
                f"scene {scene.name!r}: a trajectory gives a NaN or Inf pose at frame {frame + k} "
                "(the camera's or an object's)"
            )
    verts = [geometry.to_camera(c).to(dtype=dtype, device=device) for c in cams]
    intrinsics = scene.intrinsics

    def raster(k):
        solids = geometry.solids(cams[k]).to(device)
        return rasterize(verts[k], faces, intrinsics, near=near, face_object=face_slot, face_solid=solids)

    frags = [raster(0), raster(1) if outputs & _NEEDS_SECOND_RASTER else None]
    moving = scene.moving_objects

    result = {
        "intrinsics": intrinsics.K,
        "world_T_camera": torch.stack((scene.camera_pose(frame), scene.camera_pose(frame + 1))),
    }
    directions = [("flow", "mask", "valid", 0, 1), ("flow_backward", "mask_backward", "valid_backward", 1, 0)]
    for flow_key, mask_key, valid_key, src, dst in directions:
        if not outputs & {flow_key, mask_key, valid_key}:
            continue
        motion = _motions(cams[src], cams[dst], moving)
        flow, mask = point_flow(
            frags[src], motion, intrinsics, near, frags[dst], verts[dst], faces, occlusion_tolerance
        )
        for key, value in (
            (flow_key, flow),
            (mask_key, mask),
            (valid_key, None if mask is None else mask == 0),
        ):
            if key in outputs:
                result[key] = value
    slot_ids = geometry.slot_ids.to(device)
    if "depth" in outputs:
        result["depth"] = frags[0].depth[0]
    if "face_id" in outputs:
        result["face_id"] = frags[0].face_id[0]
    if "object_id" in outputs:
        slot = frags[0].object_id[0]
        table = torch.cat((slot_ids.new_full((1,), -1), slot_ids))  # entry 0: sky
        result["object_id"] = table.index_select(0, (slot + 1).view(-1)).view(slot.shape)
    if outputs & {"image1", "image2"}:
        from torchflow import render

        mips = render.mip_textures(textures, scene, device)
        light = render.Lighting() if lighting is None else lighting
        for key, k in (("image1", 0), ("image2", 1)):
            if key in outputs:
                reuse = frags[k] if (supersample == 1 and dtype == torch.float32) else None
                result[key] = render.render_image(
                    scene, frame + k, mips, supersample=supersample, lighting=light, device=device,
                    fragments=reuse, near=near,
                    blur_sigma=render.DEFAULT_BLUR_SIGMA if blur_sigma is None else blur_sigma,
                )  # fmt: skip
    return result


def _motions(camera_T_objects_src, camera_T_objects_dst, moving: bool) -> torch.Tensor:  # noqa: N803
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
):
    """Flow of the visible points of one view under rigid motions, with the occlusion mask.

    Args:
        fragments: Fragments of the source view (B = 1), whose `object_id` holds each pixel's object slot.
        motion: (O, 4, 4) float64 camera_dst_T_camera_src per object slot, or (1, 4, 4) for all.
        intrinsics: the camera (same for both views).
        near: near plane; moved points with z < near are "behind the camera".
        fragments_dst, verts_dst, faces: the destination view's Fragments and camera-space vertices, for
            the occlusion test; without them no mask is computed.
        occlusion_tolerance: relative depth margin.

    Returns:
        (flow (2, H, W), mask (H, W) uint8 or None).
    """
    depth = fragments.depth[0]
    dtype, device = depth.dtype, depth.device
    height, width = depth.shape
    slot = fragments.object_id[0]
    surface = slot >= 0
    rx, ry = intrinsics.pixel_rays(dtype, device)
    z = torch.where(surface, depth, 1.0)
    point = (rx[None, :] * z, ry[:, None] * z, z)  # x, y, z each H×W

    x1, y1, z1 = _apply_rigid(motion[0].to(dtype=dtype, device=device), point)
    if motion.shape[0] > 1:
        flat_slot = slot.reshape(-1)
        flat_point = [p.reshape(-1) for p in point]
        for k in range(1, motion.shape[0]):
            pixels = (flat_slot == k).nonzero().view(-1)
            if pixels.numel():
                part = _apply_rigid(
                    motion[k].to(dtype=dtype, device=device), [p.index_select(0, pixels) for p in flat_point]
                )
                for whole, values in zip((x1, y1, z1), part, strict=True):
                    whole.view(-1).index_copy_(0, pixels, values)

    behind = surface & (z1 < near)
    safe_z1 = torch.where(behind | ~surface, 1.0, z1)
    # fx · x / z + cx, evaluated in this order, in place (each pass over H×W is memory-bound).
    u1 = torch.mul(x1, intrinsics.fx).div_(safe_z1).add_(intrinsics.cx)
    v1 = torch.mul(y1, intrinsics.fy).div_(safe_z1).add_(intrinsics.cy)
    # Subtract the projection of the unmoved point rather than the pixel centre: the two differ only by
    # the rounding of X, which then cancels, and an identity motion gives exactly zero flow.
    u0 = torch.mul(point[0], intrinsics.fx).div_(point[2]).add_(intrinsics.cx)
    v0 = torch.mul(point[1], intrinsics.fy).div_(point[2]).add_(intrinsics.cy)
    flow = torch.empty((2, height, width), dtype=dtype, device=device)
    torch.sub(u1, u0, out=flow[0])
    torch.sub(v1, v0, out=flow[1])

    inside = (u1 >= 0) & (u1 < width) & (v1 >= 0) & (v1 < height)
    if fragments_dst is None:
        return flow.masked_fill_(~surface | behind | ~inside, float("nan")), None

    candidates = surface & ~behind & inside
    occluded = _occluded(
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
    )
    # The four cases are disjoint (occluded points are candidates), so the codes add up; uint8
    # arithmetic on the bool masks is much cheaper than masked writes.
    sky = ~surface
    leaves = ~inside & surface & ~behind
    mask = torch.mul(sky.view(torch.uint8), MASK_SKY)
    mask.add_(leaves.view(torch.uint8), alpha=MASK_LEAVES)
    mask.add_(occluded.view(torch.uint8), alpha=MASK_OCCLUDED)
    mask.add_(behind.view(torch.uint8), alpha=MASK_BEHIND)
    return flow.masked_fill_(mask != MASK_VALID, float("nan")), mask


def _occluded(fragments_dst, verts_dst, faces, intrinsics, face_src, u, v, z, candidates, tolerance):
    """(H, W) bool: whether the moved points (u, v, z) of the `candidates` pixels are hidden at the
    destination (see the module docstring); every input is (H, W), and candidates project inside the
    image.

    A face occludes a point when the ray through (u, v) passes through the face (inside its triangle)
    nearer than z · (1 - tolerance). Candidates are the faces visible at the destination pixel centres
    around (u, v): first the pixel containing (u, v); where its face is nearer but does not contain
    (u, v) (a crease of the point's own surface, or another triangle of an occluder), the faces of the
    four surrounding pixel centres are tried as well. The first test runs on every pixel at once (a
    candidate's pixel (floor u, floor v) is inside the image, so no compaction is needed); only the
    pixels whose seen face is another one go through `ray_triangle`.
    """
    height, width = fragments_dst.face_id.shape[1:]
    face_dst = fragments_dst.face_id[0].reshape(-1)
    face_src, u, v, z = (t.reshape(-1) for t in (face_src, u, v, z))

    def hidden_by(other, queries):
        """(occluded, unsure) of the points `queries` (pixel indices) against faces `other`."""
        depth, hit = ray_triangle(
            verts_dst, faces, other, u.index_select(0, queries), v.index_select(0, queries), intrinsics
        )
        nearer = depth < z.index_select(0, queries) * (1 - tolerance)
        return nearer & hit, nearer & ~hit

    # For candidates (0 <= u < W, 0 <= v < H) truncation is floor; other pixels only need a safe index.
    # int32 is ample for a pixel index and much cheaper to convert to than int64.
    col = u.int().clamp_(0, width - 1)
    row = v.int().clamp_(0, height - 1)
    other = face_dst.index_select(0, row.mul_(width).add_(col))
    # A point is never hidden by the face it lies on.
    ask = (candidates.reshape(-1) & (other >= 0) & (other != face_src)).nonzero().view(-1)
    occluded = torch.zeros(height * width, dtype=torch.bool, device=u.device)
    if not ask.numel():
        return occluded.view(height, width)
    hit, unsure = hidden_by(other.index_select(0, ask), ask)
    occluded.index_put_((ask,), hit)
    sel = ask[unsure]
    if sel.numel():
        col0 = (u.index_select(0, sel) - 0.5).floor().long()
        row0 = (v.index_select(0, sel) - 0.5).floor().long()
        own = face_src.index_select(0, sel)
        found = torch.zeros_like(sel, dtype=torch.bool)
        for dc in (0, 1):
            for dr in (0, 1):
                c, r = col0 + dc, row0 + dr
                inside_image = (c >= 0) & (c < width) & (r >= 0) & (r < height)
                seen = face_dst.index_select(0, r.clamp(0, height - 1) * width + c.clamp(0, width - 1))
                pick = (inside_image & (seen >= 0) & (seen != own)).nonzero().view(-1)
                if pick.numel():
                    hit = hidden_by(seen.index_select(0, pick), sel.index_select(0, pick))[0]
                    found.index_put_((pick,), found.index_select(0, pick) | hit)
        occluded.index_put_((sel,), found)
    return occluded.view(height, width)


def _apply_rigid(pose: torch.Tensor, points) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """pose (4, 4) applied to points given as their three coordinate tensors (x, y, z) of equal shape."""
    r, t = pose[:3, :3], pose[:3, 3]
    out = []
    for i in range(3):  # (r_i0 x + r_i1 y) + r_i2 z + t_i, in this order, written in place
        row = torch.mul(points[0], r[i, 0])
        row.add_(torch.mul(points[1], r[i, 1])).add_(torch.mul(points[2], r[i, 2])).add_(t[i])
        out.append(row)
    return tuple(out)


def ray_triangle(verts_cam, faces, face_id, u, v, intrinsics):
    """Where the ray through continuous pixel coordinates (u, v) meets each queried face.

    Args:
        verts_cam: (V, 3) camera-space vertices.
        faces: (F, 3) int64.
        face_id: (N,) int64 face per query.
        u, v: (N,) pixel coordinates.

    Returns:
        (depth (N,), inside (N,) bool): camera z where the ray meets the face's plane (+inf if parallel
        or behind the camera), and whether that point lies in the triangle (barycentrics >= 0). The
        test is in 3D, so it holds for faces that cross the near plane.
    """
    p = [verts_cam.index_select(0, faces[:, k].index_select(0, face_id)).unbind(1) for k in range(3)]
    rx = (u - intrinsics.cx) / intrinsics.fx
    ry = (v - intrinsics.cy) / intrinsics.fy

    def det_ray(a, b):  # r · (a × b) with r = (rx, ry, 1)
        return (
            rx * (a[1] * b[2] - a[2] * b[1]) + ry * (a[2] * b[0] - a[0] * b[2]) + (a[0] * b[1] - a[1] * b[0])
        )

    e = [det_ray(p[(k + 1) % 3], p[(k + 2) % 3]) for k in range(3)]
    total = e[0] + e[1] + e[2]
    n0 = (
        p[1][1] * p[2][2] - p[1][2] * p[2][1],
        p[1][2] * p[2][0] - p[1][0] * p[2][2],
        p[1][0] * p[2][1] - p[1][1] * p[2][0],
    )
    det = p[0][0] * n0[0] + p[0][1] * n0[1] + p[0][2] * n0[2]
    depth = det / total
    ok = (total != 0) & (depth > 0)
    inside = ok & (e[0] * total >= 0) & (e[1] * total >= 0) & (e[2] * total >= 0)
    return torch.where(ok, depth, float("inf")), inside
