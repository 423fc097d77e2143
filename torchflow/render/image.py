"""`render_image`: the image of one frame view, supersampled, shaded, optionally silhouette-antialiased and
optically blurred.

Images can be supersampled k × k (k in 1, 2, 4): the view is rasterised at k times the resolution with the
camera scaled accordingly and every k × k block is averaged; the block's average is centred on the final
pixel centre, so the flow (computed at the final resolution) stays defined at the same pixel centres.

Images are differentiable in the camera-space vertices (so in a camera pose given to
`FrameView.of(..., camera_pose=...)`): through the rasteriser's barycentrics, the interpolated uv and the
bilinear texture weights, and the face normals. The mip level of a pixel is a filter choice and gets no
gradient, nor does which face covers it (unless `silhouettes`).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from torchflow.errors import UserError
from torchflow.raster import antialias as raster_antialias
from torchflow.raster import edge_topology
from torchflow.render.blur import optical_blur
from torchflow.render.cache import IdentityCache
from torchflow.render.shading import shade
from torchflow.render.texturing import mip_textures
from torchflow.scene.lighting import Lighting
from torchflow.view import FrameView

__all__ = ["DEFAULT_BLUR_SIGMA", "DEFAULT_MIP_BIAS", "DEFAULT_SUPERSAMPLE", "render_image"]

DEFAULT_SUPERSAMPLE = 2
DEFAULT_BLUR_SIGMA = 1.0
DEFAULT_MIP_BIAS = 0.0
SUPERSAMPLES = (1, 2, 4)

_TOPOLOGIES = IdentityCache(4)  # silhouette topology of the scenes' packed meshes


def render_image(
    view: FrameView,
    textures: dict | None = None,
    *,
    supersample: int = DEFAULT_SUPERSAMPLE,
    lighting: Lighting | None = None,
    blur_sigma: float = DEFAULT_BLUR_SIGMA,
    mip_bias: float = DEFAULT_MIP_BIAS,
    silhouettes: bool = False,
) -> torch.Tensor:
    """(3, H, W) image of one frame view, differentiable in the view's vertices.

    Args:
        view: the frame (`torchflow.view.FrameView.of(scene, frame, ...)`); its Fragments at the
            supersampled resolution are rasterised once and kept on the view.
        textures: {material id: Texture or MipTexture}; default the scene's own `scene.textures`. Every
            visible material needs one.
        supersample: k in (1, 2, 4); the image is rendered at k× resolution and box-filtered.
        lighting: the light; default the scene's `scene.lighting`.
        blur_sigma: standard deviation in final pixels of a Gaussian applied after the k × k box
            average (0 for none), like a camera's optical blur; it band-limits the image so that
            sub-pixel motion resamples well (docs/images.md: NRMSE against run time).
        mip_bias: added to every texture mip level (> 0 is blurrier texture, less aliasing).
        silhouettes: blend colours across silhouette edges by their sub-pixel position
            (`torchflow.raster.antialias`, at the k× resolution, before the box filter), so the image is
            also differentiable where visibility changes: outlines against the sky and objects passing
            in front of others (~10 ms at 640×480; off by default, and nothing is computed when off).

    Returns:
        (3, H, W) in the view's dtype, in [0, 1].

    Example:
        >>> pose = scene.camera_pose(0).clone().requires_grad_(True)
        >>> image = render_image(FrameView.of(scene, 0, camera_pose=pose))
        >>> ((image - target) ** 2).mean().backward()  # pose.grad: (4, 4)
    """
    if supersample not in SUPERSAMPLES:
        raise UserError(f"supersample must be 1, 2 or 4, got {supersample!r}")
    scene, device = view.scene, view.device
    mips = mip_textures(scene.textures if textures is None else textures, device)
    light = scene.lighting if lighting is None else lighting
    geometry = view.geometry
    fragments = view.fragments(supersample)
    intrinsics = view.intrinsics_at(supersample)
    # Surfaces are told apart for the uv differences by material and object together.
    label = geometry.face_material * (int(geometry.face_slot.max()) + 1 if geometry.face_slot.numel() else 1)
    label = label + geometry.face_slot
    image = shade(fragments, view.verts, view.faces, geometry.uv, geometry.face_material, mips,
                  view.camera_T_world, intrinsics, light, face_label=label, mip_bias=mip_bias)  # fmt: skip
    if silhouettes:
        topology = _TOPOLOGIES.get(
            [geometry],
            str(device),
            lambda: edge_topology(view.faces, geometry.verts.to(device), geometry.vert_slot.to(device)),
        )
        blended = raster_antialias(image.permute(1, 2, 0), fragments, view.verts, view.faces, intrinsics,
                                   topology=topology, near=view.near)  # fmt: skip
        image = blended.permute(2, 0, 1)
    if supersample > 1:
        image = F.avg_pool2d(image[None], supersample)[0]
    return optical_blur(image, blur_sigma)
