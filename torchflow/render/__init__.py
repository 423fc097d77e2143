"""Image formation: textured, Lambertian-shaded surfaces under a sun, a sky, supersampling and blur."""

from torchflow.render.image import (
    DEFAULT_BLUR_SIGMA,
    DEFAULT_MIP_BIAS,
    Lighting,
    optical_blur,
    render_image,
    shade,
)
from torchflow.render.texturing import MipTexture, TextureAtlas, mip_textures, texture_atlas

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
