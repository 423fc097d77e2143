"""Analytic antialiasing over Fragments: colour blended across silhouette edges by sub-pixel coverage.

Inside a triangle, everything `rasterize` returns is differentiable in the vertices; where visibility
changes (an object's outline, one surface passing in front of another) the image is a step, and a
step carries no gradient. This pass turns each step at a silhouette into a ramp whose position is a
function of the vertices, the method of Laine et al., "Modular Primitives for High-Performance
Differentiable Rendering", SIGGRAPH Asia 2020 (nvdiffrast's `antialias`):

For every pair of horizontally or vertically neighbouring pixels a, b whose visible faces differ, the
segment between their centres is intersected with the screen-space triangle of the face f visible at
a. If the segment leaves f through a *silhouette edge* at t in [0, 1] (in pixels from a), the colour
is blended by the fraction of the far pixel's extent along the segment that f covers:

    t > 1/2:  colour(b) += (t - 1/2) · (colour(a) - colour(b))
    t < 1/2:  colour(a) += (1/2 - t) · (colour(b) - colour(a))

so an axis-aligned edge gets its exact coverage, and the colour is a continuous, piecewise smooth
function of the edge's position: d colour / d vertex flows through t. Each edge is blended along one
axis only, the one more across it (horizontal pairs for edges steeper than 45°, vertical pairs for the
others), so the blended image integrates to the triangle's area and its gradient to the area's
gradient, up to the pixel grid (the image jumps slightly when an edge turns through exactly 45°).
When the segment also leaves the face at b through one of its silhouette edges, the face nearer to
the camera decides.

A silhouette edge is an edge with one adjacent face only, more than two, or two whose screen-space
orientations differ (one seen from the front, one from behind). Meshes should be consistently wound;
vertices at identical positions are welded when the topology is built, so a mesh with split vertices
(per-face uv) still has interior edges. Visibility steps at edges that are not silhouettes (a fold
hidden behind its own surface) are left as steps, as in the method above; faces with a vertex at or
behind the near plane are not blended.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from torchflow.arguments import NEAR
from torchflow.camera import Intrinsics
from torchflow.errors import UserError
from torchflow.raster.fragments import Fragments

__all__ = ["EdgeTopology", "antialias", "edge_topology"]


@dataclass(frozen=True)
class EdgeTopology:
    """Which face lies across each edge of each face.

    Attributes:
        neighbour: (F, 3) int64. neighbour[f, k] is the face sharing edge k of face f (from vertex k to
            vertex (k + 1) % 3), or -1 when the edge has one face or more than two (always a silhouette).
    """

    neighbour: torch.Tensor


def edge_topology(
    faces: torch.Tensor, verts: torch.Tensor | None = None, groups: torch.Tensor | None = None
) -> EdgeTopology:
    """Build the edge adjacency of a mesh once, to pass to `antialias` for many renders.

    Args:
        faces: (F, 3) int64 vertex indices.
        verts: optional (V, 3) (or (B, V, 3): the first item is used) vertex positions; vertices at
            bit-identical positions are then treated as one, so split vertices still share edges.
        groups: optional (V,) int64 group of each vertex (e.g. its object): only vertices of one group
            are welded, so two objects that touch keep their own outlines.

    Returns:
        The `EdgeTopology` of `faces`.
    """
    if not isinstance(faces, torch.Tensor) or faces.dtype != torch.int64 or tuple(faces.shape[1:]) != (3,):
        raise UserError("faces must be an int64 tensor of shape (F, 3)")
    faces = faces.detach()
    if verts is not None:
        if not isinstance(verts, torch.Tensor) or verts.shape[-1] != 3 or verts.dim() not in (2, 3):
            shape = getattr(verts, "shape", None)
            raise UserError(f"verts must have shape (V, 3) or (B, V, 3), got {shape}")
        points = (verts[0] if verts.dim() == 3 else verts).detach().to(torch.float64)
        if groups is not None:
            if not isinstance(groups, torch.Tensor) or groups.shape != points.shape[:1]:
                raise UserError(
                    f"groups must be a ({points.shape[0]},) tensor, got {getattr(groups, 'shape', None)}"
                )
            points = torch.cat((points, groups.to(points)[:, None]), 1)
        _, weld = torch.unique(points.to(faces.device), dim=0, return_inverse=True)
        faces = weld.index_select(0, faces.reshape(-1)).view(-1, 3)
    num_faces = faces.shape[0]
    if num_faces == 0:
        return EdgeTopology(torch.zeros((0, 3), dtype=torch.int64, device=faces.device))
    start, end = faces, faces.roll(-1, dims=1)
    span = int(faces.max()) + 1
    key = (torch.minimum(start, end) * span + torch.maximum(start, end)).view(-1)  # edge k of f at 3f + k
    key_sorted, order = torch.sort(key, stable=True)
    _, group, counts = torch.unique_consecutive(key_sorted, return_inverse=True, return_counts=True)
    first = (torch.cumsum(counts, 0) - counts).index_select(0, group)
    position = torch.arange(key.numel(), device=key.device)
    other = torch.where(position == first, first + 1, first).clamp(max=key.numel() - 1)
    partner = torch.where(counts.index_select(0, group) == 2, order.index_select(0, other) // 3, -1)
    neighbour = torch.empty_like(partner).index_copy_(0, order, partner)
    return EdgeTopology(neighbour.view(num_faces, 3))


def antialias(
    color: torch.Tensor,
    fragments: Fragments,
    verts_cam: torch.Tensor,
    faces: torch.Tensor,
    intrinsics: Intrinsics | Sequence[Intrinsics],
    *,
    topology: EdgeTopology | None = None,
    near: float = NEAR,
) -> torch.Tensor:
    """Blend colours across silhouette edges by their sub-pixel position (see the module docstring).

    Args:
        color: (B, H, W, C) or (H, W, C) float colours rendered from `fragments` (any shading; the
            background where face_id is -1).
        fragments: `rasterize(verts_cam, faces, intrinsics, ...)`.
        verts_cam: (B, V, 3) or (V, 3) camera-space vertices given to `rasterize`; gradients flow to
            them through the edge positions.
        faces: (F, 3) int64, as given to `rasterize`.
        intrinsics: one `Intrinsics`, or a sequence of B, as given to `rasterize`.
        topology: `edge_topology(faces, verts)`, built here when None (build it once for many renders).
        near: the near plane given to `rasterize`; faces with a vertex at z <= near are not blended.

    Returns:
        The blended colours, same shape and dtype as `color`, differentiable in `color` and `verts_cam`.
        Pixels away from silhouettes are returned unchanged.

    Example:
        >>> frags = rasterize(verts, faces, cam)
        >>> color = face_colors[frags.face_id + 1]              # (B, H, W, 3), index 0 the background
        >>> image = antialias(color, frags, verts, faces, cam)  # d image / d verts at the outlines
    """
    squeeze = color.dim() == 3
    color = color[None] if squeeze else color
    batch, height, width = fragments.face_id.shape
    if color.dim() != 4 or tuple(color.shape[:3]) != (batch, height, width) or not color.is_floating_point():
        raise UserError(
            f"color must be a float tensor of shape (B, H, W, C) = ({batch}, {height}, {width}, C) matching "
            f"the fragments, got {tuple(color.shape)} {color.dtype}"
        )
    verts = verts_cam[None] if verts_cam.dim() == 2 else verts_cam
    if verts.dim() != 3 or verts.shape[-1] != 3 or verts.shape[0] not in (1, batch):
        raise UserError(f"verts_cam must have shape (V, 3) or ({batch}, V, 3), got {tuple(verts_cam.shape)}")
    cams = [intrinsics] * batch if isinstance(intrinsics, Intrinsics) else list(intrinsics)
    if len(cams) != batch or any(c.size != (height, width) for c in cams):
        raise UserError(f"intrinsics must be one Intrinsics or {batch} of size {height}×{width}")
    if topology is None:
        topology = edge_topology(faces, verts)
    if topology.neighbour.shape != faces.shape:
        raise UserError(f"topology is for {topology.neighbour.shape[0]} faces, faces has {faces.shape[0]}")
    verts = verts.expand(batch, -1, -1)
    screen = _ScreenTriangles(verts, faces, cams, near, topology)

    flat = color.reshape(-1, color.shape[-1])
    face = fragments.face_id.reshape(-1)
    depth = fragments.depth.detach().reshape(-1)
    index = torch.arange(batch * height * width, device=face.device).view(batch, height, width)
    deltas = []
    for axis in (0, 1):  # x then y neighbours
        a = (index[:, :, :-1] if axis == 0 else index[:, :-1, :]).reshape(-1)
        b = (index[:, :, 1:] if axis == 0 else index[:, 1:, :]).reshape(-1)
        face_a, face_b = face.index_select(0, a), face.index_select(0, b)
        pair = (face_a != face_b).nonzero().view(-1)
        a, b, face_a, face_b = (t.index_select(0, pair) for t in (a, b, face_a, face_b))
        t_ab, ok_ab = screen.exit(a, face_a, axis, +1, width, height)
        t_ba, ok_ba = screen.exit(b, face_b, axis, -1, width, height)
        # Both faces leave through a silhouette: the nearer face's outline is the one seen.
        nearer_a = depth.index_select(0, a) <= depth.index_select(0, b)
        use_ab = ok_ab & (nearer_a | ~ok_ba)
        use_ba = ok_ba & ~use_ab
        for use, t, own, far in ((use_ab, t_ab, a, b), (use_ba, t_ba, b, a)):
            sel = use.nonzero().view(-1)
            t, own, far = t.index_select(0, sel), own.index_select(0, sel), far.index_select(0, sel)
            c_own, c_far = flat.index_select(0, own), flat.index_select(0, far)
            grow = (t - 0.5).clamp(min=0)[:, None]  # the owner's face reaches into the far pixel
            shrink = (0.5 - t).clamp(min=0)[:, None]  # the far side reaches into the owner's pixel
            deltas.append((far, grow * (c_own - c_far)))
            deltas.append((own, shrink * (c_far - c_own)))
    if deltas:
        target = torch.cat([d[0] for d in deltas])
        update = torch.cat([d[1] for d in deltas]).to(flat.dtype)
        flat = flat.index_add(0, target, update)
    out = flat.view(color.shape)
    return out[0] if squeeze else out


class _ScreenTriangles:
    """Screen-space corners of every face per batch item, their orientation and silhouette edges."""

    def __init__(self, verts, faces, cams, near, topology):
        batch, num_verts, _ = verts.shape
        fx, fy, cx, cy = (
            torch.tensor([getattr(c, n) for c in cams], dtype=verts.dtype, device=verts.device)[:, None]
            for n in ("fx", "fy", "cx", "cy")
        )
        z = verts[..., 2]
        in_front = z > near
        z_safe = torch.where(in_front, z, torch.ones_like(z))  # no inf/NaN in the unused branch's gradient
        self.u = (fx * verts[..., 0] / z_safe + cx).reshape(-1)  # (B·V,), planar
        self.v = (fy * verts[..., 1] / z_safe + cy).reshape(-1)
        self.num_verts, self.num_faces = num_verts, faces.shape[0]
        self.corner = [faces[:, k].contiguous() for k in range(3)]
        offset = (torch.arange(batch, device=verts.device) * num_verts)[:, None]
        with torch.no_grad():
            ids = [(offset + c[None]).reshape(-1) for c in self.corner]  # (B·F,) per corner
            u = [self.u.detach().index_select(0, i) for i in ids]
            v = [self.v.detach().index_select(0, i) for i in ids]
            area = (u[1] - u[0]) * (v[2] - v[0]) - (v[1] - v[0]) * (u[2] - u[0])
            front = in_front.reshape(-1)
            self.eligible = front.index_select(0, ids[0]) & front.index_select(0, ids[1])
            self.eligible &= front.index_select(0, ids[2]) & (area != 0)
            self.sign = torch.where(area > 0, 1.0, -1.0).to(verts.dtype)  # (B·F,)
            num_faces = self.num_faces
            batch_of = torch.arange(batch, device=verts.device).repeat_interleave(num_faces)
            across = topology.neighbour.to(verts.device).repeat(batch, 1)  # (B·F, 3)
            across_flat = (across + (batch_of * num_faces)[:, None]).clamp(min=0)
            across_sign = self.sign.index_select(0, across_flat.view(-1)).view(-1, 3)
            self.silhouette = (across < 0) | (across_sign != self.sign[:, None])  # (B·F, 3)

    def exit(self, pixel, face, axis: int, step: int, width: int, height: int):
        """Where the segment from each pixel centre to its neighbour (step = +-1 along axis 0 = x or
        1 = y) leaves the pixel's face: (t in [0, 1], differentiable; ok: it leaves through a silhouette
        edge that this axis blends)."""
        batch = pixel // (width * height)
        item = batch * self.num_faces + face.clamp(min=0)
        x = (pixel % width).to(self.u.dtype) + 0.5
        y = ((pixel // width) % height).to(self.u.dtype) + 0.5
        vid = [batch * self.num_verts + c.index_select(0, face.clamp(min=0)) for c in self.corner]
        pu = [self.u.index_select(0, i) for i in vid]
        pv = [self.v.index_select(0, i) for i in vid]
        sign = self.sign.index_select(0, item)
        du = torch.stack([pu[(k + 1) % 3] - pu[k] for k in range(3)], 1)  # (N, 3) edge k: corner k -> k + 1
        dv = torch.stack([pv[(k + 1) % 3] - pv[k] for k in range(3)], 1)
        corner_u, corner_v = torch.stack(pu, 1), torch.stack(pv, 1)
        e_in = sign[:, None] * (du * (y[:, None] - corner_v) - dv * (x[:, None] - corner_u))  # >= 0 inside
        slope = -dv if axis == 0 else du  # d e / d x or d e / d y
        e_out = e_in + step * sign[:, None] * slope
        with torch.no_grad():
            crossing = e_out < 0
            inside = e_in.clamp(min=0)
            t_all = torch.where(crossing, inside / (inside - e_out).clamp(min=1e-300), 2.0)
            t_min, edge = t_all.min(1)
            pick = edge[:, None]
            ok = (face >= 0) & self.eligible.index_select(0, item) & (t_min <= 1)
            ok &= self.silhouette.index_select(0, item).gather(1, pick)[:, 0]
            # Each edge is blended along one axis only, the one more across it (module docstring).
            steep = dv.gather(1, pick).abs() >= du.gather(1, pick).abs()
            ok &= steep[:, 0] if axis == 0 else ~steep[:, 0]
        e_a, e_b = e_in.gather(1, pick)[:, 0], e_out.gather(1, pick)[:, 0]
        denominator = torch.where(ok, e_a - e_b, torch.ones_like(e_a))
        t = torch.where(ok, e_a / denominator, torch.zeros_like(e_a)).clamp(0, 1)
        return t, ok
