"""Image formation from Fragments: textured, Lambertian-shaded surfaces under a sun, and a sky.

Shading is view-independent (albedo × (ambient + sun · max(0, n · l)), with n the face normal turned
towards the camera), so a surface point has the same colour in every frame and brightness constancy,
which the back-warp validation measures, holds by construction.

Textures are sampled with trilinear mipmapping: the mip level of a pixel is log2 of its footprint in
texels, from the screen-space differences of the interpolated uv, so distant road texture is filtered
instead of aliasing and shimmering. All levels of all materials live in one `TextureAtlas` table, so a
view is filtered by a handful of gathers, whatever its number of materials and levels. On top of that,
images can be supersampled k × k (k in 1, 2, 4): the scene is rendered at k times the resolution with
the camera scaled accordingly and every k × k block is averaged; the block's average is centred on the
final pixel centre, so the flow (computed at the final resolution) stays defined at the same pixel
centres.

Images are differentiable in the camera-space vertices (so in a camera pose given to `render_image`):
through the rasteriser's barycentrics, the interpolated uv and the bilinear texture weights, and the face
normals. The mip level of a pixel is a filter choice and gets no gradient, nor does which face covers it.
"""

from __future__ import annotations

import math
import threading
import weakref
from collections import OrderedDict
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from torchflow.raster import antialias as raster_antialias
from torchflow.raster import edge_topology, rasterize
from torchflow.raster.fragments import Fragments
from torchflow.scene import transforms

DEFAULT_BLUR_SIGMA = 1.0
DEFAULT_MIP_BIAS = 0.0
SAMPLE_BLOCK = 1 << 15  # points per block of texture sampling (see TextureAtlas.sample_planar)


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


class MipTexture:
    """A texture tile with its mip pyramid, padded by one texel of wrap-around for seamless bilinear."""

    def __init__(self, image: torch.Tensor, metres, device=None):
        if image.dim() != 3 or image.shape[0] != 3:
            raise ValueError(f"texture image must have shape (3, H, W), got {tuple(image.shape)}")
        self.metres = (float(metres[0]), float(metres[1]))
        level = image.to(device=device, dtype=torch.float32)
        self.levels = [F.pad(level[None], (1, 1, 1, 1), mode="circular")]
        while max(level.shape[1:]) > 1:
            kernel = (2 if level.shape[1] > 1 else 1, 2 if level.shape[2] > 1 else 1)
            level = F.avg_pool2d(level[None], kernel, ceil_mode=True)[0]
            self.levels.append(F.pad(level[None], (1, 1, 1, 1), mode="circular"))
        self.height, self.width = image.shape[1:]

    @property
    def texels_per_metre(self) -> tuple[float, float]:
        return self.width / self.metres[0], self.height / self.metres[1]

    def sample(self, uv: torch.Tensor, level: torch.Tensor) -> torch.Tensor:
        """Trilinear samples (N, 3) at uv (N, 2) in metres (tiling) and fractional mip levels (N,).

        Differentiable in uv (the level is a filter choice and gets no gradient); see `TextureAtlas`.
        """
        atlas = texture_atlas({0: self}, self.levels[0].device)
        return atlas.sample(torch.zeros(uv.shape[0], dtype=torch.int64, device=uv.device), uv, level)


@dataclass(frozen=True)
class TextureAtlas:
    """Every padded mip level of every texture of a render in one flat table, sampled with plain gathers.

    Level l of texture slot s is stored row-major at `level_offset[s * max_levels + l]` with its one texel
    of wrap-around padding, so the four bilinear neighbours of any point of the tile are inside it. Trilinear
    filtering (Williams 1983, "Pyramidal parametrics"): texel i of a w-texel level has its centre at
    (i + 0.5) / w of the tile, bilinear between the four nearest centres (across the tile border by the
    padding), linear between levels floor(λ) and floor(λ) + 1 by frac(λ).

    Attributes:
        texels: (3, N) float32, planar RGB of all levels.
        slot: (M,) int64, texture slot of each material id below M; -1 where the material has no texture.
        metres: (S, 2) float64 tile size (u, v) of each slot.
        texels_per_metre: (S, 2) float64 at level 0.
        top_level: (S,) int64 index of each slot's last (1-texel) level.
        level_offset: (S * L,) flat index of padded texel (0, 0) of each level (L = max_levels); int32
            when the table has fewer than 2^31 texels, else int64.
        level_size: (2, S * L) float64 unpadded (width, height) of each level; 0 where a slot has fewer.
        max_levels: L.
    """

    texels: torch.Tensor
    slot: torch.Tensor
    metres: torch.Tensor
    texels_per_metre: torch.Tensor
    top_level: torch.Tensor
    level_offset: torch.Tensor
    level_size: torch.Tensor
    max_levels: int

    @classmethod
    def build(cls, textures: dict, device=None) -> TextureAtlas:
        """The atlas of {material id (int >= 0): MipTexture}; see `texture_atlas` for the cached one."""
        if any(not isinstance(t, MipTexture) for t in textures.values()):
            raise ValueError("textures must map material ids to MipTexture (see mip_textures)")
        materials = sorted(int(m) for m in textures)
        if materials and materials[0] < 0:
            raise ValueError(f"textures: material ids must be >= 0, got {materials[0]}")
        mips = [textures[m] for m in materials]
        max_levels = max((len(t.levels) for t in mips), default=1)
        planes, offsets, sizes = [], [], []
        for texture in mips:
            levels = [padded[0] for padded in texture.levels]
            # entries past a texture's top level are never read (levels are clamped to the top)
            for lv in range(max_levels):
                offsets.append(sum(p.shape[1] for p in planes))
                sizes.append(
                    (levels[lv].shape[2] - 2, levels[lv].shape[1] - 2) if lv < len(levels) else (0, 0)
                )
                if lv < len(levels):
                    planes.append(levels[lv].to(device).reshape(3, -1))
        start = sum(p.shape[1] for p in planes)
        texels = torch.cat(planes, 1) if planes else torch.zeros(3, 0, device=device)
        # The textures' levels become views of the table, so that a texture set is held once, not twice.
        for i, texture in enumerate(mips):
            if texture.levels[0].device == texels.device:
                texture.levels = [
                    texels[:, offsets[i * max_levels + lv] :][:, : p[0, 0].numel()].view(p.shape)
                    for lv, p in enumerate(texture.levels)
                ]
        slot = torch.full((materials[-1] + 1 if materials else 0,), -1, dtype=torch.int64)
        slot[torch.tensor(materials, dtype=torch.int64)] = torch.arange(len(materials))
        f64 = dict(dtype=torch.float64, device=device)
        return cls(
            texels=texels,
            slot=slot.to(device),
            metres=torch.tensor([t.metres for t in mips], **f64).view(-1, 2),
            texels_per_metre=torch.tensor([t.texels_per_metre for t in mips], **f64).view(-1, 2),
            top_level=torch.tensor([len(t.levels) - 1 for t in mips], dtype=torch.int64, device=device),
            level_offset=torch.tensor(
                offsets, dtype=torch.int32 if start < 2**31 else torch.int64, device=device
            ),
            level_size=torch.tensor(sizes, **f64).view(-1, 2).T.contiguous(),
            max_levels=max_levels,
        )

    def slots_of(self, materials: torch.Tensor, *, strict: bool = True) -> torch.Tensor:
        """(N,) texture slots of (N,) int64 material ids.

        A material without a texture raises a ValueError naming it, or gets slot -1 when not `strict`.
        """
        known = (materials >= 0) & (materials < self.slot.shape[0])
        slots = (
            self.slot.index_select(0, torch.where(known, materials, 0)) if self.slot.numel() else materials
        )
        slots = torch.where(known, slots, -1)
        if strict:
            _check_slots(slots, materials)
        return slots

    def sample(self, slots: torch.Tensor, uv: torch.Tensor, level: torch.Tensor) -> torch.Tensor:
        """Trilinear samples at uv of the textures of given slots.

        Args:
            slots: (N,) int64 texture slot per point (see `slots_of`).
            uv: (N, 2) texture coordinates in metres (the tile repeats); float32 or float64.
            level: (N,) fractional mip level, clamped to [0, top level of the slot]; used without gradient.

        Returns:
            (N, 3) in the dtype of uv, differentiable in uv (the bilinear weights are).
        """
        return self.sample_planar(slots, uv[:, 0], uv[:, 1], level).T

    def sample_planar(
        self, slots, u: torch.Tensor, v: torch.Tensor, level: torch.Tensor, *, out: torch.Tensor | None = None
    ) -> torch.Tensor:
        """`sample` with planar coordinates u, v (N,) each; returns (3, N), written into `out` (3, N) when
        given (not with autograd: then it is ignored).

        Points are taken in blocks of `SAMPLE_BLOCK`: the eight texels per point would otherwise need
        fresh buffers of ~100 bytes per point, which for a 1280×960 view cost more in page faults than
        the gathers themselves.
        """
        n = u.shape[0]
        if torch.is_grad_enabled() and (u.requires_grad or v.requires_grad):
            if n <= SAMPLE_BLOCK:
                return self._sample_block(slots, u, v, level)
            blocks = [
                self._sample_block(*(x[start : start + SAMPLE_BLOCK] for x in (slots, u, v, level)))
                for start in range(0, n, SAMPLE_BLOCK)
            ]
            return torch.cat(blocks, 1)
        # Without autograd each block writes its colours into the result and reuses one texel buffer.
        if out is None:
            out = torch.empty(3, n, dtype=u.dtype, device=u.device)
        size = 8 * min(n, SAMPLE_BLOCK)
        texels = _buffer("texels", 3 * size, self.texels.dtype, u.device).view(3, size)
        index = _buffer("index", size, self.level_offset.dtype, u.device)
        weight = _buffer("weight", size, u.dtype, u.device)
        for start in range(0, n, SAMPLE_BLOCK):
            stop = min(n, start + SAMPLE_BLOCK)
            part = (x[start:stop] for x in (slots, u, v, level))
            m = 8 * (stop - start)
            scratch = (texels[:, :m], index[:m].view(4, 2, -1), weight[:m].view(4, 2, -1))
            self._sample_block(*part, out=out[:, start:stop], scratch=scratch)
        return out

    def _sample_block(self, slots, u, v, level, out=None, scratch=None) -> torch.Tensor:
        """Trilinear samples (3, n) of one block; into `out` (3, n) and with `scratch` = buffers of the
        texels (3, 8n), their indices and their weights (4, 2, n) each, when given (no autograd then)."""
        dtype = u.dtype
        metres = self.metres.to(dtype)
        s = u / metres[:, 0].index_select(0, slots)
        t = v / metres[:, 1].index_select(0, slots)
        s, t = s - torch.floor(s.detach()), t - torch.floor(t.detach())
        top = self.top_level.index_select(0, slots)
        level = torch.minimum(level.detach().to(dtype).clamp(min=0), top.to(dtype))
        low = level.floor()
        frac = level - low
        key = slots * self.max_levels + low.long()
        keys = torch.stack((key, key + (low < top)))  # 2×N: levels floor(λ) and floor(λ) + 1 (or the top)
        level_size = self.level_size.to(dtype)
        size = level_size.new_empty(2, keys.numel())  # (w, h)×2×N, gathered row by row (fast 1-D path)
        for r in range(2):
            torch.index_select(level_size[r], 0, keys.view(-1), out=size[r])
        size = size.view(2, 2, -1)
        # padded texel j has its centre at j - 0.5 texels of the tile: x, y in padded texel units
        x, y = s * size[0] + 0.5, t * size[1] + 0.5
        x0, y0 = torch.floor(x.detach()), torch.floor(y.detach())
        fx = x - x0
        itype = self.level_offset.dtype  # int32 below 2^31 texels: half the index traffic of int64
        row = size[0].to(itype) + 2
        i00 = self.level_offset.index_select(0, keys.view(-1)).view(2, -1) + y0.to(itype) * row + x0.to(itype)
        bottom = (y - y0) * torch.stack((1 - frac, frac))  # 2×N: level weight × bilinear weight in y
        upper = torch.stack((1 - frac, frac)) - bottom
        if scratch is None:
            index = torch.stack((i00, i00 + 1, i00 + row, i00 + row + 1)).view(-1)  # 4×2×N
            weight = torch.stack(((1 - fx) * upper, fx * upper, (1 - fx) * bottom, fx * bottom)).view(8, -1)
            texels = self.texels.new_empty(3, index.shape[0])
        else:  # the same, written into the buffers
            texels, index, weight = scratch
            index[0].copy_(i00)
            torch.add(i00, 1, out=index[1])
            torch.add(i00, row, out=index[2])
            torch.add(index[2], 1, out=index[3])
            rest = 1 - fx
            for k, (a, b) in enumerate(((rest, upper), (fx, upper), (rest, bottom), (fx, bottom))):
                torch.mul(a, b, out=weight[k])
            index, weight = index.view(-1), weight.view(8, -1)
        for c in range(3):  # row by row: the contiguous 1-D gather is ~2x faster than along dim 1
            torch.index_select(self.texels[c], 0, index, out=texels[c])
        texels = texels.view(3, 8, -1).to(dtype)
        if out is None:
            out = texels[:, 0] * weight[0]
        else:
            torch.mul(texels[:, 0], weight[0], out=out)
        for k in range(1, 8):
            out.addcmul_(texels[:, k], weight[k])
        return out


def _check_slots(slots: torch.Tensor, materials: torch.Tensor) -> None:
    """ValueError naming the first material whose slot is -1 (no texture)."""
    if slots.numel() and int(slots.min()) < 0:
        raise ValueError(f"textures has no MipTexture for material {int(materials[slots < 0][0])}")


_WORKSPACE = threading.local()
_WORKSPACE_MAX = 1 << 20  # elements per buffer; larger ones are fresh (the workspace stays < 50 MB float32)


def _buffer(name: str, n: int, dtype: torch.dtype, device) -> torch.Tensor:
    """An uninitialised (n,) buffer for scratch without autograd, reused across calls (per thread).

    Fresh tensors of a view's size are mapped anew by the allocator and page-fault on first write, which
    costs several times the arithmetic written into them; so the shading's scratch lives here while
    n <= `_WORKSPACE_MAX` (~20 MB in all for a 640×480 view). The caller must not return it or keep
    it past the call.
    """
    if n > _WORKSPACE_MAX:
        return torch.empty(n, dtype=dtype, device=device)
    buffers = getattr(_WORKSPACE, "buffers", None)
    if buffers is None:
        buffers = _WORKSPACE.buffers = {}
    key = (name, dtype, str(device))
    held = buffers.get(key)
    if held is None or held.shape[0] < n:
        held = buffers[key] = torch.empty(max(n, SAMPLE_BLOCK), dtype=dtype, device=device)
    return held[:n]


_MIP_CACHE: dict = {}
_ATLAS_CACHE: OrderedDict = OrderedDict()
_ATLAS_CACHE_SIZE = 8


def texture_atlas(textures: dict, device=None) -> TextureAtlas:
    """The `TextureAtlas` of {material id: MipTexture}, built once per texture set and device.

    The cache holds the last few sets by identity of their MipTexture objects (so a scene's own textures
    get their own atlas, and the cached default textures of `mip_textures` reuse theirs).
    """
    device = torch.device("cpu") if device is None else torch.device(device)
    items = tuple(sorted(((int(m), t) for m, t in textures.items()), key=lambda item: item[0]))
    key = (str(device), tuple((m, id(t)) for m, t in items))
    hit = _ATLAS_CACHE.get(key)
    if hit is not None and all(a is b for (_, a), (_, b) in zip(hit[0], items, strict=True)):
        _ATLAS_CACHE.move_to_end(key)
        return hit[1]
    atlas = TextureAtlas.build(dict(items), device)
    _ATLAS_CACHE[key] = (items, atlas)
    while len(_ATLAS_CACHE) > _ATLAS_CACHE_SIZE:
        _ATLAS_CACHE.popitem(last=False)
    return atlas


def mip_textures(textures: dict | None, scene, device) -> dict:
    """{material id: MipTexture} from given textures, or the scene's: its own `scene.textures` over the
    default procedural ones.

    Default textures (road level scene.meta["texture"], 1 when absent) are built once per level and
    device and cached; so are the scene's own (by identity of its Texture objects), so that every frame
    of a scene gets the same MipTexture objects and with them the same cached `TextureAtlas`.
    """
    device = torch.device("cpu") if device is None else torch.device(device)
    if textures is None:
        from torchflow.scene.textures import default_textures

        level = int(scene.meta.get("texture", 1))
        key = (level, str(device))
        if key not in _MIP_CACHE:
            _MIP_CACHE[key] = {
                m: MipTexture(t.image, t.metres, device) for m, t in default_textures(level).items()
            }
        textures = {**_MIP_CACHE[key], **{m: _scene_mip(t, device) for m, t in scene.textures.items()}}
    return {
        m: t if isinstance(t, MipTexture) else MipTexture(t.image, t.metres, device)
        for m, t in textures.items()
    }


_SCENE_MIP_CACHE: OrderedDict = OrderedDict()


def _scene_mip(texture, device: torch.device) -> MipTexture:
    """The MipTexture of one of a scene's own Textures, cached by identity (the last 64)."""
    if isinstance(texture, MipTexture):
        return texture
    key = (id(texture), str(device))
    hit = _SCENE_MIP_CACHE.get(key)
    if hit is not None and hit[0] is texture:
        _SCENE_MIP_CACHE.move_to_end(key)
        return hit[1]
    mip = MipTexture(texture.image, texture.metres, device)
    _SCENE_MIP_CACHE[key] = (texture, mip)
    while len(_SCENE_MIP_CACHE) > 64:
        _SCENE_MIP_CACHE.popitem(last=False)
    return mip


def _uv_footprint(uv: torch.Tensor, same: torch.Tensor):
    """Per pixel, d uv / d x and d uv / d y (metres per pixel) from neighbour differences.

    Args:
        uv: (2, H, W) interpolated uv, planar.
        same: (H, W) int64 label (face material and object); differences are taken only between pixels
            with the same label, forward where possible, else backward, else zero.

    Returns:
        (d/dx, d/dy), each (2, H, W); up to `_WORKSPACE_MAX` points these are reused buffers, valid
        until the next call.
    """

    def axis_diff(dim):
        n = uv.shape[dim + 1]
        shape = list(uv.shape)
        shape[dim + 1] = n - 1
        fwd = _buffer("fwd", math.prod(shape), uv.dtype, uv.device).view(shape)
        torch.sub(uv.narrow(dim + 1, 1, n - 1), uv.narrow(dim + 1, 0, n - 1), out=fwd)  # uv.diff(dim + 1)
        ok = same.diff(dim=dim) == 0
        out = _buffer(f"footprint{dim}", uv.numel(), uv.dtype, uv.device).view(uv.shape).zero_()
        after, before = out.narrow(dim + 1, 1, n - 1), out.narrow(dim + 1, 0, n - 1)
        torch.where(ok, fwd, after, out=after)  # the backward difference where valid, else zero,
        torch.where(ok, fwd, before, out=before)  # then the forward one where that is valid
        return out

    return axis_diff(1), axis_diff(0)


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
        face_material: (F,) int64 material per face; each must have a `MipTexture` in `textures`.
        textures: {material id: MipTexture}.
        camera_T_world: (4, 4) float64, to bring the sun direction into the camera frame.
        intrinsics: the view's intrinsics (for the sky's ray directions).
        lighting: sun, ambient, sky.
        face_label: optional (F,) int64 label that separates surfaces for the uv differences
            (default: the material).
        mip_bias: added to every pixel's mip level (> 0 is blurrier texture, less aliasing).

    Returns:
        (3, H, W) in [0, 1], in the dtype of the Fragments (float32 from float32 vertices); differentiable
        in `verts_cam` through `fragments.bary` and the normals (the mip level is used without gradient).
    """
    device = verts_cam.device
    height, width = fragments.size
    face = fragments.face_id[0]
    covered = face >= 0
    dtype = fragments.bary.dtype
    image = _sky(intrinsics, camera_T_world, lighting, device, dtype)

    pix = covered.view(-1).nonzero().view(-1)
    if pix.numel() == 0:
        return image
    face_c = face.view(-1).index_select(0, pix)
    # uv at the covered pixels, planar: u_c, v_c (N,), differentiable in the vertices through the bary
    planar_bary = fragments.bary[0].permute(2, 0, 1).reshape(3, -1)  # the rasteriser's storage order
    face_uv = uv.to(device=device, dtype=dtype)[faces].permute(1, 2, 0)  # 3 corners × 2 × F
    # Without autograd the same sums are formed in place, in a few buffers (fresh ones page-fault).
    fast = not (
        torch.is_grad_enabled()
        and (fragments.bary.requires_grad or uv.requires_grad or verts_cam.requires_grad)
    )
    n = pix.shape[0]
    if fast:
        u_c, v_c, weight, part = (_buffer(f"shade{i}", n, dtype, device) for i in range(4))
        for k in range(3):
            torch.index_select(planar_bary[k], 0, pix, out=weight)
            for acc, c in zip((u_c, v_c), face_uv[k], strict=True):
                torch.index_select(c, 0, face_c, out=acc if k == 0 else part)
                (acc if k == 0 else part).mul_(weight)
                if k:
                    acc.add_(part)
    else:
        u_c = v_c = None
        for k in range(3):
            weight = planar_bary[k].index_select(0, pix)
            du, dv = (c.index_select(0, face_c) * weight for c in face_uv[k])
            u_c, v_c = (du, dv) if u_c is None else (u_c + du, v_c + dv)
    uv_img = _buffer("uv", 2 * height * width, dtype, device).view(2, -1).zero_()
    uv_img[0].index_copy_(0, pix, u_c.detach())  # row by row: 1-D index_copy_ is the fast path
    uv_img[1].index_copy_(0, pix, v_c.detach())
    uv_img = uv_img.view(2, height, width)
    label = (face_material if face_label is None else face_label).to(device)
    table = torch.cat((label.new_full((1,), -1), label))
    same = table.index_select(0, (face + 1).view(-1)).view(height, width)
    du_dx, du_dy = _uv_footprint(uv_img, same)

    # Flat Lambertian shading per face, with the normal turned towards the camera.
    v = verts_cam.to(torch.float64)
    p0, p1, p2 = (v[faces[:, k]] for k in range(3))
    normal = torch.linalg.cross(p1 - p0, p2 - p0)
    normal = normal / normal.norm(dim=1, keepdim=True).clamp(min=1e-30)
    normal = torch.where(((normal * p0).sum(1, keepdim=True) > 0), -normal, normal)
    sun = torch.as_tensor(lighting.sun_direction, dtype=torch.float64, device=device)
    sun_cam = camera_T_world[:3, :3].to(device) @ (sun / sun.norm())
    face_light = (lighting.ambient + lighting.sun * (normal @ sun_cam).clamp(min=0)).to(dtype)

    atlas = texture_atlas(textures, device)
    face_slot = atlas.slots_of(face_material.to(device), strict=False)
    slots = face_slot.index_select(0, face_c)
    if int(slots.min()) < 0:  # only the visible faces need a texture
        _check_slots(slots, face_material.to(device).index_select(0, face_c))
    per_metre = atlas.texels_per_metre.to(dtype).T.contiguous()
    scale = per_metre.new_empty(2, n)  # 2×N texels per metre, gathered row by row
    for r in range(2):
        torch.index_select(per_metre[r], 0, slots, out=scale[r])
    # the squared footprint: the longer of the pixel's two uv steps, in texels (no gradient: in place)
    squared, length, dv = (_buffer(f"shade{i}", n, dtype, device) for i in (2, 3, 4))  # 2, 3 are free
    for first, diff in ((True, du_dx), (False, du_dy)):
        out = squared if first else length
        torch.index_select(diff[0].view(-1), 0, pix, out=out)
        torch.index_select(diff[1].view(-1), 0, pix, out=dv)
        out.mul_(scale[0]).square_().addcmul_(dv.mul_(scale[1]), dv)
        if not first:
            torch.maximum(squared, length, out=squared)
    level = squared.clamp_(min=1e-12).log2_().mul_(0.5).add_(mip_bias).clamp_(min=0)
    scratch = _buffer("colour", 3 * n, dtype, device).view(3, n) if fast else None  # not kept by autograd
    colour = atlas.sample_planar(slots, u_c, v_c, level, out=scratch)
    light = face_light.index_select(0, face_c)
    colour = colour.mul_(light).clamp_(0, 1) if fast else (colour * light).clamp(0, 1)
    flat = image.view(3, -1)  # a fresh sky, written in place row by row
    for c in range(3):
        flat[c].index_copy_(0, pix, colour[c])
    return image


def _sky(intrinsics, camera_T_world, lighting: Lighting, device, dtype=torch.float32) -> torch.Tensor:
    """(3, H, W) sky gradient by the world elevation of each pixel's ray."""
    rx, ry = intrinsics.pixel_rays(dtype, device)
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
        raise ValueError(f"supersample must be 1, 2 or 4, got {supersample!r}")
    if dtype not in (torch.float32, torch.float64):
        raise ValueError(f"dtype must be torch.float32 or torch.float64, got {dtype!r}")
    if camera_pose is not None and (
        not isinstance(camera_pose, torch.Tensor)
        or camera_pose.shape != (4, 4)
        or not camera_pose.is_floating_point()
        or not bool(torch.isfinite(camera_pose.detach()).all())
    ):
        found = getattr(camera_pose, "shape", camera_pose)
        raise ValueError(f"camera_pose must be a finite float (4, 4) world_T_camera, got {found!r}")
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
    verts = geometry.to_camera(camera_T_world @ scene.object_poses(frame)).to(dtype=dtype, device=device)
    intrinsics = scene.intrinsics
    if supersample > 1:
        intrinsics = intrinsics.scaled(intrinsics.height * supersample, intrinsics.width * supersample)
    if fragments is None or supersample > 1 or fragments.bary.dtype != dtype:
        fragments = rasterize(verts, faces, intrinsics, near=near, face_object=geometry.face_slot.to(device))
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
        raise ValueError(f"blur_sigma must be a finite number >= 0, got {sigma!r}")
    if border not in ("reflect", "replicate"):
        raise ValueError(f"border must be 'reflect' or 'replicate', got {border!r}")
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
