"""The occlusion test of the ground truth: is a moved point hidden at the destination frame?

A point X' (a pixel's point of frame t moved to the destination frame) is occluded when the exact ray
through project(X') passes through another face (inside its triangle, not just its plane) nearer than X' by
more than `occlusion_tolerance` · z' (relative; default 1e-3, i.e. 1 mm at 1 m). The faces tried are those
visible at t + 1 at the pixel containing project(X') and, where that face is nearer but does not contain
project(X'), at the four pixel centres around it. A point on its own surface gives a depth equal to z' up to
rounding (~1e-6 relative in float32), so the tolerance only has to absorb rounding; checking containment
keeps points beside a convex crease of their own surface visible. The test is exact whenever the face that
is in front at project(X') is visible at one of those pixel centres; it can miss an occluder thinner than a
pixel, or the sliver within half a pixel outside the outline of an occluder seen only there.
"""

from __future__ import annotations

import torch

__all__ = ["occluded", "ray_triangle"]


def occluded(fragments_dst, verts_dst, faces, intrinsics, face_src, u, v, z, candidates, tolerance):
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
