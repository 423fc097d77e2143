"""`render_image`: the image of one frame view, supersampled, shaded, optionally silhouette-antialiased and
band-limited by the anti-aliasing filter.

Images can be supersampled k × k (k in 1, 2, 4). In the default "adaptive" mode only the pixels whose
footprint meets a change of surface get their k × k samples, from a k× raster of those subsamples alone,
and every other pixel is shaded once from the 1× raster with textures filtered as its k × k samples would
be (`torchflow.render.supersample`); in "full" mode the whole view is rasterised at k times the
resolution with the camera scaled accordingly and every k × k block is averaged. Either way a block's
average is centred on the final pixel centre, so the flow (computed at the final resolution) stays
defined at the same pixel centres.

Images are differentiable in the camera-space vertices (so in a camera pose given to
`FrameView.of(..., camera_pose=...)`): through the rasteriser's barycentrics, the interpolated uv and the
bilinear texture weights, and the face normals. The mip level of a pixel is a filter choice and gets no
gradient, nor does which face covers it (unless `silhouettes`).
"""

from __future__ import annotations

import math
import numbers
import warnings

import torch
import torch.nn.functional as F

from torchflow.arguments import DEFAULT_SUPERSAMPLE, check_supersample
from torchflow.caches import IdentityCache
from torchflow.errors import UserError
from torchflow.raster import antialias as raster_antialias
from torchflow.raster import edge_topology
from torchflow.render.filter import gaussian_filter
from torchflow.render.shading import shade
from torchflow.render.shadows import sun_shadow_map
from torchflow.render.supersample import adaptive_image
from torchflow.render.texturing import mip_textures
from torchflow.scene.lighting import Lighting
from torchflow.view import FrameView

__all__ = [
    "DEFAULT_FILTER_SIGMA",
    "DEFAULT_MIP_BIAS",
    "DEFAULT_SUPERSAMPLE",
    "DEFAULT_SUPERSAMPLE_MODE",
    "SUPERSAMPLE_MODES",
    "render_image",
]

DEFAULT_SUPERSAMPLE_MODE = "adaptive"
SUPERSAMPLE_MODES = ("adaptive", "full")
DEFAULT_FILTER_SIGMA = 1.0
"""Standard deviation in final pixels of the images' Gaussian anti-aliasing filter."""
DEFAULT_MIP_BIAS = 0.0

_TOPOLOGIES = IdentityCache(4)  # silhouette topology of the scenes' packed meshes


def render_image(
    view: FrameView,
    textures: dict | None = None,
    *,
    supersample: int = DEFAULT_SUPERSAMPLE,
    supersample_mode: str = DEFAULT_SUPERSAMPLE_MODE,
    lighting: Lighting | None = None,
    filter_sigma: float = DEFAULT_FILTER_SIGMA,
    mip_bias: float = DEFAULT_MIP_BIAS,
    silhouettes: bool = False,
    shadow_map=None,
    blur_sigma: float | None = None,
) -> torch.Tensor:
    """(3, H, W) image of one frame view, differentiable in the view's vertices.

    The scene's `Materials` and `Shadows` factors (`view.scene.factors`) act here, on every pixel and
    subsample alike (`torchflow.render.shading.factor_colour`).

    Args:
        view: the frame (`torchflow.view.FrameView.of(scene, frame, ...)`); its Fragments at the
            supersampled resolution are rasterised once and kept on the view.
        textures: {material id: Texture or MipTexture}; default the scene's own `scene.textures`. Every
            visible material needs one.
        supersample: k in (1, 2, 4): k × k samples a pixel, box-filtered.
        supersample_mode: "adaptive" (default): k × k samples only in the pixels whose 3 × 3
            neighbourhood in the 1× raster holds more than one surface (a silhouette, another object, a
            depth step, another material, normal or texture mapping; not a seam between coplanar faces of
            one surface) and that do not provably hold one surface at every subsample, ~2.7 % of a paper
            view; the others shaded once with textures filtered as their k × k samples would be. A k = 2
            pair costs ~1.4-1.5× a k = 1 pair against ~3.6× for "full", at the same back-warp NRMSE
            (docs/images.md). "full": the whole view rasterised and shaded at k× resolution. Either is
            the same at k = 1.
        lighting: the light; default the scene's `scene.lighting`.
        filter_sigma: standard deviation in final pixels of the Gaussian anti-aliasing filter applied
            after the k × k box average (0 for none; `torchflow.render.filter.gaussian_filter`), like a
            camera's optical low-pass; it band-limits the image so that sub-pixel motion resamples well
            (docs/images.md: NRMSE against run time).
        mip_bias: added to every texture mip level (> 0 is blurrier texture, less aliasing).
        silhouettes: blend colours across silhouette edges by their sub-pixel position
            (`torchflow.raster.antialias`, at the k× resolution, before the box filter), so the image is
            also differentiable where visibility changes: outlines against the sky and objects passing
            in front of others (~10 ms at 640×480; off by default, and nothing is computed when off).
            It needs the dense k× raster, so an image with silhouettes is supersampled in "full" mode.
        shadow_map: the frame's `torchflow.render.shadows.ShadowMap` when the scene's Shadows are on (made
            from the view when not given; a stereo pair's two cameras share the left one's).
        blur_sigma: the old name of `filter_sigma`, deprecated (a DeprecationWarning); it goes in the
            next release.

    Returns:
        (3, H, W) in the view's dtype, in [0, 1].

    Example:
        >>> pose = scene.camera_pose(0).clone().requires_grad_(True)
        >>> image = render_image(FrameView.of(scene, 0, camera_pose=pose))
        >>> ((image - target) ** 2).mean().backward()  # pose.grad: (4, 4)
    """
    check_supersample(supersample)
    if supersample_mode not in SUPERSAMPLE_MODES:
        raise UserError(f"supersample_mode must be 'adaptive' or 'full', got {supersample_mode!r}")
    filter_sigma = _filter_sigma(filter_sigma, blur_sigma)
    scene = view.scene
    mips = mip_textures(scene.textures if textures is None else textures, view.device)
    light = scene.lighting if lighting is None else lighting
    shadow_map = _frame_shadow_map(view, light, shadow_map)
    if supersample > 1 and supersample_mode == "adaptive" and not silhouettes:
        materials = scene.factors.materials
        image, _ = adaptive_image(view, mips, supersample, light, mip_bias, materials, shadow_map)
    else:
        image = _full_image(view, mips, supersample, light, mip_bias, silhouettes, shadow_map)
    return gaussian_filter(image, filter_sigma)


def _filter_sigma(filter_sigma, blur_sigma) -> float:
    """`filter_sigma`, or the deprecated `blur_sigma` when given; checked before anything is rendered."""
    if blur_sigma is not None:
        warnings.warn(
            "render_image(blur_sigma=...) is deprecated: the anti-aliasing filter's width is filter_sigma",
            DeprecationWarning,
            stacklevel=3,
        )
        if filter_sigma != DEFAULT_FILTER_SIGMA:
            raise UserError(f"give filter_sigma or the deprecated blur_sigma, not both (got {blur_sigma!r})")
        filter_sigma = blur_sigma
    if not isinstance(filter_sigma, numbers.Real) or not (math.isfinite(filter_sigma) and filter_sigma >= 0):
        raise UserError(f"filter_sigma must be a finite number >= 0, got {filter_sigma!r}")
    return filter_sigma


def _frame_shadow_map(view: FrameView, light: Lighting, shadow_map):
    """The view's shadow map where the scene's Shadows are on (None where off): `shadow_map` seen from the
    view's camera, or the view's own."""
    if not view.scene.factors.shadows.on:
        return None
    if shadow_map is None:
        return sun_shadow_map(view, lighting=light)
    return shadow_map.seen_from(view.world_T_camera)


def _full_image(view: FrameView, mips: dict, supersample: int, light: Lighting, mip_bias: float,
                silhouettes: bool, shadow_map) -> torch.Tensor:  # fmt: skip
    """The (3, H, W) image before the filter from the dense raster at k = `supersample` (k = 1, "full"
    mode, or silhouettes), each k × k block averaged."""
    geometry = view.geometry
    # Surfaces are told apart for the uv differences by material and object together.
    label = geometry.face_material * (int(geometry.face_slot.max()) + 1 if geometry.face_slot.numel() else 1)
    label = label + geometry.face_slot
    fragments = view.fragments(supersample)
    intrinsics = view.intrinsics_at(supersample)
    image = shade(fragments, view.verts, view.faces, geometry.uv, geometry.face_material, mips,
                  view.camera_T_world, intrinsics, light, face_label=label, mip_bias=mip_bias,
                  materials=view.scene.factors.materials, shadow_map=shadow_map,
                  vertex_colour=geometry.vertex_colour)  # fmt: skip
    if silhouettes:
        device = view.device
        topology = _TOPOLOGIES.get(
            [view if view.scene.deforming else geometry], str(device), lambda: _topology(view)
        )
        blended = raster_antialias(image.permute(1, 2, 0), fragments, view.verts, view.faces, intrinsics,
                                   topology=topology, near=view.near)  # fmt: skip
        image = blended.permute(2, 0, 1)
    if supersample > 1:
        image = F.avg_pool2d(image[None], supersample)[0]
    return image


def _topology(view: FrameView):
    """The silhouette topology of a view's meshes: vertices at one position of one object are welded. A
    deforming object's vertices are welded where they meet at rest and in the view, since vertices that
    meet at rest may part when deformed."""
    geometry, device = view.geometry, view.device
    groups = geometry.vert_slot.to(device)
    if view.scene.deforming:
        where = torch.cat((groups[:, None].to(torch.float64), view.verts.detach().to(torch.float64)), 1)
        groups = torch.unique(where, dim=0, return_inverse=True)[1]
    return edge_topology(view.faces, geometry.verts.to(device), groups)
