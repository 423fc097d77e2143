"""Shadows: the sun's shadow map of a frame, rendered with torchflow's own rasteriser (`Shadows`).

Model (L. Williams, "Casting curved shadows on curved surfaces", SIGGRAPH 1978). The scene of the frame,
every object at its pose of that instant, is rasterised once from the sun: the map holds, per texel, the
depth along the sun's view of the surface nearest to the sun. A point shaded in the camera's image is
lit by the sun when nothing in the map is nearer to the sun than the point itself (less a depth bias);
a shadowed point keeps the ambient light and `Shadows.darkness` of the sun's term (its diffuse and
specular light). A moving vehicle's shadow therefore moves with the vehicle, while the flow of the road
under it stays the road's: the ground truth never reads the map.

The sun view. torchflow's rasteriser is perspective, so the sun is a pinhole camera `SUN_DISTANCE`
metres away along the sun direction with a narrow field of view: over a map 300 m wide its rays spread
by less than 0.45°, within the sun's own disc (0.53°). The map covers the points the camera sees (its
1× raster), padded by `MARGIN` metres; its texel size is a power of two in metres and its origin lies on
that texel grid, so the texels of a static scene stay where they are from frame to frame as long as the
covered region keeps its size class, and static shadows do not shimmer.

Lookup: each point is projected into the map, compared against the four nearest texel depths with a
slope-scaled bias (`BIAS_TEXELS` texels plus `BIAS_SLOPE` · tan θ texels, θ between the face normal and
the sun), and the four results are blended bilinearly (percentage-closer filtering, Reeves, Salesin and
Cook, SIGGRAPH 1987), so shadow edges are a texel wide rather than stair-stepped. Points outside the
map are lit.

The map is a rectangle over the region, `Shadows.resolution` texels along its longer side.

Cost: one raster of the map a frame, and per shaded point a transform and four
gathers; nothing when the factor is off.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch

from torchflow.camera import Intrinsics
from torchflow.raster import rasterize
from torchflow.scene import transforms
from torchflow.scene.factors import Shadows
from torchflow.scene.lighting import Lighting

__all__ = ["BIAS_SLOPE", "BIAS_TEXELS", "MARGIN", "SUN_DISTANCE", "ShadowMap", "sun_shadow_map"]

SUN_DISTANCE = 20_000.0
"""Metres from the centre of the map to the sun's pinhole."""

MARGIN = 2.0
"""Metres added around the region the camera sees (a stereo rig's right camera sees a little more)."""

BIAS_TEXELS = 1.0
BIAS_SLOPE = 1.5


@dataclass(frozen=True)
class ShadowMap:
    """The sun's depth map of one frame.

    Attributes:
        depth: (H, W) sun-view depth (camera-space z of the sun's pinhole camera) of the surface nearest to
            the sun at each texel centre, +inf where no surface; the view's dtype.
        intrinsics: the sun camera, W × H texels (the longer side at most `Shadows.resolution`).
        sun_T_world: (4, 4) float64, world into the sun camera's axes.
        texel: metres per texel at the centre of the map.
        darkness: the share of the sun's term a shadowed point keeps (`Shadows.darkness`).
        sun_T_camera: (4, 4) float64, the shaded view's camera into the sun camera (`seen_from`).
    """

    depth: torch.Tensor
    intrinsics: Intrinsics
    sun_T_world: torch.Tensor
    texel: float
    darkness: float
    sun_T_camera: torch.Tensor | None = None

    def seen_from(self, world_T_camera: torch.Tensor) -> ShadowMap:
        """This map, for looking up points given in the camera of `world_T_camera` ((4, 4) float64)."""
        return dataclasses.replace(self, sun_T_camera=self.sun_T_world @ world_T_camera.detach().cpu())

    def face_bias(self, normal: torch.Tensor, sun_cam: torch.Tensor) -> torch.Tensor:
        """(F,) float64 depth bias in metres of faces with unit normals (F, 3) given the unit sun direction
        (3,), both in camera axes: texel · (BIAS_TEXELS + BIAS_SLOPE · tan θ), tan θ at most 20."""
        cos = (normal @ sun_cam).abs().clamp(min=0.05)
        tan = (1 - cos * cos).clamp(min=0).sqrt() / cos
        return self.texel * (BIAS_TEXELS + BIAS_SLOPE * tan)

    def sun_share(self, points, bias: torch.Tensor) -> torch.Tensor:
        """(P,) the share of the sun's light that reaches P points: 1 lit, `darkness` in shadow, between
        the two within a texel of a shadow's edge.

        Args:
            points: (x, y, z), each (P,), camera-space points of the view `seen_from` was given.
            bias: (P,) depth bias in metres (`face_bias` of each point's face).
        """
        if self.sun_T_camera is None:
            raise ValueError("ShadowMap.sun_share needs the view's camera: call seen_from first")
        x, y, z = (p.detach() for p in points)
        dtype, device = x.dtype, x.device
        m = self.sun_T_camera.to(device=device, dtype=dtype)
        sx, sy, sz = (m[r, 0] * x + m[r, 1] * y + m[r, 2] * z + m[r, 3] for r in range(3))
        cam = self.intrinsics
        u = sx / sz * cam.fx + (cam.cx - 0.5)  # continuous texel coordinates, texel centres at integers
        v = sy / sz * cam.fy + (cam.cy - 0.5)
        width, height = cam.width, cam.height
        depth = torch.nn.functional.pad(
            self.depth.to(device=device, dtype=dtype), (1, 1, 1, 1), value=math.inf
        )
        flat = depth.view(-1)
        u = u.clamp(-1.0, float(width))  # out of the map: the +inf border, lit
        v = v.clamp(-1.0, float(height))
        u0, v0 = u.floor(), v.floor()
        fu, fv = u - u0, v - v0
        i0 = u0.to(torch.int64) + 1
        j0 = v0.to(torch.int64) + 1
        reach = sz - bias.to(dtype)
        rows = []
        for dj in (0, 1):
            row = (j0 + dj).clamp(0, height + 1) * (width + 2)
            lit = [
                (reach <= flat.index_select(0, row + (i0 + di).clamp(0, width + 1))).to(dtype)
                for di in (0, 1)
            ]
            rows.append(torch.lerp(lit[0], lit[1], fu))  # exact where both agree
        share = torch.lerp(rows[0], rows[1], fv)
        return 1 - (1 - share) * (1 - self.darkness)  # exactly 1 where lit


def sun_shadow_map(view, shadows: Shadows | None = None, lighting: Lighting | None = None) -> ShadowMap:
    """The shadow map of the frame of `view` (module docstring), looked up from `view`'s camera.

    Args:
        view: a `torchflow.view.FrameView`; its 1× raster bounds the map.
        shadows: default the scene's `view.scene.factors.shadows` (its resolution and darkness).
        lighting: default the scene's `view.scene.lighting` (its sun direction).

    Example:
        >>> scene = paper_sequence("complex-S4T4").with_factors(shadows=Shadows(enabled=True))
        >>> shadow_map = sun_shadow_map(FrameView.of(scene, 0))
    """
    shadows = view.scene.factors.shadows if shadows is None else shadows
    lighting = view.scene.lighting if lighting is None else lighting
    size = shadows.resolution
    with torch.no_grad():
        sun = torch.tensor(lighting.sun_direction, dtype=torch.float64)
        sun = sun / sun.norm()
        forward = -sun  # the sun camera looks along -l
        side = torch.linalg.cross(forward, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))
        if float(side.norm()) < 1e-6:  # the sun at the zenith
            side = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
        side = side / side.norm()
        down = torch.linalg.cross(forward, side)
        axes = torch.stack((side, down, forward))  # rows: the sun camera's x, y, z in world axes
        receivers = _seen_points(view)  # N × 3 world
        if receivers.shape[0] == 0:
            receivers = view.world_T_camera.detach()[:3, 3][None].to(torch.float64)
        plane = receivers @ axes[:2].T  # N × 2 coordinates across the sun's view
        low, high = plane.min(0).values - MARGIN, plane.max(0).values + MARGIN
        extent = (high - low).tolist()
        texel = 2.0 ** math.ceil(math.log2(max(max(extent), 1e-3) / (size - 2)))
        width, height = (2 * math.ceil(e / texel / 2 + 1) for e in extent)  # even: texel edges on the grid
        centre = torch.round((low + high) / 2 / texel) * texel
        along = float((receivers @ sun).mean())
        eye = centre @ axes[:2] + (along + SUN_DISTANCE) * sun
        sun_T_world = torch.eye(4, dtype=torch.float64)
        sun_T_world[:3, :3] = axes
        sun_T_world[:3, 3] = -(axes @ eye)
        focal = SUN_DISTANCE / texel
        intrinsics = Intrinsics(fx=focal, fy=focal, cx=width / 2, cy=height / 2, width=width, height=height)
        sun_T_objects = sun_T_world @ view.world_T_camera.detach() @ view.camera_T_objects.detach()
        geometry = view.geometry
        verts = geometry.to_camera(sun_T_objects, view.scene.object_verts(view.frame)).to(
            dtype=view.dtype, device=view.device
        )
        fragments = rasterize(verts, view.faces, intrinsics, near=1.0,
                              face_solid=geometry.solids(sun_T_objects).to(view.device))  # fmt: skip
    shadow_map = ShadowMap(fragments.depth[0], intrinsics, sun_T_world, texel, shadows.darkness)
    return shadow_map.seen_from(view.world_T_camera)


def _seen_points(view) -> torch.Tensor:
    """(N, 3) float64 world points at the covered pixel centres of the view's 1× raster."""
    fragments = view.fragments(1)
    depth = fragments.depth[0].detach().to(torch.float64)
    covered = torch.isfinite(depth)
    rx, ry = view.intrinsics.pixel_rays(torch.float64, depth.device)
    z = depth[covered]
    x = rx.expand_as(depth)[covered] * z
    y = ry[:, None].expand_as(depth)[covered] * z
    camera = torch.stack((x, y, z), 1).cpu()
    return transforms.apply(view.world_T_camera.detach().to(torch.float64), camera)
