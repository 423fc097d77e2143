"""Adaptive supersampling: k × k samples only where a pixel's footprint holds a change of surface.

`adaptive_image` forms an image from the view's 1× raster (the one its ground truth reads):

- `torchflow.render.refine.refine_mask` marks the pixels whose 3 × 3 neighbourhood shows more than one
  surface (~7 % of a 640×480 street view); `torchflow.render.footprint.uniform_footprints` proves most
  of those to hold one surface at every subsample all the same (the boundary crosses the footprint of
  one of the two neighbours only). The rest are refined (~2.7 %).
- A refined pixel is the mean of its k × k subsamples, shaded from the k× raster at those subsamples
  alone (`torchflow.raster.rasterize_subsamples`: the face, depth and barycentrics of the
  full k× raster there, bit for bit). A subsample's mip level is formed from the uv steps to the next
  subsample along x and y on its own face (`shade` takes them from the neighbouring subsamples).
- Every other pixel shows one surface over its footprint, whose k × k samples would differ only in the
  texture they read. One texture lookup stands for them: at the mip level the k× image reads there
  (log2 k below the 1× level) in a pyramid whose every level is pre-filtered by the k × k box seen in
  texels (`box_prefiltered`; k subsamples of a level-(λ - log2 k) pixel are one texel apart, and the box
  of k bilinear lookups one texel apart equals, at texel centres, the kernel [1, 2, ..., 2, 1] / 2k).
  Without it the 1× texture both aliases more and changes mip level between frames nearer the camera,
  which costs ~4 % of back-warp NRMSE on the high-contrast T4 road. Its uv steps are taken within the
  pixel's surface (`shade`'s face_label; by material and object, a pixel beside a crease between two
  faces of one material and object reads the step across it, ~13 % of NRMSE on the pixels proven
  uniform), and a marked pixel proven uniform with no neighbour on its surface along an axis takes the
  steps of its own face (`shade` has none to take there).

Then the image is blurred as every image is. Cost: one 1× shading pass, the refine mask and its proof,
the subsample raster, and k² × (refined pixels) shaded subsamples.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import torch

from torchflow.caches import IdentityCache
from torchflow.raster import rasterize_subsamples
from torchflow.render.environment import environment_colour
from torchflow.render.footprint import surface_siblings, uniform_footprints
from torchflow.render.refine import alone_at, marked, surface_ids, surface_map
from torchflow.render.shading import face_normals, factor_colour, shade, vertex_colours
from torchflow.render.texturing import MipTexture, check_slots, texture_atlas
from torchflow.scene.factors import Materials
from torchflow.scene.lighting import Lighting

__all__ = ["adaptive_image", "box_prefiltered", "refined_pixels", "shade_samples"]

_PREFILTERED = IdentityCache(64)
_UV_PLANES = IdentityCache(4)  # per view: its two shading passes share them (no gradient flows in them)
_FACE_TABLES = IdentityCache(64)  # per geometry, atlas, dtype and device: what shading subsamples reads
_VIEW_LIGHTS = IdentityCache(4)  # per view and light: its two shading passes share them


def box_prefiltered(textures: dict, supersample: int) -> dict:
    """{material: MipTexture} whose every level is the source level filtered by [1, 2, ..., 2, 1] / 2k
    (k = `supersample`, k - 1 twos) along both axes, continued past the edges as the texture wraps
    (`MipTexture.shifted`); built once per MipTexture and k."""
    return {
        m: _PREFILTERED.get([t], supersample, lambda t=t: _prefilter(t, supersample))
        for m, t in textures.items()
    }


def _prefilter(texture: MipTexture, k: int) -> MipTexture:
    half = k // 2
    weights = {offset: (1.0 if abs(offset) == half else 2.0) / (2 * k) for offset in range(-half, half + 1)}
    levels = []
    for level in texture.levels:
        texels = level[:, :, 1:-1, 1:-1]  # the padding is one texel of wrap-around
        for dim in (3, 2):
            texels = sum(w * texture.shifted(texels, offset, dim) for offset, w in weights.items())
        levels.append(texture.padded(texels[0]))
    filtered = copy.copy(texture)
    filtered.levels = levels
    return filtered


def refined_pixels(view, supersample: int) -> torch.Tensor:
    """(H, W) bool: the pixels of `view` that adaptive supersampling at k = `supersample` refines, those of
    `refine_mask` (a change of surface in the 3 × 3 neighbourhood of the 1× raster) that
    `uniform_footprints` does not prove to hold one surface at all k × k subsamples."""
    return _refinement(view, supersample)[0]


def _refinement(view, k: int, surface: torch.Tensor | None = None):
    """(refined (H, W) bool, flat indices of the marked pixels proven uniform and of the refined ones, the
    (H, W) surface map); `surface`: that map, when at hand."""
    geometry = view.geometry
    fragments = view.fragments(1)
    surfaces = surface_ids(geometry).to(view.device)
    if surface is None:
        surface = surface_map(fragments, surfaces)
    mask = marked(surface)
    candidates = mask.view(-1).nonzero().view(-1)
    siblings = surface_siblings(geometry.faces, surface_ids(geometry))
    uniform = uniform_footprints(candidates, fragments.face_id[0], view.verts, view.faces, view.intrinsics,
                                 view.near, surfaces, siblings, k)  # fmt: skip
    refined = candidates.index_select(0, (~uniform).nonzero().view(-1))
    uniform = candidates.index_select(0, uniform.nonzero().view(-1))
    mask.view(-1).index_fill_(0, uniform, False)
    return mask, uniform, refined, surface


def adaptive_image(view, mips: dict, supersample: int, lighting: Lighting, mip_bias: float,
                   materials: Materials | None = None, shadow_map=None):  # fmt: skip
    """The (3, H, W) image of `view` before blur, adaptively supersampled k = `supersample` (2 or 4),
    and the (H, W) bool mask of the refined pixels.

    Args:
        view: a `torchflow.view.FrameView`.
        mips: {material: MipTexture}.
        supersample: k.
        lighting: the light.
        mip_bias: added to every mip level.
        materials, shadow_map: the Materials and Shadows factors, as `shade`'s (default off); every pixel
            and subsample is coloured with them.
    """
    k = supersample
    geometry = view.geometry
    fragments = view.fragments(1)
    filtered = box_prefiltered(mips, k)
    # uv steps for the mip level within a surface: by material and object (`label`), a pixel beside a
    # crease between faces of one material and object would read the step across it
    surface = surface_map(fragments, surface_ids(geometry).to(view.device))
    image = shade(fragments, view.verts, view.faces, geometry.uv, geometry.face_material, filtered,
                  view.camera_T_world, view.intrinsics, lighting, mip_bias=mip_bias - math.log2(k),
                  materials=materials, shadow_map=shadow_map, pixel_label=surface,
                  vertex_colour=geometry.vertex_colour)  # fmt: skip
    mask, uniform, refined, surface = _refinement(view, k, surface)
    height, width = fragments.size
    image = image.reshape(3, -1)
    alone = uniform.index_select(0, alone_at(surface, uniform).nonzero().view(-1))
    if alone.numel():  # no step within the surface along an axis: these take the uv steps of their face
        face_id = fragments.face_id.view(-1).index_select(0, alone)
        bary = fragments.bary[0].permute(2, 0, 1).reshape(3, -1).index_select(1, alone)
        row = alone // width
        colours = shade_samples(face_id, bary, row, alone - row * width, view, filtered, view.intrinsics,
                                lighting, mip_bias - math.log2(k), materials, shadow_map)  # fmt: skip
        image.index_copy_(1, alone, colours)
    if refined.numel() == 0:
        return image.view(3, height, width), mask
    intrinsics = view.intrinsics_at(k)
    samples = rasterize_subsamples(view.verts, view.faces, view.intrinsics, mask, k, near=view.near,
                                   face_solid=view.face_solid)  # fmt: skip
    colours = shade_samples(samples.face_id, samples.bary, samples.row, samples.col, view, mips, intrinsics,
                            lighting, mip_bias, materials, shadow_map)  # fmt: skip
    means = colours.view(3, -1, k * k).mean(2)
    return image.index_copy_(1, refined, means).view(3, height, width), mask


def shade_samples(face_id, bary, row, col, view, mips: dict, intrinsics, lighting: Lighting, mip_bias,
                  materials: Materials | None = None, shadow_map=None):  # fmt: skip
    """(3, N) colours of N = P·k² subsamples in block order (P pixels, each k × k row-major), as `shade`
    colours the pixels of a k× raster, with each mip level from the uv steps of its own face to the next
    subsample along x and along y (`shade` takes them from the neighbouring subsamples, the same where
    those show the same face or surface).

    Args:
        face_id: (N,) int64 visible face (-1: the sky); bary: (3, N) its barycentrics.
        row, col: (N,) int64 pixel of each subsample in the k× image of `intrinsics`.
        view, mips, lighting, mip_bias, materials, shadow_map: as `adaptive_image`'s.
    """
    device, dtype = view.device, bary.dtype
    atlas = texture_atlas(mips, device)
    tables = _face_tables(view, atlas, dtype)
    face1 = (face_id + 1).to(torch.int32)
    if tables.untextured:  # only the visible faces need a texture
        seen = torch.zeros(tables.face_slot.shape[0] + 1, dtype=torch.bool, device=device)
        seen.index_fill_(0, face1.long(), True)
        visible = seen[1:].nonzero().view(-1)
        face_material = view.geometry.face_material.to(device)
        check_slots(tables.face_slot.index_select(0, visible), face_material.index_select(0, visible))

    u = v = None
    for corner in range(3):
        du, dv = (tables.corner_uv[corner][c].index_select(0, face1) * bary[corner] for c in range(2))
        u, v = (du, dv) if u is None else (u + du, v + dv)
    slots = tables.slot.index_select(0, face1)
    level = _mip_levels(face_id, face1, row, col, view, tables, intrinsics, mip_bias)

    # Flat Lambertian shading per face, with the normal turned towards the camera (as `shade`).
    light = _view_light(view, lighting, dtype)
    materials = Materials() if materials is None else materials
    texture = atlas.sample_planar(slots, u, v, level.view(-1))
    if view.geometry.vertex_colour is not None:
        colours = view.geometry.vertex_colour.to(device=device, dtype=dtype)
        texture = texture * vertex_colours(colours, view.faces, face1, bary)
    if materials.on or shadow_map is not None or lighting.ambient_colour is not None:
        rx, ry = intrinsics.centre_rays(row, col, dtype)
        colour = factor_colour(texture, face1, bary, rx, ry, view.verts, view.faces, light.normal,
                               light.sun_cam, view.geometry.face_material.to(device), lighting, materials,
                               shadow_map)  # fmt: skip
    else:
        colour = texture * light.lambert.index_select(0, face1)
    colour = colour.clamp(0, 1)

    # The sky of `torchflow.render.sky_image`, at the rays of the subsamples that see it.
    open_sky = (face_id < 0).nonzero().view(-1)
    if open_sky.numel() == 0:
        return colour
    rx, ry = intrinsics.centre_rays(row.index_select(0, open_sky), col.index_select(0, open_sky), dtype)
    if lighting.environment is not None:
        sky = environment_colour(lighting.environment, lighting.environment_rotation_deg, rx, ry,
                                 light.camera_T_world, (intrinsics.fx, intrinsics.fy), dtype)  # fmt: skip
        return colour.index_copy_(1, open_sky, sky)
    up = light.camera_T_world[:3, :3].to(dtype).to(device)[:, 2]
    rise = (up[0] * rx + up[1] * ry).add_(up[2])
    length = (rx**2 + ry**2).add_(1).sqrt_()
    s = rise.div_(length).clamp_(-1, 1).asin_().div_(math.radians(30)).clamp_(0, 1)
    horizon = torch.tensor(lighting.sky_horizon, dtype=dtype, device=device)[:, None]
    zenith = torch.tensor(lighting.sky_zenith, dtype=dtype, device=device)[:, None]
    return colour.index_copy_(1, open_sky, ((zenith - horizon) * s).add_(horizon))


@dataclass(frozen=True)
class _FaceTables:
    """What `shade_samples` reads per face of a scene's geometry with one texture atlas; the tables
    indexed by face + 1 hold the sky's entry first (face -1).

    Attributes:
        corner_uv: [corner][u or v] (F + 1,) uv of the face's corner, in the samples' dtype; 0 for the sky.
        slot: (F + 1,) int64 texture slot, 0 for the sky and for faces without a texture.
        texels_per_metre: (u, v) (F + 1,) float64 of the face's slot at level 0.
        face_slot: (F,) int64 texture slot, -1 where the face's material has no texture.
        untextured: whether some face has none.
    """

    corner_uv: list
    slot: torch.Tensor
    texels_per_metre: tuple
    face_slot: torch.Tensor
    untextured: bool


def _face_tables(view, atlas, dtype) -> _FaceTables:
    """The `_FaceTables` of a view's geometry and `atlas`, built once per geometry, atlas and dtype."""
    key = (dtype, str(view.device))
    return _FACE_TABLES.get([view.geometry, atlas], key, lambda: _build_face_tables(view, atlas, dtype))


def _build_face_tables(view, atlas, dtype) -> _FaceTables:
    device, faces = view.device, view.faces
    face_slot = atlas.slots_of(view.geometry.face_material.to(device), strict=False)
    uv = view.geometry.uv.to(device=device, dtype=dtype)

    def with_sky(table: torch.Tensor, empty) -> torch.Tensor:
        return torch.cat((table.new_full((1,), empty), table))

    corner_uv = [[with_sky(uv[:, c].index_select(0, faces[:, k]), 0.0) for c in range(2)] for k in range(3)]
    slot = with_sky(torch.where(face_slot >= 0, face_slot, 0), 0)
    per_metre = tuple(atlas.texels_per_metre[:, c].index_select(0, slot) for c in range(2))
    untextured = bool(face_slot.numel()) and int(face_slot.min()) < 0
    return _FaceTables(corner_uv, slot, per_metre, face_slot, untextured)


@dataclass(frozen=True)
class _ViewLight:
    """What `shade_samples` reads of a view's light: the (F, 3) float64 face normals turned towards the
    camera (`face_normals`), the (3,) float64 unit direction towards the sun in camera axes, the (F + 1,)
    Lambertian term ambient + sun · max(0, n · l) per face + 1 in the samples' dtype (0 for the sky), and
    camera_T_world."""

    normal: torch.Tensor
    sun_cam: torch.Tensor
    lambert: torch.Tensor
    camera_T_world: torch.Tensor


def _view_light(view, lighting: Lighting, dtype) -> _ViewLight:
    """The `_ViewLight` of a view, kept for the view's next call unless its vertices require grad (then
    each call builds its own graph, as `FrameView.fragments`)."""
    if view.verts.requires_grad:
        return _build_view_light(view, lighting, dtype)
    return _VIEW_LIGHTS.get([view], (lighting, dtype), lambda: _build_view_light(view, lighting, dtype))


def _build_view_light(view, lighting: Lighting, dtype) -> _ViewLight:
    device = view.device
    normal = face_normals(view.verts, view.faces)
    sun = torch.as_tensor(lighting.sun_direction, dtype=torch.float64, device=device)
    camera_T_world = view.camera_T_world
    sun_cam = camera_T_world[:3, :3].to(device) @ (sun / sun.norm())
    lambert = (lighting.ambient + lighting.sun * (normal @ sun_cam).clamp(min=0)).to(dtype)
    return _ViewLight(normal, sun_cam, torch.cat((lambert.new_zeros(1), lambert)), camera_T_world)


def _mip_levels(face_id, face1, row, col, view, tables: _FaceTables, intrinsics, mip_bias) -> torch.Tensor:
    """(N,) mip level of each subsample as `torchflow.render.texturing.mip_level` forms it (log2 of the
    longer uv step in texels, + `mip_bias`, >= 0), with the steps to the next subsample along x and y
    taken on the subsample's own face: its plane and uv continued past its edges. No gradient.

    On a face's plane the barycentrics along the ray r = (rx, ry, 1) are (r · n_c) / (r · Σ n_c), so
    uv(r) = (r · a) / (r · n) with a = Σ uv_c n_c and n = Σ n_c: three dot products per position.
    """
    with torch.no_grad():
        planes = _UV_PLANES.get([view], None, lambda: _uv_planes(view))
        visible = face_id.clamp(min=0)
        # per subsample: the x, y and constant coefficient of a_u, a_v and n, one 1-D gather each
        a_u, a_v, normal = ([t.index_select(0, visible) for t in table] for table in planes)
        rx, ry = intrinsics.centre_rays(row, col, torch.float64)
        dot_u, dot_v, dot_n = (c[0] * rx + c[1] * ry + c[2] for c in (a_u, a_v, normal))
        here_u, here_v = dot_u / dot_n, dot_v / dot_n
        per_u, per_v = (t.index_select(0, face1) for t in tables.texels_per_metre)
        longest = None
        for axis, step in ((0, 1.0 / intrinsics.fx), (1, 1.0 / intrinsics.fy)):  # one subsample along x, y
            on_n = dot_n + normal[axis] * step
            du = ((dot_u + a_u[axis] * step) / on_n - here_u) * per_u
            dv = ((dot_v + a_v[axis] * step) / on_n - here_v) * per_v
            squared = du * du + dv * dv
            longest = squared if longest is None else torch.maximum(longest, squared)
        return longest.to(view.dtype).clamp_(min=1e-12).log2_().mul_(0.5).add_(mip_bias).clamp_(min=0)


def _uv_planes(view):
    """Per face of `view`, the coefficients of a_u, a_v and n of `_mip_levels` as three (x, y, z) tuples of
    contiguous (F,) float64 tensors."""
    with torch.no_grad():
        p = [view.verts.detach().to(torch.float64).index_select(0, view.faces[:, c]) for c in range(3)]
        n = [torch.linalg.cross(p[(c + 1) % 3], p[(c + 2) % 3]) for c in range(3)]  # barycentric_c ∝ r · n_c
        uv = view.geometry.uv.to(device=view.device, dtype=torch.float64)
        corner_uv = [uv.index_select(0, view.faces[:, c]) for c in range(3)]
        total = n[0] + n[1] + n[2]
        tables = [sum(n[c] * corner_uv[c][:, j : j + 1] for c in range(3)) for j in range(2)] + [total]
        return [tuple(t[:, i].contiguous() for i in range(3)) for t in tables]
