"""The occlusion test of the ground truth: is a moved point hidden at the destination frame?

The rule. A point X' (a pixel's point of frame t moved to the destination frame, at depth z') is
occluded when the exact ray through its projection (u, v) meets a face other than the point's own,
inside its triangle (not just its plane), at a depth in [near, z' · (1 - tolerance)): nearer than X'
by more than `occlusion_tolerance` · z' (relative; default 1e-3, i.e. 1 mm at 1 m), and in front of
the near plane, where the rasteriser draws it. A point on its own surface gives a depth equal to z' up
to rounding (~1e-6 relative in float32), so the tolerance only has to absorb rounding; checking
containment keeps points beside a convex crease of their own surface visible. The ray test
(`ray_triangle`) runs in float64 whatever the dtype of the view. Nothing here assumes rigid motion: the
faces are the destination view's own (deformed where an object deforms), and a deforming object's point
is moved onto its own face's deformed triangle (`torchflow.truth.flow`), so the rule holds as it is.

The guarantee: every face of the destination view is considered, also faces that cover no pixel centre
near (u, v) (slivers, faces seen nearly edge-on, objects smaller than a pixel) and faces hidden at
every pixel centre. The faces are found by a search that is conservative by 1e-4 px and by 1e-6 of
every depth bound, and each is decided by the float64 `ray_triangle`, so the mask is that ray test run
against every face, point by point; an independent float64 ray test agrees wherever its decision is
not within ~1e-9 of an edge or of the depth limit (tests/truth/test_occlusion.py).

How. `torchflow.truth.occluders.candidate_pairs` walks the faces' footprints over pixel squares and
keeps a (face, pixel) pair only where a lower bound of the face's depth over the square is nearer than
the farthest point landing in that pixel, and where the face is not proved to lie on or behind the
plane that all the pixel's points lie on (`torchflow.truth.planes`). So most points are proved visible
without any ray test. Each kept pair is joined with the points of its pixel, bounded again at the
point itself, and the few pairs left are decided by `ray_triangle`.

Solids. Given the destination view's `face_solid`, the back faces of each closed solid none of whose
corners lies behind the near plane are left out of the search (`occluders.solid_back_faces`, the
rasteriser's rule; ~2.7k of the 11.5k pairs kept on complex-S4T4's first pair). The camera is then
outside the solid and the solid lies at z >= near, so a ray that meets one of its back faces g at a
depth t has entered the solid through a front face h of it at a depth in [near, t): h hides whatever g
would, unless h is the point's own face. It is not: the ray meets h's plane once, at the point (depth z'
up to rounding), while t < z' (1 - tolerance). (A point on a front face whose ray crosses a back face of
the same solid is hidden by neither: the back face is farther than the point.) So the mask is the one
of every face, but for a ray entering the solid within EDGE_MARGIN of a front face's outline, where the
margin rather than the geometry leaves h out (a set of measure ~1e-9, as the rasteriser's depth ties),
and for a solid thinner there than the rounding of z'.

Cost (640×480, one thread, the paper's first pairs): see docs/benchmarks.md.
"""

from __future__ import annotations

import torch

from torchflow.arguments import NEAR
from torchflow.raster import budget_slices
from torchflow.truth.occluders import NOT_OWNED, SLACK, candidate_pairs, solid_back_faces
from torchflow.truth.planes import FacePlanes

__all__ = ["EDGE_MARGIN", "occluded", "ray_triangle"]

# A ray this close to an occluder's outline (in barycentric coordinates, ~1e-9 of the triangle's size) is
# not hidden by it: rounding decides such rays either way (a pixel centre on the projection of an edge),
# while the rasteriser's fill rule has already decided which face a pixel centre sees. Without motion a
# visible point so stays visible; the price is that a ray exactly along a shared edge of two occluding
# triangles (a set of measure zero) is called visible.
EDGE_MARGIN = 1e-9


def occluded(
    fragments_dst,
    verts_dst,
    faces,
    intrinsics,
    face_src,
    u,
    v,
    z,
    candidates,
    tolerance,
    *,
    near: float = NEAR,
    face_solid: torch.Tensor | None = None,
    max_faces: int = 1 << 16,
    max_pairs: int = 1 << 17,
):
    """(H, W) bool: whether the moved points (u, v, z) of the `candidates` pixels are hidden at the
    destination (the module docstring states the rule).

    Args:
        fragments_dst: the destination view's Fragments (B = 1).
        verts_dst: (V, 3) camera-space vertices of the destination view.
        faces: (F, 3) int64.
        intrinsics: the destination camera.
        face_src: (H, W) int64, the face each point lies on (it never hides its own point).
        u, v, z: (H, W) projection and depth of the moved points at the destination.
        candidates: (H, W) bool, the pixels to test; their points project inside the image and have
            z >= near.
        tolerance: relative depth margin, in [0, 1).
        near: the destination camera's near plane; faces hide points only where they are in front of it.
        face_solid: (F,) int64 closed-surface id of each face in the destination view (`FrameView.face_solid`,
            -1 open), or None; with it the back faces of solids wholly in front of the near plane are left
            out of the search (the module docstring says why the mask stays the same).
        max_faces, max_pairs: faces set up at once, and search items or (face, point) tests expanded at
            once; they bound the working memory (about 1 kB a face and 200 bytes an item).

    Returns:
        (H, W) bool, False outside `candidates`.
    """
    height, width = fragments_dst.face_id.shape[1:]
    candidates = candidates.reshape(-1)
    points = tuple(t.reshape(-1) for t in (u, v, z))
    own = face_src.reshape(-1)
    xyz = tuple(verts_dst.detach()[:, k].to(torch.float64).contiguous() for k in range(3))
    corners = tuple(faces[:, k].contiguous() for k in range(3))
    # For candidates (0 <= u < W, 0 <= v < H) truncation is floor; other pixels only need a safe index.
    pixel = points[1].int().clamp_(0, height - 1).mul_(width).add_(points[0].int().clamp_(0, width - 1))
    seen = fragments_dst.face_id[0]
    pairs = _searched_pairs(xyz, corners, intrinsics, seen, pixel, points, candidates, tolerance, near,
                            face_solid, max_faces, max_pairs)  # fmt: skip
    hidden = torch.zeros(height * width, dtype=torch.bool, device=z.device)
    for face, pair_pixel, *bound in _gathered(pairs, max_pairs):
        for pair, point in _points_of(pair_pixel.long(), pixel, candidates, max_pairs):
            _hide(hidden, face.index_select(0, pair), [t.index_select(0, pair) for t in bound], point, points,
                  own, xyz, corners, intrinsics, tolerance, near)  # fmt: skip
    return hidden.view(height, width)


def _searched_pairs(xyz, corners, intrinsics, seen, pixel, points, candidates, tolerance, near, face_solid,
                    max_faces, max_pairs):  # fmt: skip
    """The (face, pixel) pairs of `occluders.candidate_pairs` in which a face may hide a point: the
    pixels' depth limits and plane owners from the points landing in them, and the search; `seen`: the
    (H, W) face ids of the destination view."""
    u, v, z = points
    planes = FacePlanes(xyz, corners, intrinsics)
    owner = _owners(planes, seen.reshape(-1), pixel, u, v, z, candidates, tolerance)
    # The depth limit z (1 - tolerance) of the farthest point of each pixel (0 where none).
    limit = torch.zeros(seen.numel(), dtype=z.dtype, device=z.device)
    limit.scatter_reduce_(0, pixel, z * candidates, "amax").mul_(1 - tolerance)
    # A point not behind its plane by more than tolerance / 4 is hidden by nothing whose 1/z is at most
    # `behind` times its plane's: (1 - tolerance / 4) over the rule's (1 - tolerance).
    behind = (1 - tolerance / 4) / (1 - tolerance)
    shape = seen.shape
    grid = (limit.view(shape), owner.view(shape))
    skip = solid_back_faces(xyz, corners, face_solid, near)
    return candidate_pairs(
        xyz,
        corners,
        planes,
        intrinsics,
        near,
        *grid,
        behind,
        skip=skip,
        max_faces=max_faces,
        max_items=max_pairs,
    )


def _hide(hidden, pair_face, bound, point, points, own, xyz, corners, intrinsics, tolerance, near) -> None:
    """Mark in `hidden` the points that the faces `pair_face` of their (face, point) pairs hide (the rule of
    the module docstring), with `bound` (a, b, c, cap) each face's depth bound over the point's pixel."""
    # The face's depth bound at the point itself ends most pairs (a face beside the point's own in its
    # plane) without a ray test.
    pu, pv, pz = (t.index_select(0, point).to(torch.float64) for t in points)
    a, b, c, cap = bound
    keep = torch.minimum(a.mul_(pu).add_(b.mul_(pv)).add_(c), cap).mul_(pz) > (1 - SLACK) / (1 - tolerance)
    keep &= (pair_face != own.index_select(0, point)) & ~hidden.index_select(0, point)
    keep = keep.nonzero().view(-1)
    if keep.numel() == 0:
        return
    point, pair_face = point.index_select(0, keep), pair_face.index_select(0, keep)
    pu, pv, pz = (t.index_select(0, keep) for t in (pu, pv, pz))
    depth, inside = _ray_hits(xyz, corners, pair_face, pu, pv, intrinsics, margin=EDGE_MARGIN)
    hit = inside & (depth >= near) & (depth < pz * (1 - tolerance))
    hidden.index_fill_(0, point.masked_select(hit), True)


def _owners(planes: FacePlanes, seen, pixel, u, v, z, candidates, tolerance) -> torch.Tensor:
    """(H·W,) int32: the plane group that owns each pixel, -1 where no face is seen, `NOT_OWNED` where
    a point landing in the pixel is behind the plane of that group by more than tolerance / 4 of its
    depth.

    A pixel's owner is the group of the face seen at its centre. A point lies on (or in front of) that
    plane when 1/z >= iz_plane(u, v) · (1 - tolerance / 4), tested with an upper bound of iz_plane in
    float32; a point of another surface passes only where that surface is as near as the plane.
    """
    group = torch.cat((planes.group.new_full((1,), -1), planes.group))
    owner = group.index_select(0, seen.to(torch.int32).add_(1))  # int32 indices gather faster
    owner_at = owner.index_select(0, pixel).add_(2)
    a, b, c = (t.index_select(0, owner_at) for t in planes.group_upper)
    off_plane = a.mul_(u).addcmul_(b, v).add_(c).mul_(z) > (1 - SLACK) / (1 - tolerance / 4)
    elsewhere = (off_plane & candidates).nonzero().view(-1)
    return owner.index_fill_(0, pixel.index_select(0, elsewhere).long(), NOT_OWNED)


def _points_of(pair_pixel, pixel, candidates, budget: int):
    """For pairs at pixels `pair_pixel` (each holding at least one candidate point), slices of
    (pair, point) index pairs: every candidate point landing in each pair's pixel."""
    size = candidates.numel()
    asked = torch.zeros(size, dtype=torch.bool, device=pixel.device)
    asked.index_fill_(0, pair_pixel, True)
    point = (asked.index_select(0, pixel) & candidates).nonzero().view(-1)
    point_pixel, order = torch.sort(pixel.index_select(0, point))
    point = point.index_select(0, order)
    distinct, counts = torch.unique_consecutive(point_pixel, return_counts=True)
    slot = torch.empty(size, dtype=torch.int32, device=pixel.device)
    slot.index_put_((distinct,), torch.arange(distinct.numel(), dtype=torch.int32, device=pixel.device))
    slot = slot.index_select(0, pair_pixel)
    count = counts.index_select(0, slot)
    start = (torch.cumsum(counts, 0) - counts).index_select(0, slot)
    for a, b in budget_slices(count, budget):
        part = count[a:b]
        total = int(part.sum())
        pair = torch.repeat_interleave(torch.arange(a, b, device=pixel.device), part, output_size=total)
        rank = torch.arange(total, device=pixel.device) - (torch.cumsum(part, 0) - part).index_select(
            0, pair - a
        )
        yield pair, point.index_select(0, start.index_select(0, pair) + rank)


def _gathered(blocks, budget: int):
    """The blocks of tensors concatenated into blocks of at least `budget` rows (the last may be less)."""
    held, rows = [], 0
    for block in blocks:
        held.append(block)
        rows += block[0].shape[0]
        if rows >= budget:
            yield tuple(torch.cat(parts) for parts in zip(*held, strict=True))
            held, rows = [], 0
    if held:
        yield tuple(torch.cat(parts) for parts in zip(*held, strict=True))


def ray_triangle(verts_cam, faces, face_id, u, v, intrinsics, *, margin: float = 0.0):
    """Where the ray through continuous pixel coordinates (u, v) meets each queried face.

    Args:
        verts_cam: (V, 3) camera-space vertices.
        faces: (F, 3) int64.
        face_id: (N,) int64 face per query.
        u, v: (N,) pixel coordinates.
        margin: the ray counts as inside only where every barycentric coordinate is at least `margin`
            (`EDGE_MARGIN` gives the occlusion rule's inside test).

    Returns:
        (depth (N,), inside (N,) bool): camera z where the ray meets the face's plane (+inf if parallel
        or behind the camera), and whether that point lies in the triangle (barycentrics >= margin). The
        test is in 3D, so it holds for faces that cross the near plane. It runs in the inputs' dtype;
        `occluded` calls it in float64.
    """
    xyz = tuple(verts_cam[:, k].contiguous() for k in range(3))
    corners = tuple(faces[:, k].contiguous() for k in range(3))
    return _ray_hits(xyz, corners, face_id, u, v, intrinsics, margin=margin)


def _ray_hits(xyz, corners, face_id, u, v, intrinsics, margin: float = 0.0):
    """`ray_triangle` with the vertices' coordinates and the faces' corners as contiguous columns; with
    `margin` > 0 a ray counts as inside only where every barycentric coordinate is at least `margin`."""
    p = [tuple(t.index_select(0, c.index_select(0, face_id)) for t in xyz) for c in corners]
    rx, ry = intrinsics.ray(u, v)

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
    floor = margin * total * total  # b_k = e_k / total >= margin, without a division
    inside = ok & (e[0] * total >= floor) & (e[1] * total >= floor) & (e[2] * total >= floor)
    return torch.where(ok, depth, float("inf")), inside
