"""The frames of one request: each frame's views and images made once, on first use, and kept while the
pairs in frame order still reach them; with a pool, the images of upcoming pairs formed in its thread.

`torchflow.truth.pair` assembles the outputs of a pair from a `FrameCache`; `render_sequence` shares one
cache between its pairs, so that a frame is rasterised and shaded once for the pair that ends on it and
the pair that starts on it.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import torch

from torchflow.errors import UserError
from torchflow.render import DEFAULT_FILTER_SIGMA, render_image
from torchflow.render.formation import factor_images
from torchflow.render.motion_blur import motion_blurred_image
from torchflow.render.shadows import sun_shadow_map
from torchflow.scene.scene import Scene
from torchflow.truth.outputs import OUTPUTS, TABLE
from torchflow.truth.request import PairOptions, check_pair_frame
from torchflow.view import FrameView

__all__ = ["IMAGE_SOURCES", "FrameCache"]

IMAGE_SOURCES = {
    row.name: (row.frame, "right" if "right view" in row.needs else "left", row.name.endswith("_linear"))
    for row in TABLE
    if "images" in row.needs
}
"""image output -> (its frame: 0 the pair's first, 1 its second; its camera; True for linear light)."""
# the per-pixel ground truth (not an image, not the object metadata) reads a view's 1× raster
_PER_PIXEL_TRUTH = [row for row in TABLE if "images" not in row.needs and row.shape.endswith("H, W)")]
_VIEW_RASTERS = {
    "left": frozenset(row.name for row in _PER_PIXEL_TRUTH),
    "right": frozenset(row.name for row in _PER_PIXEL_TRUTH if "right view" in row.needs),
}
# camera -> the outputs that read the 1× raster of its view (the left view's also for the right mask)


class FrameCache:
    """The frame views of one request and their images, made on first use; those of the last few frames
    are kept (step + 2 of them: pairs in frame order reach back `step` frames for their first frame).

    Args:
        scene: the scene.
        outputs: the requested output names, checked (`torchflow.truth.outputs.check_outputs`).
        options: how to render them.
        step: frames between the two frames of a pair, checked (`torchflow.truth.request.check_pair_step`).
        shared: True where frames serve several pairs: the pairs are handed copies of what is kept.

    Attributes:
        pool: where `prefetch` forms images (None: nothing is prefetched); set by the caller, which shuts
            it down.
    """

    def __init__(
        self, scene: Scene, outputs: frozenset, options: PairOptions, step: int, shared: bool = False
    ):
        self.scene = scene
        self.outputs = outputs
        self.options = options
        self.step = step
        self.shared = shared
        self.keep = step + 2
        self.image_options = dict(
            supersample=options.supersample,
            supersample_mode=options.supersample_mode,
            lighting=options.lighting,
            filter_sigma=DEFAULT_FILTER_SIGMA if options.filter_sigma is None else options.filter_sigma,
        )
        self.cameras = 2 if any("right view" in OUTPUTS[name].needs for name in outputs) else 1
        self.views: dict = {}
        self.images: dict = {}
        self.shadow_maps: dict = {}
        self.pool: ThreadPoolExecutor | None = None
        self.pending: dict = {}  # (frame, camera) -> Future of the images being formed

    def view(self, frame: int, dtype: torch.dtype | None = None, camera: str = "left") -> FrameView:
        """The view of a frame from a camera in `dtype` (default the request's)."""
        key = (frame, dtype or self.options.dtype, camera)
        if key not in self.views:
            options = self.options
            self.views[key] = FrameView.of(
                self.scene, frame, dtype=key[1], device=options.device, near=options.near, camera=camera
            )
            _forget_oldest(self.views, self.keep * 2 * self.cameras)
        return self.views[key]

    def image(self, frame: int, camera: str = "left", linear: bool = False) -> torch.Tensor:
        """(3, H, W) float32 image of a frame from a camera, displayed or in linear light."""
        key = (frame, camera)
        if key not in self.images:
            pending = self.pending.pop(key, None)
            if pending is not None:
                self.images[key] = pending.result()
            else:
                self.images[key] = self._form(*self._image_inputs(frame, camera))
            _forget_oldest(self.images, self.keep * self.cameras)
        return self.images[key][linear]

    def _image_inputs(self, frame: int, camera: str) -> tuple:
        """What `_form` takes for the image of a frame: its view (images are float32 whatever the ground
        truth's dtype) and the frame's shadow map where the scene's shadows are on (else None)."""
        shadows = self.scene.factors.shadows.on and not self.scene.factors.motion_blur.on
        return self.view(frame, torch.float32, camera), self.shadow_map(frame) if shadows else None

    def _form(self, view: FrameView, shadow_map) -> tuple:
        """The (displayed, linear) image of a view; reads nothing else of this object that changes, so
        it may run in a background thread."""
        textures = self.options.textures
        if self.scene.factors.motion_blur.on:
            image = motion_blurred_image(view, textures, render=render_image, **self.image_options)
        else:
            image = render_image(view, textures, shadow_map=shadow_map, **self.image_options)
        # fog, light, exposure and sensor (displayed, linear); the image itself twice when all are off
        return factor_images(image, view, lighting=self.options.lighting)

    def prefetch(self, frame) -> None:
        """Start forming, in `pool`, the images that the pair of `frame` will ask for and that are neither
        held nor started; nothing for a frame that the pair would refuse (it raises there). The views are
        made here (the calling thread's tables only change here); so is the 1× raster of a view that the
        ground truth also reads, so that the pair does not wait for it."""
        try:
            check_pair_frame(self.scene, frame, self.step)
        except UserError:
            return
        for key in self._image_keys(frame):
            if key in self.images or key in self.pending:
                continue
            view, shadow_map = self._image_inputs(*key)
            if self.options.dtype == torch.float32 and self.outputs & _VIEW_RASTERS[key[1]]:
                view.fragments()
            self.pending[key] = self.pool.submit(self._form, view, shadow_map)

    def cancel(self) -> None:
        """Drop the images started and not yet taken (those running finish first)."""
        for pending in self.pending.values():
            pending.cancel()
        self.pending.clear()
        self.pool = None

    def _image_keys(self, frame: int) -> list[tuple[int, str]]:
        """(frame, camera) of every image the pair of `frame` asks for."""
        keys = []
        for name, (k, camera, _) in IMAGE_SOURCES.items():
            if name in self.outputs and (frame + k * self.step, camera) not in keys:
                keys.append((frame + k * self.step, camera))
        return keys

    def shadow_map(self, frame: int):
        """The sun's shadow map of a frame, rasterised once from its left view for both cameras."""
        if frame not in self.shadow_maps:
            view = self.view(frame, torch.float32)
            self.shadow_maps[frame] = sun_shadow_map(view, lighting=self.options.lighting)
            _forget_oldest(self.shadow_maps, self.keep)
        return self.shadow_maps[frame]


def _forget_oldest(held: dict, keep: int) -> None:
    while len(held) > keep:
        del held[next(iter(held))]
