"""Which candidate pixels need no refining: those whose k × k subsamples all see their centre's surface.

`torchflow.render.refine.refine_mask` marks both pixels of every pair of neighbours that see different
surfaces, but the boundary between them crosses the footprint of one of the two only, so most marked
pixels (~3 in 4 of a street view at k = 2) hold a single surface. `uniform_footprints` proves it from
the faces that the 1× raster shows in the pixel's 3 × 3 neighbourhood, in screen space, without a
raster: a marked pixel is uniform when

1. the face f at its centre covers the square through its corner subsamples (so every subsample, the
   square being convex), each corner inside every edge by a margin, with no corner of f behind the near
   plane, and
2. every face g of another surface seen in the neighbourhood is either behind f's plane at the corner
   subsamples (1/z is linear on the screen, so then at every subsample; and every face of g's surface
   lies in that plane) or, with its neighbours across an edge inside its surface, lies wholly outside
   one of its edges as seen from the square.

Surfaces that no centre of the neighbourhood sees, and faces of a seen surface that are neither seen nor
an edge neighbour of one that is, are not considered: detail that slips between the 1× centres (~10
pixels of a 640×480 street view) is missed as the 1× raster misses it. A pixel whose centre sees the
sky is never proven uniform: beside a building's outline a side face seen edge-on often slips between
the centres there.
"""

from __future__ import annotations

import torch

from torchflow.caches import IdentityCache
from torchflow.raster import inverse_depth_plane

__all__ = ["surface_siblings", "uniform_footprints"]

EDGE_MARGIN = 1e-6  # pixels: a corner this close to an edge counts as on it
DEPTH_MARGIN = 1e-7  # relative 1/z: nearer than the rasteriser's ties (~1e-9) by a wide margin

_SIBLINGS = IdentityCache(64)  # per geometry, dropped with it: as `torchflow.render.refine`'s surfaces


def surface_siblings(faces: torch.Tensor, face_surface: torch.Tensor) -> torch.Tensor:
    """(F, 3) int64: the face across each edge (v0v1, v1v2, v2v0) of every face that shares that edge's
    two vertices and its surface, -1 where none; built once per faces tensor and surface table."""
    return _SIBLINGS.get([faces, face_surface], None, lambda: _siblings(faces, face_surface))


def _siblings(faces: torch.Tensor, face_surface: torch.Tensor) -> torch.Tensor:
    num_faces = faces.shape[0]
    siblings = torch.full((num_faces, 3), -1, dtype=torch.int64)
    if num_faces == 0:
        return siblings
    ends = torch.stack((faces, faces.roll(-1, 1)), 2)  # F × 3 edges × 2 vertices
    low, high = ends.min(2).values, ends.max(2).values
    key = (face_surface[:, None] * (int(faces.max()) + 1) + low) * (int(faces.max()) + 1) + high
    order = torch.argsort(key.view(-1), stable=True)
    sorted_key = key.view(-1).index_select(0, order)
    pair = (sorted_key[1:] == sorted_key[:-1]).nonzero().view(-1)
    a, b = order.index_select(0, pair), order.index_select(0, pair + 1)  # flat (face · 3 + edge) entries
    siblings.view(-1).index_copy_(0, a, b // 3)
    siblings.view(-1).index_copy_(0, b, a // 3)
    return siblings


def uniform_footprints(
    candidates: torch.Tensor,
    face_id: torch.Tensor,
    verts_cam: torch.Tensor,
    faces: torch.Tensor,
    intrinsics,
    near: float,
    face_surface: torch.Tensor,
    siblings: torch.Tensor,
    supersample: int,
) -> torch.Tensor:
    """(C,) bool for C candidate pixels: True where every k × k subsample provably sees the surface of the
    pixel's centre (see the module docstring).

    Args:
        candidates: (C,) int64 flat pixel indices.
        face_id: (H, W) int64 face at every 1× pixel centre, -1 for the sky.
        verts_cam: (V, 3) camera-space vertices; faces: (F, 3) int64.
        intrinsics: the 1× camera; near: its near plane.
        face_surface: (F,) int64 surface of every face; siblings: (F, 3) from `surface_siblings`.
        supersample: k.
    """
    height, width = face_id.shape
    device = face_id.device
    table, valid = _face_table(verts_cam, faces, intrinsics, near)
    # A linear function's extremes over the square through the corner subsamples are its value at the
    # centre ± reach · (|d/du| + |d/dv|).
    reach = 0.5 - 0.5 / supersample
    face = face_id.view(-1).index_select(0, candidates)
    centre = face.clamp(min=0)
    row = candidates // width
    col = candidates - row * width
    x, y = col.to(torch.float64) + 0.5, row.to(torch.float64) + 0.5
    edges = _rows(table[3:], centre)
    inside = None
    for e in range(3):
        margin = _edge(edges, e, x, y) - reach * edges[3 + 4 * e]
        inside = margin if inside is None else torch.minimum(inside, margin)
    uniform = (face >= 0) & valid.index_select(0, centre) & (inside > EDGE_MARGIN)
    keep = uniform.nonzero().view(-1)
    if keep.numel() == 0:
        return uniform
    x, y, face = x.index_select(0, keep), y.index_select(0, keep), face.index_select(0, keep)
    centre_iz = _rows(table[:3], face)
    pixel, neighbour = _other_faces(face_id, row.index_select(0, keep), col.index_select(0, keep), face,
                                    face_surface)  # fmt: skip
    x, y, centre_iz = x.index_select(0, pixel), y.index_select(0, pixel), _rows(centre_iz, pixel)

    # Behind f's plane over the square: 1/z_g - (1 - margin)·1/z_f < 0 at its largest.
    g_iz = _rows(table[:3], neighbour)
    s = 1 - DEPTH_MARGIN
    du, dv = g_iz[0] - s * centre_iz[0], g_iz[1] - s * centre_iz[1]
    clear = (du * x + dv * y + (g_iz[2] - s * centre_iz[2]) + reach * (du.abs() + dv.abs())) < 0
    clear &= valid.index_select(0, neighbour)
    # Else outside one of its edges, and so its siblings across edges (tested where it is).
    test = (~clear).nonzero().view(-1)
    if test.numel():
        near_face = neighbour.index_select(0, test)
        u, v = x.index_select(0, test), y.index_select(0, test)
        apart = _outside(_rows(table[3:], near_face), u, v, reach) & valid.index_select(0, near_face)
        go = apart.nonzero().view(-1)
        if go.numel():
            member = siblings.to(device).index_select(0, near_face.index_select(0, go)).T.reshape(-1)  # 3 × G
            known = (member >= 0).nonzero().view(-1)  # the edges that have a sibling
            at = known % go.numel()
            sibling = member.index_select(0, known)
            from_go = go.index_select(0, at)
            away = _outside(_rows(table[3:], sibling), u.index_select(0, from_go), v.index_select(0, from_go),
                            reach) & valid.index_select(0, sibling)  # fmt: skip
            beside = torch.zeros(go.numel(), dtype=torch.int32, device=device)  # siblings not apart
            beside.index_add_(0, at, (~away).to(torch.int32))
            apart.index_copy_(0, go, beside == 0)
        clear.index_copy_(0, test, apart)
    blocked = torch.zeros(keep.numel(), dtype=torch.int32, device=device)
    blocked.index_add_(0, pixel, (~clear).to(torch.int32))
    uniform.index_copy_(0, keep, blocked == 0)
    return uniform


def _other_faces(face_id, row, col, face, face_surface):
    """The faces of other surfaces than `face`'s seen in the 3 × 3 neighbourhoods of N pixels, each once
    per pixel: (pixel (M,) index among the N, face (M,)).

    A neighbour outside the image is taken at the nearest pixel inside, which is in the neighbourhood
    too: the set of faces seen stays that of the neighbours inside the image.
    """
    height, width = face_id.shape
    rows = torch.stack(((row - 1).clamp_(min=0), row, (row + 1).clamp_(max=height - 1)), 1) * width
    cols = torch.stack(((col - 1).clamp_(min=0), col, (col + 1).clamp_(max=width - 1)), 1)
    seen = face_id.view(-1).index_select(0, (rows[:, :, None] + cols[:, None, :]).view(-1)).view(-1, 9)
    surface1 = torch.cat((face_surface.new_full((1,), -1), face_surface))
    seen_surface = surface1.index_select(0, (seen + 1).view(-1)).view(-1, 9)
    other = (seen >= 0) & (seen_surface != surface1.index_select(0, face + 1)[:, None])
    seen = torch.where(other, seen, -1)
    # Each round takes the largest face left at every pixel and clears its copies: a pixel sees a few.
    pixel = torch.arange(seen.shape[0], device=seen.device)
    pixels, faces = [], []
    while True:
        largest = seen.amax(1)
        left = (largest >= 0).nonzero().view(-1)
        if left.numel() == 0:
            break
        pixel, largest, seen = (t.index_select(0, left) for t in (pixel, largest, seen))
        pixels.append(pixel)
        faces.append(largest)
        seen = seen.masked_fill_(seen == largest[:, None], -1)
    if not pixels:
        return pixel[:0], face[:0]
    return torch.cat(pixels), torch.cat(faces)


def _face_table(verts_cam, faces, intrinsics, near):
    """Per face, float64 (15, F): 1/z = iz_u·u + iz_v·v + iz_0 at pixel (u, v), then (a, b, c, |a| + |b|)
    of each edge, a·u + b·v + c the signed distance in pixels from the edge, positive inside; and (F,) valid
    (every corner in front of the near plane, a plane and an area that are not zero)."""
    v = verts_cam.detach().to(torch.float64)
    x, y, z = v.unbind(1)
    in_front = z > near
    safe = torch.where(in_front, z, torch.ones_like(z))
    fx, fy, cx, cy = intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy
    corner = faces.reshape(-1)
    pu = (fx * x / safe + cx).index_select(0, corner).view(-1, 3)  # F × 3 corners
    pw = (fy * y / safe + cy).index_select(0, corner).view(-1, 3)
    p = v.index_select(0, corner).view(-1, 3, 3)
    normal = torch.linalg.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    d = (p[:, 0] * normal).sum(1)
    area = (pu[:, 1] - pu[:, 0]) * (pw[:, 2] - pw[:, 0]) - (pu[:, 2] - pu[:, 0]) * (pw[:, 1] - pw[:, 0])
    valid = in_front.index_select(0, corner).view(-1, 3).all(1) & (d != 0) & (area != 0)
    d = torch.where(d != 0, d, torch.ones_like(d))
    inverse_depth = torch.stack(inverse_depth_plane(*normal.unbind(1), d, fx, fy, cx, cy))
    # edge i runs from corner i to corner i + 1
    a, b = pw - pw.roll(-1, 1), pu.roll(-1, 1) - pu
    scale = torch.sign(area)[:, None] / torch.sqrt(a * a + b * b).clamp(min=1e-300)
    a, b = a * scale, b * scale
    edges = torch.stack((a, b, -(a * pu + b * pw), a.abs() + b.abs()), 2).view(-1, 12).T  # 12 × F
    table = torch.cat((inverse_depth, edges))
    return torch.where(valid, table, 0.0), valid


def _rows(table, index):
    """(15, N): the table's columns of N faces, gathered row by row (one 1-D gather each is several
    times faster than a gather along the second axis)."""
    return torch.stack([row.index_select(0, index) for row in table])


def _edge(edges, edge: int, u, v):
    """(N,): the signed distance of the points (u, v) from edge `edge` of N faces (`edges`: (12, N), the
    table's edge rows)."""
    return edges[4 * edge] * u + edges[1 + 4 * edge] * v + edges[2 + 4 * edge]


def _outside(edges, u, v, reach):
    """(N,) bool: the square of half-side `reach` around (u, v) lies outside one of the faces' edges."""
    apart = None
    for e in range(3):
        out = _edge(edges, e, u, v) + reach * edges[3 + 4 * e] < -EDGE_MARGIN
        apart = out if apart is None else apart | out
    return apart
