"""Image formation from Fragments: textured, Lambertian-shaded surfaces under a sun, and a sky.

Shading is view-independent (albedo × (ambient + sun · max(0, n · l)), with n the face normal turned
towards the camera), so a surface point has the same colour in every frame and brightness constancy,
which the back-warp validation measures, holds by construction.

Textures are sampled with trilinear mipmapping from one atlas image (`torchflow.render.texturing`). On top of
that, images can be supersampled k × k (k in 1, 2, 4): the scene is rendered at k times the resolution
with the camera scaled accordingly and every k × k block is averaged; the block's average is centred on
the final pixel centre, so the flow (computed at the final resolution) stays defined at the same pixel
centres.

Images are differentiable in the camera-space vertices (so in a camera pose given to `render_image`):
through the rasteriser's barycentrics, the interpolated uv and the bilinear texture weights, and the face
normals. The mip level of a pixel is a filter choice and gets no gradient, nor does which face covers it.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from torchflow.errors import UserError
from torchflow.raster import antialias as raster_antialias
from torchflow.raster import edge_topology, rasterize
from torchflow.raster.fragments import Fragments
from torchflow.render.texturing import (
    MipTexture,
    TextureAtlas,
    check_slots,
    mip_level,
    mip_textures,
    texture_atlas,
)
from torchflow.scene import transforms

__all__ = [
    "DEFAULT_BLUR_SIGMA",
    "DEFAULT_MIP_BIAS",
    "Lighting",
    "MipTexture",
    "TextureAtlas",
    "mip_textures",
    "optical_blur",
    "render_image",
    "shade",
    "texture_atlas",
]

DEFAULT_BLUR_SIGMA = 1.0
DEFAULT_MIP_BIAS = 0.0


@dataclass(frozen=True)
class Lighting:
    """A sun and ambient light; the sky is a vertical gradient by ray elevation.

    Attributes:
        sun_direction: (3,) world direction towards the sun (normalised on use).
        sun: irradiance of the sun (fraction of albedo at normal incidence).
        ambient: ambient term added everywhere.
        sky_horizon, sky_zenith: RGB of the sky at the horizon and at 30° elevation and above.
    """

    sun_direction: tuple[float, float, float] = (-0.5, 0.35, 0.8)
    sun: float = 0.65
    ambient: float = 0.35
    sky_horizon: tuple[float, float, float] = (0.78, 0.85, 0.93)
    sky_zenith: tuple[float, float, float] = (0.42, 0.6, 0.85)


def shade(
    fragments: Fragments,
    verts_cam: torch.Tensor,
    faces: torch.Tensor,
    uv: torch.Tensor,
    face_material: torch.Tensor,
    textures: dict,
    camera_T_world: torch.Tensor,  # noqa: N803
    intrinsics,
    lighting: Lighting = Lighting(),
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
    device = verts_cam.device
    height, width = fragments.size
    dtype = fragments.bary.dtype
    covered = fragments.face_id[0] >= 0
    open_rows = (~covered).any(1).nonzero().view(-1)  # rows with some sky
    if open_rows.numel() == height:
        if not bool(covered.any()):
            return _sky(intrinsics, camera_T_world, lighting, device, dtype)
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
        sky = _sky(intrinsics, camera_T_world, lighting, device, dtype, rows=(r0, r1))
        image[:, r0:r1] = torch.where(covered[r0:r1], image[:, r0:r1], sky)
    return image


def _sky(
    intrinsics, camera_T_world, lighting: Lighting, device, dtype=torch.float32, rows=None
) -> torch.Tensor:
    """(3, H, W) sky gradient by the world elevation of each pixel's ray; (3, r1 - r0, W) for rows
    (r0, r1)."""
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


def render_image(
    scene,
    frame: int,
    textures: dict,
    *,
    supersample: int = 2,
    lighting: Lighting = Lighting(),
    device=None,
    fragments: Fragments | None = None,
    near: float = 0.05,
    blur_sigma: float = DEFAULT_BLUR_SIGMA,
    mip_bias: float = DEFAULT_MIP_BIAS,
    camera_pose: torch.Tensor | None = None,
    dtype: torch.dtype = torch.float32,
    silhouettes: bool = False,
) -> torch.Tensor:
    """(3, H, W) image of one frame of a scene, differentiable in the camera pose.

    Args:
        scene: the scene.
        frame: the frame.
        textures: {material id: MipTexture}.
        supersample: k in (1, 2, 4); the image is rendered at k× resolution and box-filtered.
        lighting: the light.
        device: where to render.
        fragments: optional Fragments of this frame at the final resolution, reused when k = 1 (ignored
            when `camera_pose` is given).
        near: near plane.
        mip_bias: added to every texture mip level (see `shade`).
        blur_sigma: standard deviation in final pixels of a Gaussian applied after the k × k box
            average (0 for none), like a camera's optical blur; it band-limits the image so that
            sub-pixel motion resamples well (see the README's table of NRMSE against run time).
        camera_pose: optional (4, 4) world_T_camera that replaces `scene.camera_pose(frame)`; it may
            require grad: the image is differentiable in it (through the vertices, the barycentrics and
            the bilinear texture weights; not through which face covers a pixel, nor the mip level). The
            objects stay where the scene puts them at `frame`.
        dtype: float32 or float64, of the vertices, the shading arithmetic and the image.
        silhouettes: blend colours across silhouette edges by their sub-pixel position
            (`torchflow.raster.antialias`, at the k× resolution, before the box filter), so the image is
            also differentiable where visibility changes: outlines against the sky and objects passing
            in front of others (~10 ms at 640×480; off by default, and nothing is computed when off).

    Returns:
        (3, H, W) in `dtype`, in [0, 1].

    Example:
        >>> pose = scene.camera_pose(0).clone().requires_grad_(True)
        >>> image = render_image(scene, 0, mip_textures(None, scene, "cpu"), camera_pose=pose)
        >>> ((image - target) ** 2).mean().backward()  # pose.grad: (4, 4)
    """
    if supersample not in (1, 2, 4):
        raise UserError(f"supersample must be 1, 2 or 4, got {supersample!r}")
    if dtype not in (torch.float32, torch.float64):
        raise UserError(f"dtype must be torch.float32 or torch.float64, got {dtype!r}")
    if camera_pose is not None and (
        not isinstance(camera_pose, torch.Tensor)
        or camera_pose.shape != (4, 4)
        or not camera_pose.is_floating_point()
        or not bool(torch.isfinite(camera_pose.detach()).all())
    ):
        found = getattr(camera_pose, "shape", camera_pose)
        raise UserError(f"camera_pose must be a finite float (4, 4) world_T_camera, got {found!r}")
    device = torch.device("cpu") if device is None else torch.device(device)
    geometry = scene.geometry
    faces = geometry.faces.to(device)
    if camera_pose is None:
        world_T_camera = scene.camera_pose(frame)  # noqa: N806
    else:
        world_T_camera = camera_pose.to(torch.float64).cpu()  # noqa: N806
        fragments = None
    camera_T_world = transforms.inverse(world_T_camera)  # noqa: N806
    # composed in float64 as in `scene.camera_T_objects`, with the camera from the argument
    camera_T_objects = camera_T_world @ scene.object_poses(frame)  # noqa: N806
    verts = geometry.to_camera(camera_T_objects).to(dtype=dtype, device=device)
    intrinsics = scene.intrinsics
    if supersample > 1:
        intrinsics = intrinsics.scaled(intrinsics.height * supersample, intrinsics.width * supersample)
    if fragments is None or supersample > 1 or fragments.bary.dtype != dtype:
        solids = geometry.solids(camera_T_objects).to(device)
        fragments = rasterize(
            verts, faces, intrinsics, near=near, face_object=geometry.face_slot.to(device), face_solid=solids
        )
    label = geometry.face_material * (int(geometry.face_slot.max()) + 1 if geometry.face_slot.numel() else 1)
    label = label + geometry.face_slot
    image = shade(fragments, verts, faces, geometry.uv, geometry.face_material, textures, camera_T_world,
                  intrinsics, lighting, face_label=label, mip_bias=mip_bias)  # fmt: skip
    if silhouettes:
        topology = _edge_topology(geometry, device)
        blended = raster_antialias(image.permute(1, 2, 0), fragments, verts, faces, intrinsics,
                                   topology=topology, near=near)  # fmt: skip
        image = blended.permute(2, 0, 1)
    if supersample > 1:
        image = F.avg_pool2d(image[None], supersample)[0]
    return optical_blur(image, blur_sigma)


_TOPOLOGY: list = []  # [(weakref to the geometry's faces, device, EdgeTopology)]: the last one built


def _edge_topology(geometry, device):
    """The silhouette topology of a scene's geometry, welded within each object; cached for the last one."""
    if _TOPOLOGY:
        faces_ref, cached_device, topology = _TOPOLOGY[0]
        if faces_ref() is geometry.faces and cached_device == device:
            return topology
    topology = edge_topology(
        geometry.faces.to(device), geometry.verts.to(device), geometry.vert_slot.to(device)
    )
    _TOPOLOGY[:] = [(weakref.ref(geometry.faces), device, topology)]
    return topology


def optical_blur(image: torch.Tensor, sigma: float, border: str = "reflect") -> torch.Tensor:
    """Gaussian low-pass of a (C, H, W) image with standard deviation `sigma` pixels, radius ceil(3 sigma).

    Separable; the taps are summed as shifted slices (one multiply-add per tap), several times faster on
    CPU than a depthwise conv2d at these sizes. `border` is "reflect" (the image formation's optical blur)
    or "replicate" (augmentation's, which also works on images smaller than the kernel); sigma = 0
    returns the image.
    """
    if sigma < 0 or not math.isfinite(sigma):
        raise UserError(f"blur_sigma must be a finite number >= 0, got {sigma!r}")
    if border not in ("reflect", "replicate"):
        raise UserError(f"border must be 'reflect' or 'replicate', got {border!r}")
    if sigma == 0:
        return image
    radius = max(1, math.ceil(3 * sigma))
    taps = torch.exp(-0.5 * (torch.arange(-radius, radius + 1, dtype=torch.float64) / sigma) ** 2)
    taps = (taps / taps.sum()).tolist()
    height, width = image.shape[-2:]
    padded = F.pad(image[None], (radius, radius, radius, radius), mode=border)[0]
    rows = padded[:, :, :width] * taps[0]  # along x
    for k, weight in enumerate(taps[1:], start=1):
        rows.add_(padded[:, :, k : k + width], alpha=weight)
    out = rows[:, :height] * taps[0]  # then along y
    for k, weight in enumerate(taps[1:], start=1):
        out.add_(rows[:, k : k + height], alpha=weight)
    return out
