"""Image formation: textured, Lambertian-shaded surfaces under a sun, a sky, supersampling, the
anti-aliasing filter, and the shutter's motion blur.

`render_image(view)` renders one `torchflow.view.FrameView`; `shade` colours Fragments from plain tensors;
`torchflow.render.texturing` holds mip pyramids, the texture atlas and trilinear sampling;
`torchflow.render.supersample` supersamples only the pixels that hold a change of surface.
"""

from torchflow.render.filter import gaussian_filter
from torchflow.render.image import (
    DEFAULT_FILTER_SIGMA,
    DEFAULT_MIP_BIAS,
    DEFAULT_SUPERSAMPLE,
    DEFAULT_SUPERSAMPLE_MODE,
    SUPERSAMPLE_MODES,
    render_image,
)
from torchflow.render.shading import shade, sky_image
from torchflow.render.texturing import MipTexture, TextureAtlas, mip_textures, texture_atlas

__all__ = [
    "DEFAULT_FILTER_SIGMA",
    "DEFAULT_MIP_BIAS",
    "DEFAULT_SUPERSAMPLE",
    "DEFAULT_SUPERSAMPLE_MODE",
    "MipTexture",
    "SUPERSAMPLE_MODES",
    "TextureAtlas",
    "gaussian_filter",
    "mip_textures",
    "render_image",
    "shade",
    "sky_image",
    "texture_atlas",
]
