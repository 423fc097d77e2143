"""Coverage and depth resolve: which face is nearest at every pixel centre.

This is the non-differentiable half of the rasteriser. It works in float64 on detached vertices and
produces, per pixel, one int64 key that orders candidate faces by depth and breaks ties by face id.

The pipeline (no Python loop over triangles, spans or pixels; loops run only over memory chunks and
the ~11 bits of a span length):

1. Per-vertex packed codes (behind the near plane, and the vertex's pixel-centre column and row cells):
   a face that lies in front of the near plane between two neighbouring centre columns or rows (so it
   covers no centre) is dropped before any per-face float gather; a face crossing the near plane is
   dropped when its corners share an outcode bit (behind the near plane, outside a side of the frustum),
   computed for its corners alone. Most faces of a finely tessellated scene go here.
   With solids (`rasterize`'s face_solid), the back faces of a solid none of whose corners is behind the
   near plane are dropped as well, once their plane is known (`FrontSolids`).
2. Faces crossing the near plane are clipped to one or two triangles in front of it. The clipped part
   keeps the original face's plane, so depth and barycentrics never depend on the clip.
3. Each screen triangle becomes two trapezoids (above and below its middle vertex). Each trapezoid is
   bounded by two edges, each stored as (u at its upper end, v at its upper end, du/dv).
4. Trapezoids expand to one span per pixel row; spans expand to fragments, bucketed by the binary
   digits of the span length so every bucket is a dense (2^j, spans) broadcast with no gather and no
   padding.
5. A fragment's key is the float64 bit pattern of 1/z (positive floats order like their bits) cut to
   its top 30 mantissa bits, rounded to nearest (fewer when more than 2^22 faces need the room), with
   the low bits replaced by (2^k - 1 - face id); `scatter_reduce(amax)` keeps the nearest face per
   pixel. Depths equal to
   ~1e-9 relative (0.1 µm at 100 m) are ties and go to the lowest face id, so coplanar faces, whose
   computed depths differ only by rounding, never z-fight; a pair straddling a quantisation step
   (chance ~1e-6 for rounding-level differences) is the only exception.

Fill rule (watertight): a pixel centre (x, y) is covered by a triangle when y lies in [y_top, y_bottom)
of the triangle and x lies in [x_left(y), x_right(y)), where the boundaries are the exact crossings of
the triangle's edges with the row. An edge shared by two faces is evaluated from the same endpoint (the
upper one) with the same arithmetic in both faces, so both get bit-identical crossings and every
pixel centre on the edge goes to exactly one of them: the face to its right, or below for a horizontal
edge. This is the top-left rule of Direct3D/OpenGL with the two half-open intervals.
"""

from __future__ import annotations

import torch

from torchflow.camera import Intrinsics

__all__ = [
    "BOTTOM",
    "LEFT",
    "NEAR",
    "RIGHT",
    "TIE_MANTISSA_BITS",
    "TOP",
    "CameraBatch",
    "FrontSolids",
    "VertexCodes",
    "budget_slices",
    "clip_near",
    "scatter_fragments",
    "sort_by_v",
    "spans",
    "trapezoids",
]

NEAR, LEFT, RIGHT, TOP, BOTTOM = 1, 2, 4, 8, 16

# Mantissa bits of 1/z kept in a fragment's key: depths that agree to ~2^-30 (1e-9) relative tie, so
# coplanar faces whose planes differ only by rounding resolve by face id instead of z-fighting.
TIE_MANTISSA_BITS = 30


class CameraBatch:
    """Intrinsics of a batch as float64 (B, 1) tensors (or floats when all are equal)."""

    def __init__(self, cams: list[Intrinsics], device: torch.device):
        self.height, self.width = cams[0].height, cams[0].width
        self.uniform = all(c == cams[0] for c in cams)
        if self.uniform:
            c = cams[0]
            self.fx, self.fy, self.cx, self.cy = c.fx, c.fy, c.cx, c.cy
        else:
            values = torch.tensor([[c.fx, c.fy, c.cx, c.cy] for c in cams], dtype=torch.float64)
            values = values.to(device)
            self.fx, self.fy, self.cx, self.cy = (values[:, k : k + 1] for k in range(4))

    def per_item(self, batch_index: torch.Tensor | None):
        """(fx, fy, cx, cy) for items whose batch element is `batch_index` (floats when uniform)."""
        if self.uniform:
            return self.fx, self.fy, self.cx, self.cy
        return tuple(t.view(-1)[batch_index] for t in (self.fx, self.fy, self.cx, self.cy))


class VertexCodes:
    """Per-vertex projection and a packed integer code used to cull faces before any float gather.

    A code holds, from bit 0: the outcode bit NEAR (behind the near plane), four bits left zero, then the
    vertex's column cell ceil(u - 0.5) and row cell ceil(v - 0.5) clamped to [0, W] and [0, H]. A face in
    front of the near plane contains a pixel centre only if its corners do not all share a column cell or
    all share a row cell, since the centres it can contain lie in [min u, max u) × [min v, max v).

    The frustum's side bits (outside the left, right, top, bottom side) are needed only for faces that
    cross the near plane, and are computed for their corners alone (`outcodes`): for a face in front of
    the near plane, corners all outside one side all lie in the first or last cell of the columns or the
    rows (u < 0 gives cell 0, u > W cell W), which the cell test already drops. The side tests are the
    frustum's planes through the camera centre written without a division (u < 0 <=> fx·x + cx·z < 0 for
    z > 0), so they hold for any z.

    Attributes:
        x, y, z, u, v: (B·V,) float64 camera-space coordinates and projections of the vertices (u, v only
            meaningful in front of the near plane).
        code: (B·V,) int32 (int64 for huge images) packed codes.
    """

    def __init__(self, x, y, z, cam: CameraBatch, near: float):
        w, h = cam.width, cam.height
        col_bits, row_bits = (w + 1).bit_length(), (h + 1).bit_length()
        self.dtype = torch.int32 if 5 + col_bits + row_bits <= 31 else torch.int64
        self.col_mask = ((1 << col_bits) - 1) << 5
        self.row_mask = ((1 << row_bits) - 1) << (5 + col_bits)
        self.cam, self.near, self.num_verts = cam, near, x.shape[-1]
        # In place where it can be: a fresh (B, V) buffer per step costs more than the step.
        safe_z = torch.where(z >= near, z, 1.0)
        u = (x * cam.fx).div_(safe_z).add_(cam.cx)
        v = (y * cam.fy).div_(safe_z).add_(cam.cy)
        cell = u - 0.5
        col = cell.clamp_(-1.0, w + 1.0).ceil_().clamp_(0, w).to(self.dtype)
        row = torch.sub(v, 0.5, out=cell).clamp_(-1.0, h + 1.0).ceil_().clamp_(0, h).to(self.dtype)
        code = (z < near).to(self.dtype)  # NEAR
        code |= col.bitwise_left_shift_(5)
        code |= row.bitwise_left_shift_(5 + col_bits)
        self.x, self.y, self.z, self.u, self.v, self.code = (t.reshape(-1) for t in (x, y, z, u, v, code))

    def outcodes(self, vid):
        """The five outcode bits (NEAR, LEFT, RIGHT, TOP, BOTTOM) of the vertices `vid` (int tensor)."""
        x, y, z = (t.index_select(0, vid) for t in (self.x, self.y, self.z))
        item = None if self.cam.uniform else vid // self.num_verts
        fx, fy, cx, cy = self.cam.per_item(item)
        w, h = self.cam.width, self.cam.height
        code = (z < self.near).to(self.dtype) * NEAR
        code |= (fx * x + cx * z < 0).to(self.dtype) * LEFT
        code |= (fx * x + (cx - w) * z > 0).to(self.dtype) * RIGHT
        code |= (fy * y + cy * z < 0).to(self.dtype) * TOP
        code |= (fy * y + (cy - h) * z > 0).to(self.dtype) * BOTTOM
        return code

    def cull(self, vid):
        """(keep, crosses) for faces with corner vertex ids `vid` (three int tensors): keep a face that
        can cover a pixel centre (not wholly outside one side of the frustum or behind the near plane,
        and, in front of the near plane, spanning a centre column and row); crosses: a corner lies
        behind the near plane."""
        c0, c1, c2 = (self.code.index_select(0, i) for i in vid)
        crosses = (c0 | c1).bitwise_or_(c2).bitwise_and_(NEAR) != 0
        differ = c0.bitwise_xor_(c1).bitwise_or_(c1.bitwise_xor_(c2))  # c0, c1 are not read again
        keep = (differ & self.col_mask) != 0
        keep &= differ.bitwise_and_(self.row_mask) != 0
        cross = crosses.nonzero().view(-1)
        if cross.numel():
            # the three corners in one call: the same elementwise tests on a third of the small calls
            o0, o1, o2 = self.outcodes(torch.cat([i.index_select(0, cross) for i in vid])).view(3, -1)
            keep.index_copy_(0, cross, (o0 & o1 & o2) == 0)
        return keep, crosses


class FrontSolids:
    """Which closed solids (`rasterize`'s face_solid) lie wholly in front of the near plane in each view
    of a batch, so that their back faces can be skipped: a solid is out of the running once one of its
    faces has a corner behind the near plane (`mark_clipped`, fed with the faces `VertexCodes.cull`
    finds crossing it)."""

    def __init__(self, face_solid: torch.Tensor, batch: int):
        self.solid1 = face_solid + 1  # slot 0: open surfaces
        self.num_slots = int(face_solid.max()) + 2
        self.clipped = torch.zeros(batch * self.num_slots, dtype=torch.bool, device=face_solid.device)

    @staticmethod
    def of(face_solid: torch.Tensor | None, batch: int) -> FrontSolids | None:
        """The solids of `face_solid` (F,) for a batch of `batch` views; None when no face is in a solid."""
        if face_solid is None or face_solid.numel() == 0 or int(face_solid.max()) < 0:
            return None
        return FrontSolids(face_solid, batch)

    def _slots(self, face, item):
        solid1 = self.solid1.index_select(0, face)
        return solid1, solid1 if item is None else solid1 + item * self.num_slots

    def mark_clipped(self, face, item) -> None:
        """Faces `face` (of batch elements `item`, None for one view) have a corner behind the near plane."""
        self.clipped.index_fill_(0, self._slots(face, item)[1], True)

    def in_front(self, face, item) -> torch.Tensor:
        """(N,) bool: face `face` (of batch element `item`) is part of a solid wholly in front of the near
        plane, after every face crossing it has been marked."""
        solid1, slot = self._slots(face, item)
        return (solid1 > 0) & ~self.clipped.index_select(0, slot)


def budget_slices(counts: torch.Tensor, budget: int) -> list[tuple[int, int]]:
    """Split items into consecutive ranges whose counts add up to about `budget` (at most budget + max)."""
    n = counts.numel()
    if n == 0:
        return []
    csum = torch.cumsum(counts, 0)
    total = int(csum[-1])
    if total <= budget:
        return [(0, n)]
    targets = torch.arange(1, (total + budget - 1) // budget, device=counts.device) * budget
    cuts = torch.searchsorted(csum, targets, right=True).tolist()
    bounds = [0] + [c for c in cuts if 0 < c < n] + [n]
    bounds = sorted(set(bounds))
    return list(zip(bounds[:-1], bounds[1:], strict=True))


def _clip_point(out_xyz, in_xyz, near: float):
    """The point at z = near on the segment from an outside to an inside vertex (canonical order)."""
    xa, ya, za = out_xyz
    xb, yb, zb = in_xyz
    t = (near - za) / (zb - za)
    return xa + t * (xb - xa), ya + t * (yb - ya)


def clip_near(corners_xyz, corners_uv, inside, cam: CameraBatch, batch_index, near: float):
    """Clip faces that cross the near plane; returns screen triangles and the row of their source face.

    Args:
        corners_xyz: three (x, y, z) tuples of (C,) float64 camera-space corners.
        corners_uv: three (u, v) tuples of (C,) float64 projections (valid only for inside corners).
        inside: (C, 3) bool, corner in front of the near plane; 1 or 2 True per row.

    Returns:
        (u0, v0, u1, v1, u2, v2, source) where source indexes the C input faces; a face with two
        corners in front yields two triangles.
    """
    n_in = inside.sum(1)
    one_in = n_in == 1
    # Rotate corners so that inside corners come first, keeping the cyclic order.
    first = torch.where(
        one_in, inside.to(torch.int64).argmax(1), ((~inside).to(torch.int64).argmax(1) + 1) % 3
    )
    order = (first[:, None] + torch.arange(3, device=first.device)) % 3  # C×3

    def rotated(values):
        stacked = torch.stack(values, 1)  # C×3
        return stacked.gather(1, order).unbind(1)

    xs, ys, zs = (rotated([c[k] for c in corners_xyz]) for k in range(3))
    us, vs = (rotated([c[k] for c in corners_uv]) for k in range(2))
    fx, fy, cx, cy = cam.per_item(batch_index)

    def project_clip(out_k, in_k):
        x, y = _clip_point((xs[out_k], ys[out_k], zs[out_k]), (xs[in_k], ys[in_k], zs[in_k]), near)
        return fx * x / near + cx, fy * y / near + cy

    source = torch.arange(inside.shape[0], device=inside.device)
    # One corner in front: triangle (P0, P01, P02).
    a = one_in.nonzero().view(-1)
    u01, v01 = project_clip(1, 0)
    u02, v02 = project_clip(2, 0)
    # Two corners in front (P0, P1 in, P2 out): quad P0, P1, P12, P02 -> (P0, P1, P12), (P0, P12, P02).
    q = (~one_in).nonzero().view(-1)
    u12, v12 = project_clip(2, 1)
    tri = [
        (us[0][a], vs[0][a], u01[a], v01[a], u02[a], v02[a], source[a]),
        (us[0][q], vs[0][q], us[1][q], vs[1][q], u12[q], v12[q], source[q]),
        (us[0][q], vs[0][q], u12[q], v12[q], u02[q], v02[q], source[q]),
    ]
    return tuple(torch.cat(parts) for parts in zip(*tri, strict=True))


def sort_by_v(u0, v0, u1, v1, u2, v2):
    """Order the three corners of each triangle by v (a three-element sorting network)."""

    def swap(ua, va, ub, vb):
        s = vb < va
        return torch.where(s, ub, ua), torch.where(s, vb, va), torch.where(s, ua, ub), torch.where(s, va, vb)

    u0, v0, u1, v1 = swap(u0, v0, u1, v1)
    u1, v1, u2, v2 = swap(u1, v1, u2, v2)
    u0, v0, u1, v1 = swap(u0, v0, u1, v1)
    return u0, v0, u1, v1, u2, v2


def _row_of(v, height: int):
    """First pixel row whose centre is at or below v: ceil(v - 0.5), clamped to [0, height]."""
    return torch.ceil((v - 0.5).clamp(-1.0, height + 1.0)).to(torch.int64).clamp_(0, height)


def _slope(ua, va, ub, vb):
    dv = vb - va
    return torch.where(dv > 0, (ub - ua) / torch.where(dv > 0, dv, torch.ones_like(dv)), torch.zeros_like(dv))


def trapezoids(u0, v0, u1, v1, u2, v2, height: int):
    """Split screen triangles at their middle vertex into trapezoids with half-open row ranges.

    Returns:
        (row_start, rows, edge_a, edge_b, tri) with edge_* = (u, v, du/dv) of the edge's upper end, and
        tri the index of the source triangle; trapezoids covering no row centre are dropped.
    """
    u0, v0, u1, v1, u2, v2 = sort_by_v(u0, v0, u1, v1, u2, v2)
    r0, r1, r2 = _row_of(v0, height), _row_of(v1, height), _row_of(v2, height)
    s01, s02, s12 = _slope(u0, v0, u1, v1), _slope(u0, v0, u2, v2), _slope(u1, v1, u2, v2)
    tri = torch.arange(u0.shape[0], device=u0.device)
    row_start = torch.cat((r0, r1))
    rows = torch.cat((r1 - r0, r2 - r1))
    edge_a = (torch.cat((u0, u1)), torch.cat((v0, v1)), torch.cat((s01, s12)))
    edge_b = (torch.cat((u0, u0)), torch.cat((v0, v0)), torch.cat((s02, s02)))
    keep = (rows > 0).nonzero().view(-1)
    return (
        row_start.index_select(0, keep),
        rows.index_select(0, keep),
        tuple(t.index_select(0, keep) for t in edge_a),
        tuple(t.index_select(0, keep) for t in edge_b),
        torch.cat((tri, tri)).index_select(0, keep),
    )


def spans(row_start, rows, edge_a, edge_b, width: int):
    """Expand trapezoids to one span per covered row: (row, trapezoid index, first column, length)."""
    total = rows.sum()
    trap = torch.repeat_interleave(
        torch.arange(rows.shape[0], device=rows.device), rows, output_size=int(total)
    )
    first_span = torch.cumsum(rows, 0) - rows
    row = (row_start - first_span).index_select(0, trap) + torch.arange(trap.shape[0], device=rows.device)
    centre = row.to(torch.float64) + 0.5
    ua, va, sa = (t.index_select(0, trap) for t in edge_a)
    ub, vb, sb = (t.index_select(0, trap) for t in edge_b)
    xa = ua + (centre - va) * sa
    xb = ub + (centre - vb) * sb
    col0 = torch.ceil((torch.minimum(xa, xb) - 0.5).clamp(-1.0, width + 1.0)).to(torch.int64).clamp_(0, width)
    col1 = torch.ceil((torch.maximum(xa, xb) - 0.5).clamp(-1.0, width + 1.0)).to(torch.int64).clamp_(0, width)
    return row, centre, trap, col0, (col1 - col0).clamp_(min=0)


def scatter_fragments(keys, pixel0, length, iz0, iz_step, low, id_bits: int, width: int) -> None:
    """Write the fragments of spans into the per-pixel key buffer (amax).

    Spans are bucketed by the binary digits of their length: bit j of a span's length contributes one
    run of 2^j consecutive pixels, starting after the runs of its higher bits. Every bucket is then a
    dense (2^j, spans) broadcast, with no per-fragment gather and no padding.

    Args:
        keys: (P,) int64 key buffer, updated in place.
        pixel0: (S,) int64 flat pixel index of each span's first pixel.
        length: (S,) int64 number of pixels in the span.
        iz0: (S,) float64 1/z at the first pixel centre; iz_step: (S,) float64 change per pixel.
        low: (S,) int64 tie-break value, < 2^id_bits (larger wins).
        id_bits: number of low key bits that hold `low`.
        width: image width (bounds the span length).
    """
    cut = max(id_bits, 52 - TIE_MANTISSA_BITS)
    high_mask, half_step = -(1 << cut), 1 << (cut - 1)
    for j in range(max(width, 1).bit_length()):
        bit = 1 << j
        sel = (length & bit).nonzero().view(-1)
        if sel.numel() == 0:
            continue
        offset = length.index_select(0, sel) & -(bit << 1)
        step = iz_step.index_select(0, sel)
        start_iz = iz0.index_select(0, sel) + step * offset.to(torch.float64)
        # Runs laid out (2^j, spans): the inner, vectorised dimension is the long one.
        ar = torch.arange(bit, device=keys.device)[:, None]
        pix = (pixel0.index_select(0, sel) + offset) + ar
        # Separate multiply and add (no fused multiply-add), so CPU and CUDA round identically.
        iz = start_iz + step * ar.to(torch.float64)
        key = iz.view(torch.int64)
        key += half_step  # round to nearest: exactly representable depths sit mid-step, not on a step
        key &= high_mask
        key |= low.index_select(0, sel)
        keys.scatter_reduce_(0, pix.view(-1), key.view(-1), "amax")
