"""The planes of faces: their set-up, 1/z over the image, and where pixel rays meet them.

Every stage that reasons about a face's plane reads it from here, so the rasteriser, the subsample
raster, the occlusion search and the footprint proof agree bit for bit:

- `face_plane`: N = (v1 - v0) × (v2 - v0) and D = v0 · N from the corners, in one order of operations.
- `inverse_depth_plane`: 1/z on the plane as an affine function of the continuous pixel position,
  iz(u, v) = iz_u·u + iz_v·v + iz_0 (the ray through (u, v) is r = ((u - cx)/fx, (v - cy)/fy, 1) and
  iz = r·N / D).
- `ray_plane_coefficients` and `plane_hits`: exact, differentiable depth and barycentrics where the rays
  of pixels meet the planes of their visible faces.
"""

from __future__ import annotations

import torch

__all__ = ["face_plane", "inverse_depth_plane", "plane_hits", "ray_plane_coefficients"]


def face_plane(px, py, pz):
    """(nx, ny, nz, d) of each face's plane from its corners' coordinates (three (N,) tensors each):
    N = (v1 - v0) × (v2 - v0), D = v0 · N, so 1/z along a ray r is (r · N) / D. Evaluated in this order,
    so every caller's planes agree bit for bit with the rasteriser's."""
    e1 = (px[1] - px[0], py[1] - py[0], pz[1] - pz[0])
    e2 = (px[2] - px[0], py[2] - py[0], pz[2] - pz[0])
    nx = e1[1] * e2[2] - e1[2] * e2[1]
    ny = e1[2] * e2[0] - e1[0] * e2[2]
    nz = e1[0] * e2[1] - e1[1] * e2[0]
    return nx, ny, nz, px[0] * nx + py[0] * ny + pz[0] * nz


def inverse_depth_plane(nx, ny, nz, d, fx, fy, cx, cy):
    """(iz_u, iz_v, iz_0): 1/z = iz_u·u + iz_v·v + iz_0 at continuous pixel coordinates (u, v) on the
    plane N·X = D (`face_plane`) seen by a camera of focal lengths fx, fy and principal point cx, cy.

    Args:
        nx, ny, nz, d: (N,) float64 plane coefficients; d != 0 (the caller replaces or drops d = 0).
        fx, fy, cx, cy: floats, or tensors broadcastable to (N,) (one camera per face).

    Returns:
        three (N,) float64 tensors, formed in this order by every caller (bit for bit alike).
    """
    return nx / (fx * d), ny / (fy * d), (nz - nx * cx / fx - ny * cy / fy) / d


def plane_hits(coefficients, pix_slot, rx, ry, covered, dtype):
    """Depth and barycentrics where the rays r = (rx, ry, 1) of pixels meet the planes of their faces.

    Args:
        coefficients: `ray_plane_coefficients` of the visible faces, each a float64 table.
        pix_slot: int32 per pixel (as many as `covered` holds), 1 + the row of its face in those
            tables, 0 where no surface (which reads a dummy plane: e = (0, 0, 1), depth +inf, so every
            number stays finite and no gradient reaches the vertices from it).
        rx, ry: the rays' x and y in `dtype`, broadcastable to the pixels' shape
            (`torchflow.camera.Intrinsics.pixel_rays`, `centre_rays`).
        covered: bool, the pixels with a surface, in the shape the rays broadcast to.
        dtype: of the results.

    Returns:
        depth in the shape of `covered`, and [b0, b1, b2] the barycentrics (0 where not covered), with
        e_k = r · n_k and b_k = e_k / Σ e, formed in this order by every caller (bit for bit alike).
    """
    n0, n1, n2, normal, d = coefficients
    one = torch.ones(1, dtype=torch.float64, device=pix_slot.device)
    zero = torch.zeros(1, dtype=torch.float64, device=pix_slot.device)
    shape = covered.shape

    def per_pixel(values, empty):
        return torch.cat((empty, values)).to(dtype).index_select(0, pix_slot).view(shape)

    e = []
    for k, n in enumerate((n0, n1, n2)):
        ek = per_pixel(n[0], zero) * rx
        ek.add_(per_pixel(n[2], one if k == 2 else zero)).addcmul_(per_pixel(n[1], zero), ry)
        e.append(ek)
    along_normal = per_pixel(normal[0], zero) * rx
    along_normal.add_(per_pixel(normal[2], one)).addcmul_(per_pixel(normal[1], zero), ry)
    depth = per_pixel(d, one * float("inf")) / along_normal
    inv = covered / (e[0] + e[1] + e[2])
    return depth, [ek * inv for ek in e]


def ray_plane_coefficients(p0, p1, p2):
    """Per face, the vectors n_k with barycentric_k(r) ∝ r · n_k, and D with depth = D / (r · Σ n_k).

    For a ray r = (rx, ry, 1) from the camera centre, the hit point t·r on the plane of (p0, p1, p2)
    has barycentrics det(r, p_j, p_k) / Σ and depth t = det(p0, p1, p2) / Σ, where
    n_0 = p1 × p2, n_1 = p2 × p0, n_2 = p0 × p1 and Σ = r · (n_0 + n_1 + n_2). Σ n_k equals the normal
    N = (p1 - p0) × (p2 - p0), which is also returned, formed from the edges in float64: the depth
    D / (r · N) then does not suffer from the cancellation of the three large terms r · n_k of a sliver.
    All numbers are scaled by one positive factor per face (the results do not change) so float32
    neither under- nor overflows.

    Args:
        p0, p1, p2: the faces' corners as (x, y, z) tuples of (F,) float64 tensors.

    Returns:
        (n0, n1, n2, normal, d): n_k and the normal as (x, y, z) tuples of (F,) tensors, d (F,).
    """

    def cross(a, b):
        return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])

    n = (cross(p1, p2), cross(p2, p0), cross(p0, p1))
    normal = cross(
        tuple(a - b for a, b in zip(p1, p0, strict=True)), tuple(a - b for a, b in zip(p2, p0, strict=True))
    )
    d = p0[0] * normal[0] + p0[1] * normal[1] + p0[2] * normal[2]
    scale = torch.stack([c.detach().abs() for nk in n for c in nk], 0).amax(0)
    scale = 1.0 / torch.where(scale > 0, scale, torch.ones_like(scale))
    return (*(tuple(c * scale for c in nk) for nk in (*n, normal)), d * scale)
