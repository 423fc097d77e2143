"""The planes of a view's faces as depth functions of the pixel, and faces grouped by plane.

Along the plane of a face, 1/z is affine in the continuous pixel coordinates (u, v):
iz(u, v) = a·u + b·v + c (`torchflow.raster.inverse_depth_plane`: with the ray
r = ((u - cx)/fx, (v - cy)/fy, 1) and the plane N·X = D, iz = r·N / D). The occlusion search bounds
depths with it (`torchflow.truth.occluders`) and proves faces harmless where they lie on or behind a
plane whose points are the only ones in a region.

Faces are grouped by plane (their unit normal to ~1e-3 and their distance from the camera to ~4 mm):
a planar surface made of many triangles (a road, a facade) is one group. The grouping is only a hint:
every conclusion drawn from it is checked with the planes' own coefficients, so two faces that share a
group without being coplanar cost time, never correctness.

All coefficients are float64; `slack` bounds the rounding of an evaluation of a face's plane anywhere
in the image with 1e-6 of the magnitude of its terms (float64 rounding is ~1e-16 of it, float32 ~1e-7).
"""

from __future__ import annotations

import torch

from torchflow.camera import Intrinsics
from torchflow.raster import face_plane, inverse_depth_plane

__all__ = ["MARGIN", "FacePlanes"]

# Share of the magnitude of an evaluation's terms that bounds its rounding.
MARGIN = 1e-6
# A plane is used when |D| and |N| exceed this share of their magnitudes (else a, b = 0, c = +inf).
CONDITIONED = 1e-7
# Quantisation of the grouping key: steps per unit of a normal's component, per metre of distance.
_NORMAL_STEPS, _DISTANCE_STEPS = 2**10, 2**8
_NORMAL_RANGE, _DISTANCE_RANGE = 2 * _NORMAL_STEPS + 1, 2**26


class FacePlanes:
    """Per face of a view: iz = a·u + b·v + c, its rounding bound `slack` and its plane group.

    Attributes:
        a, b, c, slack: (F,) float64; a face seen edge-on or a needle has a = b = 0, c = slack = +inf.
        group: (F,) int32 plane group of each face (an edge-on face or a needle is alone in its group).
        group_plane: (a, b, c - slack) of each group's first face (a lower bound of its plane's 1/z)
            as (G + 2,) float64 tables indexed by group + 2; entries 0 and 1 (an owner value of -2 or
            -1: several groups, or none) and groups whose plane is not used have c = -inf, so no face
            is ever proved behind them.
        group_upper: (a, b, c + slack) of each group's first face (an upper bound of its plane's 1/z)
            as (G + 2,) float32 tables indexed by group + 2; entries 0 and 1 (no group) have c = +inf.
    """

    def __init__(self, xyz, corners, cam: Intrinsics):
        px, py, pz = (tuple(t.index_select(0, i) for i in corners) for t in xyz)
        nx, ny, nz, d = face_plane(px, py, pz)
        x0, y0, z0 = px[0], py[0], pz[0]
        n_size = nx.abs() + ny.abs() + nz.abs()
        e1_size, e2_size = ((px[k] - x0).abs() + (py[k] - y0).abs() + (pz[k] - z0).abs() for k in (1, 2))
        conditioned = (d.abs() > CONDITIONED * (x0.abs() + y0.abs() + z0.abs()) * n_size) & (
            n_size > CONDITIONED * e1_size * e2_size
        )
        safe_d = torch.where(conditioned, d, 1.0)
        a, b, c = inverse_depth_plane(nx, ny, nz, safe_d, cam.fx, cam.fy, cam.cx, cam.cy)
        self.a = torch.where(conditioned, a, 0.0)
        self.b = torch.where(conditioned, b, 0.0)
        self.c = torch.where(conditioned, c, float("inf"))
        self.slack = (self.a.abs() * cam.width + self.b.abs() * cam.height + self.c.abs()) * MARGIN

        # Group key: the unit normal (oriented by the sign of D) and the plane's distance, quantised and
        # packed into one int64 (11 bits and a sign per component, 26 bits of distance); planes beyond
        # the packed range share keys, which only costs the search time.
        length = torch.sqrt(nx * nx + ny * ny + nz * nz)
        scale = torch.where(conditioned, torch.sign(d) / torch.where(conditioned, length, 1.0), 0.0)
        key = torch.zeros_like(d, dtype=torch.int64)
        for n in (nx, ny, nz):
            key = key * _NORMAL_RANGE + torch.round(n * scale * _NORMAL_STEPS).to(torch.int64) + _NORMAL_STEPS
        distance = torch.round(d * scale * _DISTANCE_STEPS).clamp_(max=_DISTANCE_RANGE - 1).to(torch.int64)
        key = key * _DISTANCE_RANGE + distance
        alone = (~conditioned).nonzero().view(-1)
        key[alone] = -1 - alone  # never shared
        _, group = torch.unique(key, return_inverse=True)
        num_groups = int(group.max()) + 1 if group.numel() else 0
        first = torch.full((num_groups,), group.numel(), dtype=torch.int64, device=group.device)
        first.scatter_reduce_(0, group, torch.arange(group.numel(), device=group.device), "amin")
        self.group = group.to(torch.int32)
        # A group whose plane is not used (edge-on) proves nothing: it gets the entries of no group.
        usable = conditioned.index_select(0, first)
        never = (0.0, 0.0, -float("inf"))
        lower = (self.a, self.b, self.c - self.slack)
        self.group_plane = tuple(
            torch.cat((d.new_full((2,), value), torch.where(usable, t.index_select(0, first), value)))
            for value, t in zip(never, lower, strict=True)
        )
        upper = (self.a, self.b, self.c + self.slack)
        self.group_upper = tuple(
            torch.cat(
                (
                    d.new_tensor([0.0, 0.0]) if k < 2 else d.new_full((2,), float("inf")),
                    t.index_select(0, first),
                )
            ).float()
            for k, t in enumerate(upper)
        )
