"""The photometric jitter of `torchflow.data.augment`: colour steps as one affine map of RGB, a Gaussian
defocus and noise, applied to the images of a sample only (the ground truth does not depend on them).

"Defocus" is this jitter's Gaussian blur of a finished image; "blur" in torchflow means only the shutter's
motion blur (`torchflow.scene.factors.MotionBlur`)."""

from __future__ import annotations

import math
from typing import Protocol

import torch

from torchflow.errors import UserError
from torchflow.render.filter import gaussian_filter

__all__ = ["PhotometricDraws", "colour_matrix", "defocus", "hue_matrix", "jitter_frames", "jitter_images"]


class PhotometricDraws(Protocol):
    """What the jitter reads of a sample's draws (`torchflow.data.augment.AugmentParams` has it all):
    per frame (one value per frame of the pair or clip, frame 0 first) the (r, g, b) gains, brightness,
    contrast, saturation and hue in degrees; for the sample the noise and defocus standard deviations, and
    whether each frame has its own colour transform."""

    gain: tuple[tuple[float, float, float], ...]
    brightness: tuple[float, ...]
    contrast: tuple[float, ...]
    saturation: tuple[float, ...]
    hue_deg: tuple[float, ...]
    noise_sigma: float
    defocus_sigma: float
    colour_per_frame: bool


# ITU-R BT.601 luma weights (the grey of torchvision's rgb_to_grayscale and ColorJitter).
_LUMA = (0.299, 0.587, 0.114)


def hue_matrix(degrees: float) -> torch.Tensor:
    """(3, 3) float64 rotation of RGB colours by `degrees` about the grey axis (1, 1, 1) / √3.

    Rodrigues' formula R = cos θ I + sin θ [a]× + (1 − cos θ) a aᵀ; it keeps r + g + b and the grey
    colours, and 120° maps red to green, green to blue and blue to red.
    """
    theta = math.radians(degrees)
    c = 1.0 / math.sqrt(3.0)
    a = torch.full((3,), c, dtype=torch.float64)
    cross = torch.tensor([[0.0, -c, c], [c, 0.0, -c], [-c, c, 0.0]], dtype=torch.float64)  # [a]×
    return (
        math.cos(theta) * torch.eye(3, dtype=torch.float64)
        + math.sin(theta) * cross
        + (1 - math.cos(theta)) * torch.outer(a, a)
    )


def defocus(image: torch.Tensor, sigma: float) -> torch.Tensor:
    """(C, H, W) image convolved with a separable Gaussian of standard deviation `sigma` pixels,
    radius ceil(3 sigma), with replicated borders; sigma = 0 returns the image
    (`torchflow.render.gaussian_filter` with border "replicate")."""
    if sigma < 0 or not math.isfinite(sigma):
        raise UserError(f"sigma must be a finite number >= 0, got {sigma!r}")
    return gaussian_filter(image, sigma, border="replicate")


def colour_matrix(
    params: PhotometricDraws, frame: int, mean_grey: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """The colour steps of `jitter_images` for one frame as one affine map x -> A x + b of RGB.

    Gain and brightness D = diag(gain · brightness), contrast x -> m + c (x − m), saturation
    S = s I + (1 − s) 1 wᵀ (w the BT.601 luma weights), hue R (`hue_matrix`): A = R S c D and, since S and
    R keep grey colours (S 1 = R 1 = 1), b = (1 − c) m 1.

    Args:
        params: the draws; frame: the frame's index in them; mean_grey: m, the mean grey after gain
            and brightness.

    Returns:
        A (3, 3) and b (3,), float64.
    """
    d = torch.tensor(params.gain[frame], dtype=torch.float64) * params.brightness[frame]
    luma = torch.tensor(_LUMA, dtype=torch.float64)
    saturation = params.saturation[frame]
    s = saturation * torch.eye(3, dtype=torch.float64) + (1 - saturation) * torch.outer(torch.ones(3), luma)
    contrast = params.contrast[frame]
    a = hue_matrix(params.hue_deg[frame]) @ s @ torch.diag(contrast * d)
    return a, torch.full((3,), (1 - contrast) * mean_grey, dtype=torch.float64)


def jitter_images(image1, image2, params: PhotometricDraws, generator: torch.Generator):
    """(image1, image2) with the photometric jitter of `params`; either may be None (left None).

    The two frames of a pair through `jitter_frames` (the steps are described there).
    """
    return tuple(jitter_frames([image1, image2], params, generator))


def jitter_frames(images, params: PhotometricDraws, generator: torch.Generator) -> list:
    """The frames of a pair or clip with the photometric jitter of `params`; any may be None (left None).

    In order: gain · brightness, contrast about the mean grey (of the frames given, or of each frame
    with `colour_per_frame`), saturation about the BT.601 grey, hue rotation (`hue_matrix`) — together
    one affine map of RGB (`colour_matrix`) — then a clamp to [0, 1], a Gaussian defocus (`defocus`),
    additive Gaussian noise drawn from `generator` (independent per frame, frame 0's first, always drawn
    for every frame when noise_sigma > 0 so the stream does not depend on which images were requested)
    and a clamp to [0, 1]. Steps at their identity (all factors 1 and hue 0; sigma 0) are skipped, so the
    identity leaves the images bit-identical. Two frames are exactly `jitter_images`.

    Args:
        images: N (3, H, W) float images (or None), one per frame of `params` (a (N, 3, H, W) tensor
            iterates as its frames).
        params: the draws, with N values per frame field.
        generator: draws the noise.

    Returns:
        A list of N new (3, H, W) images (None where the input was None).

    Example:
        >>> params = Augment(brightness=(0.5, 1.5)).draw(augment_generator(0, 3), (48, 64), frames=3)
        >>> frames = torch.stack(jitter_frames(clip["images"], params, augment_generator(0, 3)))
    """
    images = list(images)
    if len(images) != len(params.gain):
        raise UserError(f"images has {len(images)} frames but the draws are for {len(params.gain)}")
    present = [k for k, im in enumerate(images) if im is not None]
    if not present:
        return images
    luma = torch.tensor(_LUMA, dtype=torch.float64)
    # m_k = mean grey of frame k after gain and brightness = luma · D_k · (channel means of frame k).
    greys = {}
    for k in present:
        channel_means = images[k].mean(dim=(-2, -1), dtype=torch.float64).cpu()
        scale = torch.tensor(params.gain[k], dtype=torch.float64) * params.brightness[k]
        greys[k] = float(luma @ (scale * channel_means))
    for k in present:
        identity = (
            params.gain[k] == (1.0, 1.0, 1.0)
            and params.brightness[k] == params.contrast[k] == params.saturation[k] == 1
            and params.hue_deg[k] == 0
        )
        if identity:
            continue
        mean = greys[k] if params.colour_per_frame else sum(greys.values()) / len(greys)
        a, b = colour_matrix(params, k, mean)
        image = images[k]
        flat = torch.addmm(b.to(image)[:, None], a.to(image), image.reshape(3, -1))
        images[k] = flat.view_as(image).clamp_(0.0, 1.0)
    images = [None if im is None else defocus(im, params.defocus_sigma) for im in images]
    if params.noise_sigma > 0:
        shape = images[present[0]].shape
        noise = torch.randn((len(images), *shape), generator=generator, dtype=torch.float32)
        for k in present:
            images[k] = (images[k] + params.noise_sigma * noise[k].to(images[k])).clamp_(0.0, 1.0)
    return images
