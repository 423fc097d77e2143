"""Shading: the colour of one view from its Fragments, and the sky.

Shading is view-independent (albedo × (ambient + sun · max(0, n · l)), with n the face normal turned
towards the camera), so a surface point has the same colour in every frame and brightness constancy,
which the back-warp validation measures, holds by construction. Textures are sampled with trilinear
mipmapping from one atlas image (`torchflow.render.texturing`).
"""

from __future__ import annotations

import math

import torch

from torchflow.raster.fragments import Fragments
from torchflow.render.texturing import check_slots, mip_level, texture_atlas
from torchflow.scene.lighting import Lighting

__all__ = ["shade", "sky_image"]


def shade(
    fragments: Fragments,
    verts_cam: torch.Tensor,
    faces: torch.Tensor,
    uv: torch.Tensor,
    face_material: torch.Tensor,
    textures: dict,
    camera_T_world: torch.Tensor,
    intrinsics,
    lighting: Lighting | None = None,
    face_label: torch.Tensor | None = None,
    mip_bias: float = 0.0,
) -> torch.Tensor:
    """Colour one view (B = 1) from its Fragments.

    Args:
        fragments: the view's Fragments.
        verts_cam: (V, 3) camera-space vertices used to rasterise it.
        faces: (F, 3) int64.
        uv: (V, 2) per-vertex texture coordinates in metres.
        face_material: (F,) int64 material per face; each visible one must have a `MipTexture` in
            `textures`.
        textures: {material id: MipTexture}.
        camera_T_world: (4, 4) float64, to bring the sun direction into the camera frame.
        intrinsics: the view's intrinsics (for the sky's ray directions).
        lighting: sun, ambient, sky.
        face_label: optional (F,) int64 label that separates surfaces for the uv differences
            (default: the material).
        mip_bias: added to every pixel's mip level (> 0 is blurrier texture, less aliasing).

    Every pixel is shaded in one dense pass (an empty pixel reads a dummy face 0 of every per-face table,
    shifted by one as in the rasteriser, and gets the sky), so no pixel list is gathered or scattered.

    Returns:
        (3, H, W) in [0, 1], in the dtype of the Fragments (float32 from float32 vertices); differentiable
        in `verts_cam` through `fragments.bary` and the normals (the mip level is used without gradient).
    """
    lighting = Lighting() if lighting is None else lighting
    device = verts_cam.device
    height, width = fragments.size
    dtype = fragments.bary.dtype
    covered = fragments.face_id[0] >= 0
    open_rows = (~covered).any(1).nonzero().view(-1)  # rows with some sky
    if open_rows.numel() == height:
        if not bool(covered.any()):
            return sky_image(intrinsics, camera_T_world, lighting, device, dtype)
    face1 = (fragments.face_id[0] + 1).view(-1).to(torch.int32)  # 0: no surface
    bary = fragments.bary[0].permute(2, 0, 1).reshape(3, -1)  # the rasteriser's planar storage; 0 if empty
    materials = face_material.to(device)
    atlas = texture_atlas(textures, device)
    face_slot = atlas.slots_of(materials, strict=False)
    if face_slot.numel() and int(face_slot.min()) < 0:  # only the visible faces need a texture
        seen = torch.zeros(face_slot.shape[0] + 1, dtype=torch.bool, device=device)
        seen.index_fill_(0, face1.long(), True)
        visible = seen[1:].nonzero().view(-1)
        check_slots(face_slot.index_select(0, visible), materials.index_select(0, visible))

    def per_pixel(table: torch.Tensor, empty) -> torch.Tensor:
        """(P,) values of a per-face (F,) table at every pixel, `empty` where no surface."""
        return torch.cat((table.new_full((1,), empty), table)).index_select(0, face1)

    # uv at every pixel, differentiable in the vertices through the barycentrics
    face_uv = uv.to(device=device, dtype=dtype)[faces]  # F × 3 corners × 2
    u = v = None
    for k in range(3):
        du, dv = (per_pixel(face_uv[:, k, c], 0.0) * bary[k] for c in range(2))
        u, v = (du, dv) if u is None else (u + du, v + dv)
    label = materials if face_label is None else face_label.to(device)
    same = per_pixel(label, -1).view(height, width)
    slots = per_pixel(torch.where(face_slot >= 0, face_slot, 0), 0)
    per_metre = atlas.texels_per_metre.to(dtype)
    texels_u, texels_v = (per_metre[:, c].index_select(0, slots).view(height, width) for c in range(2))
    level = mip_level(u.view(height, width), v.view(height, width), same, texels_u, texels_v, mip_bias)

    # Flat Lambertian shading per face, with the normal turned towards the camera.
    p0, p1, p2 = (verts_cam.to(torch.float64)[faces[:, k]] for k in range(3))
    normal = torch.linalg.cross(p1 - p0, p2 - p0)
    normal = normal / normal.norm(dim=1, keepdim=True).clamp(min=1e-30)
    normal = torch.where(((normal * p0).sum(1, keepdim=True) > 0), -normal, normal)
    sun = torch.as_tensor(lighting.sun_direction, dtype=torch.float64, device=device)
    sun_cam = camera_T_world[:3, :3].to(device) @ (sun / sun.norm())
    face_light = (lighting.ambient + lighting.sun * (normal @ sun_cam).clamp(min=0)).to(dtype)

    colour = atlas.sample_planar(slots, u, v, level.view(-1)) * per_pixel(face_light, 0.0)
    image = colour.clamp_(0, 1).view(3, height, width)
    if open_rows.numel():  # the sky, computed only over the rows that show some
        r0, r1 = int(open_rows[0]), int(open_rows[-1]) + 1
        sky = sky_image(intrinsics, camera_T_world, lighting, device, dtype, rows=(r0, r1))
        image[:, r0:r1] = torch.where(covered[r0:r1], image[:, r0:r1], sky)
    return image


def sky_image(
    intrinsics, camera_T_world, lighting: Lighting, device, dtype=torch.float32, rows=None
) -> torch.Tensor:
    """(3, H, W) sky of a view: `lighting`'s gradient by the world elevation of each pixel's ray;
    (3, r1 - r0, W) for rows (r0, r1). `camera_T_world` is (4, 4) float64."""
    rx, ry = intrinsics.pixel_rays(dtype, device)
    if rows is not None:
        ry = ry[rows[0] : rows[1]]
    up = camera_T_world[:3, :3].to(dtype).to(device)[:, 2]  # world z in camera axes
    rise = (up[0] * rx[None, :] + up[1] * ry[:, None]).add_(up[2])  # r · up for r = (rx, ry, 1)
    length = (rx[None, :] ** 2 + ry[:, None] ** 2).add_(1).sqrt_()
    s = rise.div_(length).clamp_(-1, 1).asin_().div_(math.radians(30)).clamp_(0, 1)  # in place: no faults
    horizon = torch.tensor(lighting.sky_horizon, dtype=dtype, device=device)[:, None, None]
    zenith = torch.tensor(lighting.sky_zenith, dtype=dtype, device=device)[:, None, None]
    return ((zenith - horizon) * s).add_(horizon)
