"""What a request of `render_pair` / `render_sequence` takes beyond its outputs: the options (`PairOptions`,
the one place their defaults are written) and the step and frame rules for a scene.

The outputs are checked by `torchflow.truth.outputs.check_outputs`, the step and frame by the rules of
`torchflow.arguments`, here given the scene's frames and name for their messages.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass

import torch

from torchflow.arguments import DEFAULT_SUPERSAMPLE, NEAR, check_frame, check_step
from torchflow.errors import UserError
from torchflow.render import DEFAULT_SUPERSAMPLE_MODE
from torchflow.scene.lighting import Lighting
from torchflow.scene.scene import Scene

__all__ = ["PairOptions", "check_pair_frame", "check_pair_step"]


@dataclass(frozen=True)
class PairOptions:
    """How `render_pair` and `render_sequence` render a pair, with their defaults.

    Attributes:
        dtype: float32 or float64 for every floating output except the images (float32).
        device: where to render (None: the CPU).
        near: near plane of the camera, metres.
        occlusion_tolerance: relative depth margin of the occlusion test (`torchflow.truth.occlusion`),
            in [0, 1).
        supersample: images only: k in (1, 2, 4), rendered at k× resolution and box-filtered
            (`torchflow.render`); the flow stays at the final pixel centres. Default 2: with the
            default filter it keeps the back-warp NRMSE of every paper pair below the paper's.
        supersample_mode: images only: "adaptive" (the default: k × k samples only where a pixel's
            footprint changes surface) or "full" (the whole frame at k×); see `torchflow.render`.
        filter_sigma: images only: the Gaussian anti-aliasing filter in pixels (None: the renderer's
            default, `torchflow.render`; 0 for none).
        textures: images only: {material id: Texture or MipTexture}; None: the scene's own textures.
        lighting: images only: a `torchflow.scene.lighting.Lighting`; None: the scene's.
    """

    dtype: torch.dtype = torch.float32
    device: str | torch.device | None = None
    near: float = NEAR
    occlusion_tolerance: float = 1e-3
    supersample: int = DEFAULT_SUPERSAMPLE
    supersample_mode: str = DEFAULT_SUPERSAMPLE_MODE
    filter_sigma: float | None = None
    textures: dict | None = None
    lighting: Lighting | None = None

    def __post_init__(self):
        if self.dtype not in (torch.float32, torch.float64):
            raise UserError(f"dtype must be torch.float32 or torch.float64, got {self.dtype}")
        if not (self.occlusion_tolerance >= 0 and self.occlusion_tolerance < 1):
            raise UserError(f"occlusion_tolerance must be in [0, 1), got {self.occlusion_tolerance!r}")

    @classmethod
    def of(cls, options: dict, caller: str) -> PairOptions:
        """The options given to `caller` as keyword arguments.

        `blur_sigma=`, the old name of `filter_sigma=`, is taken for one release with a
        DeprecationWarning. A name that is no option is a TypeError, as for any function's keywords.
        """
        options = dict(options)
        if "blur_sigma" in options:
            if "filter_sigma" in options:
                raise UserError("give filter_sigma, not both filter_sigma and blur_sigma (its old name)")
            warnings.warn(
                f"{caller}(blur_sigma=...) is renamed {caller}(filter_sigma=...) (the anti-aliasing filter; "
                "'blur' is the shutter's motion blur); blur_sigma goes in the next release",
                DeprecationWarning,
                stacklevel=3,
            )
            options["filter_sigma"] = options.pop("blur_sigma")
        names = [field.name for field in dataclasses.fields(cls)]
        unknown = sorted(set(options) - set(names))
        if unknown:
            raise TypeError(f"{caller} got unknown options {unknown}; its options are {', '.join(names)}")
        return cls(**options)


def check_pair_step(scene: Scene, step, name: str = "step") -> int:
    """`step` checked for pairs of `scene`: an int >= 1 that fits in its frames (`arguments.check_step`)."""
    return check_step(step, name, frames=scene.num_frames, where=f"of scene {scene.name!r}")


def check_pair_frame(scene: Scene, frame, step: int, name: str = "frame") -> int:
    """`frame` checked as the first frame of a pair of `scene`, `step` frames apart
    (`arguments.check_frame`)."""
    last = scene.num_frames - 1
    return check_frame(
        frame,
        name,
        last=last - step,
        what=f"the pair's first frame, so that frame + step <= {last}, for scene {scene.name!r} with "
        f"{scene.num_frames} frames and step {step}",
    )
